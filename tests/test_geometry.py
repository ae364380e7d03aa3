"""Geometry on a hand-made scene with known answers (no renderer)."""

import math

import numpy as np
import pytest
from handmade import handmade_scene

from vista_mani.envs.actions import STOP, AgentPose, next_pose
from vista_mani.envs.geometry import (
    SceneGeometry,
    geometric_target_pixels,
    goal_field,
    min_target_pixels,
    points_in_view,
)
from vista_mani.envs.oracle import ORACLE_MARGIN, FollowerGoal, ShortestPathFollower


@pytest.fixture(scope="module")
def geom():
    return SceneGeometry(handmade_scene())


def test_occupancy_walls_and_free_space(geom):
    assert geom.occupied[geom.cell_of(2.5, 1.0)]  # the dividing wall
    assert geom.occupied[geom.cell_of(4.0, 3.0)]  # under the table top
    assert not geom.occupied[geom.cell_of(3.5, 1.0)]
    assert geom.is_navigable(3.5, 1.0)
    # within the agent radius (0.18) of the wall face at x = 2.45: free but not navigable
    assert not geom.occupied[geom.cell_of(2.35, 1.0)] and not geom.is_navigable(2.35, 1.0)
    assert geom.is_navigable(2.2, 1.0)
    assert not geom.is_navigable(-1.0, -1.0)  # outside the apartment


def test_blocked_and_free_moves(geom):
    assert geom.move_allowed(3.5, 1.0, 3.75, 1.0)
    assert not geom.move_allowed(2.2, 1.0, 2.8, 1.0)  # through the wall, even in one long step
    assert not geom.move_allowed(2.2, 1.0, 2.45, 1.0)


def test_geodesic_goes_around_the_wall(geom):
    goal = np.zeros(geom.frame.shape, dtype=bool)
    goal[geom.cell_of(3.5, 1.0)] = True
    field = geom.distance_field(goal)
    d = geom.lookup(field, 1.5, 1.0)
    # around the wall end at y = 2.4 + radius: well above the straight-line 2.0 m
    detour = math.hypot(1.0, 1.6 - 1.0 + 1.0) + math.hypot(1.0, 1.6)
    assert d > 3.0 and d == pytest.approx(detour, rel=0.15)
    path = geom.shortest_path(field, 1.5, 1.0)
    assert np.all([geom.is_navigable(*p) for p in path[1:-1]])
    assert path[:, 1].max() > 2.4  # passes over the wall end


def test_unreachable_is_inf(geom):
    goal = np.zeros(geom.frame.shape, dtype=bool)
    goal[geom.cell_of(3.5, 1.0)] = True
    field = geom.distance_field(goal)
    assert math.isinf(geom.lookup(field, -1.0, -1.0))


def test_horizontal_distance_to_surface(geom):
    mug = handmade_scene().instance_index("Mug_00")
    # the mug is a cylinder of radius 0.045 at (4.0, 3.0): distance from (3.0, 3.0) is 1.0 - 0.045
    assert geom.horizontal_distance(mug, 3.0, 3.0) == pytest.approx(0.955, abs=0.01)


def test_line_of_sight_blocked_by_panel(geom):
    hidden = handmade_scene().instance_index("Mug_01")
    eye_behind = np.array([1.6, 0.9, 0.88])  # the panel at x 1.0-1.1 is between eye and mug
    eye_front = np.array([0.6, 1.8, 0.88])
    assert not geom.line_of_sight(hidden, eye_behind)
    assert geom.line_of_sight(hidden, eye_front)


def test_goal_region_respects_distance_and_visibility(geom):
    hidden = handmade_scene().instance_index("Mug_01")
    region = geom.goal_region(hidden, 1.0)
    assert region.any()
    rows, cols = np.nonzero(region)
    xy = geom.frame.to_world(np.stack([rows, cols], 1))
    assert all(geom.horizontal_distance(hidden, *p) < 1.0 for p in xy[::7])
    assert not region[geom.cell_of(1.5, 0.9)]  # 0.9 m away but behind the panel


def test_points_in_view_frustum():
    eye = np.array([0.0, 0.0, 0.88])
    pts = np.array([[2.0, 0.0, 0.88], [-2.0, 0.0, 0.88], [2.0, 3.0, 0.88], [0.3, 0.0, 0.0]])
    inview = points_in_view(pts, eye, 0.0, 0.0, 224, 224, 90.0)
    assert inview.tolist() == [True, False, False, False]
    assert points_in_view(pts[3:], eye, 0.0, 60.0, 224, 224, 90.0).tolist() == [
        True
    ]  # looking down


def test_follower_reaches_and_sees_target(geom):
    scene = handmade_scene()
    ti = scene.instance_index("Mug_00")
    fol = ShortestPathFollower(geom, step_size=0.25, rotate_deg=30, look_deg=30)
    samples = geom.target_samples(ti)
    goal = FollowerGoal(
        goal_field(geom, ti, 1.0, ORACLE_MARGIN), ti, 0.5 * (samples.min(0) + samples.max(0))
    )
    pose = AgentPose(1.5, 1.0, 180.0, 0.0)
    for _ in range(100):
        hd = geom.horizontal_distance(ti, pose.x, pose.y)
        vis = hd < 1.0 and geometric_target_pixels(
            geom, ti, pose.x, pose.y, pose.yaw, pose.horizon, 224, 224, 90.0, scale=1.0
        ) >= min_target_pixels(224, 224)
        a = fol.act(goal, pose, vis)
        if a == STOP:
            break
        new = next_pose(pose, a, step_size=0.25, rotate_deg=30, look_deg=30)
        if a == 0:
            assert geom.move_allowed(pose.x, pose.y, new.x, new.y)
        pose = new
    assert a == STOP and vis
