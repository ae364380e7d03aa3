"""R2R route-instruction data sets (``vista-mani datasets generate --task r2r``).

Splits (:data:`~vista_mani.envs.episodes.schema.R2R_SPLITS`): ``train``, ``val_seen``, ``val_unseen``
and ``test`` come from :func:`vista_mani.envs.episodes.language.routes.generate_splits` (routes, reference
paths, 3 instructions each with their gold ``sub_instructions``; see that module for the R2R
constraints and the scene splits); ``val_unseen_phrasing`` is made in the same pass as ``val_unseen``
from the same routes and oracle checks (same episodes kept, same order, held-out wording); ``mini`` is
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

GENERATOR_VERSION = 2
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
def route_split(split: str) -> str:
    """The split whose routes ``split`` uses: ``val_unseen`` for ``mini`` and the phrasing split."""
    base = "val_unseen" if split == "mini" else split
    return routes.PHRASING_SPLITS.get(base, base)


def scene_episode_sets(
    scene_id: str, names: tuple[str, ...]
) -> tuple[dict[str, list[dict]], dict[str, int], list[float]]:
    """One scene of splits on the same routes: the kept episodes of each split (route order), the
    rejections, the oracle's nDTW per kept route. The oracle runs once per route (on ``names[0]``'s
    episode): it sees only the geometry, which the splits share, so all keep the same routes."""
    by_split, rej = routes.generate_splits(names, scene_ids=[scene_id])
    rej = dict(rej)
    rej.setdefault("follower_failed", 0)
    kept: dict[str, list[dict]] = {n: [] for n in names}
    nd = []
    for i, ep in enumerate(by_split[names[0]]):
        for n in names:
            validate_r2r_episode(by_split[n][i])
        run = simulate_oracle(ep)
        if not run.success:
            rej["follower_failed"] += 1
            continue
        for n in names:
            kept[n].append(by_split[n][i])
        nd.append(run.ndtw)
    return kept, rej, nd


def scene_episodes(scene_id: str, split: str) -> tuple[list[dict], dict[str, int], list[float]]:
    """One scene of a split: its episodes (route order), rejections, the oracle's nDTW per episode."""
    kept, rej, nd = scene_episode_sets(scene_id, (split,))
    return kept[split], rej, nd


def generate_group(
    names: list[str], workers: int = 1, progress: bool = True
) -> dict[str, tuple[list[dict], dict[str, int], list[float]]]:
    """Splits on the same routes (e.g. ``val_unseen``, ``val_unseen_phrasing``, ``mini``) from one
    route sampling and one oracle check: per split its episodes in file order, rejections, nDTW.

    The order is :func:`routes.generate_splits`' (route r of scene s sorts by (r, s)); scenes are
    generated independently, so ``workers`` does not change the result."""
    for n in names:
        if n not in R2R_SPLITS:
            raise ValueError(f"unknown R2R split {n!r} (known: {R2R_SPLITS})")
    bases = {route_split(n) for n in names}
    if len(bases) != 1:
        raise ValueError(f"generate_group: splits {names!r} do not share their routes")
    (base,) = bases
    files = tuple(dict.fromkeys("val_unseen" if n == "mini" else n for n in names))
    ids = splits.scene_ids(routes.ROUTES_PER_SCENE[base][0])
    results = map_scenes(
        scene_episode_sets, [(sid, files) for sid in ids], f"r2r {base} scenes", workers, progress
    )
    rej = merge_rejections(r for _, r, _ in results)
    out = {}
    for name in files:
        keyed = []
        for pos, (by_split, _, nd) in enumerate(results):
            for ep, ep_ndtw in zip(by_split[name], nd, strict=True):
                route_idx = int(ep["id"].rsplit("_", 1)[1])
                keyed.append(((route_idx, pos), ep, ep_ndtw))
        keyed.sort(key=lambda item: item[0])
        out[name] = ([e for _, e, _ in keyed], dict(rej), [x for _, _, x in keyed])
    if "mini" in names:
        eps, _, nd = out["val_unseen"]
        out["mini"] = (eps[:MINI_EPISODES], dict(rej), nd[:MINI_EPISODES])
    return {n: out[n] for n in names}


def generate_split(
    split: str, workers: int = 1, progress: bool = True
) -> tuple[list[dict], dict[str, int], list[float]]:
    """Episodes of one R2R split in file order, rejections by reason, the oracle's nDTW per episode."""
    return generate_group([split], workers, progress)[split]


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
            "phrasing_splits": dict(routes.PHRASING_SPLITS),
        }
    )
    for split in split_names:
        if split not in R2R_SPLITS:
            raise ValueError(f"unknown R2R split {split!r} (known: {R2R_SPLITS})")
    # splits on the same routes (val_unseen, val_unseen_phrasing, mini) are made in one pass
    cache: dict[str, tuple] = {}
    for split in split_names:
        t0 = time.time()
        if split not in cache:
            group = [s for s in split_names if route_split(s) == route_split(split)]
            cache.update(generate_group(group, workers=workers))
        eps, rej, nd = cache[split]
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
