"""Ray backend overhead: the same oracle episodes on the local process pool and on Ray, in one run.

Runs the first ``--episodes`` (48) episodes of VistaObjectNav-v1 ``val`` with ``--workers`` (2) on
both backends, checks that the records are equal (wall-clock field aside), and prints each
backend's wall time, steps/s and a last line ``ray_vs_local_wall_ratio: X`` (target <= 1.10).
``--rounds 2`` runs local, ray, ray, local and compares the sums, so that a drift in machine load
hits both alike.

``--mode cli`` (default) times what a user waits for: the whole ``vista-mani eval`` command in a
fresh process (imports, validation, run directory, workers, report), ``--backend local`` against
``--backend ray`` (which starts its private Ray instance while the command imports the rest, and
shuts it down at the end). ``--mode backend`` times only the backend call (``run_pool`` against
``run_ray``, the latter starting and stopping Ray itself) after the plan is prepared in-process.

    LP_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ray.py [--mode cli|backend]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=48)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--split", default="val")
    ap.add_argument("--rounds", type=int, default=1, choices=(1, 2))
    ap.add_argument("--mode", choices=("cli", "backend"), default="cli")
    args = ap.parse_args()
    if args.mode == "cli":
        return cli_mode(args)

    from vista_mani.eval.run import EvalConfig, prepare
    from vista_mani.eval.run.pool import run_pool
    from vista_mani.eval.run.ray_pool import run_ray

    with tempfile.TemporaryDirectory() as tmp:
        config = EvalConfig(
            out=tmp,
            env_id="VistaObjectNav-v1",
            split=args.split,
            agent="oracle",
            episodes=args.episodes,
            workers=args.workers,
            progress=False,
        )
        plan = prepare(config)
    jobs = list(enumerate(plan.selected))
    backends = {"local": run_pool, "ray": run_ray}
    order = ["local", "ray"] if args.rounds == 1 else ["local", "ray", "ray", "local"]
    wall = {name: 0.0 for name in backends}
    runs: list[list[dict]] = []
    for name in order:
        got: list = []
        t0 = time.perf_counter()
        crashes = backends[name](plan.setup, jobs, args.workers, got.append)
        dt = time.perf_counter() - t0
        wall[name] += dt
        recs = sorted((r.to_json() for r in got), key=lambda r: r["episode_index"])
        steps = sum(r["steps"] for r in recs)
        print(
            f"{name:5s}: {len(recs)} episodes, {steps} steps in {dt:.1f} s "
            f"({steps / dt:.1f} steps/s, {crashes} worker crashes)",
            flush=True,
        )
        runs.append([{k: v for k, v in r.items() if k != "wall_time_s"} for r in recs])
    verdict(runs, wall, args.rounds)


def verdict(runs: list[list[dict]], wall: dict[str, float], rounds: int) -> None:
    """Print the equality check, the wall times and the last-line ratio; exit 1 if records differ."""
    equal = all(run == runs[0] for run in runs)
    sr = sum(bool(r["success"]) for r in runs[0]) / max(1, len(runs[0]))
    print(f"records equal (timing aside): {equal}; oracle SR {sr:.3f}")
    print(f"wall: local {wall['local']:.1f} s, ray {wall['ray']:.1f} s ({rounds} round(s))")
    print(f"ray_vs_local_wall_ratio: {wall['ray'] / wall['local']:.3f}")
    if not equal:
        raise SystemExit("records differ between the local and the Ray backend")


def _cli_run(backend: str, args: argparse.Namespace, out: Path) -> tuple[float, list[dict]]:
    """Wall seconds of one ``vista-mani eval`` process, and its records (timing aside)."""
    cmd = [sys.executable, "-m", "vista_mani.cli", "eval", "--env", "VistaObjectNav-v1"]
    cmd += ["--split", args.split, "--agent", "oracle", "--episodes", str(args.episodes)]
    cmd += ["--workers", str(args.workers), "--backend", backend, "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(cmd + ["--no-progress"], check=True, stdout=subprocess.DEVNULL)
    dt = time.perf_counter() - t0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    recs = sorted((json.loads(x) for x in lines), key=lambda r: r["episode_index"])
    return dt, [{k: v for k, v in r.items() if k != "wall_time_s"} for r in recs]


def cli_mode(args: argparse.Namespace) -> None:
    order = ["local", "ray"] if args.rounds == 1 else ["local", "ray", "ray", "local"]
    wall = {"local": 0.0, "ray": 0.0}
    runs: list[list[dict]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, name in enumerate(order):
            dt, recs = _cli_run(name, args, Path(tmp) / f"{i}_{name}")
            wall[name] += dt
            steps = sum(r["steps"] for r in recs)
            print(
                f"{name:5s}: vista-mani eval, {len(recs)} episodes, {steps} steps in {dt:.1f} s "
                f"({steps / dt:.1f} steps/s)",
                flush=True,
            )
            runs.append(recs)
    verdict(runs, wall, args.rounds)


if __name__ == "__main__":
    main()
