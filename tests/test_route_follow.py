"""Route progress and route following (R2R) on synthetic maps and poses: turns, doorway crossings,
pass-landmark recovery, the waypoint choice, stop-landmark gating, and CoW's non-R2R behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vista_mani.agents.api import TaskSpec
from vista_mani.agents.nav import cow as cow_module
from vista_mani.agents.nav import route_follow
from vista_mani.agents.nav.cow import CowPolicy
from vista_mani.agents.nav.frontier import FrontierContext, FrontierExplorer
from vista_mani.agents.nav.mapping import MapConfig, OccupancyMap, Pose2D, apply_action
from vista_mani.agents.nav.planning import PlanGrid, PlannerConfig
from vista_mani.agents.nav.route_follow import FollowConfig, RouteFollower, find_doorways
from vista_mani.agents.nav.route_progress import ProgressConfig, RouteProgress, gap_test
from vista_mani.agents.nav.sub_instructions import SubInstruction as S
from vista_mani.envs.actions import MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, STOP
from vista_mani.envs.presets import PRESETS

STOP_STEP = S("stop", landmark="desk")


def blank_map() -> OccupancyMap:
    return OccupancyMap(MapConfig())


def fill(occ: OccupancyMap, x0: float, y0: float, x1: float, y1: float, what: str) -> None:
    """Mark the cells of a rectangle (map metres) occupied or free."""
    r0, c0 = occ.to_cell(np.array([x0, y0]))
    r1, c1 = occ.to_cell(np.array([x1, y1]))
    sl = (slice(r0, r1 + 1), slice(c0, c1 + 1))
    if what == "occ":
        occ.occ_hits[sl] = 5
    else:
        occ.free[sl] = True
    occ._grow_bbox(np.array([[r0, c0], [r1, c1]]))


def wall_with_door(occ: OccupancyMap, y: float = 1.0, half_gap: float = 0.45) -> None:
    """A 0.1 m wall along x at ``y`` from x = -3 to 3 with a doorway |x| < half_gap; free around."""
    fill(occ, -3.0, y - 2.5, 3.0, y + 2.5, "free")
    fill(occ, -3.0, y - 0.05, -half_gap, y + 0.05, "occ")
    fill(occ, half_gap, y - 0.05, 3.0, y + 0.05, "occ")


def walk(progress: RouteProgress, occ: OccupancyMap, poses, t0: int = 1, **kw) -> int:
    for k, p in enumerate(poses):
        progress.update(p, occ, t0 + k, **kw)
    return t0 + len(poses)


# --------------------------------------------------------------------------- turns


@pytest.mark.parametrize(
    "direction, not_yet, enough",
    [("left", 30.0, 60.0), ("right", -30.0, -60.0), ("around", 120.0, 180.0)],
)
def test_a_turn_advances_only_after_the_heading_changed_by_its_angle(direction, not_yet, enough):
    occ = blank_map()
    p = RouteProgress([S("turn", direction=direction), STOP_STEP])
    p.update(Pose2D(0.0, 0.0, not_yet % 360), occ, 1)
    assert p.index == 0
    if direction != "around":  # the wrong way round never counts
        p.update(Pose2D(0.0, 0.0, (-enough) % 360), occ, 2)
        assert p.index == 0
    p.update(Pose2D(0.0, 0.0, enough % 360), occ, 3)
    assert p.index == 1 and p.advances[0]["reason"].startswith("heading changed")


def test_a_turn_not_executed_is_skipped_after_its_distance_budget():
    occ = blank_map()
    p = RouteProgress([S("turn", direction="left"), STOP_STEP], ProgressConfig(turn_budget_m=1.0))
    walk(p, occ, [Pose2D(0.25 * k, 0.0, 0.0) for k in range(1, 4)])
    assert p.index == 0
    walk(p, occ, [Pose2D(1.0, 0.0, 0.0)], t0=5)
    assert p.index == 1 and "skipped" in p.advances[0]["reason"]


# --------------------------------------------------------------------------- doorways


def test_a_doorway_crossing_advances_leave_and_enter():
    occ = blank_map()
    wall_with_door(occ)
    steps = [S("leave", room="kitchen"), S("pass", landmark="sofa"), S("enter", room="bedroom")]
    p = RouteProgress(steps + [STOP_STEP], start=Pose2D(0.0, 0.0, 90.0))
    walk(p, occ, [Pose2D(0.0, 0.25 * k, 90.0) for k in range(1, 4)])  # up to 0.25 m short
    assert p.index == 0 and not p.crossings
    walk(p, occ, [Pose2D(0.0, 0.25 * k, 90.0) for k in range(4, 9)], t0=4)
    assert p.index == 3 and p.at_stop
    assert [a["reason"] for a in p.advances] == [
        "doorway crossed",
        "skipped: a doorway was crossed",
        "doorway crossed",
    ]
    c = p.crossings[0]
    assert abs(c.xy[0]) < 0.1 and abs(c.xy[1] - 1.0) < 0.15 and abs(c.heading - 90.0) < 1e-6


def test_a_furniture_gap_or_a_wall_alongside_is_not_a_doorway():
    occ = blank_map()
    fill(occ, -3.0, -3.0, 3.0, 3.0, "free")
    fill(occ, -1.5, 0.6, -0.45, 1.5, "occ")  # two deep pieces of furniture 0.9 m apart
    fill(occ, 0.45, 0.6, 1.5, 1.5, "occ")
    fill(occ, 0.3, -2.0, 0.4, -0.5, "occ")  # a wall the agent walks along
    p = RouteProgress([S("enter", room="bedroom"), STOP_STEP], start=Pose2D(0.0, 0.0, 90.0))
    walk(p, occ, [Pose2D(0.0, 0.25 * k, 90.0) for k in range(1, 9)])
    walk(p, occ, [Pose2D(0.0, -0.25 * k, 270.0) for k in range(1, 8)], t0=20)
    assert p.index == 0 and not p.crossings
    ok, _, _ = gap_test(occ, np.array([[0.0, 1.0]]), np.array([90.0]))
    assert not ok[0]


def test_find_doorways_sees_the_gap_in_the_wall_only():
    occ = blank_map()
    wall_with_door(occ)
    fill(occ, -2.5, -1.2, -1.6, -0.3, "occ")  # a table and a shelf with a passage between
    fill(occ, -0.8, -1.2, 0.1, -0.3, "occ")
    doors = find_doorways(PlanGrid(occ, PlannerConfig()))
    assert len(doors) == 1
    d = doors[0]
    assert abs(d.xy[0]) < 0.1 and abs(d.xy[1] - 1.0) < 0.1 and d.along % 180 == 90.0


# --------------------------------------------------------------------------- landmarks


def test_a_pass_landmark_never_seen_is_skipped_after_its_budget():
    occ = blank_map()
    cfg = ProgressConfig(pass_budget_steps=10, pass_budget_m=100.0)
    p = RouteProgress([S("pass", landmark="red sofa", side="left"), STOP_STEP], cfg)
    walk(p, occ, [Pose2D(0.0, 0.0, 30.0 * k % 360) for k in range(1, 10)])
    assert p.index == 0
    p.update(Pose2D(0.0, 0.0, 0.0), occ, 10)
    assert p.index == 1 and p.advances[0]["reason"].startswith("skipped: not seen in 10 steps")


def test_a_seen_landmark_is_passed_on_its_side():
    occ = blank_map()
    p = RouteProgress([S("pass", landmark="red sofa", side="left"), STOP_STEP])
    lm = (1.5, 1.2)
    p.update(Pose2D(0.25, 0.0, 0.0), occ, 1, landmark_xy=lm)
    walk(p, occ, [Pose2D(0.25 * k, 0.0, 0.0) for k in range(2, 6)], t0=2)
    assert p.index == 0  # still ahead of the agent
    p.update(Pose2D(1.5, 0.0, 0.0), occ, 7)
    assert p.index == 1
    assert p.advances[0]["reason"] == "passed on the left (named left)"


# --------------------------------------------------------------------------- following


def corridor_map() -> OccupancyMap:
    """Free corridor x in [-1, 3], walls at y = +-0.7, unknown beyond both ends."""
    occ = blank_map()
    fill(occ, -1.0, -0.6, 3.0, 0.6, "free")
    fill(occ, -1.0, 0.65, 3.0, 0.75, "occ")
    fill(occ, -1.0, -0.75, 3.0, -0.65, "occ")
    return occ


def chosen_frontier_x(scorer) -> float:
    occ = corridor_map()
    explorer = FrontierExplorer(PlannerConfig(), scorer)
    pose = Pose2D(0.0, 0.0, 0.0)
    ctx = FrontierContext((0.0, 0.0), 0.0, "desk", 0, occ.config.cell_size, occ)
    step = explorer.step(occ, pose, ctx)
    assert step.frontier is not None
    return step.frontier.goal_xy[0]


def test_route_following_changes_the_chosen_frontier():
    plain = chosen_frontier_x(None)
    assert plain < 0  # the nearest frontier: 1 m behind
    ahead = RouteFollower([S("leave", room="kitchen"), STOP_STEP])
    assert chosen_frontier_x(ahead.scorer(None)) > 2.5  # the route heading is straight on
    around = RouteFollower([S("turn", direction="around"), STOP_STEP])
    assert chosen_frontier_x(around.scorer(None)) < 0


def test_base_weight_decides_who_owns_the_frontier_choice():
    """VISTA's setting (ROUTE_REASONER_WEIGHT): its reasoner's ranking (here: prefer the frontier
    behind) overrides the route heading; at the follower's default weight it only nudges."""
    from dataclasses import replace

    from vista_mani.agents.vista.agent import ROUTE_REASONER_WEIGHT

    def behind_first(frontiers, ctx):
        return [-float(f.goal_xy[0]) for f in frontiers]

    steps = [S("leave", room="kitchen"), STOP_STEP]
    follower_decides = RouteFollower(steps)
    assert chosen_frontier_x(follower_decides.scorer(behind_first)) > 2.5
    reasoner_decides = RouteFollower(steps)
    reasoner_decides.config = replace(reasoner_decides.config, base_weight=ROUTE_REASONER_WEIGHT)
    assert chosen_frontier_x(reasoner_decides.scorer(behind_first)) < 0


