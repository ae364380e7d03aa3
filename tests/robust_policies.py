"""Misbehaving policies for the runner's robustness tests (tests/test_runner_robust.py).

Spawned workers import them by name (``robust_policies:<Class>``: the workers inherit the test
process's ``sys.path``). Every one turns left twice and stops unless the episode is the one it is told
to misbehave on, so the other episodes' records match a well-behaved run.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from vista_mani.agents import BasePolicy


def spec(name: str) -> str:
    """The agent spec of a policy class defined here."""
    return f"{__name__}:{name}"


class _TwoTurns(BasePolicy):
    """Turns left twice, then stops; ``misbehave(t)`` runs before each act on the chosen episode."""

    def __init__(self, on: str = "ep1", after: int = 2):
        self.on, self.after = on, after

    def reset(self, task):
        super().reset(task)
        self.eid, self.t = task.episode_id, 0

    def act(self, observation):
        self.t += 1
        if self.eid == self.on and self.t > self.after:
            return self.misbehave()
        return "RotateLeft" if self.t <= 2 else "Stop"

    def misbehave(self):
        raise NotImplementedError


class SleepyPolicy(_TwoTurns):
    """Hangs forever in ``act`` on episode ``on`` after ``after`` steps."""

    def misbehave(self):
        while True:
            time.sleep(3600)


class ExitingPolicy(_TwoTurns):
    """Kills its own process (``os._exit(7)``) on episode ``on`` after ``after`` steps."""

    def misbehave(self):
        os._exit(7)


class _BadStr(str):
    def __str__(self):
        raise ValueError("this action has no string")


class MischiefPolicy(BasePolicy):
    """One misdeed per episode id: ``die`` calls ``os._exit(7)`` in act, ``exit`` raises SystemExit in act, ``interrupt`` raises
    KeyboardInterrupt in reset, ``unreadable`` returns an action whose ``str()`` raises, ``junk``
    returns documented invalid actions (counted, not an error); any other id behaves."""

    def reset(self, task):
        super().reset(task)
        self.eid, self.t = task.episode_id, 0
        if self.eid == "interrupt":
            raise KeyboardInterrupt

    def act(self, observation):
        self.t += 1
        if self.t > 2:
            if self.eid == "die":
                os._exit(7)
            if self.eid == "exit":
                raise SystemExit(4)
            if self.eid == "unreadable":
                return _BadStr("Stop")
            if self.eid == "junk" and self.t <= 4:
                return [None, np.float32(2.0)][self.t - 3]
        return "RotateLeft" if self.t <= 2 else "Stop"


class LeakyPolicy(_TwoTurns):
    """Keeps ``mb`` MiB more (written, so resident) after every episode: a memory leak."""

    def __init__(self, mb: int = 100):
        super().__init__(on="", after=0)
        self.mb, self.ballast = mb, []

    def reset(self, task):
        super().reset(task)
        self.ballast.append(np.ones(self.mb * 2**20 // 8))


class PidPolicy(SleepyPolicy):
    """Writes its process id to ``<pid_dir>/<pid>`` when built; hangs on episodes in ``hang``."""

    def __init__(self, pid_dir: str = "", hang: str = "ep4,ep5"):
        super().__init__(on="", after=0)
        self.hang = set(hang.split(","))
        Path(pid_dir, str(os.getpid())).touch()

    def reset(self, task):
        super().reset(task)
        if self.eid in self.hang:
            self.on = self.eid
