"""The ``cow`` policy: options, privilege, stop logic and whole episodes in a ray-cast box world; one
``render`` test runs it through the evaluation runner on the real environment (``mini`` split)."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from vista_mani.agents.api import PolicyOptionError, coerce_options
from vista_mani.agents.localizers import base as loc_base
from vista_mani.agents.localizers.base import Localizer, LocalizerError
from vista_mani.agents.nav.cow import CowPolicy
from vista_mani.agents.registry import make_policy, policy_is_privileged
from vista_mani.envs.actions import ROTATE_LEFT, STOP

SPEC = "vista_mani.agents.nav.cow:CowPolicy"


class MaskLocalizer(Localizer):
    """Non-privileged stand-in that reads a test-only key (``test_mask``)."""

    privileged = False
    threshold = 0.4

    def __init__(self, path: str | None = None) -> None:
        self.path = path

    def relevance(self, observation: dict) -> np.ndarray:
        return np.asarray(observation["test_mask"], dtype=np.float32)


@pytest.fixture
def mask_localizer(monkeypatch):
    monkeypatch.setitem(loc_base._REGISTRY, "test_mask", MaskLocalizer)
    return "test_mask"


# --------------------------------------------------------------------------- options & privilege


def test_options_convert_from_strings_and_build():
    opts = coerce_options(
        CowPolicy,
        {
            "localizer": "gt",
            "threshold": "0.3",
            "commonsense": "no",
            "localizer_path": "none",
            "spin_steps": "9",
        },
    )
    assert opts == {
        "localizer": "gt",
        "threshold": 0.3,
        "commonsense": False,
        "localizer_path": None,
        "spin_steps": 9,
    }
    p = make_policy(SPEC, {"threshold": "0.3"})
    assert p.threshold == 0.3 and p.config.spin_steps == 12
    assert make_policy(SPEC, {}).threshold == 0.5  # gt's default
    with pytest.raises(PolicyOptionError, match="no option"):
        make_policy(SPEC, {"nonsense": "1"})
    with pytest.raises(PolicyOptionError, match="explore_horizon"):
        CowPolicy(explore_horizon=45.0)
    with pytest.raises(PolicyOptionError, match="stop_distance"):
        CowPolicy(stop_distance=1.2)
    # the goal-map knobs reach its config; a bad one names itself
    p = make_policy(SPEC, {"miss_logodds": "-0.5", "confirm_frames": "3", "min_stop_pixels": "20"})
    gc = p.goal_config
    assert (gc.miss_logodds, gc.confirm_frames, gc.verify_min_pixels) == (-0.5, 3, 20)
    with pytest.raises(PolicyOptionError, match="miss_logodds=0.5"):
        CowPolicy(miss_logodds=0.5)


def test_privileged_follows_the_localizer(mask_localizer):
    assert CowPolicy.privileged_for({}) is True
    assert CowPolicy.privileged_for({"localizer": "gt"}) is True
    assert policy_is_privileged(CowPolicy, {"localizer": "gt"}) is True
    assert CowPolicy().privileged is True
    assert CowPolicy.privileged_for({"localizer": mask_localizer}) is False
    assert CowPolicy(localizer=mask_localizer).privileged is False
    with pytest.raises(LocalizerError, match="unknown"):
        CowPolicy.privileged_for({"localizer": "no_such_localizer"})


def test_localizer_path_reaches_model_loading_localizers(mask_localizer):
    p = CowPolicy(localizer=mask_localizer, localizer_path="/models/x.pt")
    assert p.localizer.path == "/models/x.pt"
    assert p.threshold == 0.4
    with pytest.raises(LocalizerError, match="loads no model"):
        CowPolicy(localizer="gt", localizer_path="/models/x.pt")


def test_commonsense_without_a_scorer_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "vista_mani.agents.nav.commonsense", None)  # import fails
    with pytest.raises(PolicyOptionError, match="commonsense"):
        CowPolicy(commonsense=True)
    monkeypatch.setitem(sys.modules, "vista_mani.agents.nav.commonsense", types.ModuleType("empty"))
    with pytest.raises(PolicyOptionError, match="make_frontier_scorer"):
        CowPolicy(commonsense=True)


def test_commonsense_scorer_is_plugged_in(monkeypatch, box_world, run_episode):
    calls = {"reset": [], "observe": 0, "score": 0}

    class Scorer:
        def reset(self, goal, task=None):
            calls["reset"].append(goal)

        def observe(self, observation, pose, occupancy):
            calls["observe"] += 1

        def __call__(self, frontiers, context):
            calls["score"] += 1
            return [-f.distance for f in frontiers]

    mod = types.ModuleType("vista_mani.agents.nav.commonsense")
    mod.make_frontier_scorer = Scorer
    monkeypatch.setitem(sys.modules, "vista_mani.agents.nav.commonsense", mod)
    p = CowPolicy(commonsense=True)
    w = box_world.BoxWorld(
        room=(-1.0, -1.0, 5.0, 1.0),
        boxes=((1.2, -1.0, 0.0, 1.4, 0.3, 1.5), (4.0, -0.1, 0.0, 4.2, 0.1, 0.5)),
        target=1,
    )
    actions, pose, _ = run_episode(p, w)
    assert calls["reset"] == ["mug"] and calls["observe"] == len(actions) and calls["score"] > 0


# --------------------------------------------------------------------------- box-world episodes


def test_stops_once_a_close_target_is_confirmed(box_world, run_episode):
    # one frame makes a candidate, never a Stop; the tilt towards it gives the second viewpoint
    w = box_world.BoxWorld(boxes=((0.7, -0.1, 0.0, 0.9, 0.1, 0.9),), target=0)
    p = CowPolicy()
    p.reset(box_world.task())
    assert p.act(box_world.gt_obs(w, 0.0, 0.0, 0.0, 0.0)) != STOP
    assert len(p.goal_map.candidates()) == 1 and p.goal_map.targets() == []
    actions, pose, _ = run_episode(p, w, max_steps=6)
    assert actions[-1] == STOP and len(actions) <= 3
    assert (pose.x, pose.y) == (0.0, 0.0)
    assert p.last_target_distance == pytest.approx(0.7, abs=0.02)
    assert [i.state for i in p.goal_map.instances] == ["confirmed"]


def test_does_not_stop_when_far_or_barely_visible(box_world):
    far = box_world.BoxWorld(
        room=(-2.0, -2.0, 4.0, 2.0), boxes=((3.0, -0.1, 0.0, 3.2, 0.1, 0.9),), target=0
    )
    p = CowPolicy()
    p.reset(box_world.task())
    assert p.act(box_world.gt_obs(far, 0.0, 0.0, 0.0, 0.0)) != STOP
    assert p.mode == "exploit"  # seen: it goes for it, no spin
    # close, but fewer confident pixels than min_stop_pixels
    near = box_world.BoxWorld(boxes=((0.7, -0.1, 0.0, 0.9, 0.1, 0.9),), target=0)
    obs = box_world.gt_obs(near, 0.0, 0.0, 0.0, 0.0)
    keep = np.zeros_like(obs["target_mask"])
    rr, cc = np.nonzero(obs["target_mask"])
    keep[rr[:3], cc[:3]] = True
    obs["target_mask"] = keep
    p = CowPolicy(min_stop_pixels=12)
    p.reset(box_world.task())
    assert p.act(obs) != STOP


def test_spins_first_when_nothing_is_seen(box_world, run_episode):
    w = box_world.BoxWorld(room=(-2.0, -2.0, 2.0, 2.0))
    actions, _, _ = run_episode(CowPolicy(), w, max_steps=14)
    assert actions[:12] == [ROTATE_LEFT] * 12


def test_finds_a_target_behind_it_and_stops_within_reach(box_world, run_episode):
    # the target stands in the room corner behind the start; a wall stub in between
    w = box_world.BoxWorld(
        room=(-3.0, -2.0, 2.0, 2.0),
        boxes=((-2.6, 1.3, 0.0, -2.4, 1.5, 0.6), (-1.5, -0.4, 0.0, -1.3, 2.0, 1.5)),
        target=0,
    )
    actions, pose, horizon = run_episode(CowPolicy(), w)
    assert actions[-1] == STOP
    assert box_world.target_distance(w, pose) < 1.0
    _, mask = w.render(pose.x, pose.y, pose.yaw, horizon)
    assert mask.sum() >= 10


def test_episodes_are_deterministic_and_independent_of_reset_order(
    mask_localizer, box_world, run_episode
):
    w = box_world.BoxWorld(
        room=(-3.0, -2.0, 2.0, 2.0), boxes=((-2.6, 1.3, 0.0, -2.4, 1.5, 0.6),), target=0
    )
    other = box_world.BoxWorld(
        room=(-1.0, -1.0, 5.0, 1.0), boxes=((4.0, -0.1, 0.0, 4.2, 0.1, 0.5),), target=0
    )
    p = CowPolicy(localizer=mask_localizer)
    first, _, _ = run_episode(p, w)
    run_episode(p, other)
    run_episode(p, other)
    again, _, _ = run_episode(p, w)
    fresh, _, _ = run_episode(CowPolicy(localizer=mask_localizer), w)
    assert first == again == fresh
    assert first[-1] == STOP


def test_blocked_moves_are_recovered(box_world, run_episode):
    # a low box the level camera cannot see right in front blocks the first moves
    w = box_world.BoxWorld(
        room=(-2.0, -2.0, 4.0, 2.0),
        boxes=((3.0, -0.1, 0.0, 3.2, 0.1, 0.9), (0.3, -0.25, 0.0, 0.5, 0.25, 0.03)),
        target=0,
    )
    actions, pose, _ = run_episode(CowPolicy(), w)
    assert actions[-1] == STOP and box_world.target_distance(w, pose) < 1.0


# --------------------------------------------------------------------------- the real env


@pytest.mark.render
def test_runs_through_the_runner_on_mini(tmp_path):
    from vista_mani.eval.run import EvalConfig, evaluate

    res = evaluate(
        EvalConfig(
            out=tmp_path / "cow",
            env_id="VistaObjectNav-v1",
            split="mini",
            agent=SPEC,
            agent_options={"localizer": "gt"},
            workers=0,
            progress=False,
        )
    )
    assert len(res.records) == 12
    assert res.errors == 0 and all(r["termination"] != "error" for r in res.records)
    assert all(r["privileged"] for r in res.records)
    assert sum(r["success"] for r in res.records) >= 6


def test_a_stall_on_one_spot_turns_approaching_off_for_a_while(box_world):
    """Two full turns on one spot (outside the look-around) start ``stall_explore_steps`` steps in
    which ``_decide`` approaches nothing; moving, or the look-around itself, never counts."""
    from vista_mani.agents.nav.mapping import Pose2D

    p = CowPolicy()
    n, k = p.config.stall_steps, p.config.stall_explore_steps
    p.reset(box_world.task())
    here, there = Pose2D(0.0, 0.0, 0.0), Pose2D(0.25, 0.0, 0.0)
    p.mode = "spin"
    assert not any(p._stalled(here) for p.t in range(40))  # the look-around: no stall
    p.mode = "explore"
    off = []
    for t in range(40, 100):
        p.t = t
        off.append(p._stalled(here))
    assert off.index(True) == n - 1 and sum(off[n - 1 : n - 1 + k]) == k and not off[n - 1 + k]
    p.reset(box_world.task())
    p.mode = "explore"
    walk = []
    for t in range(100):
        p.t = t
        walk.append(p._stalled(here if t % 10 else there))  # moves every 10 steps
    assert not any(walk)
