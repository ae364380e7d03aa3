"""Environment throughput vs raw SAPIEN rendering, measured in one run; batched GPU envs too.

Prints env steps/s (224x224 RGB + depth + segmentation, a val scene, a forward-heavy random action mix),
the raw render-plus-readback rate of the same scene, camera and camera poses (SAPIEN calls only: set the
mast joints, update_render, take_picture, read back the same textures), measured in interleaved rounds
so machine noise hits both alike, reconfigure time and RSS, and a last line
``env_vs_raw_render_ratio: X`` (env rate / raw rate; 1.0 = the harness adds nothing).

``--num-envs 1,16,64,256``: each N > 1 builds ``gym.make(..., num_envs=N)`` (N GPU sub-scenes,
physx_cuda; one episode drawn per sub-env, so the sub-scenes hold different apartments) in its own
process, killed after ``--time-limit`` seconds (its stepping stops at 80 % of that so a slow build
still reports a rate), and steps it with batched random actions: one line
``num_envs_N: rendered_steps_per_s: X`` (N * steps / time, every sub-env rendered each step) with the
speed-up over N = 1 of the same run. N = 1 always runs (the baseline and the last line). Without
CUDA an N > 1 prints the env's one-line refusal and the run goes on (exit 0); a real failure of an
N > 1 is printed likewise and makes the exit status 1 (after the last line).

    LP_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_env.py [--steps 300]
    python benchmarks/bench_env.py --num-envs 1,16,64,256 --time-limit 120   # on a GPU machine
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

RESULT = "BENCH_ENV_RESULT "
"""Prefix of the child process's one JSON result line."""
T_START = time.perf_counter()


def num_envs_list(text: str) -> list[int]:
    """``--num-envs`` as sorted distinct counts >= 1, 1 always included (the baseline)."""
    try:
        ns = {int(t) for t in text.split(",") if t.strip()}
    except ValueError:
        raise argparse.ArgumentTypeError(f"--num-envs {text!r}: expected e.g. 1,16,64") from None
    if not ns or min(ns) < 1:
        raise argparse.ArgumentTypeError(f"--num-envs {text!r}: counts must be >= 1")
    return sorted(ns | {1})


def bench_single(args: argparse.Namespace) -> tuple[float, float]:
    """The one-env measurement (prints all its lines but the ratio): (env rate, ratio)."""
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
    env.close()
    env_rate = n / env_t
    raw_rate = n / raw_t
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    print(f"resolution: {args.width}x{args.height}  scene: {eps[0]['scene']}")
    print(f"gym_make_s: {make_s:.2f}")
    print(
        f"reconfigure_s: {np.mean(rec[1:]):.3f} (mean of {len(rec) - 1})  plain_reset_s: {plain_reset:.4f}"
    )
    print(f"env_steps_per_s: {env_rate:.1f}")
    print(f"raw_render_readback_per_s: {raw_rate:.1f}")
    print(f"max_rss_mb: {rss_mb:.0f}")
    return env_rate, env_rate / raw_rate


