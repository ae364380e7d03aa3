"""VISTA decisions per second with the embedded defaults, per stage, against its ablations and ``cow``.

Runs each variant through the real evaluation runner on the first N episodes of a split (one worker,
so variants share the machine alike), reads the per-step traces the runner writes, and prints per
variant: steps, policy decisions per second (policy time only, the simulator excluded), the mean
milliseconds of each stage (localizer, caption, imagine, inpaint, filter, reason, commonsense) and
a last line ``vista_vs_cow_decision_time_ratio: X`` (VISTA's mean decision time / cow learned's).
The seed reports 8 decisions/s on an A100.

    .venv/bin/python benchmarks/bench_vista.py [--episodes 2] [--split val] [--threads 1]
        [--variants vista "vista cot=false" ...]   (default: all; "cow learned" always runs)
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

VARIANTS = {
    "vista": {},
    "vista imagination=false": {"imagination": "false"},
    "vista filter=false": {"filter": "false"},
    "vista ais=false": {"ais": "false"},
    "vista cot=false": {"cot": "false"},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--split", default="val")
    ap.add_argument("--env", default="VistaObjectNav-v1")
    ap.add_argument("--threads", type=int, default=1, help="torch threads in the policy")
    ap.add_argument("--out", default=None, help="keep the run folders here (default: temporary)")
    ap.add_argument("--md", default=None, help="also write the table as markdown to this file")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from vista_mani.eval.run import EvalConfig, evaluate

    root = Path(args.out or tempfile.mkdtemp(prefix="bench_vista_"))
    rows = {}
    chosen = {k: VARIANTS[k] for k in args.variants}
    for name, opts in {**chosen, "cow learned": None}.items():
        out = root / name.replace(" ", "_").replace("=", "-")
        agent = "cow" if opts is None else "vista"
        options = {"localizer": "learned"} if opts is None else opts
        t0 = time.time()
        evaluate(
            EvalConfig(
                out=out,
                env_id=args.env,
                split=args.split,
                agent=agent,
                agent_options=options,
                episodes=args.episodes,
                workers=1,
                resume=True,
                progress=False,
            )
        )
        wall = time.time() - t0
        steps, total, stages = 0, 0.0, {}
        for f in sorted((out / "traces").glob("*.jsonl")):
            for line in f.read_text().splitlines():
                lat = json.loads(line)["latency_ms"]
                steps += 1
                total += lat["total"]
                for k, v in lat.items():
                    if k != "total":
                        stages[k] = stages.get(k, 0.0) + v
        recs = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
        if steps == 0:  # cow writes no trace: policy time = wall minus nothing we can split
            steps = sum(r["steps"] for r in recs)
            total = 1000 * sum(r["wall_time_s"] for r in recs)
            stages = {"episode (policy + simulator)": total}
        rows[name] = (steps, total / max(1, steps), {k: v / steps for k, v in stages.items()}, wall)
    print(f"{'variant':28s} {'steps':>6s} {'ms/decision':>12s} {'decisions/s':>12s}  stages (ms)")
    for name, (n, ms, st, wall) in rows.items():
        stage = ", ".join(f"{k} {v:.1f}" for k, v in sorted(st.items(), key=lambda kv: -kv[1]))
        print(f"{name:28s} {n:6d} {ms:12.1f} {1000 / ms:12.2f}  {stage}  (wall {wall:.0f} s)")
    cow_ms = rows["cow learned"][1]
    print(
        "note: 'cow learned' has no trace, so its time includes the simulator step; "
        "the ratio is therefore a lower bound"
    )
    if "vista" in rows:
        print(f"vista_vs_cow_decision_time_ratio: {rows['vista'][1] / cow_ms:.2f}")
    if args.md:
        md = [
            "# VISTA decisions per second (`benchmarks/bench_vista.py`)",
            "",
            f"{args.episodes} {args.split} episodes of {args.env} per variant, one worker, "
            f"{args.threads} torch thread(s), run on {time.strftime('%Y-%m-%d')} on this machine "
            f"({os.cpu_count()} CPU cores). Policy time only (the simulator excluded) except for "
            "'cow learned', whose time includes the simulator step. Stages in mean ms per decision, "
            "amortised over all decisions.",
            "",
            "| variant | decisions | ms/decision | decisions/s | stages (ms) |",
            "|---|---|---|---|---|",
        ]
        for name, (n, ms, st, _) in rows.items():
            stage = ", ".join(f"{k} {v:.1f}" for k, v in sorted(st.items(), key=lambda kv: -kv[1]))
            md.append(f"| {name} | {n} | {ms:.1f} | {1000 / ms:.2f} | {stage} |")
        Path(args.md).parent.mkdir(parents=True, exist_ok=True)
        Path(args.md).write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
