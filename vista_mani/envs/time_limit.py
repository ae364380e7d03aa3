"""The episode budget of a plain ``gym.make`` comes from the env's preset, not from registration.

``@register_env(..., max_episode_steps=N)`` makes ManiSkill's ``MSTimeLimit`` wrapper *replace* the
env's ``truncated`` by ``elapsed_steps >= N`` (and by all-False when N is None), so one registered
number overrode every preset's ``max_steps`` (the ``cow`` preset's 250 steps ran on to 500 under
``gym.make`` + ``CPUGymWrapper``). :func:`use_preset_time_limit` swaps that wrapper, in the gym
registry entry of our env ids, for :class:`PresetTimeLimit`, which keeps the env's own ``truncated``
(``elapsed_steps >= preset.max_steps``, batched) and exposes the preset's budget as
``_max_episode_steps`` where ManiSkill's wrappers look for it (``find_max_episode_steps_value``:
RecordEpisode, ManiSkillVectorEnv). A ``gym.make(..., max_episode_steps=M)`` still adds gym's own
``TimeLimit`` below it, so the smaller of the two budgets ends the episode.
"""

from __future__ import annotations

import gymnasium as gym
import torch
from gymnasium.envs.registration import WrapperSpec

ENTRY_POINT = "vista_mani.envs.time_limit:PresetTimeLimit"


class PresetTimeLimit(gym.Wrapper):
    """Truncate at the preset's ``max_steps`` (the env computes it); ``truncated`` as a batched
    bool tensor, like ManiSkill's own time-limit wrapper."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        budget = int(env.unwrapped.preset.max_steps)
        inner = env
        while inner is not None:  # a user's gym.make(max_episode_steps=M) below us
            if isinstance(inner, gym.wrappers.TimeLimit):
                budget = min(budget, int(inner._max_episode_steps))
            inner = getattr(inner, "env", None)
        self._max_episode_steps = budget

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        base = self.env.unwrapped
        truncated = torch.as_tensor(truncated, device=base.device).reshape(-1).bool()
        limit = torch.as_tensor(base.elapsed_steps, device=base.device).reshape(-1)
        truncated = truncated | (limit >= self._max_episode_steps)
        return obs, reward, terminated, truncated, info


def use_preset_time_limit(env_id: str) -> None:
    """Make ``gym.make(env_id)`` limit episodes by the preset (module docstring)."""
    from mani_skill.utils.registration import REGISTERED_ENVS

    spec = gym.registry[env_id]
    spec.max_episode_steps = None
    spec.additional_wrappers = (WrapperSpec("PresetTimeLimit", ENTRY_POINT, {}),)
    REGISTERED_ENVS[env_id].max_episode_steps = None
