"""Stage 3's step in before Stop (:mod:`vista_mani.agents.vista.reach`): the rule on the detected
pixels' distances, and in the box world that a mask bleeding onto the table in front of the goal no
longer makes the agent stop out of reach."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vista_mani.agents.nav.goal_map import FrameEvidence
from vista_mani.agents.nav.mapping import MapConfig, OccupancyMap, Pose2D
from vista_mani.agents.nav.planning import PlannerConfig
from vista_mani.agents.vista.reach import Reach


def test_the_rule_steps_in_only_while_part_of_the_detection_is_out_of_reach():
    r = Reach(steps=2)
    near_table_far_goal = np.r_[np.full(60, 0.8), np.full(20, 1.3)]  # median 0.8, 0.9 q 1.3
    assert not r.wanted(np.r_[np.full(60, 0.8), np.full(20, 1.05)], 1)  # a fringe behind it
    assert r.wanted(near_table_far_goal, 1)
    assert not r.wanted(np.full(80, 0.8), 1)  # all of it within reach: Stop
    assert not r.wanted(np.r_[np.full(60, 0.5), np.full(20, 1.3)], 1)  # right in front: Stop
    assert not r.wanted(np.array([]), 1)
    r.taken[1] = 2
    assert not r.wanted(near_table_far_goal, 1) and r.wanted(near_table_far_goal, 2)
    assert not Reach(enabled=False).wanted(near_table_far_goal, 1)


def test_step_in_needs_a_safe_step_on_the_map():
    pts = np.array([[0.8, 0.0, 0.7]] * 60 + [[1.3, 0.0, 0.8]] * 20)
    owner = np.ones(len(pts), dtype=int)
    ev = FrameEvidence(pts, owner, len(pts), 0.8, {1: 80}, {1: 0.8}, {1: 1.0})
    pose = Pose2D(0.0, 0.0, 0.0)
    occ = OccupancyMap(MapConfig())
    occ.mark_free_disc((0.0, 0.0), 1.0)
    r = Reach()
    assert r.step_in(1, ev, pose, occ, PlannerConfig()) and r.taken == {1: 1}
    wall = np.array([[x, y] for x in (0.15, 0.2, 0.25) for y in np.arange(-0.3, 0.31, 0.05)])
    rc = occ.to_cell(wall)
    occ.occ_hits[rc[:, 0], rc[:, 1]] = 10  # an obstacle right ahead: the same pixels, no step
    assert not Reach().step_in(1, ev, pose, occ, PlannerConfig())


def test_a_mask_bleeding_onto_the_table_no_longer_stops_out_of_reach(
    box_world, run_episode, vista_models
):
    """The localizer marks the goal and the table it stands on; the table's front face makes the
    median distance small while the goal is beyond 1 m. With ``reach`` the agent steps in first."""
    pytest.importorskip("diffusers")
    from test_vista_agent import _FixedFilter

    from vista_mani.agents.vista.agent import VistaPolicy
    from vista_mani.envs.actions import STOP

    boxes = ((1.0, -0.4, 0.0, 2.0, 0.4, 0.4), (1.45, -0.06, 0.4, 1.55, 0.06, 0.55))
    world = box_world.BoxWorld(room=(-1.0, -1.5, 2.5, 1.5), boxes=boxes, target=1)
    table = box_world.BoxWorld(room=(-1.0, -1.5, 2.5, 1.5), boxes=boxes, target=0)
    runs = {}
    for reach in (True, False):
        torch.manual_seed(0)
        pol = VistaPolicy(**vista_models, verifier="none", reach=reach, spin_steps=0)
        pol.alignment.paf = _FixedFilter(1.0)

        def bleeding(obs, pol=pol):
            p = pol.tracker.pose
            _, top = table.render(p.x, p.y, p.yaw, float(obs["horizon"]))
            return (obs["test_mask"] | top).astype(np.float32)

        pol.localizer.text.relevance = bleeding
        actions, pose, _ = run_episode(pol, world, max_steps=60)
        chosen = [d["choice"] for r in pol.episode_trace() for d in r["decisions"]]
        runs[reach] = (actions, pose, chosen, pol.reach.total)
    (a_on, pose_on, c_on, n_on), (a_off, pose_off, c_off, n_off) = runs[True], runs[False]
    assert a_on[-1] == STOP and a_off[-1] == STOP
    assert box_world.target_distance(world, pose_off) >= 1.0  # stopped at the table's edge
    assert n_on >= 1 and any(c.startswith("step in, then STOP") for c in c_on)
    assert n_off == 0 and not any(c.startswith("step in") for c in c_off)
    assert box_world.target_distance(world, pose_on) < 1.0