def test_leave_drives_through_a_doorway_and_gates_the_stop_landmark():
    occ = blank_map()
    wall_with_door(occ, y=1.5)
    rf = RouteFollower(
        [S("leave", room="kitchen"), S("enter", room="bedroom"), STOP_STEP],
        FollowConfig(spin_steps=0),
    )
    pose = Pose2D(1.0, 0.0, 0.0)
    rf.observe({}, pose, occ, 0)
    assert rf.oriented

    class Inst:  # a stop-landmark instance in the start room, and one past the doorway
        def __init__(self, x, y):
            self.centroid = np.array([x, y, 0.5])

    here, there = Inst(1.0, 0.5), Inst(0.0, 2.5)
    assert not rf.admits(here) and not rf.admits(there)
    planner = PlannerConfig()
    path = []
    for t in range(1, 60):
        a = rf.waypoint_action(occ, planner, pose)
        if a is None:
            break
        path.append(a)
        pose = apply_action(pose, a)
        rf.observe({}, pose, occ, t)
    assert MOVE_AHEAD in path and rf.progress.at_stop
    assert pose.y > 1.5 and abs(pose.x) < 0.6
    assert rf.admits(there) and not rf.admits(here)
    assert rf.state()["advances"][-1]["reason"] == "doorway crossed"


