"""R2R route-instruction data sets (``vista-mani datasets generate --task r2r``).

Splits (:data:`~vista_mani.envs.episodes.schema.R2R_SPLITS`): ``train``, ``val_seen``, ``val_unseen``
and ``test`` come from :func:`vista_mani.envs.episodes.language.routes.generate_split` (routes, reference
paths, 3 instructions each; see that module for the R2R constraints and the scene splits); ``mini`` is
the first :data:`MINI_EPISODES` episodes of ``val_unseen``, unchanged (same ids, ``split`` field
``"val_unseen"``). Every episode is validated
(:func:`~vista_mani.envs.episodes.schema.validate_r2r_episode`) and then checked with the privileged oracle run on the geometry
alone with the real motion model (:func:`simulate_oracle`): an episode the oracle cannot win within the
check preset's step budget is rejected (``follower_failed``). Files go to
``<data root>/r2r/<split>.jsonl.gz`` with ``manifest.json`` beside them (counts, rejections by reason,
sha256 of the canonical JSONL, generator versions, the geometric oracle's mean nDTW). Deterministic:
the same code gives byte-identical files.

The goal geometry and the oracle that follows the reference path are :mod:`vista_mani.envs.r2r_goal`'s,
shared with the environment ``VistaR2R-v1``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vista_mani.envs.actions import MOVE_AHEAD, STOP
from vista_mani.envs.episodes.gen.common import CHECK_PRESET, map_scenes, merge_rejections
from vista_mani.envs.episodes.io import data_root, verify_splits, write_manifest, write_split
from vista_mani.envs.episodes.language import routes
from vista_mani.envs.episodes.schema import (
    R2R,
    R2R_NDTW_THRESHOLD,
    R2R_SPLITS,
    R2R_SUCCESS_DISTANCE,
    start_pose,
    validate_r2r_episode,
)
from vista_mani.envs.geometry import scene_geometry
from vista_mani.envs.oracle import ShortestPathFollower
from vista_mani.envs.presets import get_preset
from vista_mani.envs.r2r_goal import goal_geometry, oracle_action
from vista_mani.envs.scenes import splits
from vista_mani.envs.scenes.gen.generate import generate_scene
from vista_mani.envs.trajectory import ndtw

GENERATOR_VERSION = 1
MINI_EPISODES = 8


@dataclass
class OracleRun:
    """The oracle's run on one episode: the check's verdict and what the manifest reports."""

    success: bool
    positions: list[list[float]]  # [x, y, 0] after reset and every action
    steps: int
    distance_to_goal: float
    ndtw: float
    fell_back: bool = False


def simulate_oracle(episode: dict, preset_name: str = CHECK_PRESET) -> OracleRun:
    """Run the oracle on the geometry alone (no renderer) with the environment's motion model."""
    preset = get_preset(preset_name)
    scene = generate_scene(episode["scene"])
    geom = scene_geometry(scene.to_json(), preset.agent_radius, preset.camera_height)
    goal = goal_geometry(geom, episode)
    follower = ShortestPathFollower(
        geom, step_size=preset.step_size, rotate_deg=preset.rotate_deg, look_deg=preset.look_deg
    )
    follower.reset()
    pose = start_pose(episode, preset.initial_horizon)
    positions = [[pose.x, pose.y, 0.0]]
    stopped = False
    steps = 0
    while steps < preset.max_steps:
        action = oracle_action(geom, follower, goal, pose)
        steps += 1
        if action == STOP:
            stopped = True
            break
        new = preset.next_pose(pose, action)
        if action != MOVE_AHEAD or geom.move_allowed(pose.x, pose.y, new.x, new.y):
            pose = new
        positions.append([pose.x, pose.y, 0.0])
    distance = goal.distance(geom, pose.x, pose.y)
    return OracleRun(
        success=stopped and distance < R2R_SUCCESS_DISTANCE,
        positions=positions,
        steps=steps,
        distance_to_goal=distance,
        ndtw=ndtw(positions, episode["reference_path"], R2R_NDTW_THRESHOLD),
        fell_back=goal.fell_back,
    )


