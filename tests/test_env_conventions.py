"""ManiSkill conventions a plain gym user relies on (issue 17), checked without rendering."""

import math

import gymnasium as gym
import numpy as np
import pytest

import vista_mani.envs  # noqa: F401  (registers the envs)
from vista_mani.envs.tasks.object_nav import sapien_cuda_available
from vista_mani.envs.time_limit import ENTRY_POINT


@pytest.mark.parametrize("env_id", ["VistaObjectNav-v1", "VistaLangObjectNav-v1", "VistaR2R-v1"])
def test_the_registered_time_limit_is_the_presets(env_id):
    spec = gym.registry[env_id]
    assert spec.max_episode_steps is None  # no registered number overrides the preset's
    assert [w.entry_point for w in spec.additional_wrappers] == [ENTRY_POINT]


def test_num_envs_without_cuda_is_refused_in_one_line():
    if sapien_cuda_available():
        pytest.skip("SAPIEN finds a CUDA device here: num_envs > 1 is allowed")
    with pytest.raises(ValueError) as e:
        gym.make("VistaObjectNav-v1", num_envs=4, width=32, height=32)
    msg = str(e.value)
    assert "num_envs=4" in msg and "CUDA GPU" in msg and "\n" not in msg


# ---------------------------------------------------------------- policy_observation (pure numpy)
def _raw(n=2, h=6, w=8, seed=0):
    """A ManiSkill-layout observation as the env's get_obs builds it (batched torch tensors)."""
    import torch

    g = torch.Generator().manual_seed(seed)
    rgb = torch.randint(0, 256, (n, h, w, 3), generator=g).to(torch.uint8)
    depth = torch.randint(0, 20000, (n, h, w, 1), generator=g).to(torch.int16)
    seg = torch.randint(0, 9, (n, h, w, 1), generator=g).to(torch.int16)
    intr = torch.rand((n, 3, 3), generator=g)
    cam = torch.rand((n, 16), generator=g)
    horizon = torch.tensor([30.0, -30.0][:n])
    extra = {
        "horizon": horizon,
        "camera_pose": cam,
        "gps_compass": torch.rand((n, 3), generator=g),
        "last_action_success": torch.tensor([True, False][:n]),
        "agent_pose": torch.rand((n, 5), generator=g),
        "oracle_action": torch.tensor([2, 5][:n]),
    }
    obs = {
        "agent": {"qpos": torch.zeros(n, 4), "qvel": torch.zeros(n, 4)},
        "extra": extra,
        "sensor_param": {"nav_cam": {"intrinsic_cv": intr}},
        "sensor_data": {
            "nav_cam": {"rgb": rgb, "depth": depth, "segmentation": seg, "target_mask": seg == 3}
        },
    }
    flat = {  # what get_obs returned before issue 17, from the same frame
        "rgb": rgb,
        "depth": depth[..., 0].float() / 1000.0,
        "intrinsics": intr.float(),
        "camera_pose": cam.reshape(n, 4, 4),
        "horizon": horizon,
        "segmentation": seg[..., 0].int(),
        "target_mask": seg[..., 0] == 3,
        "agent_pose": extra["agent_pose"],
        "oracle_action": extra["oracle_action"],
    }
    return obs, flat


def _same(a, b):
    assert set(a) <= set(b), set(a) ^ set(b)
    for k, v in a.items():
        w = b[k]
        assert type(v) is type(w), (k, type(v), type(w))
        if isinstance(v, np.ndarray):
            assert v.dtype == w.dtype and v.shape == w.shape, (k, v.dtype, w.dtype)
            assert v.tobytes() == w.tobytes(), k
        else:
            assert v == w, k


def test_policy_observation_matches_the_flat_layout_bit_for_bit():
    from mani_skill.utils import common

    from vista_mani.envs.observation import policy_observation

    obs, flat = _raw(n=1)
    # what the runner saw before: the flat obs through CPUGymWrapper (numpy, unbatched)
    before = policy_observation(common.unbatch(common.to_numpy(flat)))
    for view in (obs, common.unbatch(common.to_numpy(obs))):  # raw env, CPUGymWrapper
        after = policy_observation(view)
        _same(before, after)
        assert after["gps_compass"].dtype == np.float32 and after["gps_compass"].shape == (3,)
        assert after["last_action_success"] is True
    assert isinstance(before["horizon"], float) and isinstance(before["oracle_action"], int)
    assert before["depth"].dtype == np.float32 and before["depth"].shape == (6, 8)
    assert before["segmentation"].dtype == np.int32


def test_policy_observation_picks_the_sub_env():
    from vista_mani.envs.observation import policy_observation

    obs, flat = _raw(n=2)
    for i in range(2):
        got = policy_observation(obs, i)
        assert np.array_equal(got["rgb"], obs["sensor_data"]["nav_cam"]["rgb"][i].numpy())
        assert got["horizon"] == [30.0, -30.0][i]
        assert got["last_action_success"] is [True, False][i]
        assert got["oracle_action"] == [2, 5][i]
        _same(policy_observation(flat, i), got)


