"""``VistaR2R-v1`` and its data sets: make/reset/step, the oracle on ``mini``, Stop far from the goal,
determinism of the generator, the committed files against their manifest.

The ``render`` tests run the real environment (CPU renderer, a minute or so); the others are pure
geometry and file checks.
"""

from __future__ import annotations

import numpy as np
import pytest

from vista_mani.envs.episodes.gen import r2r as r2r_gen
from vista_mani.envs.episodes.io import load_manifest, load_split
from vista_mani.envs.episodes.language import routes
from vista_mani.envs.episodes.schema import R2R_SPLITS, EpisodeError, validate_r2r_episode
from vista_mani.envs.observation import policy_observation
from vista_mani.envs.r2r_goal import ORACLE_GOAL_RADIUS, goal_geometry

SCENE = "val_000"


@pytest.fixture(scope="module")
def mini():
    return load_split("mini", task="r2r")


# --------------------------------------------------------------------------- data sets (fast)


def test_committed_files_verify_against_manifest():
    assert r2r_gen.verify(list(R2R_SPLITS)) == []
    man = load_manifest("r2r")
    assert man["task"] == "r2r" and man["generator_version"] == r2r_gen.GENERATOR_VERSION
    for split in R2R_SPLITS:
        entry = man["splits"][split]
        assert entry["episodes"] == len(load_split(split, task="r2r").episodes) > 0
        assert entry["rejected"]["follower_failed"] >= 0


def test_mini_is_the_val_unseen_prefix(mini):
    val = load_split("val_unseen", task="r2r")
    assert len(mini.episodes) == r2r_gen.MINI_EPISODES
    assert mini.episodes == val.episodes[: r2r_gen.MINI_EPISODES]
    # the prefix is representative: it spans several scenes
    assert len({e["scene"] for e in mini.episodes}) >= 4


def test_splits_are_disjoint_and_on_their_scenes():
    from vista_mani.envs.scenes import splits

    seen = {}
    for split in ("train", "val_seen", "val_unseen", "test"):
        eps = load_split(split, task="r2r").episodes
        scene_split = routes.ROUTES_PER_SCENE[split][0]
        assert {e["scene"] for e in eps} <= set(splits.scene_ids(scene_split))
        seen[split] = {
            (e["scene"], str(e["initial_position"]), str(e["goal_position"])) for e in eps
        }
        for e in eps:
            assert e["task"] == "r2r" and len(e["instructions"]) == 3
            assert routes.MIN_LENGTH <= e["shortest_path_length"] <= routes.MAX_LENGTH
    assert not seen["train"] & seen["val_seen"]


def test_generation_deterministic_for_one_scene():
    a, ra = routes.generate_split("val_unseen", scene_ids=[SCENE])
    b, rb = routes.generate_split("val_unseen", scene_ids=[SCENE])
    assert a == b and ra == rb and len(a) == routes.ROUTES_PER_SCENE["val_unseen"][1]
    # and the committed split holds exactly those episodes (minus follower rejections) for the scene
    committed = [e for e in load_split("val_unseen", task="r2r").episodes if e["scene"] == SCENE]
    kept, _, _ = r2r_gen.scene_episodes(SCENE, "val_unseen")
    assert committed == kept


def test_validation_names_the_field(mini):
    ep = dict(mini.episodes[0])
    validate_r2r_episode(ep)
    bad = {**ep, "reference_path": [[0.0, 0.0, 0.0]]}
    with pytest.raises(EpisodeError, match="reference_path"):
        validate_r2r_episode(bad)
    bad = {**ep, "instruction": "something else"}
    with pytest.raises(EpisodeError, match="instruction"):
        validate_r2r_episode(bad)
    bad = {k: v for k, v in ep.items() if k != "goal_position"}
    with pytest.raises(EpisodeError, match="goal_position"):
        validate_r2r_episode(bad)