def bench_batched_child(args: argparse.Namespace, n: int) -> dict:
    """Build ``num_envs=n`` (GPU sub-scenes), step it with random batched actions (no Stop, no
    resets: the env keeps rendering past its step budget) until ``--steps`` or 80 % of
    ``--time-limit`` since this process started."""
    import gymnasium as gym
    import numpy as np
    import torch

    import vista_mani.envs  # noqa: F401

    t0 = time.perf_counter()
    env = gym.make(
        "VistaObjectNav-v1", num_envs=n, split=args.split, width=args.width, height=args.height
    )
    make_s = time.perf_counter() - t0
    base = env.unwrapped
    t = time.perf_counter()
    env.reset(seed=0)
    reset_s = time.perf_counter() - t
    scenes = len({e["scene"] for e in base.current_episodes})
    sync = torch.cuda.synchronize if torch.cuda.is_available() else (lambda: None)
    rng = np.random.default_rng(0)

    def actions():
        return torch.as_tensor(rng.choice([0, 0, 0, 1, 2, 3, 4], size=n))

    for _ in range(5):  # warm-up
        env.step(actions())
    sync()
    deadline = T_START + 0.8 * args.time_limit
    steps = 0
    t = time.perf_counter()
    while steps < args.steps and (steps < 10 or time.perf_counter() < deadline):
        obs, *_ = env.step(actions())
        steps += 1
    sync()
    step_s = time.perf_counter() - t
    rgb = obs["sensor_data"][base.CAMERA_UID]["rgb"]
    out = {
        "n": n,
        "steps": steps,
        "step_s": step_s,
        "rate": n * steps / step_s,
        "make_s": make_s,
        "reset_s": reset_s,
        "scenes": scenes,
        "sim": type(base.scene.px).__name__,
        "obs_device": str(rgb.device),
        "rgb_shape": list(rgb.shape),
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    if torch.cuda.is_available():
        out["gpu"] = torch.cuda.get_device_name()
    env.close()
    return out


def bench_batched(args: argparse.Namespace, n: int, single_rate: float) -> tuple[str, bool]:
    """(the line for ``num_envs=n``, whether it failed for a reason other than no CUDA)."""
    from vista_mani.envs.tasks.object_nav import sapien_cuda_available

    if not sapien_cuda_available():  # the env's own refusal, in one line (nothing is built)
        import gymnasium as gym

        import vista_mani.envs  # noqa: F401

        try:
            gym.make("VistaObjectNav-v1", num_envs=n, split=args.split).close()
        except ValueError as e:
            return f"num_envs_{n}: refused: {e}", False
        return f"num_envs_{n}: failed: no CUDA, yet the env did not refuse num_envs={n}", True
    cmd = [sys.executable, __file__, "--child", str(n)]
    cmd += ["--steps", str(args.steps), "--split", args.split, "--time-limit", str(args.time_limit)]
    cmd += ["--width", str(args.width), "--height", str(args.height)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=args.time_limit)
    except subprocess.TimeoutExpired:
        return f"num_envs_{n}: failed: killed after --time-limit {args.time_limit:g} s", True
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith(RESULT)]
    if p.returncode != 0 or not lines:
        tail = (p.stderr.strip().splitlines() or ["(no stderr)"])[-1]
        return f"num_envs_{n}: failed (exit {p.returncode}): {tail}", True
    r = json.loads(lines[-1][len(RESULT) :])
    speedup = r["rate"] / single_rate
    return (
        f"num_envs_{n}: rendered_steps_per_s: {r['rate']:.1f} (speedup_vs_1: {speedup:.1f}x; "
        f"{r['steps']} batched steps in {r['step_s']:.2f} s, {r['scenes']} scenes, "
        f"gym_make_s {r['make_s']:.1f}, reset_s {r['reset_s']:.2f}, {r['sim']}, "
        f"obs on {r['obs_device']} {r['rgb_shape']}, max_rss_mb {r['max_rss_mb']:.0f}"
        f"{', ' + r['gpu'] if 'gpu' in r else ''})"
    ), False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--split", default="val")
    ap.add_argument("--width", type=int, default=224)
    ap.add_argument("--height", type=int, default=224)
    ap.add_argument(
        "--num-envs",
        type=num_envs_list,
        default=[1],
        help="comma list of sub-env counts, e.g. 1,16,64,256 (N > 1: GPU sub-scenes)",
    )
    ap.add_argument(
        "--time-limit", type=float, default=300.0, help="seconds per N > 1 (its own process)"
    )
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(RESULT + json.dumps(bench_batched_child(args, args.child)), flush=True)
        return
    single_rate, ratio = bench_single(args)
    failed = False
    for n in args.num_envs[1:]:
        line, bad = bench_batched(args, n, single_rate)
        print(line, flush=True)
        failed = failed or bad
    print(f"env_vs_raw_render_ratio: {ratio:.3f}")
    if failed:
        sys.exit(1)


if __name__ == "__main__":
    main()
