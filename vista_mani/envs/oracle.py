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

import heapq
import math
from dataclasses import dataclass

import numpy as np

from vista_mani.envs.actions import (
    HORIZON_LIMITS_DEG,
    LOOK_DOWN,
    LOOK_UP,
    MOVE_AHEAD,
    ROTATE_LEFT,
    ROTATE_RIGHT,
    STOP,
    AgentPose,
    next_pose,
)
from vista_mani.envs.geometry import SceneGeometry

ORACLE_MARGIN = 0.15
"""The follower aims for a region this much stricter than the success distance."""
EXCLUSION_RADIUS = 0.35
"""Around a viewpoint that failed to show the target, this much of the region is dropped."""
MAX_EXCLUSIONS = 8


@dataclass
class FollowerGoal:
    """What the follower needs to know about one episode's goal."""

    field: np.ndarray  # geodesic distance to the follower's (slightly stricter) success region
    target_index: int
    target_center: np.ndarray  # (3,)
    success_field: np.ndarray | None = (
        None  # distance to the success region itself (for re-planning)
    )


def view_towards(
    center: np.ndarray, x: float, y: float, camera_height: float, rotate_deg: float, look_deg: float
) -> tuple[float, float]:
    """(yaw, horizon) in degrees, on the action lattice, that point a camera at (x, y) at ``center``."""
    dx, dy = center[0] - x, center[1] - y
    yaw = (round(math.degrees(math.atan2(dy, dx)) / rotate_deg) * rotate_deg) % 360.0
    down = math.degrees(math.atan2(camera_height - center[2], max(1e-6, math.hypot(dx, dy))))
    lo, hi = HORIZON_LIMITS_DEG
    return yaw, min(hi, max(lo, round(down / look_deg) * look_deg))


def follower_goal(
    geom: SceneGeometry, target_index: int, success_distance: float, x: float, y: float
) -> FollowerGoal:
    """The follower's goal for a start at (x, y): the region ``ORACLE_MARGIN`` inside the success distance
    when the start can reach it, else the success region itself (small targets on high shelves)."""
    from vista_mani.envs.geometry import goal_field

    field = goal_field(geom, target_index, success_distance, ORACLE_MARGIN)
    if not math.isfinite(geom.lookup(field, x, y)):
        field = goal_field(geom, target_index, success_distance)
    samples = geom.target_samples(target_index)
    center = 0.5 * (samples.min(axis=0) + samples.max(axis=0))
    return FollowerGoal(
        field, target_index, center, goal_field(geom, target_index, success_distance)
    )


