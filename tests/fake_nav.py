"""A tiny stand-in for the navigation environment (a straight corridor) and the runner tests' helpers.

Tests get this module through the ``fake_nav`` fixture (conftest.py). The env is registered as
``fake_nav:FakeNav-v0`` and the policies are named ``fake_nav:<Class>``, so spawned workers import
them by module name (they inherit the test process's ``sys.path``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np

from vista_mani.agents import BasePolicy
from vista_mani.eval.run import EvalConfig


class FakeNav(gym.Env):
    """Corridor along +x. The winning region is x >= l (l = shortest_path_length); the target sits at
    x = l + 0.75, so the horizontal distance is < 1.0 exactly in the winning region. Episode id
    "crash" kills the process at reset, "boom" makes env.step raise."""

    def __init__(self, preset="cow", split="val", privileged=False, width=None, height=None):
        self.privileged = privileged
        self.action_space = gym.spaces.Discrete(6)
        self.observation_space = gym.spaces.Dict(
            {"rgb": gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)}
        )

    def _obs(self):
        v = int(self.x * 40) % 256
        obs = {
            "rgb": np.full((8, 8, 3), v, np.uint8),
            "depth": np.full((8, 8), self.tx - self.x, np.float32),
            "intrinsics": np.eye(3, dtype=np.float32),
            "camera_pose": np.eye(4, dtype=np.float32),
            "horizon": np.float32(0.0),
        }
        if self.privileged:
            if self.yaw != 0:
                a = 1
            elif self.x < self.l - 1e-9:
                a = 0
            else:
                a = 5
            obs["oracle_action"] = np.int64(a)
            obs["agent_pose"] = np.array([self.x, 0, 0, self.yaw, 0], np.float32)
        return obs

    def _info(self, stopped=False, ok=True):
        hd = self.tx - self.x
        visible = self.yaw == 0 and hd < 2.0
        return {
            "success": bool(stopped and visible and hd < 1.0),
            "stopped": stopped,
            "action_success": ok,
            "agent_pose": np.array([self.x, 0.0, 0.0, self.yaw, 0.0], np.float32),
            "distance_to_goal": max(0.0, self.l - self.x),
            "horizontal_distance": hd,
            "target_visible": visible,
            "target_pixels": 10 if visible else 0,
            "target_in_view": visible,
            "elapsed_steps": self.t,
        }

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        ep = options["episode"]
        self.ep = ep
        if ep["id"] == "crash":
            os._exit(3)
        self.l = float(ep["shortest_path_length"])
        self.tx = self.l + 0.75
        self.x, self.yaw, self.t = 0.0, int(ep.get("initial_orientation", 0)), 0
        return self._obs(), self._info()

    def step(self, action):
        if self.ep["id"] == "boom":
            raise RuntimeError("simulated simulator failure")
        self.t += 1
        ok = True
        a = int(action)
        if a == 0:
            if self.yaw == 0 and self.x + 0.25 <= self.tx - 0.25 + 1e-9:
                self.x = round(self.x + 0.25, 6)
            else:
                ok = False
        elif a in (1, 2):
            self.yaw = (self.yaw + (30 if a == 1 else -30)) % 360
        stopped = a == 5
        return self._obs(), 0.0, stopped, False, self._info(stopped, ok)


if "FakeNav-v0" not in gym.registry:
    gym.register("FakeNav-v0", entry_point=FakeNav, disable_env_checker=True)
ENV_ID = f"{__name__}:FakeNav-v0"


def policy(name: str) -> str:
    """The agent spec of a policy class defined here, e.g. ``policy("GarbagePolicy")``."""
    return f"{__name__}:{name}"


def episodes(ids=None, n=6):
    """An episode set on the corridor: episode i has l = 0.25 (i + 1); odd ones start turned 30 deg."""
    ids = ids or [f"ep{i}" for i in range(n)]
    eps = []
    for i, eid in enumerate(ids):
        eps.append(
            {
                "id": eid,
                "scene": f"scene{i % 2}",
                "split": "val",
                "task": "objectnav",
                "object_type": ["Mug", "Apple", "Vase"][i % 3],
                "target_instance_id": f"t{i}",
                "target_position": [0.75 + 0.25 * (i + 1), 0.0, 0.5],
                "initial_position": {"x": 0.0, "y": 0.0, "z": 0.0},
                "initial_orientation": 0 if i % 2 == 0 else 30,
                "initial_horizon": 0,
                "shortest_path": [{"x": 0.0, "y": 0.0, "z": 0.0}],
                "shortest_path_length": 0.25 * (i + 1),
            }
        )
    return SimpleNamespace(episodes=eps, sha256="f" * 64, split="val")


def r2r_episodes(n=4):
    """R2R-task episodes on the corridor: the goal is x = l; the reference path is the lattice
    points the fake oracle walks, so its nDTW is exactly 1."""
    es = episodes(n=n)
    for i, ep in enumerate(es.episodes):
        l_ = ep["shortest_path_length"]
        k = int(round(l_ / 0.25))
        ep.update(
            {
                "task": "r2r",
                "object_type": "route",
                "target_instance_id": "",
                "goal_position": [l_, 0.0, 0.0],
                "reference_path": [[0.25 * j, 0.0, 0.0] for j in range(k + 1)],
                "instruction": f"walk {l_} m along the corridor ({i})",
            }
        )
        ep["instructions"] = [ep["instruction"]] * 3
    return es


def config(out, **kw) -> EvalConfig:
    """An in-process, quiet EvalConfig of the oracle on the corridor; ``kw`` overrides."""
    base = dict(out=out, env_id=ENV_ID, split="val", agent="oracle", workers=0, progress=False)
    base.update(kw)
    return EvalConfig(**base)


def strip_times(records):
    """Records without their wall-clock field (everything else is deterministic)."""
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


def truncate_after(path: Path, k: int) -> None:
    """Keep ``k`` lines of a JSONL file and half of the next: a run killed mid-write."""
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(b"".join(lines[:k]) + lines[k][: len(lines[k]) // 2])


def write_split(root: Path, n=4) -> None:
    """The corridor episodes as the ObjectNav ``val`` split of a data set root."""
    from vista_mani.envs.episodes.io import write_split as write

    write(root / "objectnav" / "val.jsonl.gz", episodes(n=n).episodes)


def read_lines(path: Path) -> list[dict]:
    """The JSON objects of a JSONL file, in order."""
    return [json.loads(line) for line in path.read_text().splitlines()]


# --------------------------------------------------------------------------- policies


class GarbagePolicy(BasePolicy):
    """Returns junk, then one valid action, then Stop."""

    JUNK = [None, "Jump", 17, -1, 2.5, "stop", {"a": 1}, True]

    def reset(self, task):
        super().reset(task)
        self.t = 0

    def act(self, observation):
        self.t += 1
        if self.t <= len(self.JUNK):
            return self.JUNK[self.t - 1]
        return np.int64(2) if self.t == len(self.JUNK) + 1 else "Stop"


class RaisingPolicy(BasePolicy):
    """Raises on episode ``raise_on`` after two steps, otherwise turns twice and stops."""

    def __init__(self, raise_on: str = "ep1"):
        self.raise_on = raise_on

    def reset(self, task):
        super().reset(task)
        self.eid, self.t = task.episode_id, 0

    def act(self, observation):
        self.t += 1
        if self.eid == self.raise_on and self.t > 2:
            raise ValueError("policy exploded")
        return "RotateLeft" if self.t <= 2 else "Stop"


class PeekingPolicy(BasePolicy):
    """Non-privileged: fails loudly if it ever sees a privileged key."""

    def act(self, observation):
        leaked = {"segmentation", "target_mask", "agent_pose", "oracle_action"} & set(observation)
        if leaked:
            raise AssertionError(f"privileged keys leaked: {sorted(leaked)}")
        return "Stop"


class InstructionPolicy(BasePolicy):
    """Checks that the instruction arrives in reset and in every observation; then stops at once."""

    def reset(self, task):
        super().reset(task)
        assert task.task == "r2r" and task.instruction.startswith("walk ")
        self.instruction = task.instruction

    def act(self, observation):
        assert observation["instruction"] == self.instruction
        return "Stop"
