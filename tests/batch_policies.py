"""Policies and an env for the sensor-grant and batched-driving tests (tests/test_runner_batch.py).

Spawned workers import them by name (``batch_policies:<Name>``: workers inherit the test process's
``sys.path``). ``FakeNavSensors-v0`` is the fake corridor (tests/fake_nav.py) that also gives the
non-privileged sensors ``gps_compass`` and ``last_action_success``.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from fake_nav import FakeNav

from vista_mani.agents import BasePolicy


def spec(name: str) -> str:
    """The agent spec of a policy class defined here."""
    return f"{__name__}:{name}"


class FakeNavSensors(FakeNav):
    """The corridor plus ``gps_compass`` ([x, y, heading_rad] from the start) and
    ``last_action_success``."""

    def _with_sensors(self, obs, ok):
        obs["gps_compass"] = np.array([self.x, 0.0, math.radians(self.yaw)], np.float32)
        obs["last_action_success"] = bool(ok)
        return obs

    def reset(self, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        return self._with_sensors(obs, True), info

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        return self._with_sensors(obs, info["action_success"]), r, term, trunc, info


if "FakeNavSensors-v0" not in gym.registry:
    gym.register("FakeNavSensors-v0", entry_point=FakeNavSensors, disable_env_checker=True)
SENSOR_ENV_ID = f"{__name__}:FakeNavSensors-v0"


# --------------------------------------------------------------------------- key recorders


class KeyRecorder(BasePolicy):
    """Notes the observation's key set at every step (in-process runs: ``seen``), turns, stops."""

    seen: list[frozenset] = []

    def reset(self, task):
        super().reset(task)
        self.t = 0

    def act(self, observation):
        type(self).seen.append(frozenset(observation))
        self.t += 1
        return "RotateLeft" if self.t <= 2 else "Stop"


class GpsKeys(KeyRecorder):
    sensors = ("gps_compass",)
    seen: list[frozenset] = []


class PoseKeys(KeyRecorder):
    privileged = ("agent_pose",)
    seen: list[frozenset] = []


class AllPrivilegedKeys(KeyRecorder):
    privileged = True
    seen: list[frozenset] = []


class PlainKeys(KeyRecorder):
    seen: list[frozenset] = []


class BadSensor(KeyRecorder):
    sensors = ("gps",)


class BadKey(KeyRecorder):
    privileged = ("agent_pos",)


class InstanceBatch(KeyRecorder):
    """Declares ``act_batch`` the old way (an instance method): refused."""

    def act_batch(self, observations):
        return [self.act(o) for o in observations]


# --------------------------------------------------------------------------- batched policies


class BatchedWalker(BasePolicy):
    """Walks the corridor from its depth image (seeded random turns when the way is blocked): the
    batched call stacks the slots' depth images, each slot then decides from its own row. Its
    trace notes the batch size of each step, so spawned runs show how they were driven."""

    sizes: list[int] = []
    """The batch sizes ``act_batch`` saw in this process."""

    def reset(self, task):
        super().reset(task)
        self.t = 0
        self.rows: list[dict] = []

    def decide(self, clearance: float, batch: int) -> str | int:
        self.t += 1
        self.rows.append({"t": self.t, "batch": batch})
        if self.t > 12 or clearance < 0.4:
            return "Stop"
        return "MoveAhead" if self.rng.random() < 0.8 else int(self.rng.integers(1, 3))

    def act(self, observation):
        return self.decide(float(np.median(observation["depth"])), 1)

    @classmethod
    def act_batch(cls, policies, observations):
        cls.sizes.append(len(observations))
        depth = np.stack([np.asarray(o["depth"]) for o in observations])
        med = np.median(depth.reshape(len(observations), -1), axis=1)
        return [p.decide(float(m), len(policies)) for p, m in zip(policies, med, strict=True)]

    def episode_trace(self):
        return self.rows


class BatchRaiser(BatchedWalker):
    """``act_batch`` raises once any of its observations is of episode ``on`` past step 2."""

    def __init__(self, on: str = "ep1"):
        self.on = on

    @classmethod
    def act_batch(cls, policies, observations):
        if any(p.task.episode_id == p.on and p.t >= 2 for p in policies):
            raise RuntimeError("batched model exploded")
        return super().act_batch(policies, observations)


class ShortBatch(BatchedWalker):
    """``act_batch`` returns one action too few."""

    @classmethod
    def act_batch(cls, policies, observations):
        return ["Stop"] * (len(observations) - 1)