class ShortestPathFollower:
    def __init__(
        self, geom: SceneGeometry, *, step_size: float, rotate_deg: float, look_deg: float
    ):
        self.geom = geom
        self.step = step_size
        self.rot = rotate_deg
        self.look = look_deg
        self._plan: tuple | None = None
        self.gave_up = False
        """True once an exact search found no action sequence to the goal (reset per episode)."""
        self._excluded: list[tuple[float, float]] = []
        self._override: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        """Forget the plan, the give-up flag and excluded viewpoints; call at every episode start."""
        self._plan = None
        self.gave_up = False
        self._excluded = []
        self._override = None

    def _field(self, goal: FollowerGoal) -> np.ndarray:
        if self._override is not None and self._override[0] is goal.field:
            return self._override[1]
        return goal.field

    def _exclude_here(self, goal: FollowerGoal, pose: AgentPose) -> bool:
        """This spot is in the goal region but the target is not visible from it (e.g. mostly hidden
        behind another object): drop a disc around it from the region and re-plan. False when no
        region is left to try."""
        self._excluded.append((pose.x, pose.y))
        if len(self._excluded) > MAX_EXCLUSIONS:
            return False
        base = goal.field if goal.success_field is None else goal.success_field
        centers = self.geom.frame.to_world(np.stack(np.nonzero(base == 0.0), axis=1))
        region = np.zeros(goal.field.shape, dtype=bool)
        keep = np.ones(len(centers), dtype=bool)
        for ex, ey in self._excluded:
            keep &= np.hypot(centers[:, 0] - ex, centers[:, 1] - ey) > EXCLUSION_RADIUS
        rc = self.geom.frame.to_cell(centers[keep])
        region[rc[:, 0], rc[:, 1]] = True
        field = self.geom.distance_field(region)
        if not np.isfinite(self.geom.lookup(field, pose.x, pose.y)):
            return False
        self._override = (goal.field, field)
        self._plan = None
        return True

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
        ok = self.geom.moves_allowed(starts.reshape(-1, 2), ends.reshape(-1, 2)).reshape(
            ends.shape[:2]
        )
        return ends, ok

    def _planned_action(self, goal: FollowerGoal, pose: AgentPose) -> int | None:
        if self._plan is None:
            return None
        key, expected, actions = self._plan
        if key != id(self._field(goal)) or not actions or not _same_pose(pose, expected):
            self._plan = None
            return None
        a = actions.pop(0)
        self._plan = (
            key,
            next_pose(pose, a, step_size=self.step, rotate_deg=self.rot, look_deg=self.look),
            actions,
        )
        return a

    def _astar(
        self, goal: FollowerGoal, pose: AgentPose, max_expansions: int = 20000
    ) -> list[int] | None:
        """Exact search over (x, y, heading) states of the real motion model to the goal region.

        Cost: 0.25 per MoveAhead, 0.02 per turn; heuristic: the geodesic field (metres)."""
        n = int(round(360.0 / self.rot))
        turn_cost = 0.02
        start = (round(pose.x, 4), round(pose.y, 4), int(round(pose.yaw / self.rot)) % n)
        field = self._field(goal)
        heap = [(self.geom.lookup(field, start[0], start[1]), 0.0, 0, start)]
        parent: dict = {start: None}
        best_g = {start: 0.0}
        counter = 0
        expansions = 0
        while heap and expansions < max_expansions:
            _, g, _, st = heapq.heappop(heap)
            if g > best_g.get(st, math.inf) + 1e-12:
                continue
            x, y, k = st
            if self.geom.lookup(field, x, y) == 0.0:
                actions = []
                while parent[st] is not None:
                    st, a = parent[st]
                    actions.append(a)
                return actions[::-1]
            expansions += 1
            succ = [
                ((x, y, (k + 1) % n), ROTATE_LEFT, turn_cost),
                ((x, y, (k - 1) % n), ROTATE_RIGHT, turn_cost),
            ]
            yaw = math.radians(k * self.rot)
            nx, ny = (
                round(x + self.step * math.cos(yaw), 6),
                round(y + self.step * math.sin(yaw), 6),
            )
            if self.geom.move_allowed(x, y, nx, ny):
                succ.append(((round(nx, 4), round(ny, 4), k), MOVE_AHEAD, self.step))
            for ns, a, c in succ:
                ng = g + c
                if ng < best_g.get(ns, math.inf) - 1e-12:
                    best_g[ns] = ng
                    parent[ns] = (st, a)
                    counter += 1
                    h = self.geom.lookup(field, ns[0], ns[1])
                    if math.isfinite(h):
                        heapq.heappush(heap, (ng + h, ng, counter, ns))
        return None

    def in_goal(self, goal: FollowerGoal, pose: AgentPose) -> bool:
        return self.geom.lookup(self._field(goal), pose.x, pose.y) == 0.0

    def act(self, goal: FollowerGoal, pose: AgentPose, target_visible: bool) -> int:
        """Next action. ``target_visible`` = the success test's visibility and distance parts hold now."""
        if target_visible or self.in_goal(goal, pose):
            self._plan = None
            return self._face_and_stop(goal, pose, target_visible)
        planned = self._planned_action(goal, pose)
        if planned is not None:
            return planned
        n = int(round(360.0 / self.rot))
        ks = np.arange(-(n // 2), n // 2 + 1)
        yaws = pose.yaw + ks * self.rot
        e1, ok1 = self._ends(np.array([[pose.x, pose.y]]), yaws)
        e1, ok1 = e1[0], ok1[0]
        c1 = np.where(ok1, self.geom.lookup_many(self._field(goal), e1), np.inf)
        # two-step lookahead: after each first move, the best second move (small penalty per turn)
        e2, ok2 = self._ends(e1, ks * self.rot + pose.yaw)
        c2 = np.where(
            ok2,
            self.geom.lookup_many(self._field(goal), e2.reshape(-1, 2)).reshape(ok2.shape),
            np.inf,
        )
        c2 = c2 + 1e-3 * np.abs(ks - ks[:, None])
        cost = np.where(ok1, np.minimum(c1, c2.min(axis=1)), np.inf)
        cost = np.where(c1 == 0.0, 0.0, cost)
        order = sorted(range(len(ks)), key=lambda i: (abs(int(ks[i])), -int(ks[i])))
        best_i, best_cost = None, math.inf
        for i in order:
            if cost[i] < best_cost - 1e-9:
                best_i, best_cost = i, float(cost[i])
        cur = self.geom.lookup(self._field(goal), pose.x, pose.y)
        if (best_i is None or best_cost >= cur - 1e-6) and not self.gave_up:
            # greedy is stuck in a local minimum of the heading-constrained motion: plan exactly
            plan = self._astar(goal, pose)
            self.gave_up = not plan
            if plan:
                self._plan = (id(self._field(goal)), pose, plan)
                return self._planned_action(goal, pose)
        if best_i is None:  # no move is possible from here at all
            return ROTATE_LEFT
        k = int(ks[best_i])
        if k == 0:
            return MOVE_AHEAD
        return ROTATE_LEFT if k > 0 else ROTATE_RIGHT

    def desired_view(self, goal: FollowerGoal, pose: AgentPose) -> tuple[float, float]:
        """(yaw, horizon) in degrees, on the action lattice, that point the camera at the target."""
        return view_towards(
            goal.target_center, pose.x, pose.y, self.geom.camera_height, self.rot, self.look
        )

    def _face_and_stop(self, goal: FollowerGoal, pose: AgentPose, target_visible: bool) -> int:
        if target_visible:
            return STOP
        yaw, horizon = self.desired_view(goal, pose)
        dyaw = (yaw - pose.yaw + 180.0) % 360.0 - 180.0
        if abs(dyaw) > self.rot / 2:
            return ROTATE_LEFT if dyaw > 0 else ROTATE_RIGHT
        if abs(horizon - pose.horizon) > 1e-6:
            return LOOK_DOWN if horizon > pose.horizon else LOOK_UP
        # facing the target but it is not visible from here: look for another viewpoint in the region
        if self._exclude_here(goal, pose):
            return self.act(goal, pose, target_visible)
        return STOP


def _same_pose(a: AgentPose, b: AgentPose) -> bool:
    return (
        abs(a.x - b.x) < 1e-3
        and abs(a.y - b.y) < 1e-3
        and abs(((a.yaw - b.yaw + 180.0) % 360.0) - 180.0) < 1e-3
        and abs(a.horizon - b.horizon) < 1e-3
    )
