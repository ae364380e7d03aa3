"""What the episode generators share: the checked start sampler, the checking tools, rejection counts and
the per-scene map (in worker processes when asked).

A start is drawn from the navigable 0.25 m lattice in an order seeded by the episode family, yaw a
multiple of 30 deg, and rejected (the rejection counted by reason) when it cannot reach the success
region (``unreachable``), is already within it or closer than :data:`MIN_PATH_LENGTH`
(``degenerate``), or when the privileged shortest-path follower, run on the geometry alone with the
real motion model, cannot reach a pose that sees the target within the preset budget
(``follower_failed``). That last check makes the data set and the success test agree before any pixel
is rendered.
"""

from __future__ import annotations

import hashlib
import math
import sys
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from vista_mani.envs.actions import MOVE_AHEAD, STOP, AgentPose
from vista_mani.envs.geometry import (
    SceneGeometry,
    geometric_target_pixels,
    goal_field,
    min_target_pixels,
)
from vista_mani.envs.oracle import FollowerGoal, ShortestPathFollower, follower_goal
from vista_mani.envs.presets import Preset, get_preset
from vista_mani.envs.scenes.spec import SceneSpec

CHECK_PRESET = "cow"
"""The preset whose motion model, image and step budget every generated episode is checked with."""
STARTS_VERSION = 1
"""Part of every start order's seed: bumping it redraws the starts of the ObjectNav and
described-object data sets (it has been ObjectNav's ``generator_version``, 1, since the first data set)."""
MIN_PATH_LENGTH = 0.5
"""Starts closer than this (m, geodesic) to the success region are ``degenerate``."""


def new_rejections() -> dict[str, int]:
    return {"unreachable": 0, "degenerate": 0, "follower_failed": 0, "too_few_starts": 0}


def merge_rejections(counts: Iterable[dict[str, int]]) -> dict[str, int]:
    """Sum per-scene rejection counts by reason."""
    out: dict[str, int] = {}
    for per_scene in counts:
        for reason, n in per_scene.items():
            out[reason] = out.get(reason, 0) + n
    return out


def checking_tools(scene: SceneSpec):
    """(preset, geometry, follower, start lattice) with which data set episodes are checked."""
    preset = get_preset(CHECK_PRESET)
    geom = SceneGeometry(scene, preset.agent_radius, preset.camera_height)
    follower = ShortestPathFollower(
        geom, step_size=preset.step_size, rotate_deg=preset.rotate_deg, look_deg=preset.look_deg
    )
    return preset, geom, follower, geom.lattice_points()


def follower_wins(
    geom: SceneGeometry,
    follower: ShortestPathFollower,
    goal: FollowerGoal,
    target_index: int,
    start: AgentPose,
    preset: Preset,
    budget: int,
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
        action = follower.act(goal, pose, visible)
        if action == STOP:
            return visible
        new = preset.next_pose(pose, action)
        if action == MOVE_AHEAD and not geom.move_allowed(pose.x, pose.y, new.x, new.y):
            return False
        pose = new
    return False


def sample_starts(
    geom: SceneGeometry,
    follower: ShortestPathFollower,
    preset: Preset,
    lattice: np.ndarray,
    target_index: int,
    n: int,
    seed_key: str,
    rejected: dict[str, int],
) -> list[dict]:
    """Up to ``n`` checked starts for ``target_index``: lattice points drawn in an order seeded by
    ``seed_key``, each rejected (and counted in ``rejected``) unless the follower wins from it.

    Returns the RoboTHOR start fields (``initial_*``, ``shortest_path``, ``shortest_path_length``).
    """
    field = goal_field(geom, target_index, preset.success_distance)
    seed = int(hashlib.sha256(f"{seed_key}/{STARTS_VERSION}".encode()).hexdigest()[:8], 16)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(lattice))
    out: list[dict] = []
    for j in order:
        if len(out) == n:
            break
        x, y = (float(v) for v in lattice[j])
        yaw = float(30 * int(rng.integers(12)))
        dist = geom.lookup(field, x, y)
        if not math.isfinite(dist):
            rejected["unreachable"] += 1
            continue
        if dist < MIN_PATH_LENGTH:
            rejected["degenerate"] += 1
            continue
        start = AgentPose(x, y, yaw, preset.initial_horizon)
        goal = follower_goal(geom, target_index, preset.success_distance, x, y)
        if not follower_wins(geom, follower, goal, target_index, start, preset, preset.max_steps):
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
                "shortest_path_length": round(float(dist), 4),
            }
        )
    if len(out) < n:
        rejected["too_few_starts"] += n - len(out)
    return out


def _apply(call: tuple[Callable, tuple]):
    job, args = call
    return job(*args)


def map_scenes(
    job: Callable, jobs: list[tuple], desc: str, workers: int = 1, progress: bool = True
) -> list:
    """``[job(*args) for args in jobs]``, in ``workers`` processes when > 1, in order, with a progress
    bar. ``job`` must be a module-level function (it is pickled for the worker processes)."""
    calls = [(job, args) for args in jobs]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            return list(_progress(pool.map(_apply, calls), len(calls), desc, progress))
    return [_apply(c) for c in _progress(calls, len(calls), desc, progress)]


def _progress(it, total: int, desc: str, enabled: bool):
    if not enabled:
        return it
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr)
