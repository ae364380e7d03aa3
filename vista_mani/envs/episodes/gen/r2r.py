"""R2R route-instruction data sets (``vista-mani datasets generate --task r2r``) and the R2R goal geometry.

Splits (:data:`SPLITS`): ``train``, ``val_seen``, ``val_unseen`` and ``test`` come from
:func:`vista_mani.envs.episodes.language.routes.generate_split` (routes, reference paths, 3 instructions each; see that
module for the R2R constraints and the scene splits); ``mini`` is the first :data:`MINI_EPISODES`
episodes of ``val_unseen``, unchanged (same ids, ``split`` field ``"val_unseen"``). Every episode is
validated (:func:`validate_r2r_episode`) and then checked with the privileged oracle run on the geometry
alone with the real motion model (:func:`simulate_oracle`): an episode the oracle cannot win within the
check preset's step budget is rejected (``follower_failed``). Files go to
``<data root>/r2r/<split>.jsonl.gz`` with ``manifest.json`` beside them (counts, rejections by reason,
sha256 of the canonical JSONL, generator versions, the geometric oracle's mean nDTW). Deterministic:
the same code gives byte-identical files.

Goal geometry (shared by the environment ``VistaR2R-v1`` and the check here, :func:`goal_geometry`):

- ``distance_to_goal`` = geodesic distance from the agent to the goal point: the fast-marching distance
  to the navigable cells within :data:`~vista_mani.envs.episodes.language.routes.GOAL_RADIUS` of the goal plus that radius
  (the same construction as the episode's ``shortest_path_length``); inside that disc, the Euclidean
  distance; inf where the goal cannot be reached. Success: Stop with ``distance_to_goal <``
  :data:`SUCCESS_DISTANCE` (strict).
- The oracle follows the reference path: its field is a travel time to the cells within
  :data:`ORACLE_GOAL_RADIUS` m *geodesic* of the goal (a Euclidean disc could reach through a wall), with
  speed 1 within :data:`CORRIDOR_WIDTH` m of the reference polyline, falling linearly to
  :data:`CORRIDOR_MIN_SPEED` over :data:`CORRIDOR_FALLOFF` m, so descending it tracks the reference path
  (and picks the reference's side of an obstacle where two routes are about as long). Inside that region
  the oracle stops. Should the follower get stuck on the corridor field (its exact search gives up), it
  falls back for the rest of the episode to the plain geodesic distance to the same region.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from vista_mani.envs.actions import MOVE_AHEAD, STOP, AgentPose, next_pose
from vista_mani.envs.episodes.gen.objectnav import map_scenes, merge_rejections
from vista_mani.envs.episodes.io import (
    EpisodeError,
    data_root,
    validate_episode,
    write_manifest,
    write_split,
)
from vista_mani.envs.episodes.language import routes
from vista_mani.envs.geometry import GRID_RES, SceneGeometry, resample_polyline, scene_geometry
from vista_mani.envs.oracle import FollowerGoal, ShortestPathFollower
from vista_mani.envs.presets import get_preset
from vista_mani.envs.scenes import splits
from vista_mani.envs.scenes.gen.generate import generate_scene

TASK = "r2r"
GENERATOR_VERSION = 1
SPLITS: tuple[str, ...] = ("train", "val_seen", "val_unseen", "test", "mini")
MINI_EPISODES = 8
CHECK_PRESET = "cow"
SUCCESS_DISTANCE = 3.0
ORACLE_GOAL_RADIUS = 0.5
CORRIDOR_WIDTH = 0.05
CORRIDOR_FALLOFF = 0.15
CORRIDOR_MIN_SPEED = 0.05
NDTW_THRESHOLD = 3.0
N_INSTRUCTIONS = 3


# ----------------------------------------------------------------------------- goal geometry
@dataclass
class R2RGoal:
    """One episode's goal on one scene geometry."""

    goal: np.ndarray  # (2,) goal point on the floor
    distance_field: np.ndarray  # geodesic distance (m) to the GOAL_RADIUS disc, inf if unreachable
    reference_path: np.ndarray  # (N, 3)
    _follower: FollowerGoal | None = None
    _fallback: FollowerGoal | None = None
    fell_back: bool = False  # the oracle switched to the geodesic field (episode state)

    def distance(self, geom: SceneGeometry, x: float, y: float) -> float:
        """Geodesic distance (m) from (x, y) to the goal point (inf if unreachable)."""
        d = geom.lookup(self.distance_field, x, y)
        if not math.isfinite(d):
            return math.inf
        if d == 0.0:
            return float(math.hypot(x - self.goal[0], y - self.goal[1]))
        return float(d + routes.GOAL_RADIUS)

    def _region(self, geom: SceneGeometry) -> np.ndarray:
        region = (self.distance_field + routes.GOAL_RADIUS <= ORACLE_GOAL_RADIUS) & geom.navigable
        if not region.any():
            region = (self.distance_field == 0.0) & geom.navigable
        return region

    def follower_goal(self, geom: SceneGeometry) -> FollowerGoal:
        """The oracle's goal (computed on first use): the reference-path corridor field, or after a
        fall-back the geodesic distance to the same region."""
        center = np.array([self.goal[0], self.goal[1], geom.camera_height])
        if self.fell_back:
            if self._fallback is None:
                self._fallback = FollowerGoal(
                    geom.distance_field(self._region(geom)), -1, center, None
                )
            return self._fallback
        if self._follower is None:
            field = corridor_field(geom, self.reference_path, self._region(geom))
            self._follower = FollowerGoal(field, -1, center, None)
        return self._follower