# --------------------------------------------------------------------------- CoW


def r2r_task(instruction: str) -> TaskSpec:
    return TaskSpec("r2r", "route", instruction, PRESETS["cow"].to_dict(), "r2r_ep", seed=3)


def test_cow_on_objectnav_never_builds_a_route_follower(box_world, run_episode, monkeypatch):
    built = []

    def spy(*a, **kw):
        built.append(a)
        raise AssertionError("a route follower on a non-R2R task")

    monkeypatch.setattr(cow_module, "build_route_follower", spy)
    monkeypatch.setattr(route_follow, "RouteProgress", spy)
    w = box_world.BoxWorld(room=(-2.0, -2.0, 2.0, 2.0))  # nothing to find: it spins, explores
    p = CowPolicy(localizer="gt", parser="no-such-parser")
    actions, _, _ = run_episode(p, w, max_steps=20)
    assert not built and p.route_follower is None and p.route_state is None
    assert actions[:12] == [ROTATE_LEFT] * 12  # the plain 360 deg spin
    # the same policy on an R2R episode does build one (so the spy above can fire)
    monkeypatch.undo()
    p.parser_name = "rules"
    p.reset(r2r_task("Turn around. Leave the kitchen. Stop beside the mug."))
    assert p.route_follower is not None and p.route_state["steps"][0] == "turn around"


def test_cow_on_r2r_turns_after_its_look_around(box_world):
    w = box_world.BoxWorld(room=(-2.0, -2.0, 2.0, 2.0))
    p = CowPolicy(localizer="gt", parser="rules")
    p.reset(r2r_task("Turn right. Walk out of the kitchen. Stop beside the mug."))
    pose, actions = Pose2D(), []
    for _ in range(16):
        a = int(p.act(box_world.gt_obs(w, pose.x, pose.y, pose.yaw, 0.0)))
        actions.append(a)
        pose = apply_action(pose, a) if a != MOVE_AHEAD else pose
    assert actions[:12] == [ROTATE_LEFT] * 12
    assert actions[12:15] == [ROTATE_RIGHT] * 3 and p.route_follower.oriented
    assert p.route_state["advances"][0]["reason"] == "heading changed -90 deg"
    assert STOP not in actions and math.isclose(p.route_follower.heading, -90.0)


