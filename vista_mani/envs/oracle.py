"""Privileged shortest-path follower for the discrete action set.

Used (a) to give privileged policies the ``oracle_action`` observation and (b) in the data set generator
to prove every episode can be won with the real motion model. It needs the true pose and the geometry, so
it lives with the environment; policies only ever see the action it proposes.

Moving: among the headings reachable by k turns (k = -6..6), choose the one whose MoveAhead (followed by
one more best move: a two-step lookahead, so doorways at 30-degree headings do not trap it) lowers the
geodesic distance to the success region most; turn towards it or move. At the goal: turn to face the
target, tilt the camera towards it, and Stop once the target is visible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .actions import (
    HORIZON_LIMITS_DEG,
    LOOK_DOWN,
    LOOK_UP,
    MOVE_AHEAD,
    ROTATE_LEFT,
    ROTATE_RIGHT,
    STOP,
    AgentPose,
)
from .geometry import SceneGeometry

ORACLE_MARGIN = 0.15
"""The follower aims for a region this much stricter than the success distance."""


@dataclass
class FollowerGoal:
    """What the follower needs to know about one episode's goal."""

    field: np.ndarray  # geodesic distance to the follower's (slightly stricter) success region
    target_index: int
    target_center: np.ndarray  # (3,)


class ShortestPathFollower:
    def __init__(self, geom: SceneGeometry, *, step_size: float, rotate_deg: float, look_deg: float):
        self.geom = geom
        self.step = step_size
        self.rot = rotate_deg
        self.look = look_deg

    def _after_move(self, x: float, y: float, yaw_deg: float) -> tuple[float, float] | None:
        yaw = math.radians(yaw_deg)
        nx, ny = round(x + self.step * math.cos(yaw), 6), round(y + self.step * math.sin(yaw), 6)
        if not self.geom.move_allowed(x, y, nx, ny):
            return None
        return nx, ny

    def _ends(self, xy: np.ndarray, yaws_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Endpoints of MoveAhead from each xy (N, 2) at each yaw (K,) -> (N, K, 2) and validity."""
        yaw = np.radians(yaws_deg)
        d = self.step * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        ends = np.round(xy[:, None, :] + d[None, :, :], 6)
        starts = np.broadcast_to(xy[:, None, :], ends.shape)
        ok = self.geom.moves_allowed(starts.reshape(-1, 2), ends.reshape(-1, 2)).reshape(ends.shape[:2])
        return ends, ok

    def in_goal(self, goal: FollowerGoal, pose: AgentPose) -> bool:
        return self.geom.lookup(goal.field, pose.x, pose.y) == 0.0

    def act(self, goal: FollowerGoal, pose: AgentPose, target_visible: bool) -> int:
        """Next action. ``target_visible`` = the success test's visibility and distance parts hold now."""
        if target_visible or self.in_goal(goal, pose):
            return self._face_and_stop(goal, pose, target_visible)
        n = int(round(360.0 / self.rot))
        ks = np.arange(-(n // 2), n // 2 + 1)
        yaws = pose.yaw + ks * self.rot
        e1, ok1 = self._ends(np.array([[pose.x, pose.y]]), yaws)
        e1, ok1 = e1[0], ok1[0]
        c1 = np.where(ok1, self.geom.lookup_many(goal.field, e1), np.inf)
        # two-step lookahead: after each first move, the best second move (small penalty per turn)
        e2, ok2 = self._ends(e1, ks * self.rot + pose.yaw)
        c2 = np.where(ok2, self.geom.lookup_many(goal.field, e2.reshape(-1, 2)).reshape(ok2.shape), np.inf)
        c2 = c2 + 1e-3 * np.abs(ks - ks[:, None])
        cost = np.where(ok1, np.minimum(c1, c2.min(axis=1)), np.inf)
        cost = np.where(c1 == 0.0, 0.0, cost)
        order = sorted(range(len(ks)), key=lambda i: (abs(int(ks[i])), -int(ks[i])))
        best_i, best_cost = None, math.inf
        for i in order:
            if cost[i] < best_cost - 1e-9:
                best_i, best_cost = i, float(cost[i])
        if best_i is None:
            return ROTATE_LEFT
        k = int(ks[best_i])
        if k == 0:
            return MOVE_AHEAD
        return ROTATE_LEFT if k > 0 else ROTATE_RIGHT

    def desired_view(self, goal: FollowerGoal, pose: AgentPose) -> tuple[float, float]:
        """(yaw, horizon) in degrees, on the action lattice, that point the camera at the target."""
        dx = goal.target_center[0] - pose.x
        dy = goal.target_center[1] - pose.y
        yaw = math.degrees(math.atan2(dy, dx))
        yaw = (round(yaw / self.rot) * self.rot) % 360.0
        dist = max(1e-6, math.hypot(dx, dy))
        down = math.degrees(math.atan2(self.geom.camera_height - goal.target_center[2], dist))
        lo, hi = HORIZON_LIMITS_DEG
        horizon = min(hi, max(lo, round(down / self.look) * self.look))
        return yaw, horizon

    def _face_and_stop(self, goal: FollowerGoal, pose: AgentPose, target_visible: bool) -> int:
        if target_visible:
            return STOP
        yaw, horizon = self.desired_view(goal, pose)
        dyaw = (yaw - pose.yaw + 180.0) % 360.0 - 180.0
        if abs(dyaw) > self.rot / 2:
            return ROTATE_LEFT if dyaw > 0 else ROTATE_RIGHT
        if abs(horizon - pose.horizon) > 1e-6:
            return LOOK_DOWN if horizon > pose.horizon else LOOK_UP
        # facing the target but it is not visible from here: step forward if that stays in the region
        nxt = self._after_move(pose.x, pose.y, pose.yaw)
        if nxt is not None and self.geom.lookup(goal.field, *nxt) == 0.0:
            return MOVE_AHEAD
        return STOP
