"""A ray-cast box world for the agent tests, and a loop that plays a policy in it with the env's
motion rules (no simulator).

Tests get this module through the ``box_world`` fixture (conftest.py); ``run_episode`` is also a
fixture of its own.
"""

from __future__ import annotations

import math

import numpy as np

from vista_mani.agents.api import TaskSpec
from vista_mani.agents.nav.mapping import Pose2D, apply_action
from vista_mani.envs.actions import HORIZON_LIMITS_DEG, LOOK_DOWN, LOOK_UP, MOVE_AHEAD, STOP

CAMERA_HEIGHT = 0.88


def camera_to_body(horizon_deg: float, height: float = CAMERA_HEIGHT) -> np.ndarray:
    """OpenCV camera (x right, y down, z forward) -> body (x fwd, y left, z up), as the env makes it."""
    h = math.radians(horizon_deg)
    m = np.eye(4)
    m[:3, 0] = (0.0, -1.0, 0.0)
    m[:3, 1] = -np.array([math.sin(h), 0.0, math.cos(h)])
    m[:3, 2] = (math.cos(h), 0.0, -math.sin(h))
    m[:3, 3] = (0.0, 0.0, height)
    return m


def intrinsics(w: int = 224, h: int = 224, vfov_deg: float = 90.0) -> np.ndarray:
    f = (h / 2) / math.tan(math.radians(vfov_deg) / 2)
    return np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])


class BoxWorld:
    """A ray-cast room: floor z=0, ceiling, four walls, axis-aligned boxes; one box may be the target.

    ``render`` gives the z-depth (mm-quantised like the env) and the target mask of a camera at body
    pose (x, y, yaw) with the given horizon. ``move_allowed`` mimics the env's collision test
    (clearance > radius along the move).
    """

    def __init__(
        self,
        room: tuple[float, float, float, float] = (-2.0, -2.0, 2.0, 2.0),
        boxes: tuple[tuple[float, float, float, float, float, float], ...] = (),
        target: int | None = None,
        ceiling: float = 2.7,
        size: int = 112,
    ) -> None:
        self.room = room
        self.boxes = np.asarray(boxes, dtype=float).reshape(-1, 6)
        self.target = target
        self.ceiling = ceiling
        self.size = size
        self.K = intrinsics(size, size)

    def observation(self, x: float, y: float, yaw: float, horizon: float = 0.0) -> dict:
        depth, mask = self.render(x, y, yaw, horizon)
        rgb = np.zeros((self.size, self.size, 3), dtype=np.uint8)
        # texture that moves with the viewpoint, so frames differ whenever the pose does
        rgb[..., 0] = (np.floor(depth * 40) % 255).astype(np.uint8)
        return {
            "rgb": rgb,
            "depth": depth,
            "intrinsics": self.K.astype(np.float32),
            "camera_pose": camera_to_body(horizon).astype(np.float32),
            "horizon": np.float32(horizon),
            "target_mask": mask,
        }

    def render(
        self, x: float, y: float, yaw: float, horizon: float
    ) -> tuple[np.ndarray, np.ndarray]:
        n = self.size
        v, u = np.mgrid[0:n, 0:n]
        K = self.K
        dc = np.stack(
            [(u + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], np.ones_like(u, float)],
            -1,
        )
        T = camera_to_body(horizon)
        db = dc @ T[:3, :3].T
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        d = np.stack(
            [c * db[..., 0] - s * db[..., 1], s * db[..., 0] + c * db[..., 1], db[..., 2]], -1
        )
        o = np.array([x, y, CAMERA_HEIGHT])
        x0, y0, x1, y1 = self.room
        lo = np.array([x0, y0, 0.0])
        hi = np.array([x1, y1, self.ceiling])
        with np.errstate(divide="ignore", invalid="ignore"):
            t_exit = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf)).min(-1)
            t = t_exit
            hit = np.full(t.shape, -1)
            for i, b in enumerate(self.boxes):
                blo, bhi = b[:3], b[3:]
                ta, tb = (blo - o) / d, (bhi - o) / d
                tmin = np.nanmax(np.minimum(ta, tb), axis=-1)
                tmax = np.nanmin(np.maximum(ta, tb), axis=-1)
                ok = (tmax >= tmin) & (tmin > 0) & (tmin < t)
                t = np.where(ok, tmin, t)
                hit = np.where(ok, i, hit)
        depth = np.round(t, 3).astype(np.float32)  # dc has z = 1: t is the z-depth
        mask = hit == self.target if self.target is not None else np.zeros(t.shape, bool)
        return depth, mask

    def clearance(self, x: float, y: float) -> float:
        x0, y0, x1, y1 = self.room
        c = min(x - x0, x1 - x, y - y0, y1 - y)
        for b in self.boxes:
            dx = max(b[0] - x, 0.0, x - b[3])
            dy = max(b[1] - y, 0.0, y - b[4])
            c = min(c, math.hypot(dx, dy))
        return c

    def move_allowed(self, x: float, y: float, nx: float, ny: float, radius: float = 0.18) -> bool:
        return all(
            self.clearance(x + t * (nx - x), y + t * (ny - y)) > radius
            for t in np.linspace(0, 1, 21)
        )