def test_unknown_parser_is_a_clear_option_error():
    p = CowPolicy(localizer="gt", parser="no-such-parser")
    with pytest.raises(Exception, match="option parser='no-such-parser'"):
        p.reset(r2r_task("Leave the kitchen. Stop beside the mug."))


def drive(rf: RouteFollower, occ: OccupancyMap, pose: Pose2D, steps: int = 60) -> Pose2D:
    for t in range(1, steps):
        a = rf.waypoint_action(occ, PlannerConfig(), pose)
        if a is None:
            break
        pose = apply_action(pose, a)
        rf.observe({}, pose, occ, t)
    return pose


def test_route_cues_beyond_a_doorway_change_which_one_is_taken():
    def two_doors() -> OccupancyMap:
        occ = blank_map()
        fill(occ, -1.5, -4.0, 3.5, 3.0, "free")
        fill(occ, 0.95, 1.05, 1.05, 3.0, "occ")  # doors at y = 0.6 (near) and y = -2.5 (far)
        fill(occ, 0.95, -2.05, 1.05, 0.15, "occ")
        fill(occ, 0.95, -4.0, 1.05, -2.95, "occ")
        return occ

    steps = [S("leave", room="kitchen"), S("enter", room="bedroom"), S("stop", landmark="desk")]
    assert RouteFollower(steps).cue_texts() == ["bed", "dresser", "desk"]
    assert RouteFollower(steps).cue_points("bed").shape == (0, 2)
    for cues, door_y in ((False, 0.6), (True, -2.5)):
        occ = two_doors()
        rf = RouteFollower(steps, FollowConfig(spin_steps=0))
        pose = Pose2D(0.0, 0.0, 0.0)
        rf.observe({}, pose, occ, 0)
        if cues:  # a bed and a dresser seen through the far doorway
            rf.note_cue("bed", np.array([[2.5, -2.5 + 0.1 * k] for k in range(12)]))
            rf.note_cue("dresser", np.array([[2.2 + 0.05 * k, -3.0] for k in range(12)]))
            assert rf.cue_points("bed").shape == (12, 2)
        pose = drive(rf, occ, pose)
        assert rf.progress.at_stop
        assert abs(rf.progress.crossings[0].xy[1] - door_y) < 0.15


def test_a_later_turn_sets_the_route_heading_only_once_executed():
    cfg = FollowConfig(spin_steps=0, progress=ProgressConfig(pass_budget_steps=2))
    rf = RouteFollower([S("pass", landmark="sofa"), S("turn", direction="left"), STOP_STEP], cfg)
    occ = blank_map()
    for t in range(3):
        rf.observe({}, Pose2D(0.0, 0.0, 0.0), occ, t)
    assert rf.progress.current.kind == "turn" and rf.heading == 0.0
    assert sorted(rf._headings(through_door=False)) == [0.0, 90.0]  # straight on, or the turn
    rf.observe({}, Pose2D(0.0, 0.0, 30.0), occ, 3)
    assert rf.heading == 0.0
    rf.observe({}, Pose2D(0.0, 0.0, 60.0), occ, 4)
    assert rf.progress.at_stop and rf.heading == 90.0


class FakeInstance:
    def __init__(self, x: float, y: float) -> None:
        self.centroid = np.array([x, y, 0.5])

    def distance(self, pose: Pose2D) -> float:
        return math.hypot(self.centroid[0] - pose.x, self.centroid[1] - pose.y)


class FakeGoalMap:
    def __init__(self, *instances: FakeInstance) -> None:
        self.instances = instances

    def targets(self, pose: Pose2D) -> list[FakeInstance]:
        return list(self.instances)