def goal_geometry(geom: SceneGeometry, episode: dict) -> R2RGoal:
    gx, gy = (float(v) for v in episode["goal_position"][:2])
    disc = routes.disc_mask(geom, gx, gy, routes.GOAL_RADIUS)
    ref = np.asarray(episode["reference_path"], dtype=float)
    return R2RGoal(np.array([gx, gy]), geom.distance_field(disc), ref)


def corridor_field(geom: SceneGeometry, reference_path, region: np.ndarray) -> np.ndarray:
    """Travel time to ``region`` with speed 1 along the reference polyline, slower away from it."""
    ref = np.asarray(reference_path, dtype=float)[:, :2]
    pts = resample_polyline(ref, GRID_RES * 0.4)
    rc = geom.frame.to_cell(pts)
    ok = geom.frame.inside(rc)
    mask = np.zeros(geom.frame.shape, dtype=bool)
    mask[rc[ok, 0], rc[ok, 1]] = True
    off = ndimage.distance_transform_edt(~mask) * GRID_RES if mask.any() else np.zeros(mask.shape)
    speed = np.clip(1.0 - (off - CORRIDOR_WIDTH) / CORRIDOR_FALLOFF, CORRIDOR_MIN_SPEED, 1.0)
    return geom.distance_field(region, speed=speed)


def oracle_action(
    geom: SceneGeometry, follower: ShortestPathFollower, goal: R2RGoal, pose: AgentPose
) -> int:
    """The privileged oracle's next action: follow the reference-path corridor, Stop in the goal region.

    ``follower`` and ``goal`` carry the episode's state (call ``follower.reset()`` and make a fresh
    ``goal`` per episode). A follower that gave up on the corridor field is reset and switched to the
    geodesic field; one that gave up on that too stops where it is."""
    fg = goal.follower_goal(geom)
    if geom.lookup(fg.field, pose.x, pose.y) == 0.0:
        return STOP
    if follower.gave_up:
        if goal.fell_back:
            return STOP
        goal.fell_back = True
        follower.reset()
        return oracle_action(geom, follower, goal, pose)
    return follower.act(fg, pose, False)


@dataclass
class OracleRun:
    success: bool
    positions: list[list[float]]  # [x, y, 0] after reset and every action
    steps: int
    distance_to_goal: float
    ndtw: float
    fell_back: bool = False


def simulate_oracle(episode: dict, preset_name: str = CHECK_PRESET) -> OracleRun:
    """Run the oracle on the geometry alone (no renderer) with the environment's motion model."""
    from vista_mani.envs.trajectory import ndtw

    preset = get_preset(preset_name)
    scene = generate_scene(episode["scene"])
    geom = scene_geometry(scene.to_json(), preset.agent_radius, preset.camera_height)
    goal = goal_geometry(geom, episode)
    fol = ShortestPathFollower(
        geom, step_size=preset.step_size, rotate_deg=preset.rotate_deg, look_deg=preset.look_deg
    )
    fol.reset()
    p = episode["initial_position"]
    pose = AgentPose(
        float(p["x"]),
        float(p["y"]),
        float(episode["initial_orientation"]) % 360.0,
        preset.initial_horizon,
    )
    positions = [[pose.x, pose.y, 0.0]]
    stopped = False
    steps = 0
    while steps < preset.max_steps:
        a = oracle_action(geom, fol, goal, pose)
        steps += 1
        if a == STOP:
            stopped = True
            break
        new = next_pose(
            pose,
            a,
            step_size=preset.step_size,
            rotate_deg=preset.rotate_deg,
            look_deg=preset.look_deg,
        )
        if a != MOVE_AHEAD or geom.move_allowed(pose.x, pose.y, new.x, new.y):
            pose = new
        positions.append([pose.x, pose.y, 0.0])
    d = goal.distance(geom, pose.x, pose.y)
    return OracleRun(
        success=stopped and d < SUCCESS_DISTANCE,
        positions=positions,
        steps=steps,
        distance_to_goal=d,
        ndtw=ndtw(positions, episode["reference_path"], NDTW_THRESHOLD),
        fell_back=goal.fell_back,
    )


