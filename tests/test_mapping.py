"""Mapping from depth and dead reckoning (pure numpy, synthetic frames; no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vista_mani.agents.nav.mapping import (
    LOOK_DOWN,
    MOVE_AHEAD,
    ROTATE_LEFT,
    ROTATE_RIGHT,
    MapConfig,
    OccupancyMap,
    Pose2D,
    PoseTracker,
    apply_action,
    backproject,
    body_to_map,
)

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

    def render(self, x: float, y: float, yaw: float, horizon: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        n = self.size
        v, u = np.mgrid[0:n, 0:n]
        K = self.K
        dc = np.stack([(u + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)  # fmt: skip
        T = camera_to_body(horizon)
        db = dc @ T[:3, :3].T
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        d = np.stack([c * db[..., 0] - s * db[..., 1], s * db[..., 0] + c * db[..., 1], db[..., 2]], -1)  # fmt: skip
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


# --------------------------------------------------------------------------- geometry


def test_point_on_axis_lands_in_the_right_cell():
    depth = np.zeros((8, 8), np.float32)
    depth[3, 5] = 2.0
    K = np.array([[4.0, 0, 5.5], [0, 4.0, 3.5], [0, 0, 1]])  # pixel (3, 5) centre = principal point
    pts, pix = backproject(depth, K, camera_to_body(0.0))
    assert pix.tolist() == [[3, 5]]
    np.testing.assert_allclose(pts[0], [2.0, 0.0, CAMERA_HEIGHT], atol=1e-9)
    world = body_to_map(pts, Pose2D(1.0, 0.5, 90.0))
    np.testing.assert_allclose(world[0], [1.0, 2.5, CAMERA_HEIGHT], atol=1e-9)

    m = OccupancyMap(MapConfig(cell_size=0.05, size_m=10.0, pixel_stride=1))
    m.integrate(depth, K, camera_to_body(0.0), Pose2D(1.0, 0.5, 90.0))
    occ = np.argwhere(m.occupied)
    assert occ.tolist() == [m.to_cell(np.array([1.0, 2.5])).tolist()]
    np.testing.assert_allclose(m.to_xy(occ[0]), [1.0, 2.5], atol=0.025 + 1e-9)


def test_tilted_camera_floor_point_is_floor():
    # looking 30 deg down, the principal ray meets the floor 0.88 / tan(30 deg) ahead
    depth = np.zeros((8, 8), np.float32)
    depth[3, 5] = CAMERA_HEIGHT / math.sin(math.radians(30))
    K = np.array([[4.0, 0, 5.5], [0, 4.0, 3.5], [0, 0, 1]])
    pts, _ = backproject(depth, K, camera_to_body(30.0))
    np.testing.assert_allclose(pts[0], [CAMERA_HEIGHT / math.tan(math.radians(30)), 0, 0], atol=1e-6)  # fmt: skip
    m = OccupancyMap(MapConfig(size_m=10.0, pixel_stride=1))
    m.integrate(depth, K, camera_to_body(30.0), Pose2D())
    assert not m.occupied.any()
    assert m.free[tuple(m.to_cell(pts[0, :2]))]


def test_world_map_matches_room_walls():
    w = BoxWorld(room=(-1.0, -3.0, 3.0, 1.5))
    m = OccupancyMap(MapConfig(size_m=12.0))
    for k in range(12):
        obs = w.observation(0.0, 0.0, 30.0 * k)
        m.integrate(obs["depth"], obs["intrinsics"], obs["camera_pose"], Pose2D(0, 0, 30.0 * k))
    xy = m.to_xy(np.argwhere(m.occupied))
    on_wall = (
        np.isclose(xy[:, 0], -1.0, atol=0.05)
        | np.isclose(xy[:, 0], 3.0, atol=0.05)
        | np.isclose(xy[:, 1], -3.0, atol=0.05)
        | np.isclose(xy[:, 1], 1.5, atol=0.05)
    )
    assert len(xy) > 200 and on_wall.all()


# --------------------------------------------------------------------------- pose


def test_rotations_and_moves_update_the_pose_exactly():
    p = Pose2D()
    for a in [ROTATE_LEFT] * 3 + [MOVE_AHEAD] * 4:
        p = apply_action(p, a)
    assert (p.x, p.y, p.yaw) == pytest.approx((0.0, 1.0, 90.0), abs=1e-9)
    for a in [ROTATE_RIGHT] * 4 + [MOVE_AHEAD] * 2:
        p = apply_action(p, a)
    assert p.yaw == pytest.approx(330.0)
    assert (p.x, p.y) == pytest.approx((0.5 * math.cos(math.radians(-30)), 1.0 - 0.25), abs=1e-9)
    assert apply_action(p, LOOK_DOWN) == p


def test_tracker_follows_a_trajectory_in_the_box_world():
    w = BoxWorld()
    truth = Pose2D(0.0, 0.0, 0.0)
    tr = PoseTracker()
    tr.update(None, w.observation(truth.x, truth.y, truth.yaw))
    for a in [
        MOVE_AHEAD,
        ROTATE_LEFT,
        MOVE_AHEAD,
        MOVE_AHEAD,
        ROTATE_RIGHT,
        ROTATE_RIGHT,
        MOVE_AHEAD,
    ]:
        new = apply_action(truth, a)
        if a != MOVE_AHEAD or w.move_allowed(truth.x, truth.y, new.x, new.y):
            truth = new
        est = tr.update(a, w.observation(truth.x, truth.y, truth.yaw))
        assert (est.x, est.y, est.yaw) == pytest.approx((truth.x, truth.y, truth.yaw), abs=1e-9)


def test_blocked_move_leaves_the_pose_unchanged():
    w = BoxWorld(room=(-0.5, -2.0, 0.3, 2.0))  # wall 0.3 m ahead: MoveAhead is blocked
    assert not w.move_allowed(0, 0, 0.25, 0)
    tr = PoseTracker()
    obs = w.observation(0.0, 0.0, 0.0)
    tr.update(None, obs)
    pose = tr.update(MOVE_AHEAD, w.observation(0.0, 0.0, 0.0))
    assert tr.last_move_blocked
    assert pose == Pose2D()
    # a real move changes the frame and is integrated
    for yaw in (30.0, 60.0, 90.0):
        pose = tr.update(ROTATE_LEFT, w.observation(0.0, 0.0, yaw))
        assert not tr.last_move_blocked
    pose = tr.update(MOVE_AHEAD, w.observation(0.0, 0.25, 90.0))
    assert not tr.last_move_blocked
    assert (pose.x, pose.y, pose.yaw) == pytest.approx((0.0, 0.25, 90.0), abs=1e-9)


def test_mark_blocked_ahead_blocks_cells_in_front():
    m = OccupancyMap(MapConfig(size_m=6.0))
    m.mark_blocked_ahead(Pose2D(0.0, 0.0, 90.0), distance=0.3)
    xy = m.to_xy(np.argwhere(m.blocked))
    assert len(xy) and np.allclose(xy[:, 1], 0.3, atol=0.05) and np.all(np.abs(xy[:, 0]) <= 0.15)
    assert m.occupied[tuple(m.to_cell(np.array([0.0, 0.3])))]


# --------------------------------------------------------------------------- free space


def test_free_space_is_carved_between_camera_and_obstacle():
    # a pillar 2 m ahead, the room wall 3.5 m ahead
    w = BoxWorld(room=(-3.0, -3.0, 3.5, 3.0), boxes=((1.9, -0.15, 0.0, 2.1, 0.15, 1.5),))
    m = OccupancyMap(MapConfig(size_m=12.0, pixel_stride=1))
    obs = w.observation(0.0, 0.0, 0.0)
    m.integrate(obs["depth"], obs["intrinsics"], obs["camera_pose"], Pose2D())
    cell = lambda x, y: tuple(m.to_cell(np.array([x, y])))  # noqa: E731
    # floor closer than 0.88 m is outside a level 90-degree view; carving frees it anyway
    for x in (0.1, 0.4, 0.8, 1.5, 1.8):
        assert m.free[cell(x, 0.0)] and not m.occupied[cell(x, 0.0)], x
    assert m.occupied[cell(1.9, 0.0)]
    # behind the pillar (hidden floor) stays unknown; beside it the floor is free up to the wall
    assert m.unknown[cell(2.5, 0.0)]
    assert m.free[cell(2.5, 1.0)]
    assert any(m.occupied[cell(3.5, y)] for y in (0.95, 1.0, 1.05))
    assert m.unknown[cell(4.0, 1.0)]
    # behind the camera nothing is known
    assert m.unknown[cell(-1.0, 0.0)]


def test_relevance_is_max_per_cell_and_returns_points():
    w = BoxWorld(boxes=((1.0, -0.1, 0.0, 1.2, 0.1, 0.5),), target=0)
    obs = w.observation(0.0, 0.0, 0.0)
    rel = obs["target_mask"].astype(np.float32) * 0.7
    m = OccupancyMap(MapConfig(size_m=8.0))
    pts = m.integrate_relevance(rel, obs["depth"], obs["intrinsics"], obs["camera_pose"], Pose2D(), 0.5)  # fmt: skip
    assert len(pts) == int(obs["target_mask"].sum()) > 0
    # the box's near face and top
    assert np.all((pts[:, 0] > 0.99) & (pts[:, 0] < 1.21) & (pts[:, 2] < 0.51))
    assert np.isclose(m.confidence.max(), 0.7)
    rel2 = rel * (0.9 / 0.7)
    m.integrate_relevance(rel2, obs["depth"], obs["intrinsics"], obs["camera_pose"], Pose2D(), 0.5)
    m.integrate_relevance(rel, obs["depth"], obs["intrinsics"], obs["camera_pose"], Pose2D(), 0.5)
    assert np.isclose(m.confidence.max(), 0.9)
    h = m.target_height()[m.confidence > 0]
    assert np.all((h >= 0) & (h <= 0.51))
    # below threshold: nothing stored
    m2 = OccupancyMap(MapConfig(size_m=8.0))
    assert len(m2.integrate_relevance(rel * 0.5, obs["depth"], obs["intrinsics"], obs["camera_pose"], Pose2D(), 0.5)) == 0  # fmt: skip
    assert m2.confidence.max() == 0