def test_route_level_stop_needs_an_active_confirmed_instance_within_its_radius():
    rf = RouteFollower([STOP_STEP], FollowConfig(spin_steps=0, stop_radius=1.0))
    pose = Pose2D(0.0, 0.0, 0.0)
    rf.observe({}, pose, blank_map(), 0)
    near, far = FakeInstance(0.8, 0.0), FakeInstance(1.3, 0.0)
    assert rf.should_stop(FakeGoalMap(far, near), pose, lambda i: True)
    assert not rf.should_stop(FakeGoalMap(far), pose, lambda i: True)
    assert not rf.should_stop(FakeGoalMap(near), pose, lambda i: i is not near)
    off = RouteFollower([STOP_STEP], FollowConfig(spin_steps=0))  # the default: CoW's rule only
    off.observe({}, pose, blank_map(), 0)
    assert not off.should_stop(FakeGoalMap(near), pose, lambda i: True)


def test_the_route_room_is_what_lies_past_the_last_route_doorway():
    from vista_mani.agents.nav.route_progress import Crossing

    rf = RouteFollower([S("enter", room="bedroom"), STOP_STEP], FollowConfig(spin_steps=0))
    assert not rf.outside_room((-5.0, 0.0))  # no doorway crossed yet: no room to be outside of
    entry = Crossing((0.0, 0.0), 0.0, 0.9, t=10)  # into the room, heading +x
    rf.progress.crossings.append(entry)
    rf.progress.route_crossings.append(entry)
    assert rf.outside_room((-1.0, 0.5)) and not rf.outside_room((2.0, 0.5))
    rf.progress.index = 1  # the stop is current: instances are admitted past the doorway only
    assert rf.admits(FakeInstance(2.0, -1.0)) and not rf.admits(FakeInstance(-1.0, 0.5))
    assert rf._route_cost((-1.0, 0.5), (2.0, 0.0), [180.0]) >= rf.config.behind_penalty
    assert rf._route_cost((4.0, 0.5), (2.0, 0.0), [0.0]) < 0.5


def test_a_landmark_seen_in_the_camera_is_located_and_passed_on_its_side(box_world):
    w = box_world.BoxWorld(
        room=(-1.0, -2.0, 4.0, 2.0), boxes=((1.4, 0.7, 0.0, 1.6, 0.9, 0.6),), target=0
    )
    rf = RouteFollower(
        [S("pass", landmark="red box", side="left"), STOP_STEP],
        FollowConfig(spin_steps=0, landmark_pixels=8),
        detector=lambda obs, text: obs["target_mask"].astype(np.float32),
    )
    occ = blank_map()
    for k in range(9):
        pose = Pose2D(0.25 * k, 0.0, 0.0)
        rf.observe(w.observation(pose.x, pose.y, pose.yaw), pose, occ, k)
        if k == 2:
            lm = rf.progress.landmark_xy
            assert lm is not None and math.hypot(lm[0] - 1.5, lm[1] - 0.8) < 0.3
    assert rf.progress.at_stop
    assert rf.progress.advances[0]["reason"] == "passed on the left (named left)"


def test_a_watched_place_is_detected_and_found_by_room_or_head_noun(box_world):
    """VISTA's immediate goal on a route: a watched room is detected through its furniture and a
    landmark by its head noun, so :meth:`RouteFollower.place_points` finds where it was seen (before
    the fix the lookup used the room name as a cue key and never found anything)."""
    w = box_world.BoxWorld(
        room=(-1.0, -2.0, 4.0, 2.0), boxes=((1.4, -0.1, 0.0, 1.6, 0.1, 0.6),), target=0
    )
    seen: list[str] = []

    def detector(obs, text):
        seen.append(text)
        return obs["target_mask"].astype(np.float32)

    steps = [S("pass", landmark="red box", side="left"), STOP_STEP]
    pose = Pose2D(0.0, 0.0, 0.0)
    obs = w.observation(pose.x, pose.y, pose.yaw)
    for place, texts in (("red box", ["red box"]), ("bedroom", ["bed", "dresser"])):
        rf = RouteFollower(steps, FollowConfig(spin_steps=0, landmark_pixels=8), detector=detector)
        rf.observe(obs, pose, blank_map(), 0)
        assert rf.place_points(place).shape == (0, 2)  # not watched: never looked for
        seen.clear()
        rf.watch([place])
        rf.observe(obs, pose, blank_map(), 1)
        assert [t for t in texts if t in seen] == texts
        pts = rf.place_points(place)
        assert len(pts) > 0 and abs(float(np.median(pts[:, 0])) - 1.4) < 0.3
    rf.note_cue("blue box", np.array([[3.0, 1.0]]))
    assert len(rf.place_points("the green box")) == 1  # one head noun, one cue key
    rf.watch([])
    seen.clear()
    rf.observe(obs, pose, blank_map(), 2)
    assert "bed" not in seen
