"""``vista-mani train ais``: calibrate the Adaptive Imagination Scheduler's thresholds on TRAIN episodes.

Why calibrate: u_t and s_t have no natural units (s_t is a cosine of a small encoder's embeddings, u_t
mixes an entropy with a revisit rate), so fixed thresholds would put the agent in one mode always.
Why to a share: the static share is what the design states ("static on roughly 40 % of the steps")
and what costs depend on; a median of each marginal gives whatever joint share the correlation of
u and s makes (0.15 on the schema 1 calibration).

The command runs ``vista`` with ``ais=false`` (always dynamic, so both quantities are measured on
every step; s_t is measured against I_SD in every mode) on the first N episodes of a train split,
drops the initial-spin steps (trace rows with ``agent_mode == "spin"``: the scheduler's decision
matters once the agent moves), and sets the thresholds with :func:`thresholds_for_share`. The result
goes to ``data/models/ais_thresholds.json`` (schema 2) with the run's provenance; the agent reads it
as its defaults (:mod:`vista_mani.agents.vista.ais`). The run itself stays in ``--runs``
(``runs/ais_calibration``), which ``vista-mani train reasoner`` labels. Never run on val.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vista_mani.agents.vista.ais import THRESHOLDS_FILE

DEFAULT_OUT = THRESHOLDS_FILE
DEFAULT_SHARE = 0.4
_BISECTION_STEPS = 60


def joint_share(u: np.ndarray, s: np.ndarray, tau_u: float, tau_s: float) -> float:
    """Share of steps the scheduler would put in static mode (no hysteresis): u < tau_u, s > tau_s."""
    return float(np.mean((u < tau_u) & (s > tau_s))) if len(u) else 0.0


def thresholds_for_share(
    u: Sequence[float], s: Sequence[float], share: float
) -> tuple[float, float]:
    """(tau_u, tau_s) so that the share of steps with ``u < tau_u`` and ``s > tau_s`` is ``share``
    as closely as the data allow.

    One quantile level q for both marginals, ``tau_u = quantile(u, q)`` and
    ``tau_s = quantile(s, 1 - q)``: the two signals count alike, and the joint share grows
    monotonically with q, so q is found by bisection (ties in the data make the share a step
    function; the closest q evaluated wins, the smaller on equal error).
    """
    ua, sa = np.asarray(u, dtype=np.float64), np.asarray(s, dtype=np.float64)
    if ua.shape != sa.shape or ua.ndim != 1 or len(ua) == 0:
        raise ValueError(
            f"thresholds_for_share: u {ua.shape} and s {sa.shape}: need equal, 1-D, > 0"
        )
    if not (np.isfinite(ua).all() and np.isfinite(sa).all()):
        raise ValueError("thresholds_for_share: u and s must be finite")
    if not 0.0 < share < 1.0:
        raise ValueError(f"thresholds_for_share: share={share!r} must be in (0, 1)")

    def taus(q: float) -> tuple[float, float]:
        return float(np.quantile(ua, q)), float(np.quantile(sa, 1.0 - q))

    def err(q: float) -> float:
        return joint_share(ua, sa, *taus(q)) - share

    lo, hi = 0.0, 1.0
    best_q, best_e = 0.0, abs(err(0.0))
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        e = err(mid)
        if abs(e) < best_e or (abs(e) == best_e and mid < best_q):
            best_q, best_e = mid, abs(e)
        if e < 0:
            lo = mid
        else:
            hi = mid
    # q = 1 puts tau_u at max(u), which no u is below: the top end is reached by the bisection only
    return taus(best_q)


def trace_values(traces: Path) -> tuple[list[float], list[float], int]:
    """(u, s, spin rows dropped) of every trace row under ``traces`` (``*.jsonl``)."""
    u, s, spin = [], [], 0
    for f in sorted(traces.glob("*.jsonl")):
        for n, line in enumerate(f.read_text().splitlines(), 1):
            row = json.loads(line)
            if row.get("agent_mode") == "spin":
                spin += 1
                continue
            try:
                u.append(float(row["u"]))
                s.append(float(row["s"]))
            except (KeyError, TypeError, ValueError) as e:
                raise SystemExit(f"{f}:{n}: trace row without numeric 'u' and 's' ({e})") from e
    return u, s, spin


def calibrate(
    runs: str,
    episodes: int,
    split: str,
    env_id: str,
    static_share: float,
    workers: int,
    out: str | Path,
) -> dict:
    from vista_mani.eval.run import EvalConfig, evaluate

    if not split.startswith("train"):
        raise SystemExit(f"--split {split!r}: calibration uses train splits only")
    run_dir = Path(runs)
    evaluate(
        EvalConfig(
            out=run_dir,
            env_id=env_id,
            split=split,
            agent="vista",
            agent_options={"ais": "false"},
            episodes=episodes,
            workers=workers,
            resume=True,
            progress=True,
        )
    )
    u, s, spin = trace_values(run_dir / "traces")
    if not u:
        raise SystemExit(f"{run_dir}/traces: no trace rows after the spin; did the run finish?")
    tau_u, tau_s = thresholds_for_share(u, s, static_share)
    ua, sa = np.asarray(u), np.asarray(s)
    res = {
        "schema_version": 2,
        "tau_u": tau_u,
        "tau_s": tau_s,
        "static_share": static_share,
        "static_share_if_applied": joint_share(ua, sa, tau_u, tau_s),
        "s_margin": 0.0,
        "steps": len(u),
        "spin_steps_dropped": spin,
        "episodes": episodes,
        "split": split,
        "env": env_id,
        "run": str(run_dir),
        "u_percentiles": {str(p): float(np.percentile(ua, p)) for p in (10, 25, 50, 75, 90)},
        "s_percentiles": {str(p): float(np.percentile(sa, p)) for p in (10, 25, 50, 75, 90)},
    }
    Path(out).write_text(json.dumps(res, indent=1))
    return res


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--episodes", type=int, default=24, help="first N episodes of the split")
    p.add_argument("--split", default="train", help="a train split (never val)")
    p.add_argument("--env", default="VistaObjectNav-v1")
    p.add_argument(
        "--static-share",
        type=float,
        default=DEFAULT_SHARE,
        help="target share of (non-spin) steps in static mode",
    )
    p.add_argument("--runs", default="runs/ais_calibration", help="run directory (resumable)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=str(DEFAULT_OUT))
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani train ais``."""
    if not 0.0 < args.static_share < 1.0:
        raise SystemExit(f"--static-share {args.static_share}: must be in (0, 1)")
    res = calibrate(
        args.runs, args.episodes, args.split, args.env, args.static_share, args.workers, args.out
    )
    print(json.dumps(res, indent=1))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0
