"""Generate the ObjectNav episode data sets (``vista-mani datasets generate``).

Per scene and target category: starts are drawn (seeded by scene and category) from the navigable 0.25 m
lattice, yaw a multiple of 30 deg. A start is rejected, and the rejection counted by reason, when it
cannot reach the success region (``unreachable``), is already within it or closer than
``MIN_PATH_LENGTH`` (``degenerate``), or when the privileged shortest-path follower, run on the geometry
alone with the real motion model, cannot reach a pose that sees the target within the preset budget
(``follower_failed``). That last check makes the data set and the success test agree before any pixel is
rendered.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from vista_mani.envs.actions import STOP, AgentPose, next_pose
from vista_mani.envs.episodes.io import data_root, validate_episode, write_manifest, write_split
from vista_mani.envs.geometry import (
    SceneGeometry,
    geometric_target_pixels,
    goal_field,
    min_target_pixels,
)
from vista_mani.envs.oracle import ShortestPathFollower, follower_goal
from vista_mani.envs.presets import get_preset
from vista_mani.envs.scenes import splits
from vista_mani.envs.scenes.gen.generate import generate_scene
from vista_mani.envs.scenes.spec import TARGET_CATEGORIES

GENERATOR_VERSION = 1
EPISODES_PER_CATEGORY = 10
MIN_PATH_LENGTH = 0.5
CHECK_PRESET = "cow"
MINI_EPISODES = 12


def _follower_check(
    geom, follower, goal, target_index, start: AgentPose, preset, budget: int
) -> bool:
    """Run the follower on the geometry alone; True when it stops with the success test met.

    Visibility is the environment's own rule, evaluated without a renderer: >= min_target_pixels in a
    ray-cast image of the same triangles (matches the renderer's segmentation count) and line of sight.
    """
    pose = start
    follower.reset()
    need = min_target_pixels(preset.width, preset.height)
    eye_h = geom.camera_height
    for _ in range(budget):
        if follower.gave_up:
            return False
        hd = geom.horizontal_distance(target_index, pose.x, pose.y)
        visible = False
        if hd < preset.success_distance:
            px = geometric_target_pixels(
                geom,
                target_index,
                pose.x,
                pose.y,
                pose.yaw,
                pose.horizon,
                preset.width,
                preset.height,
                preset.vfov_deg,
                scale=1.0,
            )
            visible = px >= need and geom.line_of_sight(
                target_index, np.array([pose.x, pose.y, eye_h])
            )
        a = follower.act(goal, pose, visible)
        if a == STOP:
            return visible
        new = next_pose(
            pose,
            a,
            step_size=preset.step_size,
            rotate_deg=preset.rotate_deg,
            look_deg=preset.look_deg,
        )
        if a == 0 and not geom.move_allowed(pose.x, pose.y, new.x, new.y):
            return False
        pose = new
    return False


def sample_starts(
    geom, follower, preset, lattice, t_idx: int, n: int, seed_key: str, rejected: dict[str, int]
) -> list[dict]:
    """Up to ``n`` checked starts for target ``t_idx``: lattice points drawn in an order seeded by
    ``seed_key``, each rejected (and counted in ``rejected``) unless the follower wins from it.

    Returns the RoboTHOR start fields (``initial_*``, ``shortest_path``, ``shortest_path_length``).
    """
    field = goal_field(geom, t_idx, preset.success_distance)
    seed = int(hashlib.sha256(f"{seed_key}/{GENERATOR_VERSION}".encode()).hexdigest()[:8], 16)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(lattice))
    out: list[dict] = []
    for j in order:
        if len(out) == n:
            break
        x, y = (float(v) for v in lattice[j])
        yaw = float(30 * int(rng.integers(12)))
        d = geom.lookup(field, x, y)
        if not math.isfinite(d):
            rejected["unreachable"] += 1
            continue
        if d < MIN_PATH_LENGTH:
            rejected["degenerate"] += 1
            continue
        start = AgentPose(x, y, yaw, preset.initial_horizon)
        goal = follower_goal(geom, t_idx, preset.success_distance, x, y)
        if not _follower_check(geom, follower, goal, t_idx, start, preset, preset.max_steps):
            rejected["follower_failed"] += 1
            continue
        path = geom.shortest_path(field, x, y)
        out.append(
            {
                "initial_position": {"x": round(x, 4), "y": round(y, 4), "z": 0.0},
                "initial_orientation": int(yaw),
                "initial_horizon": 0,
                "shortest_path": [
                    {"x": round(float(p[0]), 3), "y": round(float(p[1]), 3), "z": 0.0} for p in path
                ],
                "shortest_path_length": round(float(d), 4),
            }
        )
    if len(out) < n:
        rejected["too_few_starts"] += n - len(out)
    return out


def new_rejections() -> dict[str, int]:
    return {"unreachable": 0, "degenerate": 0, "follower_failed": 0, "too_few_starts": 0}


def checking_tools(scene):
    """(preset, geometry, follower, start lattice) with which data set episodes are checked."""
    preset = get_preset(CHECK_PRESET)
    geom = SceneGeometry(scene, preset.agent_radius, preset.camera_height)
    follower = ShortestPathFollower(
        geom, step_size=preset.step_size, rotate_deg=preset.rotate_deg, look_deg=preset.look_deg
    )
    return preset, geom, follower, geom.lattice_points()


def scene_episodes(scene_id: str, split: str) -> tuple[list[dict], dict[str, int]]:
    """All episodes of one scene (before global ordering) and the rejection counts."""
    scene = generate_scene(scene_id)
    preset, geom, follower, lattice = checking_tools(scene)
    rejected = new_rejections()
    out = []
    for c_idx, cat in enumerate(TARGET_CATEGORIES):
        targets = scene.targets(cat)
        if not targets:
            rejected["too_few_starts"] += EPISODES_PER_CATEGORY
            continue
        tgt = targets[0]
        t_idx = scene.instance_index(tgt.id)
        starts = sample_starts(
            geom, follower, preset, lattice, t_idx, EPISODES_PER_CATEGORY, f"{scene_id}/{cat}",
            rejected,
        )  # fmt: skip
        for made, st in enumerate(starts):
            out.append(
                {
                    "id": f"{scene_id}_{cat}_{made:02d}",
                    "scene": scene_id,
                    "split": split,
                    "task": "objectnav",
                    "object_type": cat,
                    "target_instance_id": tgt.id,
                    "target_position": [round(float(v), 4) for v in tgt.position],
                    **st,
                    "_order": (made, c_idx),
                }
            )
    return out, rejected


def _order(episodes: list[dict], scene_ids: list[str]) -> list[dict]:
    s_pos = {s: i for i, s in enumerate(scene_ids)}
    n_cat = len(TARGET_CATEGORIES)

    def key(e):
        r, c = e["_order"]
        s = s_pos[e["scene"]]
        return (r, (c - s) % n_cat, s)

    ordered = sorted(episodes, key=key)
    for e in ordered:
        e.pop("_order")
    return ordered


def _scene_job(args):
    return scene_episodes(*args)


def map_scenes(job, jobs: list, desc: str, workers: int = 1, progress: bool = True) -> list:
    """``[job(j) for j in jobs]``, in ``workers`` processes when > 1, in order, with a progress bar.

    ``job`` must be a module-level function (it is pickled for the worker processes)."""
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            return list(_progress(pool.map(job, jobs), len(jobs), desc, progress))
    return [job(j) for j in _progress(jobs, len(jobs), desc, progress)]


def merge_rejections(counts) -> dict[str, int]:
    """Sum per-scene rejection counts by reason."""
    out: dict[str, int] = {}
    for r in counts:
        for k, v in r.items():
            out[k] = out.get(k, 0) + v
    return out


def generate_split(
    split: str, workers: int = 1, progress: bool = True
) -> tuple[list[dict], dict[str, int]]:
    ids = splits.scene_ids(split)
    results = map_scenes(
        _scene_job, [(sid, split) for sid in ids], f"{split} scenes", workers, progress
    )
    eps = [e for es, _ in results for e in es]
    rej = merge_rejections(r for _, r in results)
    eps = _order(eps, ids)
    if split == "mini":
        eps = eps[:MINI_EPISODES]
    for e in eps:
        validate_episode(e)
    return eps, rej


def _progress(it, total, desc, enabled):
    if not enabled:
        return it
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr)


def generate_all(split_names: list[str], root: Path | None = None, workers: int = 1) -> dict:
    root = root or data_root()
    task_dir = root / "objectnav"
    manifest_path = task_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {"splits": {}}
    manifest.update(
        {
            "task": "objectnav",
            "generator_version": GENERATOR_VERSION,
            "check_preset": CHECK_PRESET,
            "episodes_per_category": EPISODES_PER_CATEGORY,
            "min_path_length": MIN_PATH_LENGTH,
        }
    )
    for split in split_names:
        t0 = time.time()
        eps, rej = generate_split(split, workers=workers)
        sha = write_split(task_dir / f"{split}.jsonl.gz", eps)
        manifest["splits"][split] = {
            "episodes": len(eps),
            "scenes": len({e["scene"] for e in eps}),
            "rejected": rej,
            "sha256": sha,
            "seconds": round(time.time() - t0, 1),
        }
        print(
            f"[datasets] {split}: {len(eps)} episodes, rejected {rej}, sha256 {sha[:12]}",
            file=sys.stderr,
        )
    write_manifest(manifest_path, manifest)
    return manifest


def verify(split_names: list[str], root: Path | None = None) -> list[str]:
    """Re-load every split and compare its hash and count with the manifest; returns the problems."""
    from vista_mani.envs.episodes.io import verify_splits

    return verify_splits("objectnav", split_names, root)


ALL_SPLITS = ["train", "val", "test", "mini"]


TASKS = ("objectnav", "langobjectnav", "r2r")


def _task_module(args: argparse.Namespace):
    """The generator module of ``--task``: this one, :mod:`.lang_dataset` or :mod:`.r2r_dataset`."""
    task = getattr(args, "task", None) or "objectnav"
    if task not in TASKS:
        raise ValueError(f"--task: unknown task {task!r} (known: {', '.join(TASKS)})")
    if task == "r2r":
        from vista_mani.envs.episodes.gen import r2r as r2r_dataset

        return r2r_dataset
    if task == "langobjectnav":
        from vista_mani.envs.episodes.gen import langobjectnav as lang_dataset

        return lang_dataset
    return None


def generate_cli(args: argparse.Namespace) -> int:
    mod = _task_module(args)
    if mod is not None:
        return mod.generate_cli(args)
    names = getattr(args, "splits", None) or ALL_SPLITS
    generate_all(
        names,
        Path(args.root) if getattr(args, "root", None) else None,
        workers=getattr(args, "workers", 1) or 1,
    )
    return 0


def verify_cli(args: argparse.Namespace) -> int:
    from vista_mani.envs.episodes.io import report_problems

    mod = _task_module(args)
    if mod is not None:
        return mod.verify_cli(args)
    names = getattr(args, "splits", None) or ALL_SPLITS
    return report_problems(verify(names, Path(args.root) if getattr(args, "root", None) else None))