PRESET = {
    "name": "cow",
    "width": 112,
    "height": 112,
    "vfov_deg": 90.0,
    "max_steps": 250,
    "initial_horizon": 0.0,
    "step_size": 0.25,
    "rotate_deg": 30.0,
    "look_deg": 30.0,
    "camera_height": 0.88,
    "agent_radius": 0.18,
    "success_distance": 1.0,
}


def task(seed: int = 7, episode_id: str = "ep", max_steps: int = 250) -> TaskSpec:
    """An ObjectNav episode looking for a mug, with the CoW preset (``max_steps``: its budget)."""
    preset = {**PRESET, "max_steps": max_steps}
    return TaskSpec("objectnav", "Mug", None, preset, episode_id, seed=seed)


def gt_obs(world: BoxWorld, x: float, y: float, yaw: float, horizon: float) -> dict:
    """The observation, plus the target mask under the test-only key ``test_mask`` (what a
    non-privileged test localizer reads)."""
    obs = world.observation(x, y, yaw, horizon)
    obs["test_mask"] = obs["target_mask"]
    return obs


def run_episode(
    policy, world: BoxWorld, start=(0.0, 0.0, 0.0), max_steps: int = 150, seed: int = 7
) -> tuple[list[int], Pose2D, float]:
    """Play ``policy`` in ``world`` with the env's motion rules; returns (actions, final pose, horizon)."""
    policy.reset(task(seed, max_steps=max_steps))  # the policy knows the budget, as in the env
    pose, horizon = Pose2D(*start), 0.0
    lo, hi = HORIZON_LIMITS_DEG
    actions = []
    for _ in range(max_steps):
        a = int(policy.act(gt_obs(world, pose.x, pose.y, pose.yaw, horizon)))
        actions.append(a)
        if a == STOP:
            break
        if a in (LOOK_UP, LOOK_DOWN):
            horizon = min(hi, max(lo, horizon + (30.0 if a == LOOK_DOWN else -30.0)))
            continue
        new = apply_action(pose, a)
        if a != MOVE_AHEAD or world.move_allowed(pose.x, pose.y, new.x, new.y):
            pose = new
    return actions, pose, horizon


def target_distance(world: BoxWorld, pose: Pose2D) -> float:
    """Horizontal distance from ``pose`` to the target box."""
    b = world.boxes[world.target]
    dx = max(b[0] - pose.x, 0.0, pose.x - b[3])
    dy = max(b[1] - pose.y, 0.0, pose.y - b[4])
    return float(np.hypot(dx, dy))
