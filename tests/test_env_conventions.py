"""ManiSkill conventions a plain gym user relies on (issue 17), checked without rendering."""

import gymnasium as gym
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
