"""``VistaLangObjectNav-v1``: make/reset/step, the oracle on ``mini`` through the runner, and that only the
described instance counts (stopping at a same-category distractor fails).

The ``render`` tests run the real environment on the CPU renderer.
"""

from __future__ import annotations

import gymnasium as gym
import pytest

import vista_mani.envs  # noqa: F401  (registers the environments)
from vista_mani.envs.actions import STOP
from vista_mani.envs.episodes.io import load_split
from vista_mani.envs.episodes.schema import LANGOBJECTNAV
from vista_mani.envs.observation import policy_observation


@pytest.mark.render
def test_make_reset_step_and_description():
    env = gym.make("VistaLangObjectNav-v1", split="mini", privileged=True)
    try:
        obs, info = env.reset(seed=3)
        u = env.unwrapped
        ep = u.current_episodes[0]
        assert u.current_descriptions == [ep["description"]]
        assert obs["sensor_data"]["nav_cam"]["rgb"].shape[-3:] == (224, 224, 3)
        assert policy_observation(obs)["rgb"].shape == (224, 224, 3)
        obs, _, term, trunc, info = env.step(1)
        assert not bool(term) and not bool(trunc)
    finally:
        env.close()


def test_wrong_split_name_is_named():
    with pytest.raises(ValueError, match="not a langobjectnav split"):
        gym.make("VistaLangObjectNav-v1", split="val")


@pytest.mark.render
def test_oracle_succeeds_on_mini_via_runner(tmp_path):
    from vista_mani.eval.run import EvalConfig, evaluate

    res = evaluate(
        EvalConfig(
            out=tmp_path / "run",
            env_id="VistaLangObjectNav-v1",
            split="mini",
            agent="oracle",
            workers=0,
            progress=False,
        )
    )
    mini = load_split("mini", LANGOBJECTNAV).episodes
    assert res.summary["episodes"] == len(mini) and res.errors == 0
    assert res.summary["metrics"]["success"]["mean"] == 1.0
    for r in res.records:
        assert r["instruction"] and r["instruction"] == next(
            e["description"] for e in mini if e["id"] == r["episode_id"]
        )


@pytest.mark.render
def test_stopping_at_the_distractor_fails():
    """Play an appearance-distractor episode retargeted at the distractor: its oracle reaches the
    distractor, and Stop there is a failure for the original episode's target."""
    ep = next(e for e in load_split("appearance_distractors", LANGOBJECTNAV).episodes)
    other = ep["target_instance_id"].replace("_00", "_01")
    env = gym.make("VistaLangObjectNav-v1", split="appearance_distractors", privileged=True)
    try:
        decoy = dict(ep, target_instance_id=other)
        obs, info = env.reset(options={"episode": decoy})
        u = env.unwrapped
        poses = []
        for _ in range(250):
            a = policy_observation(obs)["oracle_action"]
            if a == STOP:
                break
            obs, _, _, _, info = env.step(a)
        assert policy_observation(obs)["oracle_action"] == STOP
        pose = u.episode_states[0].pose
        poses.append(pose)
        # same pose, the real target: not a success
        start = dict(
            ep,
            initial_position={"x": pose.x, "y": pose.y, "z": 0.0},
            initial_orientation=int(round(pose.yaw)) % 360,
            shortest_path_length=1.0,
        )
        obs, info = env.reset(options={"episode": start})
        u.teleport([pose])
        obs, _, term, _, info = env.step(STOP)
        assert bool(term) and not bool(info["success"])
    finally:
        env.close()
