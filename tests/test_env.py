"""VistaObjectNav-v1 contract tests on the hand-made scene (needs the renderer)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from handmade import handmade_episode, handmade_scene

from vista_mani.envs.observation import policy_observation

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def env():
    from mani_skill.utils.wrappers import CPUGymWrapper

    import vista_mani.envs  # noqa: F401
    from vista_mani.envs.scenes.catalog import register_scene

    register_scene(handmade_scene())
    e = CPUGymWrapper(gym.make("VistaObjectNav-v1", privileged=True, episodes=[handmade_episode()]))
    yield e
    e.close()


def _run(env, ep, actions):
    obs, info = env.reset(seed=0, options={"episode": ep})
    for a in actions:
        obs, _, term, trunc, info = env.step(a)
    return obs, info


def test_spaces_and_observation(env):
    assert env.unwrapped.single_action_space == gym.spaces.Discrete(6)
    raw, info = env.reset(seed=0, options={"episode": handmade_episode()})
    cam = raw["sensor_data"]["nav_cam"]
    assert cam["depth"].shape == (224, 224, 1) and cam["depth"].dtype == np.int16  # ManiSkill's mm
    assert cam["segmentation"].shape == (224, 224, 1) and cam["segmentation"].dtype == np.int16
    assert set(raw["sensor_param"]["nav_cam"]) == {"intrinsic_cv", "extrinsic_cv", "cam2world_gl"}
    assert set(raw["agent"]) >= {"qpos", "qvel"}
    obs = policy_observation(raw)
    assert obs["rgb"].shape == (224, 224, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (224, 224) and obs["depth"].dtype == np.float32
    assert obs["intrinsics"][0, 0] == pytest.approx(112.0)  # 90 deg FOV at 224 px
    assert set(obs) >= {"segmentation", "target_mask", "agent_pose", "oracle_action"}
    assert obs["last_action_success"] is True
    np.testing.assert_allclose(obs["gps_compass"], [0.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(obs["agent_pose"], info["agent_pose"], atol=1e-6)
    np.testing.assert_allclose(info["agent_pose"], [1.0, 1.6, 0.0, 0.0, 0.0], atol=1e-6)


def test_depth_matches_open3d_ray(env):
    from vista_mani.envs.geometry import SceneGeometry

    raw, _ = env.reset(seed=0, options={"episode": handmade_episode(x=3.5, y=1.0, yaw=0)})
    obs = policy_observation(raw)
    # looking along +x from x = 3.5: the outer wall face is at x = 5.0 -> 1.5 m at the image centre
    assert obs["depth"][112, 112] == pytest.approx(1.5, abs=0.02)
    g = SceneGeometry(handmade_scene())
    inst, t = g.first_hits(np.array([[3.5, 1.0, 0.88]]), np.array([[6.0, 1.0, 0.88]]))
    assert t[0] * 2.5 == pytest.approx(obs["depth"][112, 112], abs=0.02)


def test_blocked_move_does_not_move(env):
    # facing the dividing wall (x = 2.45) from x = 2.2: MoveAhead is blocked
    obs, info = _run(env, handmade_episode(x=2.2, y=1.0, yaw=0), [0])
    assert not info["action_success"] and policy_observation(obs)["last_action_success"] is False
    np.testing.assert_allclose(info["agent_pose"][:2], [2.2, 1.0], atol=1e-6)
    obs, info = _run(env, handmade_episode(x=2.2, y=1.0, yaw=0), [1, 1, 1, 0])  # face +y, move
    assert info["action_success"] and info["agent_pose"][1] > 1.0
    # three 30 deg left turns from yaw 0, then 0.25 m ahead: 0.25 m left of the start, facing left
    gps = policy_observation(obs)["gps_compass"]
    np.testing.assert_allclose(gps, [0.0, 0.25, np.pi / 2], atol=1e-5)


def test_rotation_and_horizon_limits(env):
    _, info = _run(env, handmade_episode(), [2, 2, 3, 3, 3])
    assert info["agent_pose"][3] == pytest.approx(300.0)
    assert info["agent_pose"][4] == pytest.approx(-30.0) and not info["action_success"]


def test_stop_near_visible_target_succeeds(env):
    # 0.75 m from the mug's axis, facing it, looking down 30 deg
    obs, info = _run(env, handmade_episode(x=3.25, y=3.0, yaw=0), [4, 5])
    assert info["target_pixels"] >= 10 and info["target_visible"]
    assert info["horizontal_distance"] < 1.0 and info["success"]


def test_stop_facing_away_fails(env):
    _, info = _run(env, handmade_episode(x=3.25, y=3.0, yaw=180), [5])
    assert info["horizontal_distance"] < 1.0 and not info["target_visible"] and not info["success"]


def test_stop_with_target_behind_panel_fails(env):
    ep = handmade_episode(target="Mug_01", x=1.5, y=0.9, yaw=180)
    _, info = _run(env, ep, [4, 5])
    assert info["horizontal_distance"] < 1.0
    assert info["target_pixels"] == 0 and not info["success"]


class _NoSpec(gym.Wrapper):
    @property
    def spec(self):
        return None


def test_no_segmentation_without_privilege():
    from mani_skill.utils.wrappers import CPUGymWrapper

    import vista_mani.envs  # noqa: F401
    from vista_mani.envs.scenes.catalog import register_scene

    register_scene(handmade_scene())
    e = CPUGymWrapper(gym.make("VistaObjectNav-v1", episodes=[handmade_episode()]))
    try:
        raw, _ = e.reset(seed=0)
        assert set(raw["sensor_data"]["nav_cam"]) == {"rgb", "depth"}
        assert set(raw["extra"]) == {"horizon", "camera_pose", "gps_compass", "last_action_success"}
        obs = policy_observation(raw)
        assert set(obs) == {"rgb", "depth", "intrinsics", "camera_pose", "horizon"} | {
            "gps_compass",
            "last_action_success",
        }
        # ManiSkill's TimeLimitWrapper cannot be re-created from the spec; check the env contract itself
        check_env(_NoSpec(e), skip_render_check=True)
    finally:
        e.close()


def test_reconfigure_only_when_scene_changes(env):
    from vista_mani.envs.scenes.catalog import register_scene

    register_scene(handmade_scene("hand_001"))
    _, info = env.reset(seed=0, options={"episode": handmade_episode()})
    _, info = env.reset(seed=1, options={"episode": handmade_episode(x=3.5, y=1.0)})
    assert not info["reconfigure"]
    _, info = env.reset(seed=1, options={"episode": handmade_episode(scene_id="hand_001")})
    assert info["reconfigure"]
    _, info = env.reset(
        seed=1, options={"episode": handmade_episode(scene_id="hand_001", x=3.5, y=1.0)}
    )
    assert not info["reconfigure"]


@pytest.mark.slow
@pytest.mark.parametrize(("preset", "user_limit", "ends"), [("cow", None, 250), ("cow", 12, 12)])
def test_plain_gym_truncates_at_the_presets_budget(preset, user_limit, ends):
    """ManiSkill's registered time limit used to replace the env's truncation (cow ran to 500)."""
    from mani_skill.utils.gym_utils import find_max_episode_steps_value
    from mani_skill.utils.wrappers import CPUGymWrapper

    import vista_mani.envs  # noqa: F401
    from vista_mani.envs.scenes.catalog import register_scene

    register_scene(handmade_scene())
    kw = {} if user_limit is None else {"max_episode_steps": user_limit}
    e = CPUGymWrapper(
        gym.make(
            "VistaObjectNav-v1",
            preset=preset,
            width=32,
            height=32,
            episodes=[handmade_episode()],
            **kw,
        )
    )
    try:
        assert find_max_episode_steps_value(e) == ends
        e.reset(seed=0, options={"episode": handmade_episode()})
        steps, trunc = 0, False
        while not trunc and steps < 261:
            _, _, term, trunc, _ = e.step(1)  # RotateLeft: never terminates
            assert not term
            steps += 1
        assert trunc and steps == ends
    finally:
        e.close()
