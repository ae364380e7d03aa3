"""Per-step cost of the goal evidence path: localizer + goal map, one CPU core, 224x224 (issue 13).

Renders ``--frames`` frames along an exploration walk in a TRAIN apartment (the agent's own kind of
view), then times, per frame, in one run (so the ratios compare like with like on a noisy machine):

* ``learned`` (localizer v2) on a category goal + :meth:`GoalMap.update`: the ObjectNav step;
* ``learned`` on a Pasture description (colour + relation: the decomposition path) + the goal map;
* the goal map alone;
* localizer v1 for reference: ``learned_text`` + the goal map.

Prints the median and 90th-percentile milliseconds of each and the ratio of the ObjectNav and the
description step to the 30 ms budget (``<= 1.0`` meets it).

    .venv/bin/python benchmarks/bench_goal_evidence.py [--frames 60] [--scene-index 0]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

BUDGET_MS = 30.0


def render_frames(n: int, scene_index: int) -> list[dict]:
    import numpy as np

    from vista_mani.envs.episodes.io import load_split
    from vista_mani.envs.frame_renderer import FrameRenderer
    from vista_mani.envs.presets import get_preset
    from vista_mani.offline.semantic_data import walk_poses

    eps = load_split("train", "objectnav").episodes
    scene = sorted({e["scene"] for e in eps})[scene_index]
    eps = [e for e in eps if e["scene"] == scene]
    ren = FrameRenderer("cow")
    try:
        state = ren.load(eps[0])
        poses = walk_poses(state.geom, eps, n, np.random.default_rng(0), get_preset("cow"), 1)
        out = []
        for p in poses:
            f = ren.render_frame(p)
            out.append(
                {
                    "rgb": f["rgb"],
                    "depth": f["depth"],
                    "intrinsics": ren.u.render_frame()["intrinsics"][0].cpu().numpy(),
                    "camera_pose": ren.u.camera_to_body(p.horizon),
                    "horizon": p.horizon,
                    "pose": p,
                }
            )
        return out
    finally:
        ren.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--scene-index", type=int, default=0)
    args = ap.parse_args()

    import numpy as np
    import torch

    torch.set_num_threads(1)
    from vista_mani.agents.api import TaskSpec
    from vista_mani.agents.localizers.base import make_localizer
    from vista_mani.agents.nav.goal_map import GoalMap
    from vista_mani.agents.nav.mapping import Pose2D

    frames = render_frames(args.frames, args.scene_index)
    # body poses relative to the walk's start, as the agent's dead reckoning has them
    p0 = frames[0]["pose"]

    def rel_pose(p) -> Pose2D:
        c, s = np.cos(np.radians(-p0.yaw)), np.sin(np.radians(-p0.yaw))
        dx, dy = p.x - p0.x, p.y - p0.y
        return Pose2D(c * dx - s * dy, s * dx + c * dy, (p.yaw - p0.yaw) % 360.0)

    v2 = make_localizer("learned")
    v1 = make_localizer("learned_text")
    results: dict[str, list[float]] = {}

    def run(name, loc, goal, category, with_map=True):
        task = TaskSpec(
            "langobjectnav" if goal != category else "objectnav", category, goal, {}, "b"
        )
        if loc is not None:
            loc.reset(goal, task)
        gm = GoalMap()
        ts = []
        for t, f in enumerate(frames):
            obs = {k: f[k] for k in ("rgb", "depth", "intrinsics", "camera_pose", "horizon")}
            t0 = time.perf_counter()
            rel = loc.relevance(obs) if loc is not None else np.zeros(f["depth"].shape, np.float32)
            if with_map:
                gm.update(
                    rel,
                    f["depth"],
                    f["intrinsics"],
                    f["camera_pose"],
                    rel_pose(f["pose"]),
                    loc.threshold if loc is not None else 0.5,
                    t,
                )
            ts.append(1000 * (time.perf_counter() - t0))
        results[name] = ts[3:]  # the first frames warm caches and allocators

    run("objectnav: learned v2 + goal map", v2, "mug", "Mug")
    run("description: learned v2 + describe + goal map", v2, "the red mug on the table", "Mug")
    run("goal map alone", None, "mug", "Mug")
    run("reference: learned_text v1 + goal map", v1, "mug", "Mug")
    print(f"{len(frames)} frames, 224x224, torch threads {torch.get_num_threads()}")
    for name, ts in results.items():
        print(f"{name:50s} median {np.median(ts):6.1f} ms  p90 {np.percentile(ts, 90):6.1f} ms")
    for name in list(results)[:2]:
        print(
            f"ratio_to_30ms_budget[{name.split(':')[0]}]: {np.median(results[name]) / BUDGET_MS:.2f}"
        )


if __name__ == "__main__":
    main()
