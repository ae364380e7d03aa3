"""Reference policies: ``random``, ``forward`` and the privileged ``oracle``.

They bracket the benchmark: ``oracle`` (shortest-path follower) shows what is achievable and catches
harness bugs (its success must be ~1), ``random`` and ``forward`` show what needs no perception of the
target at all (success ~0).
"""

from __future__ import annotations

import numpy as np

from vista_mani.agents.api import BasePolicy, TaskSpec
from vista_mani.envs.actions import ACTIONS, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, STOP


class RandomPolicy(BasePolicy):
    """Uniform over the six actions (Stop included), from a generator seeded with ``task.seed``.

    Options: ``include_stop: bool = True`` (False draws only the five motion actions, so the episode
    always runs to the step limit).
    """

    def __init__(self, include_stop: bool = True) -> None:
        self.include_stop = bool(include_stop)

    def act(self, observation: dict) -> int:
        n = len(ACTIONS) if self.include_stop else STOP  # Stop is the last action
        return int(self.rng.integers(0, n))


class ForwardPolicy(BasePolicy):
    """MoveAhead until blocked, then turn a random (seeded) way until the way ahead is clear. Never stops.

    Blocked means either of:

    - *obstacle ahead*: depth points, back-projected with the observation's ``intrinsics`` and
      ``camera_pose`` into the body frame, inside the corridor the agent would sweep
      (0 < x < ``clearance`` m, \\|y\\| < ``half_width`` m, ``min_height`` < z < 2 m). Without
      intrinsics the median depth of the central patch is compared with ``clearance`` instead;
    - *blocked move*: the last action was MoveAhead and the depth image did not change (a blocked
      MoveAhead does not move the agent), which catches low obstacles the camera cannot see.

    Options: ``clearance: float = 0.45``, ``half_width: float = 0.2``, ``min_height: float = 0.05``.
    """

    def __init__(self, clearance: float = 0.45, half_width: float = 0.2, min_height: float = 0.05):
        self.clearance = float(clearance)
        self.half_width = float(half_width)
        self.min_height = float(min_height)

    def reset(self, task: TaskSpec) -> None:
        super().reset(task)
        self._last_action: int | None = None
        self._last_depth: np.ndarray | None = None
        self._turn: int | None = None  # direction while escaping an obstacle
        self._turns = 0

    def obstacle_ahead(self, observation: dict) -> bool:
        depth = np.asarray(observation["depth"], dtype=np.float32)
        if depth.ndim == 3:
            depth = depth[..., 0]
        K = observation.get("intrinsics")
        T = observation.get("camera_pose")
        if K is None or T is None:
            h, w = depth.shape
            patch = depth[h * 2 // 5 : h * 3 // 5, w * 2 // 5 : w * 3 // 5]
            valid = patch[patch > 0]
            return bool(valid.size and np.median(valid) < self.clearance)
        K = np.asarray(K, dtype=np.float64)
        T = np.asarray(T, dtype=np.float64)
        h, w = depth.shape
        step = max(1, min(h, w) // 64)  # subsample: a coarse check is enough
        d = depth[::step, ::step].astype(np.float64)
        v, u = np.mgrid[0:h:step, 0:w:step]
        m = d > 0
        if not np.any(m):
            return False
        z = d[m]
        x = (u[m] + 0.5 - K[0, 2]) / K[0, 0] * z
        y = (v[m] + 0.5 - K[1, 2]) / K[1, 1] * z
        pts = T[:3, :3] @ np.stack([x, y, z]) + T[:3, 3:4]  # body frame: x fwd, y left, z up
        bx, by, bz = pts
        inside = (
            (bx > 0)
            & (bx < self.clearance)
            & (np.abs(by) < self.half_width)
            & (bz > self.min_height)
            & (bz < 2.0)
        )
        return bool(np.count_nonzero(inside) >= 3)

    def _move_was_blocked(self, observation: dict) -> bool:
        if self._last_action != MOVE_AHEAD or self._last_depth is None:
            return False
        depth = np.asarray(observation["depth"], dtype=np.float32)
        return depth.shape == self._last_depth.shape and bool(
            np.max(np.abs(depth - self._last_depth), initial=0.0) < 1e-3
        )

    def act(self, observation: dict) -> int:
        blocked = self._move_was_blocked(observation) or self.obstacle_ahead(observation)
        if blocked and self._turns < 12:
            if self._turn is None:
                self._turn = ROTATE_LEFT if self.rng.random() < 0.5 else ROTATE_RIGHT
            action = self._turn
            self._turns += 1
        else:  # clear ahead (or a full circle of turns found nothing better): go
            self._turn = None
            self._turns = 0
            action = MOVE_AHEAD
        self._last_action = action
        self._last_depth = np.array(observation["depth"], dtype=np.float32, copy=True)
        return action


class OraclePolicy(BasePolicy):
    """Privileged shortest-path follower: returns ``observation["oracle_action"]``.

    The environment computes that action from the true pose and the geodesic distance field: walk the
    shortest path to the nearest winning point, turn (and tilt) to face the target, then Stop. Its
    success on a split must be ~1; anything less is a harness bug.
    """

    privileged = True

    def act(self, observation: dict) -> int:
        if "oracle_action" not in observation:
            raise KeyError(
                "observation has no 'oracle_action': the oracle needs an env made with privileged=True"
            )
        return int(np.asarray(observation["oracle_action"]).reshape(-1)[0])
