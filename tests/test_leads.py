"""Stage 3's follow-up of a forgotten "look closer" (:mod:`vista_mani.agents.vista.leads`): the
bookkeeping on a real goal map, and in the box world that it turns a goal the localizer saw once
from afar into a Stop that the agent without it does not make."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vista_mani.agents.nav.goal_map import GoalMap
from vista_mani.agents.nav.mapping import Pose2D
from vista_mani.agents.vista.leads import LEAD_ID, Leads


def _frame(gmap, world, x, y, yaw, level=1.0, step=0):
    obs = world.observation(x, y, yaw, 0.0)
    rel = obs["target_mask"].astype(np.float32) * level
    pose = Pose2D(x, y, yaw)
    return gmap.update(rel, obs["depth"], obs["intrinsics"], obs["camera_pose"], pose, 0.5, step)


@pytest.fixture
def room(box_world):
    """A 4 x 4 m room with a 0.2 m target box 1.5 m ahead of the start."""
    return box_world.BoxWorld(boxes=((1.5, -0.1, 0.0, 1.7, 0.1, 0.5),), target=0)


def test_a_chosen_instance_that_the_goal_map_forgets_becomes_one_lead(room):
    g = GoalMap()
    _frame(g, room, 0.0, 0.0, 0.0, level=0.6)  # a weak one-frame candidate, as in the traces
    (inst,) = g.instances
    leads = Leads(patience=5)
    leads.reset()
    assert leads.pursue(g, 1) is None  # nothing chosen yet
    leads.note(inst)
    assert leads.pursue(g, 1) is None  # still in the goal map: the usual approach
    for t in (1, 2, 3):  # missed from closer and closer: forgotten
        _frame(g, room, 0.25 * t, 0.0, 0.0, level=0.0, step=t)
    assert g.instances == [] and g.instance(inst.id) is None
    lead = leads.pursue(g, 4)
    assert lead is not None and lead.id == LEAD_ID and lead.state == "confirmed"
    assert np.allclose(lead.centroid, inst.centroid) and leads.followed == 1
    assert leads.pursue(g, 9) is lead  # within patience
    assert leads.pursue(g, 10) is None  # patience over: given up, and never again at that place
    leads.note(inst)
    assert leads.pursue(g, 11) is None and leads.followed == 1
    off = Leads(enabled=False)
    off.note(inst)
    assert off.pursue(g, 2) is None


def test_a_goal_seen_once_from_afar_is_looked_at_closely(box_world, run_episode, vista_models):
    """The localizer sees the goal in one frame from afar and then only within 1 m: with leads the
    agent goes to where it was and stops there; without, the forgotten candidate is lost."""
    pytest.importorskip("diffusers")
    from test_vista_agent import _FixedFilter

    from vista_mani.agents.vista.agent import VistaPolicy
    from vista_mani.envs.actions import STOP

    torch.manual_seed(0)
    world = box_world.BoxWorld(
        room=(-3.0, -1.0, 3.5, 1.0), boxes=((2.6, -0.1, 0.0, 2.8, 0.1, 0.5),), target=0
    )
    runs = {}
    for leads in (True, False):
        pol = VistaPolicy(**vista_models, verifier="none", leads=leads, spin_steps=0)
        pol.alignment.paf = _FixedFilter(1.0)
        seen = []

        def flaky(obs, pol=pol, seen=seen):
            near = box_world.target_distance(world, pol.tracker.pose) < 1.0
            first = obs["test_mask"].any() and not seen
            if first:
                seen.append(pol.t)
            return obs["test_mask"].astype(np.float32) * float(near or first)

        pol.localizer.text.relevance = flaky
        actions, pose, _ = run_episode(pol, world, max_steps=60)
        chosen = [d["choice"] for r in pol.episode_trace() for d in r["decisions"]]
        runs[leads] = (actions, pose, chosen, pol.leads.followed)
    (a_on, pose_on, c_on, n_on), (a_off, _, c_off, n_off) = runs[True], runs[False]
    assert n_on == 1 and "LEAD" in c_on and n_off == 0 and "LEAD" not in c_off
    assert a_on[-1] == STOP and box_world.target_distance(world, pose_on) < 1.0
    assert STOP not in a_off or len(a_off) > len(a_on)
