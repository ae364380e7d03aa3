"""Frontier detection, deterministic ordering and planning on hand-made maps (pure numpy)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vista_mani.agents.nav.frontier import (
    FrontierContext,
    FrontierExplorer,
    apply_scorer,
    cluster_frontiers,
    detect_frontiers,
    find_frontiers,
    find_revisits,
)
from vista_mani.agents.nav.mapping import MapConfig, OccupancyMap, Pose2D, apply_action
from vista_mani.agents.nav.planning import PlanGrid, PlannerConfig, choose_action, disc_mask
from vista_mani.envs.actions import MOVE_AHEAD


def hand_map(free_rects=(), wall_rects=(), size_m: float = 8.0) -> OccupancyMap:
    """A map whose free / occupied cells are the given rectangles (x0, y0, x1, y1) in metres."""
    m = OccupancyMap(MapConfig(size_m=size_m))
    xy = m.to_xy(np.stack(np.mgrid[0 : m.n, 0 : m.n], axis=-1))
    for x0, y0, x1, y1 in free_rects:
        m.free |= (xy[..., 0] >= x0) & (xy[..., 0] < x1) & (xy[..., 1] >= y0) & (xy[..., 1] < y1)
    for x0, y0, x1, y1 in wall_rects:
        inside = (xy[..., 0] >= x0) & (xy[..., 0] < x1) & (xy[..., 1] >= y0) & (xy[..., 1] < y1)
        m.occ_hits[inside] += 1
    rr, cc = np.nonzero(m.free | (m.occ_hits > 0))
    m.bbox = [int(rr.min()), int(cc.min()), int(rr.max()), int(cc.max())]
    return m


def ctx(pose: Pose2D) -> FrontierContext:
    return FrontierContext((pose.x, pose.y), pose.yaw, "mug", 0, 0.05)


def test_detect_frontiers_on_a_hand_made_grid():
    free = np.zeros((6, 8), bool)
    free[1:5, 1:5] = True
    unknown = np.zeros((6, 8), bool)
    unknown[:, 5:] = True
    unknown[0, 0] = True  # only diagonal to free cell (1, 1): not a frontier
    f = detect_frontiers(free, unknown)
    expected = np.zeros_like(free)
    expected[1:5, 4] = True
    np.testing.assert_array_equal(f, expected)
    trav = np.ones_like(free)
    trav[4, 4] = False
    assert not detect_frontiers(free, unknown, trav)[4, 4]


def test_cluster_frontiers_drops_small_ones_and_orders_by_first_cell():
    mask = np.zeros((10, 10), bool)
    mask[6:9, 2] = True  # 3 cells
    mask[1, 3:8] = True  # 5 cells
    mask[4, 9] = True  # 1 cell
    clusters = cluster_frontiers(mask, min_cells=2)
    assert [len(c) for c in clusters] == [5, 3]
    assert clusters[0][0].tolist() == [1, 3]


def two_door_map() -> OccupancyMap:
    """A 2 x 2 m room around the origin, walls with one opening east and one west (equally far)."""
    walls = [
        (-1.1, -1.1, 1.1, -1.0),
        (-1.1, 1.0, 1.1, 1.1),
        (-1.1, -1.1, -1.0, -0.4),
        (-1.1, 0.4, -1.0, 1.1),
        (1.0, -1.1, 1.1, -0.4),
        (1.0, 0.4, 1.1, 1.1),
    ]
    return hand_map(free_rects=[(-1.0, -1.0, 1.0, 1.0), (-1.1, -0.4, 1.1, 0.4)], wall_rects=walls)


def test_frontier_order_is_deterministic_and_independent_of_resets():
    m = two_door_map()
    pose = Pose2D(0.0, 0.0, 90.0)  # facing north: both doors at |bearing| 90 deg, equal distance
    grid = PlanGrid(m, PlannerConfig())
    fr = find_frontiers(grid, grid.field_from_xy((pose.x, pose.y)), pose)
    assert len(fr) == 2
    assert fr[0].distance == pytest.approx(fr[1].distance, abs=0.05)
    # tie on distance and |bearing|: the lower cell index (row-major) goes first, here the west door
    # (same rows, lower column)
    assert fr[0].goal_xy[0] < 0 < fr[1].goal_xy[0]

    explorer = FrontierExplorer()
    first = explorer.step(m, pose, ctx(pose))
    choices = []
    for _ in range(5):
        explorer.reset()
        s = explorer.step(m, pose, ctx(pose))
        choices.append((s.action, s.frontier.goal_xy))
        # a fresh explorer agrees too
        s2 = FrontierExplorer().step(m, pose, ctx(pose))
        assert (s2.action, s2.frontier.goal_xy) == choices[-1]
    assert len(set(choices)) == 1
    assert choices[0] == (first.action, first.frontier.goal_xy)


def test_frontiers_ordered_by_distance_then_bearing():
    m = two_door_map()
    pose = Pose2D(0.5, 0.0, 90.0)  # nearer the east door
    grid = PlanGrid(m, PlannerConfig())
    fr = find_frontiers(grid, grid.field_from_xy((pose.x, pose.y)), pose)
    assert fr[0].goal_xy[0] > 0 and fr[0].distance < fr[1].distance
    assert fr[0].bearing_deg == pytest.approx(-90.0, abs=10)


def test_scorer_reorders_and_must_score_every_frontier():
    m = two_door_map()
    pose = Pose2D(0.5, 0.0, 90.0)
    grid = PlanGrid(m, PlannerConfig())
    fr = find_frontiers(grid, grid.field_from_xy((pose.x, pose.y)), pose)
    seen = {}

    def prefer_west(frontiers, context):
        seen["goal"] = context.goal_text
        return [-f.centroid_xy[0] for f in frontiers]

    ranked = apply_scorer(fr, prefer_west, ctx(pose))
    assert ranked[0].goal_xy[0] < 0 and seen["goal"] == "mug"
    assert apply_scorer(fr, lambda f, c: [0.0] * len(f), ctx(pose)) == fr  # ties keep the order
    with pytest.raises(ValueError, match="scores"):
        apply_scorer(fr, lambda f, c: [1.0], ctx(pose))
    explorer = FrontierExplorer(scorer=prefer_west)
    assert explorer.step(m, pose, ctx(pose)).frontier.goal_xy[0] < 0
    # scored=False (a broken stall): the default order, the nearer east door
    assert (
        FrontierExplorer(scorer=prefer_west)
        .step(m, pose, ctx(pose), scored=False)
        .frontier.goal_xy[0]
        > 0
    )


def test_small_enclosed_unknown_pockets_are_not_frontiers():
    m = hand_map(
        free_rects=[(-1.0, -1.0, 1.0, 1.0)],
        wall_rects=[
            (-1.1, -1.1, 1.1, -1.0),
            (-1.1, 1.0, 1.1, 1.1),
            (-1.1, -1.1, -1.0, 1.1),
            (1.0, -1.1, 1.1, 1.1),
        ],
    )
    # a 20 x 20 cm hole of unknown in the middle of the room (under a stool, say)
    rc = m.to_cell(np.array([[0.3, 0.3], [0.5, 0.5]]))
    m.free[rc[0, 0] : rc[1, 0], rc[0, 1] : rc[1, 1]] = False
    grid = PlanGrid(m, PlannerConfig())
    pose = Pose2D(-0.5, -0.5, 0.0)
    assert find_frontiers(grid, grid.field_from_xy((pose.x, pose.y)), pose) == []
    grid = PlanGrid(m, PlannerConfig(min_pocket_m2=0.0))
    assert len(find_frontiers(grid, grid.field_from_xy((pose.x, pose.y)), pose)) == 1


def drive(
    grid: PlanGrid, fld: np.ndarray, pose: Pose2D, max_steps: int = 120
) -> tuple[Pose2D, int]:
    """Follow choose_action with the map as the world (moves it rejects do not happen)."""
    for t in range(max_steps):
        action, _ = choose_action(grid, fld, pose)
        if action is None:
            return pose, t
        new = apply_action(pose, action)
        if action == MOVE_AHEAD:
            assert grid.moves_ok(np.array([[pose.x, pose.y]]), np.array([[new.x, new.y]]))[0]
        pose = new
    return pose, max_steps


def room_with_wall(wall: tuple[float, float, float, float]) -> OccupancyMap:
    """A 4 x 4 m room around the origin with its outer walls and one more ``wall`` inside."""
    outer = [
        (-2.1, -2.1, 2.1, -2.0),
        (-2.1, 2.0, 2.1, 2.1),
        (-2.1, -2.1, -2.0, 2.1),
        (2.0, -2.1, 2.1, 2.1),
    ]
    return hand_map(free_rects=[(-2.0, -2.0, 2.0, 2.0)], wall_rects=[wall, *outer])


def test_planner_reaches_a_goal_around_a_wall():
    # room 4 x 4 m, a wall at x = 0 from the south side up to y = 1.0 (a 1 m gap in the north)
    wall = (-0.05, -2.0, 0.05, 1.0)
    m = room_with_wall(wall)
    grid = PlanGrid(m, PlannerConfig())
    goal = disc_mask(grid, (1.0, -1.0), 0.15) & grid.traversable
    fld = grid.travel_field(goal)
    start = Pose2D(-1.0, -1.0, 0.0)  # facing the wall
    assert math.isfinite(float(grid.lookup(fld, np.array([start.x, start.y]))[()]))
    end, steps = drive(grid, fld, start)
    assert float(grid.lookup(fld, np.array([end.x, end.y]))[()]) == 0.0
    assert steps < 80
    # a straight line would be 2 m; going round the wall is longer than that
    assert float(grid.lookup(fld, np.array([start.x, start.y]))[()]) > 3.0


def test_unreachable_goal_gives_no_action():
    wall = (-0.05, -2.0, 0.05, 2.0)  # the wall closes the room completely
    m = room_with_wall(wall)
    grid = PlanGrid(m, PlannerConfig())
    fld = grid.travel_field(disc_mask(grid, (1.0, -1.0), 0.15) & grid.traversable)
    assert choose_action(grid, fld, Pose2D(-1.0, -1.0, 0.0)) == (None, None)


def test_explorer_gives_up_on_an_unreachable_frontier_and_reports_none():
    m = two_door_map()
    ex = FrontierExplorer(PlannerConfig(goal_patience=3))
    pose = Pose2D(0.0, 0.0, 90.0)
    # the agent never moves (every action is ignored): it must cycle through and give up
    results = [ex.step(m, pose, ctx(pose)) for _ in range(12)]
    assert results[-1].action is None and len(ex.excluded) >= 2


def closed_room() -> OccupancyMap:
    """The 4 x 4 m room of :func:`room_with_wall`, fully seen (no frontier), with the agent's trail
    along its southern edge (y = -1.5)."""
    m = room_with_wall((-0.05, 1.9, 0.05, 2.0))
    for x in np.arange(-1.5, 1.51, 0.25):
        m.mark_visited((float(x), -1.5))
    return m


def test_a_fully_seen_map_gets_revisit_places_away_from_the_trail():
    m = closed_room()
    grid = PlanGrid(m, PlannerConfig())
    pose = Pose2D(-1.5, -1.5, 0.0)
    fld = grid.field_from_xy((pose.x, pose.y))
    assert find_frontiers(grid, fld, pose) == []
    assert find_frontiers(grid, fld, pose, relaxed=True) == []
    places = find_revisits(grid, fld, pose)
    assert places and all(p.kind == "revisit" for p in places)
    gaps = [p.goal_xy[1] + 1.5 for p in places]  # the trail is the line y = -1.5
    assert min(gaps) >= PlannerConfig().revisit_gap - 0.05
    xy = np.array([p.goal_xy for p in places])
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
    assert np.all(d[~np.eye(len(places), dtype=bool)] >= PlannerConfig().revisit_spacing - 1e-6)
    assert [p.distance for p in places] == sorted(p.distance for p in places)
    # an excluded (reached) place is not offered again
    again = find_revisits(grid, fld, pose, [places[0].goal_xy])
    assert again and min(math.dist(p.goal_xy, places[0].goal_xy) for p in again) > 0.4
    step = FrontierExplorer().step(m, pose, ctx(pose))
    assert step.action is not None and step.frontier.kind == "revisit"


def test_without_a_trail_there_is_nothing_to_revisit():
    m = room_with_wall((-0.05, 1.9, 0.05, 2.0))
    grid = PlanGrid(m, PlannerConfig())
    pose = Pose2D(0.0, 0.0, 0.0)
    assert find_revisits(grid, grid.field_from_xy((pose.x, pose.y)), pose) == []
    assert FrontierExplorer().step(m, pose, ctx(pose)).action is None


def test_a_start_in_a_narrow_gap_plans_with_the_tight_inflation():
    """A passage out of a dead end (between solid furniture) whose clearance on the 5 cm map is
    0.15 m: the inflated band (0.18 m) closes it, the tight inflation (0.12 m) does not; without
    the fallback (tight = normal inflation) the explorer has nothing to do and the agent turns."""
    walls = [(-2.0, 0.15, 2.0, 1.5), (-2.0, -1.5, 2.0, -0.15), (-3.5, -1.5, -2.0, 1.5)]
    m = hand_map(free_rects=[(-2.0, -0.15, 3.0, 0.15)], wall_rects=walls)
    grid = PlanGrid(m, PlannerConfig())
    across = grid.cells_of(np.array([[-1.0, y] for y in np.arange(-0.15, 0.151, 0.05)]))
    assert not grid.clear[across[:, 0], across[:, 1]].any()
    pose = Pose2D(-1.0, 0.0, 0.0)
    m.mark_visited((pose.x, pose.y))
    tight = PlannerConfig().tight_inflation
    step = FrontierExplorer().step(m, pose, ctx(pose))
    assert step.action is not None and step.frontier.kind == "frontier"
    assert (
        FrontierExplorer(PlannerConfig(tight_inflation=0.18)).step(m, pose, ctx(pose)).action
        is None
    )
    assert tight < PlannerConfig().inflation