def test_geometric_oracle_wins_mini_and_follows_the_reference(mini):
    for ep in mini.episodes:
        run = r2r_gen.simulate_oracle(ep)
        assert run.success, ep["id"]
        assert run.distance_to_goal < ORACLE_GOAL_RADIUS + 1e-6
        assert run.ndtw > 0.85, (ep["id"], run.ndtw)


def test_distance_to_goal_is_geodesic(mini):
    from vista_mani.envs.geometry import scene_geometry
    from vista_mani.envs.scenes.gen.generate import generate_scene

    ep = mini.episodes[0]
    geom = scene_geometry(generate_scene(ep["scene"]).to_json(), 0.18, 0.88)
    goal = goal_geometry(geom, ep)
    p = ep["initial_position"]
    # at the start it is the episode's shortest-path length; at the goal 0
    assert goal.distance(geom, p["x"], p["y"]) == pytest.approx(
        ep["shortest_path_length"], abs=1e-4
    )
    gx, gy = ep["goal_position"][:2]
    assert goal.distance(geom, gx, gy) == 0.0
    # never shorter than the straight line
    assert goal.distance(geom, p["x"], p["y"]) >= np.hypot(p["x"] - gx, p["y"] - gy) - 1e-6


# --------------------------------------------------------------------------- the environment


@pytest.mark.render
def test_make_reset_step_without_arguments():
    import gymnasium as gym

    import vista_mani.envs  # noqa: F401

    env = gym.make("VistaR2R-v1")
    try:
        assert env.unwrapped.split == "val_unseen" and env.unwrapped.TASK == "r2r"
        obs, info = env.reset(seed=0)
        flat = policy_observation(obs)
        assert {"rgb", "depth", "intrinsics", "camera_pose", "horizon", "gps_compass"} <= set(flat)
        for k in (
            "success",
            "stopped",
            "distance_to_goal",
            "horizontal_distance",
            "agent_pose",
            "target_visible",
            "target_pixels",
            "target_in_view",
            "action_success",
        ):
            assert k in info, k
        assert not bool(info["target_visible"]) and int(info["target_pixels"]) == 0
        obs, _, term, trunc, info = env.step(1)
        assert not bool(term) and not bool(info["stopped"])
        assert (
            env.unwrapped.current_instructions[0]
            == env.unwrapped.current_episodes[0]["instruction"]
        )
    finally:
        env.close()


@pytest.mark.render
def test_stop_far_from_goal_fails(mini):
    import gymnasium as gym

    import vista_mani.envs  # noqa: F401

    env = gym.make("VistaR2R-v1", split="mini", privileged=True)
    try:
        ep = mini.episodes[0]
        obs, info = env.reset(seed=0, options={"episode": ep})
        d0 = float(info["distance_to_goal"])
        assert d0 == pytest.approx(ep["shortest_path_length"], abs=1e-4) and d0 >= 3.0
        flat = policy_observation(obs)
        assert flat["target_mask"].shape == (224, 224) and not flat["target_mask"].any()
        assert flat["segmentation"].any()  # unlike the mask, the segmentation is there
        assert flat["oracle_action"] != 5  # the oracle does not stop at the start
        _, _, term, _, info = env.step(5)
        assert bool(info["stopped"]) and bool(term)
        assert not bool(info["success"]) and bool(info["fail"])
    finally:
        env.close()


@pytest.mark.render
def test_oracle_succeeds_on_mini_via_runner(tmp_path, mini):
    from vista_mani.eval.run import EvalConfig, evaluate

    res = evaluate(
        EvalConfig(
            out=tmp_path / "run",
            env_id="VistaR2R-v1",
            split="mini",
            agent="oracle",
            workers=0,
            progress=False,
        )
    )
    assert res.summary["episodes"] == len(mini.episodes) and res.errors == 0
    assert res.summary["metrics"]["success"]["mean"] == 1.0
    for r in res.records:
        assert r["success"] and r["env_success"] is True and r["termination"] == "stop"
        assert r["ndtw"] > 0.8 and r["sdtw"] == r["ndtw"]
        assert r["instruction"] and len(r["reference_path"]) >= 2
    assert res.summary["metrics"]["ndtw"]["mean"] > 0.8
