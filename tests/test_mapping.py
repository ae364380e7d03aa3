"""Mapping from depth and dead reckoning (pure numpy, synthetic frames from the box world; no
simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vista_mani.agents.nav.mapping import (
    MapConfig,
    OccupancyMap,
    Pose2D,
    PoseTracker,
    apply_action,
    backproject,
    body_to_map,
)
from vista_mani.envs.actions import LOOK_DOWN, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT

# --------------------------------------------------------------------------- geometry


def test_point_on_axis_lands_in_the_right_cell(box_world):
    depth = np.zeros((8, 8), np.float32)
    depth[3, 5] = 2.0
    K = np.array([[4.0, 0, 5.5], [0, 4.0, 3.5], [0, 0, 1]])  # pixel (3, 5) centre = principal point
    pts, pix = backproject(depth, K, box_world.camera_to_body(0.0))
    assert pix.tolist() == [[3, 5]]
    np.testing.assert_allclose(pts[0], [2.0, 0.0, box_world.CAMERA_HEIGHT], atol=1e-9)
    world = body_to_map(pts, Pose2D(1.0, 0.5, 90.0))
    np.testing.assert_allclose(world[0], [1.0, 2.5, box_world.CAMERA_HEIGHT], atol=1e-9)

    m = OccupancyMap(MapConfig(cell_size=0.05, size_m=10.0, pixel_stride=1))
    m.integrate(depth, K, box_world.camera_to_body(0.0), Pose2D(1.0, 0.5, 90.0))
    occ = np.argwhere(m.occupied)
    assert occ.tolist() == [m.to_cell(np.array([1.0, 2.5])).tolist()]
    np.testing.assert_allclose(m.to_xy(occ[0]), [1.0, 2.5], atol=0.025 + 1e-9)


def test_tilted_camera_floor_point_is_floor(box_world):
    # looking 30 deg down, the principal ray meets the floor 0.88 / tan(30 deg) ahead
    depth = np.zeros((8, 8), np.float32)
    depth[3, 5] = box_world.CAMERA_HEIGHT / math.sin(math.radians(30))
    K = np.array([[4.0, 0, 5.5], [0, 4.0, 3.5], [0, 0, 1]])
    pts, _ = backproject(depth, K, box_world.camera_to_body(30.0))
    np.testing.assert_allclose(
        pts[0], [box_world.CAMERA_HEIGHT / math.tan(math.radians(30)), 0, 0], atol=1e-6
    )
    m = OccupancyMap(MapConfig(size_m=10.0, pixel_stride=1))
    m.integrate(depth, K, box_world.camera_to_body(30.0), Pose2D())
    assert not m.occupied.any()
    assert m.free[tuple(m.to_cell(pts[0, :2]))]


def test_world_map_matches_room_walls(box_world):
    w = box_world.BoxWorld(room=(-1.0, -3.0, 3.0, 1.5))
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


def test_tracker_follows_a_trajectory_in_the_box_world(box_world):
    w = box_world.BoxWorld()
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


def test_blocked_move_leaves_the_pose_unchanged(box_world):
    w = box_world.BoxWorld(room=(-0.5, -2.0, 0.3, 2.0))  # wall 0.3 m ahead: MoveAhead is blocked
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


def test_free_space_is_carved_between_camera_and_obstacle(box_world):
    # a pillar 2 m ahead, the room wall 3.5 m ahead
    w = box_world.BoxWorld(room=(-3.0, -3.0, 3.5, 3.0), boxes=((1.9, -0.15, 0.0, 2.1, 0.15, 1.5),))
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