def test_policy_observation_without_privileged_or_sensor_keys():
    from vista_mani.agents.api import PRIVILEGED_KEYS, SENSOR_KEYS
    from vista_mani.envs.observation import policy_observation

    obs, _ = _raw(n=1)
    for k in ("agent_pose", "oracle_action", "gps_compass", "last_action_success"):
        del obs["extra"][k]
    del obs["sensor_data"]["nav_cam"]["segmentation"], obs["sensor_data"]["nav_cam"]["target_mask"]
    got = policy_observation(obs)
    assert set(got) == {"rgb", "depth", "intrinsics", "camera_pose", "horizon"}
    assert not set(got) & set(PRIVILEGED_KEYS + SENSOR_KEYS)


def test_depth_in_metres_is_the_envs_division_bit_for_bit():
    import torch

    from vista_mani.envs.observation import policy_observation

    mm = torch.arange(-32768, 32768, dtype=torch.int32).to(torch.int16).reshape(1, 256, 256, 1)
    obs, _ = _raw(n=1)
    obs["sensor_data"]["nav_cam"]["depth"] = mm
    want = (mm[..., 0].float() / 1000.0)[0].numpy()
    rgb = obs["sensor_data"]["nav_cam"]["rgb"]
    for d, im in ((mm, rgb), (mm.numpy(), rgb.numpy()), (mm.numpy()[0], rgb.numpy()[0])):
        o = {**obs, "sensor_data": {"nav_cam": {"rgb": im, "depth": d}}}  # torch, numpy, unbatched
        assert policy_observation(o)["depth"].tobytes() == want.tobytes()
    obs["sensor_data"]["nav_cam"]["depth"] = mm.float()
    with pytest.raises(ValueError, match="depth: expected int16 mm"):
        policy_observation(obs)


@pytest.mark.parametrize(
    "start,pose,want",
    [
        ((1.0, 2.0, 90.0), (1.0, 3.0, 120.0), (1.0, 0.0, math.pi / 6)),  # forward, turned left
        ((1.0, 2.0, 90.0), (0.0, 2.0, 90.0), (0.0, 1.0, 0.0)),  # facing +y, left is -x
        ((0.0, 0.0, 0.0), (0.5, -0.25, 330.0), (0.5, -0.25, -math.pi / 6)),
        ((0.0, 0.0, 350.0), (0.0, 0.0, 10.0), (0.0, 0.0, math.pi / 9)),  # wraps across 0
        ((0.0, 0.0, 0.0), (0.0, 0.0, 180.0), (0.0, 0.0, -math.pi)),  # [-pi, pi)
    ],
)
def test_gps_compass_is_habitats_start_frame(start, pose, want):
    from vista_mani.envs.actions import AgentPose
    from vista_mani.envs.observation import gps_compass

    got = gps_compass(AgentPose(*start, 0.0), AgentPose(*pose, 30.0))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, want, atol=1e-6)


# ------------------------------------------------------ partial resets (bookkeeping, no GPU)
def _eps():
    return [{"id": f"{s}-{k}", "scene": s} for s in ("a", "b", "c") for k in range(4)]


def test_reset_indices():
    import torch

    from vista_mani.envs.conventions import reset_indices

    assert reset_indices(None, 3) == [0, 1, 2]
    assert reset_indices(torch.tensor([2, 0]), 3) == [2, 0]
    for bad in ([3], [1, 1], [-1]):
        with pytest.raises(ValueError, match="env_idx"):
            reset_indices(bad, 3)


def test_partial_draws_keep_each_sub_envs_scene():
    from vista_mani.envs.conventions import draw_episodes

    eps = _eps()
    full = draw_episodes(eps, 5, [0, 1, 2], 7919)
    assert draw_episodes(eps, 5, [0, 1, 2], 7919) == full  # seeded: reproducible
    assert draw_episodes(eps, 5, [1], 7919) == [full[1]]  # sub-env i draws with seed + i * stride
    for seed in range(20):
        got = draw_episodes(eps, seed, [2, 0], 7919, scenes=["c", "a"])
        assert [e["scene"] for e in got] == ["c", "a"]
    with pytest.raises(ValueError, match="sub-env 1 keeps scene 'z'"):
        draw_episodes(eps, 0, [1], 7919, scenes=["z"])


def test_partial_reset_refuses_another_scene():
    from vista_mani.envs.conventions import check_partial_scenes

    check_partial_scenes([{"id": "x", "scene": "b"}], [1], ["a", "b"])
    with pytest.raises(ValueError, match="sub-env 0 has 'a'") as e:
        check_partial_scenes([{"id": "x", "scene": "b"}], [0], ["a", "b"])
    assert "\n" not in str(e.value)


