"""An R2R episode's goal on a scene geometry: the distance that scores it and the reference-path oracle.

Shared by the environment ``VistaR2R-v1`` and the data set check
(:func:`vista_mani.envs.episodes.gen.r2r.simulate_oracle`), so both measure the same thing:

- ``distance_to_goal`` = geodesic distance from the agent to the goal point: the fast-marching distance
  to the navigable cells within :data:`~vista_mani.envs.episodes.schema.R2R_GOAL_RADIUS` of the goal
  plus that radius (the same construction as the episode's ``shortest_path_length``); inside that disc,
  the Euclidean distance; inf where the goal cannot be reached. Success: Stop with
  ``distance_to_goal <`` :data:`~vista_mani.envs.episodes.schema.R2R_SUCCESS_DISTANCE` (strict).
- The oracle follows the reference path: its field is a travel time to the cells within
  :data:`ORACLE_GOAL_RADIUS` m *geodesic* of the goal (a Euclidean disc could reach through a wall), with
  speed 1 within :data:`CORRIDOR_WIDTH` m of the reference polyline, falling linearly to
  :data:`CORRIDOR_MIN_SPEED` over :data:`CORRIDOR_FALLOFF` m, so descending it tracks the reference path
  (and picks the reference's side of an obstacle where two routes are about as long). Inside that region
  the oracle stops. Should the follower get stuck on the corridor field (its exact search gives up), it
  falls back for the rest of the episode to the plain geodesic distance to the same region.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from vista_mani.envs.actions import STOP, AgentPose
from vista_mani.envs.episodes.schema import R2R_GOAL_RADIUS
from vista_mani.envs.geometry import GRID_RES, SceneGeometry, disc_mask, resample_polyline
from vista_mani.envs.oracle import FollowerGoal, ShortestPathFollower

ORACLE_GOAL_RADIUS = 0.5
CORRIDOR_WIDTH = 0.05
CORRIDOR_FALLOFF = 0.15
CORRIDOR_MIN_SPEED = 0.05


@dataclass
class R2RGoal:
    """One episode's goal on one scene geometry."""

    goal: np.ndarray  # (2,) goal point on the floor
    distance_field: (
        np.ndarray
    )  # geodesic distance (m) to the R2R_GOAL_RADIUS disc, inf if unreachable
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
        return float(d + R2R_GOAL_RADIUS)

    def _region(self, geom: SceneGeometry) -> np.ndarray:
        region = (self.distance_field + R2R_GOAL_RADIUS <= ORACLE_GOAL_RADIUS) & geom.navigable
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
    """The goal of R2R ``episode`` (its ``goal_position`` and ``reference_path``) on ``geom``."""
    gx, gy = (float(v) for v in episode["goal_position"][:2])
    disc = disc_mask(geom, gx, gy, R2R_GOAL_RADIUS)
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
