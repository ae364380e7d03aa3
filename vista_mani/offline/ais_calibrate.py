"""``vista-mani train ais``: calibrate the Adaptive Imagination Scheduler's thresholds on TRAIN episodes.

Why calibrate: u_t and s_t have no natural units (s_t is a cosine of a small encoder's embeddings, u_t
mixes an entropy with a revisit rate), so fixed thresholds would put the agent in one mode always.
The command runs ``vista`` with ``ais=false`` (always dynamic, so both quantities are measured on
every step) on the first N episodes of a train split, and sets ``tau_u`` and ``tau_s`` to the
requested quantiles of the per-step values (defaults: the median of each, so roughly a quarter of
the steps qualify for static mode when both are independent). The thresholds go to
``data/models/ais_thresholds.json`` with the run's provenance; the agent reads them as its defaults
(:mod:`vista_mani.agents.vista.ais`). The run itself stays in ``--runs`` (``runs/ais_calibration``),
which ``vista-mani train reasoner`` labels. Never run on val.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from vista_mani.agents.vista.ais import THRESHOLDS_FILE

DEFAULT_OUT = THRESHOLDS_FILE


def calibrate(
    runs: str,
    episodes: int,
    split: str,
    env_id: str,
    q_u: float,
    q_s: float,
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
    u, s = [], []
    for f in sorted((run_dir / "traces").glob("*.jsonl")):
        for line in f.read_text().splitlines():
            row = json.loads(line)
            u.append(row["u"])
            s.append(row["s"])
    if not u:
        raise SystemExit(f"{run_dir}/traces: no trace rows; did the run finish?")
    res = {
        "schema_version": 1,
        "tau_u": float(np.quantile(u, q_u)),
        "tau_s": float(np.quantile(s, q_s)),
        "quantiles": {"u": q_u, "s": q_s},
        "steps": len(u),
        "episodes": episodes,
        "split": split,
        "env": env_id,
        "run": str(run_dir),
        "u_percentiles": {str(p): float(np.percentile(u, p)) for p in (10, 25, 50, 75, 90)},
        "s_percentiles": {str(p): float(np.percentile(s, p)) for p in (10, 25, 50, 75, 90)},
        "static_share_if_applied": float(
            np.mean((np.asarray(u) < np.quantile(u, q_u)) & (np.asarray(s) > np.quantile(s, q_s)))
        ),
    }
    Path(out).write_text(json.dumps(res, indent=1))
    return res


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--episodes", type=int, default=24, help="first N episodes of the split")
    p.add_argument("--split", default="train", help="a train split (never val)")
    p.add_argument("--env", default="VistaObjectNav-v1")
    p.add_argument("--q-u", type=float, default=0.5, help="quantile of u_t for tau_u")
    p.add_argument("--q-s", type=float, default=0.5, help="quantile of s_t for tau_s")
    p.add_argument("--runs", default="runs/ais_calibration", help="run directory (resumable)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=str(DEFAULT_OUT))
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani train ais``."""
    for name in ("q_u", "q_s"):
        if not 0.0 < getattr(args, name) < 1.0:
            raise SystemExit(f"--{name.replace('_', '-')}: must be in (0, 1)")
    res = calibrate(
        args.runs, args.episodes, args.split, args.env, args.q_u, args.q_s, args.workers, args.out
    )
    print(json.dumps(res, indent=1))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0