def test_initialize_episode_renews_only_the_named_sub_envs(monkeypatch):
    """The env's own ``_initialize_episode`` on a stand-in env (num_envs > 1 needs a GPU)."""
    from types import SimpleNamespace

    import torch

    from vista_mani.envs.presets import get_preset
    from vista_mani.envs.tasks import object_nav
    from vista_mani.envs.tasks.object_nav import VistaObjectNavEnv

    class Follower:
        def __init__(self, geom, **kw):
            self.geom = geom

        def reset(self):
            pass

    monkeypatch.setattr(object_nav, "scene_geometry", lambda js, r, h: f"geom:{js}")
    monkeypatch.setattr(object_nav, "ShortestPathFollower", Follower)
    teleports = []
    stub = SimpleNamespace(
        num_envs=3,
        preset=get_preset("cow"),
        STATE_CLASS=lambda ep, scene, geom, preset: SimpleNamespace(episode=ep, geom=geom),
        _scenes=[SimpleNamespace(to_json=lambda s=s: s) for s in "abc"],
        _states=[],
        _followers=[],
        _teleport=lambda env_idx=None: teleports.append(env_idx),
    )
    stub._pending = {0: {"id": "a0"}, 1: {"id": "b0"}, 2: {"id": "c0"}}
    VistaObjectNavEnv._initialize_episode(stub, torch.arange(3), {})
    first = list(stub._states)
    assert [s.episode["id"] for s in first] == ["a0", "b0", "c0"] and stub._pending is None
    assert [f.geom for f in stub._followers] == ["geom:a", "geom:b", "geom:c"]
    stub._pending = {2: {"id": "c1"}, 0: {"id": "a1"}}
    VistaObjectNavEnv._initialize_episode(stub, torch.tensor([2, 0]), {})
    assert [s.episode["id"] for s in stub._states] == ["a1", "b0", "c1"]
    assert stub._states[1] is first[1] and stub._states[0] is not first[0]
    assert teleports == [None, [2, 0]]  # all joints, then only the reset sub-envs' rows
    stub._states, stub._followers, stub._pending = [], [], {1: {"id": "b1"}}
    with pytest.raises(RuntimeError, match="never had episodes"):
        VistaObjectNavEnv._initialize_episode(stub, torch.tensor([1]), {})


# --------------------------------------------------------------- the human render camera
def test_agent_marker_points_along_the_yaw():
    from vista_mani.envs.conventions import MARKER_COLOR, draw_agent_marker

    img = np.zeros((2, 512, 512, 3), np.uint8)
    out = draw_agent_marker(img, [0.0, 90.0])
    assert not img.any()  # a copy
    red = (out == MARKER_COLOR).all(axis=-1)
    rows, cols = np.nonzero(red[0])
    assert cols.max() - 256 > 256 - cols.min() + 3  # yaw 0 (+x): the tip is to the right
    rows, cols = np.nonzero(red[1])
    assert 256 - rows.min() > rows.max() - 256 + 3  # yaw 90 (+y): the tip is up


def _make(**kw):

    return gym.make("VistaObjectNav-v1", split="val", **kw)


@pytest.mark.render
def test_flatten_rgbd_wrapper_gives_rgb():
    from mani_skill.utils.wrappers import FlattenRGBDObservationWrapper

    env = FlattenRGBDObservationWrapper(_make(), rgb=True, depth=True, state=False)
    try:
        obs, _ = env.reset(seed=0)
        assert obs["rgb"].shape == (1, 224, 224, 3) and obs["depth"].shape == (1, 224, 224, 1)
        obs, *_ = env.step(1)
        assert "rgb" in obs and "state" not in obs
    finally:
        env.close()


@pytest.mark.render
def test_record_episode_in_rgb_array_mode_writes_an_mp4(tmp_path):
    from mani_skill.utils.wrappers import RecordEpisode

    from vista_mani.envs.conventions import MARKER_COLOR, RENDER_SIZE
    from vista_mani.envs.scenes.gen.structure import CEILING_COLOR

    env = RecordEpisode(
        _make(render_mode="rgb_array"), str(tmp_path), save_trajectory=False, max_steps_per_video=4
    )
    try:
        env.reset(seed=0)
        img = env.render()[0].cpu().numpy()
        for a in (1, 0, 2, 5):
            env.step(a)
    finally:
        env.close()
    assert img.shape == (RENDER_SIZE, RENDER_SIZE, 3)
    # the apartment, not the ceiling seen from above (a white square on grey)
    ceiling = np.abs(img.astype(int) - np.array(CEILING_COLOR[:3]) * 255).max(axis=-1) < 12
    assert ceiling.mean() < 0.05 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    c = RENDER_SIZE // 2
    assert ((img[c - 8 : c + 8, c - 8 : c + 8] == MARKER_COLOR).all(axis=-1)).any()
    videos = list(tmp_path.glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000
