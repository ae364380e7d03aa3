"""Batched vs unbatched evaluation of one policy through the runner, measured in one run.

Runs ``vista_mani.eval.run.evaluate`` (the runner ``vista-mani eval`` uses) on the first K episodes of
a split with ``--batch-size 1`` and ``--batch-size B``, in the interleaved order 1, B, B, 1 so that
machine drift hits both alike, checks that every run's records equal the first run's (``wall_time_s``
aside: the contract of ``--batch-size``), and prints each run's policy steps/s (the records' steps /
the run's wall time) and the ratio of the batched to the unbatched rate. Before the runs it builds and
closes the slots once per batch size (after one warm-up build: imports, model loading), to print the
set-up time the run's wall time includes (B envs and policies for batch B: with few episodes it
weighs on the batched rate) and a rate without it.

Default: CoW with the learned localizer (``act_batch``: one localizer forward over the slots' frames).
Without CUDA a batch is B CPU envs in one worker; with CUDA one env of B GPU sub-scenes.

    LP_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_batch.py --episodes 8
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

TIMING_FIELDS = ("wall_time_s",)
"""Record fields that may differ between the runs (everything else must be equal)."""


def record_differences(a: list[dict], b: list[dict]) -> list[str]:
    """What differs between two runs' records (timing fields aside), one line per difference."""
    out = []
    if [r["episode_id"] for r in a] != [r["episode_id"] for r in b]:
        return [
            f"episode ids differ: {[r['episode_id'] for r in a]} vs {[r['episode_id'] for r in b]}"
        ]
    for ra, rb in zip(a, b, strict=True):
        keys = (set(ra) | set(rb)) - set(TIMING_FIELDS)
        for k in sorted(keys):
            if ra.get(k) != rb.get(k):
                va, vb = repr(ra.get(k))[:60], repr(rb.get(k))[:60]
                out.append(f"{ra['episode_id']}: {k}: {va} vs {vb}")
    return out


def setup_seconds(config, batch: int) -> float:
    """Seconds to build (and close) ``batch`` slots (envs + policies) as the run does."""
    from vista_mani.eval.run.batch import BatchDriver
    from vista_mani.eval.run.config import prepare
    from vista_mani.eval.run.loop import EpisodeRunner

    plan = prepare(config)
    t = time.perf_counter()
    runner = BatchDriver(plan.setup, batch) if batch > 1 else EpisodeRunner(plan.setup)
    runner.close()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8, help="the first K episodes of the split")
    ap.add_argument("--batch-size", type=int, default=4, help="the batched run's --batch-size")
    ap.add_argument("--split", default="val")
    ap.add_argument("--agent", default="cow")
    ap.add_argument(
        "--agent-opt",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="policy option (default: localizer=learned)",
    )
    ap.add_argument("--workers", type=int, default=0, choices=(0, 1))
    ap.add_argument("--width", type=int, default=None)
    ap.add_argument("--height", type=int, default=None)
    ap.add_argument("--keep", default=None, help="keep the run directories under this folder")
    args = ap.parse_args()
    opts = dict(kv.split("=", 1) for kv in (args.agent_opt or ["localizer=learned"]))

    from vista_mani.eval.run.config import EvalConfig
    from vista_mani.eval.run.evaluate import evaluate

    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_batch_"))
    b = args.batch_size

    def config(batch: int, name: str) -> EvalConfig:
        return EvalConfig(
            out=root / name,
            split=args.split,
            agent=args.agent,
            agent_options=dict(opts),
            episodes=args.episodes,
            workers=args.workers,
            width=args.width,
            height=args.height,
            progress=False,
            batch_size=batch,
        )

    setup_seconds(config(1, "setup"), 1)  # warm-up: imports, model file caches
    setup = {n: setup_seconds(config(n, "setup"), n) for n in (1, b)}
    runs: list[tuple[int, float, list[dict]]] = []
    for k, n in enumerate((1, b, b, 1)):
        t = time.perf_counter()
        res = evaluate(config(n, f"run{k}_batch{n}"))
        runs.append((n, time.perf_counter() - t, res.records))
    runs_steps = [sum(int(r["steps"]) for r in recs) for _, _, recs in runs]
    steps = runs_steps[0]
    errors = sum(r["termination"] == "error" for r in runs[0][2])
    sr = sum(bool(r["success"]) for r in runs[0][2]) / max(len(runs[0][2]), 1)
    print(
        f"run: {args.agent} {opts} on {len(runs[0][2])} {args.split} episodes, workers "
        f"{args.workers}; {steps} steps, {errors} errors, SR {sr:.3f}; "
        f"load_avg_1m {os.getloadavg()[0]:.1f} ({os.cpu_count()} cpus)"
    )
    diffs = []
    for k, (n, wall, recs) in enumerate(runs):
        d = record_differences(runs[0][2], recs)
        diffs += [f"run {k} (batch {n}) vs run 0: {x}" for x in d]
        s = runs_steps[k]
        print(
            f"run_{k}_batch_{n}: wall_s {wall:.1f}  steps_per_s {s / wall:.2f}  "
            f"without set-up {s / max(wall - setup[n], 1e-9):.2f}  "
            f"records {'identical' if not d else f'DIFFER ({len(d)})'}"
        )
    print(f"setup_s: batch 1 {setup[1]:.1f}, batch {b} {setup[b]:.1f} (built once, not in a run)")
    for line in diffs[:20]:
        print(line)

    def mean_rate(n: int, minus: float) -> float:
        k = [i for i, (m, _, _) in enumerate(runs) if m == n]
        return sum(runs_steps[i] for i in k) / sum(runs[i][1] - minus for i in k)

    rate = {n: mean_rate(n, 0.0) for n in (1, b)}
    net = {n: mean_rate(n, setup[n]) for n in (1, b)}
    print(f"steps_per_s: batch 1 {rate[1]:.2f}, batch {b} {rate[b]:.2f} (mean of 2 runs each)")
    print(f"steps_per_s_without_setup: batch 1 {net[1]:.2f}, batch {b} {net[b]:.2f}")
    print(f"records_identical: {not diffs}")
    print(f"batch_{b}_vs_1_ratio: {rate[b] / rate[1]:.3f}")
    if diffs:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
