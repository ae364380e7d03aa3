"""Full evaluation pipeline vs the bare environment, measured in one run.

Runs ``vista_mani.eval.run.evaluate`` (spawned workers, per-scene schedule, records fsynced, summary)
on the first N episodes of a split, and, before and after it, the bare env's stepping rate in the same
number of concurrent processes: the same env (``make_env`` of the run's worker setup), stepped with
the env's own oracle action for a privileged agent (else a forward-heavy random mix), only the
``env.step`` calls timed. Prints both rates, their ratio, the per-episode overhead, the projected time
of a 1,800-episode run, and each worker's resident memory (start / peak / end, as the workers report
it), so that a leak shows as end >> start over many episodes.

    LP_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_runner.py --episodes 120
    # memory over many episodes, small frames:
    .venv/bin/python benchmarks/bench_runner.py --agent random --episodes 200 --width 64 --height 64
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import multiprocessing as mp
import os
import tempfile
import time
from typing import Any

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

FULL_VAL = 1800


def bare_env_rate(setup: Any, episodes: list[dict], steps: int, barrier: Any, q: Any) -> None:
    """One process: build the run's env, wait for the others, then time ``steps`` env.step calls
    (resets to the next episode of the same scene are not timed). Puts (steps, step seconds,
    set-up seconds) on ``q``."""
    import numpy as np

    from vista_mani.eval.run.pool import THREAD_ENV

    os.environ.update(THREAD_ENV)
    import torch

    torch.set_num_threads(1)
    from vista_mani.eval.run.config import episode_seed
    from vista_mani.eval.run.loop import make_env

    t0 = time.perf_counter()
    env = make_env(setup)
    eps = [e for e in episodes if e["scene"] == episodes[0]["scene"]]
    k = 0
    obs, _ = env.reset(seed=episode_seed(0, str(eps[0]["id"])), options={"episode": eps[0]})
    setup_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    barrier.wait()
    n, step_s = 0, 0.0
    while n < steps:
        if "oracle_action" in obs:
            a = int(np.asarray(obs["oracle_action"]).reshape(-1)[0])
        else:
            a = int(rng.choice([0, 0, 0, 1, 2, 3, 4]))
        t = time.perf_counter()
        obs, _, term, trunc, _ = env.step(a)
        step_s += time.perf_counter() - t
        n += 1
        if term or trunc or a == 5:
            k = (k + 1) % len(eps)
            ep = eps[k]
            obs, _ = env.reset(seed=episode_seed(0, str(ep["id"])), options={"episode": ep})
    env.close()
    q.put((n, step_s, setup_s))


def measure_bare(setup: Any, episodes: list[dict], workers: int, steps: int) -> tuple[float, float]:
    """(total env steps/s of ``workers`` concurrent processes, mean env set-up seconds)."""
    ctx = mp.get_context("spawn")
    barrier, q = ctx.Barrier(workers), ctx.Queue()
    procs = [
        ctx.Process(target=bare_env_rate, args=(setup, episodes, steps, barrier, q))
        for _ in range(workers)
    ]
    for p in procs:
        p.start()
    results = [q.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
    rate = sum(n / s for n, s, _ in results)
    return rate, sum(r[2] for r in results) / len(results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=120)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--split", default="val")
    ap.add_argument("--agent", default="oracle")
    ap.add_argument("--width", type=int, default=None)
    ap.add_argument("--height", type=int, default=None)
    ap.add_argument("--env-steps", type=int, default=300, help="bare env steps per process")
    ap.add_argument(
        "--scenes",
        type=int,
        default=None,
        help="run every episode of the split's first K scenes instead of --episodes (a full run's "
        "episodes per scene, so the projection amortizes scene set-up as a full run does)",
    )
    args = ap.parse_args()

    import importlib

    from vista_mani.eval.run import EvalConfig, evaluate, prepare
    from vista_mani.eval.run.pool import run_pool

    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_runner_") as tmp:
        config = EvalConfig(
            out=os.path.join(tmp, "run"),
            split=args.split,
            agent=args.agent,
            episodes=args.episodes,
            workers=args.workers,
            width=args.width,
            height=args.height,
            progress=False,
        )
        plan = prepare(config)
        if args.scenes is not None:
            from vista_mani.envs.episodes.io import load_split

            all_eps = load_split(args.split).episodes
            keep = list(dict.fromkeys(e["scene"] for e in all_eps))[: args.scenes]
            ids = [str(e["id"]) for e in all_eps if e["scene"] in keep]
            config = dataclasses.replace(config, episodes=None, episode_ids=ids)
            plan = prepare(config)
        before, setup_s = measure_bare(plan.setup, plan.selected, args.workers, args.env_steps)
        stats: dict = {}
        # (the package exports the function evaluate, so take its module from importlib)
        E = importlib.import_module("vista_mani.eval.run.evaluate")
        E.run_pool = functools.partial(run_pool, stats=stats)  # the workers' RSS reports
        t0 = time.perf_counter()
        res = evaluate(config)
        wall = time.perf_counter() - t0
        E.run_pool = run_pool
        after, _ = measure_bare(plan.setup, plan.selected, args.workers, args.env_steps)
    load1 = os.getloadavg()

    steps = sum(int(r["steps"]) for r in res.records)
    n = len(res.records)
    bare = (before + after) / 2
    rate = steps / wall
    per_ep = (wall * args.workers - steps / (bare / args.workers)) / n
    res_w, res_h = plan.setup.preset["width"], plan.setup.preset["height"]
    print(
        f"run: {args.agent} on {n} {args.split} episodes, {args.workers} workers, "
        f"{res_w}x{res_h}; {steps} steps, {res.errors} errors, SR "
        f"{sum(bool(r['success']) for r in res.records) / max(n, 1):.3f}"
    )
    print(f"load_avg_1m: {load0[0]:.1f} before, {load1[0]:.1f} after ({os.cpu_count()} cpus)")
    print(f"pipeline_wall_s: {wall:.1f}")
    print(f"pipeline_steps_per_s: {rate:.1f}")
    print(
        f"env_steps_per_s: {bare:.1f} ({args.workers} processes, env.step only; "
        f"{before:.1f} before, {after:.1f} after)"
    )
    print(f"env_setup_s: {setup_s:.1f} (per process, gym.make + first reset)")
    print(f"per_episode_overhead_s: {per_ep:.3f} (worker time not spent in env.step)")
    linear = wall * FULL_VAL / n
    amortized = setup_s + (wall - setup_s) * FULL_VAL / n
    print(
        f"projected_{FULL_VAL}_episodes_s: {amortized:.0f} (one start-up + the rest scaled; "
        f"{linear:.0f} scaling everything)"
    )
    for wid, (start, peak, end) in sorted(stats.get("rss_mb", {}).items()):
        print(f"worker_{wid}_rss_mb: start {start:.0f} peak {peak:.0f} end {end:.0f}")
    if stats:
        print(
            f"crashes: {stats['crashes']} timeouts: {stats['timeouts']} recycled: {stats['recycled']}"
        )
    print(f"pipeline_vs_env_ratio: {rate / bare:.3f}")


if __name__ == "__main__":
    main()