# ----------------------------------------------------------------------------- validation
def _point(v, n: int = 3) -> bool:
    return (
        isinstance(v, (list, tuple))
        and len(v) == n
        and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v
        )
    )


def validate_r2r_episode(ep: dict, where: str = "episode") -> None:
    """:func:`~vista_mani.envs.episodes.io.validate_episode` plus the R2R fields; raises EpisodeError."""
    validate_episode(ep, where)
    eid = ep.get("id", "?")
    if ep["task"] != TASK:
        raise EpisodeError(f"{where} {eid}: field 'task' is {ep['task']!r}, expected {TASK!r}")
    for name in ("goal_position", "reference_path", "instructions", "instruction"):
        if name not in ep:
            raise EpisodeError(f"{where} {eid}: missing field {name!r}")
    if not _point(ep["goal_position"]):
        raise EpisodeError(f"{where} {eid}: field 'goal_position' is {ep['goal_position']!r}")
    ref = ep["reference_path"]
    if not isinstance(ref, list) or len(ref) < 2 or not all(_point(p) for p in ref):
        raise EpisodeError(
            f"{where} {eid}: field 'reference_path' must be a list of >= 2 [x, y, z] points"
        )
    ins = ep["instructions"]
    if (
        not isinstance(ins, list)
        or len(ins) != N_INSTRUCTIONS
        or not all(isinstance(s, str) and s.strip() for s in ins)
    ):
        raise EpisodeError(
            f"{where} {eid}: field 'instructions' must be {N_INSTRUCTIONS} non-empty strings"
        )
    if ep["instruction"] != ins[0]:
        raise EpisodeError(f"{where} {eid}: field 'instruction' is not instructions[0]")


# ----------------------------------------------------------------------------- generation
def _scene_job(args: tuple[str, str]) -> tuple[list[dict], dict[str, int], list[float]]:
    """One scene of a split: its episodes (route order), rejections, the oracle's nDTW per episode."""
    split, sid = args
    eps, rej = routes.generate_split(split, scene_ids=[sid])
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
        raise ValueError(f"unknown R2R split {split!r} (known: {SPLITS})")
    ids = splits.scene_ids(routes.ROUTES_PER_SCENE[split][0])
    results = map_scenes(
        _scene_job, [(split, sid) for sid in ids], f"r2r {split} scenes", workers, progress
    )
    rej = merge_rejections(r for _, r, _ in results)
    keyed = []
    for s, (eps, _, nd) in enumerate(results):
        for ep, x in zip(eps, nd, strict=True):
            route_idx = int(ep["id"].rsplit("_", 1)[1])
            keyed.append(((route_idx, s), ep, x))
    keyed.sort(key=lambda t: t[0])
    return [e for _, e, _ in keyed], rej, [x for _, _, x in keyed]


def generate_all(split_names: list[str], root: Path | None = None, workers: int = 1) -> dict:
    root = root or data_root()
    task_dir = root / TASK
    manifest_path = task_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {"splits": {}}
    manifest.update(
        {
            "task": TASK,
            "generator_version": GENERATOR_VERSION,
            "routes_generator_version": routes.GENERATOR_VERSION,
            "check_preset": CHECK_PRESET,
            "success_distance": SUCCESS_DISTANCE,
            "mini_episodes": MINI_EPISODES,
            "routes_per_scene": {k: v[1] for k, v in routes.ROUTES_PER_SCENE.items()},
        }
    )
    cache: dict[str, tuple] = {}
    for split in split_names:
        if split not in SPLITS:
            raise ValueError(f"unknown R2R split {split!r} (known: {SPLITS})")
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
    from vista_mani.envs.episodes.io import verify_splits

    return verify_splits(TASK, split_names, root, validate=validate_r2r_episode)


def generate_cli(args: argparse.Namespace) -> int:
    names = getattr(args, "splits", None) or list(SPLITS)
    generate_all(
        names,
        Path(args.root) if getattr(args, "root", None) else None,
        workers=getattr(args, "workers", 1) or 1,
    )
    return 0


def verify_cli(args: argparse.Namespace) -> int:
    from vista_mani.envs.episodes.io import report_problems

    names = getattr(args, "splits", None) or list(SPLITS)
    return report_problems(verify(names, Path(args.root) if getattr(args, "root", None) else None))
