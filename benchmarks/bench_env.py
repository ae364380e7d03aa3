"""Environment throughput vs raw SAPIEN rendering, measured in one run.

Prints env steps/s (224x224 RGB + depth + segmentation, a val scene, a forward-heavy random action mix),
the raw render-plus-readback rate of the same scene, camera and camera poses (SAPIEN calls only: set the
mast joints, update_render, take_picture, read back the same textures), measured in interleaved rounds
so machine noise hits both alike, reconfigure time and RSS, and a last line
``env_vs_raw_render_ratio: X`` (env rate / raw rate; 1.0 = the harness adds nothing).

    LP_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_env.py [--steps 300]
"""

from __future__ import annotations

import argparse
import os
import resource
import time

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--split", default="val")
    ap.add_argument("--width", type=int, default=224)
    ap.add_argument("--height", type=int, default=224)
    args = ap.parse_args()

    import gymnasium as gym
    import numpy as np
    from mani_skill.utils.wrappers import CPUGymWrapper

    import vista_mani.envs  # noqa: F401
    from vista_mani.envs.episodes.io import load_split

    eps = load_split(args.split).episodes
    t0 = time.perf_counter()
    env = CPUGymWrapper(
        gym.make("VistaObjectNav-v1", split=args.split, width=args.width, height=args.height)
    )
    make_s = time.perf_counter() - t0
    base = env.unwrapped
    env.reset(seed=0, options={"episode": eps[0]})

    # reconfigure time: alternate between episodes of two different scenes
    other = next(e for e in eps if e["scene"] != eps[0]["scene"])
    rec = []
    for ep in (other, eps[0], other, eps[0]):
        t = time.perf_counter()
        env.reset(seed=0, options={"episode": ep})
        rec.append(time.perf_counter() - t)
    t = time.perf_counter()
    for _ in range(5):
        env.reset(seed=0, options={"episode": eps[0]})
    plain_reset = (time.perf_counter() - t) / 5

    import torch

    rng = np.random.default_rng(0)
    actions = rng.choice([0, 0, 0, 1, 2, 3, 4], size=args.steps)  # no Stop: the episode keeps going
    for a in actions[:10]:  # warm-up
        env.step(int(a))
    cam = base.scene.sensors[base.CAMERA_UID].camera
    robot = base.agent.robot

    def raw_render(qpos_batch):
        # SAPIEN only: pose the camera mast, update the render state, render, read back the textures
        for q in qpos_batch:
            robot.set_qpos(q)
            base.scene.update_render(update_sensors=True, update_human_render_cameras=False)
            cam.take_picture()
            for name in ("Color", "PositionSegmentation"):
                cam.get_picture(name)

    # Interleave rounds (env steps, then raw renders of the very same camera poses) so that machine
    # noise hits both alike; the ratio is total env rate / total raw rate.
    env.reset(seed=0, options={"episode": eps[0]})
    env_t = raw_t = 0.0
    n = 0
    rounds = np.array_split(actions, max(1, args.steps // 30))
    for chunk in rounds:
        poses = []
        t = time.perf_counter()
        for a in chunk:
            _, _, term, trunc, _ = env.step(int(a))
            n += 1
            poses.append(robot.get_qpos().clone())
            if term or trunc:
                env.reset(seed=0, options={"episode": eps[0]})
        env_t += time.perf_counter() - t
        t = time.perf_counter()
        raw_render(poses)
        raw_t += time.perf_counter() - t
    env_rate = n / env_t
    raw_rate = n / raw_t
    del torch
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    print(f"resolution: {args.width}x{args.height}  scene: {eps[0]['scene']}")
    print(f"gym_make_s: {make_s:.2f}")
    print(
        f"reconfigure_s: {np.mean(rec[1:]):.3f} (mean of {len(rec) - 1})  plain_reset_s: {plain_reset:.4f}"
    )
    print(f"env_steps_per_s: {env_rate:.1f}")
    print(f"raw_render_readback_per_s: {raw_rate:.1f}")
    print(f"max_rss_mb: {rss_mb:.0f}")
    print(f"env_vs_raw_render_ratio: {env_rate / raw_rate:.3f}")


if __name__ == "__main__":
    main()
