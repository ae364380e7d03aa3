"""Per-frame cost of VISTA's alignment memory update at 224x224, one CPU core (issue 14).

Renders ``--frames`` frames along an exploration walk in a TRAIN apartment
(:func:`bench_goal_evidence.render_frames`), makes an attention map per frame (its depth, scaled to
[0, 1]: dense, so every stride-sampled pixel is projected), and times
:meth:`AlignmentMemory.update` on each, several times, in one run. Prints the median and
90th-percentile milliseconds and their ratio to the 3 ms budget (``<= 1.0`` meets it); this
replaces the timed unit test, which these noisy machines made flaky.

    .venv/bin/python benchmarks/bench_alignment_memory.py [--frames 30] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

BUDGET_MS = 3.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--scene-index", type=int, default=0)
    args = ap.parse_args()

    import numpy as np
    from bench_goal_evidence import render_frames

    from vista_mani.agents.nav.mapping import Pose2D
    from vista_mani.agents.vista.alignment_memory import AlignmentMemory

    frames = render_frames(args.frames, args.scene_index)
    mem = AlignmentMemory()
    times = []
    for _ in range(args.repeats):
        for f in frames:
            depth = np.asarray(f["depth"], np.float32).reshape(f["depth"].shape[:2])
            att = np.clip(depth / max(1e-6, float(depth.max())), 0.0, 1.0)
            p = f["pose"]
            t0 = time.perf_counter()
            mem.update(att, depth, f["intrinsics"], f["camera_pose"], Pose2D(p.x, p.y, p.yaw))
            times.append(1000.0 * (time.perf_counter() - t0))
    med, p90 = np.median(times), np.quantile(times, 0.9)
    print(
        f"alignment memory update, {len(times)} calls at 224x224: median {med:.2f} ms, p90 {p90:.2f} ms"
    )
    print(
        f"ratio to the {BUDGET_MS:.0f} ms budget: median {med / BUDGET_MS:.2f}, p90 {p90 / BUDGET_MS:.2f}"
    )


if __name__ == "__main__":
    main()