# ----------------------------------------------------------------------------- generation
def scene_episodes(scene_id: str, split: str) -> tuple[list[dict], dict[str, int], list[float]]:
    """One scene of a split: its episodes (route order), rejections, the oracle's nDTW per episode."""
    eps, rej = routes.generate_split(split, scene_ids=[scene_id])
    rej = dict(rej)
    rej.setdefault("follower_failed", 0)
    kept, nd = [], []
    for ep in eps:
        validate_r2r_episode(ep)
        run = simulate_oracle(ep)
        if not run.success:
            rej["follower_failed"] += 1
            continue
        kept.append(ep)
        nd.append(run.ndtw)
    return kept, rej, nd


def generate_split(
    split: str, workers: int = 1, progress: bool = True
) -> tuple[list[dict], dict[str, int], list[float]]:
    """Episodes of one R2R split in file order, rejections by reason, the oracle's nDTW per episode.

    The order is :func:`routes.generate_split`'s (route r of scene s sorts by (r, s)); scenes are
    generated independently, so ``workers`` does not change the result."""
    if split == "mini":
        eps, rej, nd = generate_split("val_unseen", workers, progress)
        return eps[:MINI_EPISODES], rej, nd[:MINI_EPISODES]
    if split not in routes.ROUTES_PER_SCENE:
        raise ValueError(f"unknown R2R split {split!r} (known: {R2R_SPLITS})")
    ids = splits.scene_ids(routes.ROUTES_PER_SCENE[split][0])
    results = map_scenes(
        scene_episodes, [(sid, split) for sid in ids], f"r2r {split} scenes", workers, progress
    )
    rej = merge_rejections(r for _, r, _ in results)
    keyed = []
    for pos, (eps, _, nd) in enumerate(results):
        for ep, ep_ndtw in zip(eps, nd, strict=True):
            route_idx = int(ep["id"].rsplit("_", 1)[1])
            keyed.append(((route_idx, pos), ep, ep_ndtw))
    keyed.sort(key=lambda item: item[0])
    return [e for _, e, _ in keyed], rej, [x for _, _, x in keyed]


def generate_all(split_names: list[str], root: Path | None = None, workers: int = 1) -> dict:
    root = root or data_root()
    task_dir = root / R2R
    manifest_path = task_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {"splits": {}}
    manifest.update(
        {
            "task": R2R,
            "generator_version": GENERATOR_VERSION,
            "routes_generator_version": routes.GENERATOR_VERSION,
            "check_preset": CHECK_PRESET,
            "success_distance": R2R_SUCCESS_DISTANCE,
            "mini_episodes": MINI_EPISODES,
            "routes_per_scene": {k: v[1] for k, v in routes.ROUTES_PER_SCENE.items()},
        }
    )
    cache: dict[str, tuple] = {}
    for split in split_names:
        if split not in R2R_SPLITS:
            raise ValueError(f"unknown R2R split {split!r} (known: {R2R_SPLITS})")
    for split in split_names:
        t0 = time.time()
        if split == "mini" and "val_unseen" in cache:
            eps, rej, nd = cache["val_unseen"]
            eps, nd = eps[:MINI_EPISODES], nd[:MINI_EPISODES]
        else:
            eps, rej, nd = generate_split(split, workers=workers)
            cache[split] = (eps, rej, nd)
        sha = write_split(task_dir / f"{split}.jsonl.gz", eps)
        manifest["splits"][split] = {
            "episodes": len(eps),
            "scenes": len({e["scene"] for e in eps}),
            "rejected": dict(sorted(rej.items())),
            "sha256": sha,
            "oracle_ndtw_mean": round(float(np.mean(nd)), 4) if nd else None,
            "mean_path_length": round(float(np.mean([e["shortest_path_length"] for e in eps])), 3)
            if eps
            else None,
            "seconds": round(time.time() - t0, 1),
        }
        print(
            f"[datasets] r2r {split}: {len(eps)} episodes, rejected {rej}, sha256 {sha[:12]}",
            file=sys.stderr,
        )
    write_manifest(manifest_path, manifest)
    return manifest


def verify(split_names: list[str], root: Path | None = None) -> list[str]:
    """Re-load every split, re-validate its R2R fields and compare hashes and counts with the manifest."""
    return verify_splits(R2R, split_names, root, validate=validate_r2r_episode)
