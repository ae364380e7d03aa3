"""The ``cow`` policy: options, privilege, stop logic and whole episodes in a ray-cast box world; one
``render`` test runs it through the evaluation runner on the real environment (``mini`` split)."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
from test_mapping import BoxWorld

from vista_mani.agents.api import PolicyOptionError, TaskSpec, coerce_options
from vista_mani.agents.localizers import base as loc_base
from vista_mani.agents.localizers.base import Localizer, LocalizerError
from vista_mani.agents.nav.cow import CowPolicy
from vista_mani.agents.nav.mapping import (
    LOOK_DOWN,
    LOOK_UP,
    MOVE_AHEAD,
    ROTATE_LEFT,
    STOP,
    Pose2D,
    apply_action,
)
from vista_mani.agents.registry import make_policy, policy_is_privileged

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
SPEC = "vista_mani.agents.nav.cow:CowPolicy"


def task(seed: int = 7, episode_id: str = "ep") -> TaskSpec:
    return TaskSpec("objectnav", "Mug", None, PRESET, episode_id, seed=seed)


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
        },  # fmt: skip
    )
    assert opts == {"localizer": "gt", "threshold": 0.3, "commonsense": False, "localizer_path": None, "spin_steps": 9}  # fmt: skip
    p = make_policy(SPEC, {"threshold": "0.3"})
    assert p.threshold == 0.3 and p.config.spin_steps == 12
    assert make_policy(SPEC, {}).threshold == 0.5  # gt's default
    with pytest.raises(PolicyOptionError, match="no option"):
        make_policy(SPEC, {"nonsense": "1"})
    with pytest.raises(PolicyOptionError, match="explore_horizon"):
        CowPolicy(explore_horizon=45.0)
    with pytest.raises(PolicyOptionError, match="stop_distance"):
        CowPolicy(stop_distance=1.2)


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


def test_commonsense_scorer_is_plugged_in(monkeypatch):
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
    w = BoxWorld(room=(-1.0, -1.0, 5.0, 1.0), boxes=((1.2, -1.0, 0.0, 1.4, 0.3, 1.5), (4.0, -0.1, 0.0, 4.2, 0.1, 0.5)), target=1)  # fmt: skip
    actions, pose, _ = run_episode(p, w)
    assert calls["reset"] == ["mug"] and calls["observe"] == len(actions) and calls["score"] > 0


# --------------------------------------------------------------------------- box-world episodes


def gt_obs(world: BoxWorld, x: float, y: float, yaw: float, horizon: float) -> dict:
    obs = world.observation(x, y, yaw, horizon)
    obs["test_mask"] = obs["target_mask"]
    return obs


def run_episode(
    policy, world: BoxWorld, start=(0.0, 0.0, 0.0), max_steps: int = 150, seed: int = 7
):
    """Play ``policy`` in ``world`` with the env's motion rules; returns (actions, final pose, horizon)."""
    policy.reset(task(seed))
    pose, horizon = Pose2D(*start), 0.0
    actions = []
    for _ in range(max_steps):
        a = int(policy.act(gt_obs(world, pose.x, pose.y, pose.yaw, horizon)))
        actions.append(a)
        if a == STOP:
            break
        if a in (LOOK_UP, LOOK_DOWN):
            horizon = min(60.0, max(-30.0, horizon + (30.0 if a == LOOK_DOWN else -30.0)))
            continue
        new = apply_action(pose, a)
        if a != MOVE_AHEAD or world.move_allowed(pose.x, pose.y, new.x, new.y):
            pose = new
    return actions, pose, horizon


def target_distance(world: BoxWorld, pose: Pose2D) -> float:
    b = world.boxes[world.target]
    dx = max(b[0] - pose.x, 0.0, pose.x - b[3])
    dy = max(b[1] - pose.y, 0.0, pose.y - b[4])
    return float(np.hypot(dx, dy))


def test_stops_at_once_when_the_target_is_close_and_in_view():
    w = BoxWorld(boxes=((0.7, -0.1, 0.0, 0.9, 0.1, 0.9),), target=0)
    p = CowPolicy()
    p.reset(task())
    assert p.act(gt_obs(w, 0.0, 0.0, 0.0, 0.0)) == STOP
    assert p.last_target_distance == pytest.approx(0.7, abs=0.02)


def test_does_not_stop_when_far_or_barely_visible():
    far = BoxWorld(room=(-2.0, -2.0, 4.0, 2.0), boxes=((3.0, -0.1, 0.0, 3.2, 0.1, 0.9),), target=0)
    p = CowPolicy()
    p.reset(task())
    assert p.act(gt_obs(far, 0.0, 0.0, 0.0, 0.0)) != STOP
    assert p.mode == "exploit"  # seen: it goes for it, no spin
    # close, but fewer confident pixels than min_stop_pixels
    near = BoxWorld(boxes=((0.7, -0.1, 0.0, 0.9, 0.1, 0.9),), target=0)
    obs = gt_obs(near, 0.0, 0.0, 0.0, 0.0)
    keep = np.zeros_like(obs["target_mask"])
    rr, cc = np.nonzero(obs["target_mask"])
    keep[rr[:3], cc[:3]] = True
    obs["target_mask"] = keep
    p = CowPolicy(min_stop_pixels=12)
    p.reset(task())
    assert p.act(obs) != STOP


def test_spins_first_when_nothing_is_seen():
    w = BoxWorld(room=(-2.0, -2.0, 2.0, 2.0))
    actions, _, _ = run_episode(CowPolicy(), w, max_steps=14)
    assert actions[:12] == [ROTATE_LEFT] * 12


def test_finds_a_target_behind_it_and_stops_within_reach():
    # the target stands in the room corner behind the start; a wall stub in between
    w = BoxWorld(
        room=(-3.0, -2.0, 2.0, 2.0),
        boxes=((-2.6, 1.3, 0.0, -2.4, 1.5, 0.6), (-1.5, -0.4, 0.0, -1.3, 2.0, 1.5)),
        target=0,
    )
    actions, pose, horizon = run_episode(CowPolicy(), w)
    assert actions[-1] == STOP
    assert target_distance(w, pose) < 1.0
    _, mask = w.render(pose.x, pose.y, pose.yaw, horizon)
    assert mask.sum() >= 10


def test_episodes_are_deterministic_and_independent_of_reset_order(mask_localizer):
    w = BoxWorld(room=(-3.0, -2.0, 2.0, 2.0), boxes=((-2.6, 1.3, 0.0, -2.4, 1.5, 0.6),), target=0)
    other = BoxWorld(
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


def test_blocked_moves_are_recovered():
    # a low box the level camera cannot see right in front blocks the first moves
    w = BoxWorld(
        room=(-2.0, -2.0, 4.0, 2.0),
        boxes=((3.0, -0.1, 0.0, 3.2, 0.1, 0.9), (0.3, -0.25, 0.0, 0.5, 0.25, 0.03)),
        target=0,
    )
    actions, pose, _ = run_episode(CowPolicy(), w)
    assert actions[-1] == STOP and target_distance(w, pose) < 1.0


# --------------------------------------------------------------------------- the real env


@pytest.mark.render
def test_runs_through_the_runner_on_mini(tmp_path):
    from vista_mani.eval.run.runner import EvalConfig, evaluate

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
