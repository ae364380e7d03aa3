"""What the episode loop observes of an episode, read from the env's ``info`` after reset and after
every step: the scorers' input (the policy never sees ``info``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _host(v: Any) -> np.ndarray:
    """``v`` as a numpy array; a torch tensor (on the GPU too: a batched env's info) copied to
    the host first, which ``np.asarray`` alone refuses for a CUDA tensor."""
    if hasattr(v, "detach") and hasattr(v, "cpu"):
        v = v.detach().cpu().numpy()
    return np.asarray(v)


def info_scalar(info: Mapping[str, Any], key: str, default: Any = None) -> Any:
    """``info[key]`` as a python scalar; ``default`` when missing (``KeyError`` without a default)."""
    if key not in info:
        if default is None:
            raise KeyError(f"env info has no {key!r}")
        return default
    v = _host(info[key]).reshape(-1)
    return v[0].item() if v.size else default


def info_pose(info: Mapping[str, Any]) -> list[float]:
    """``info["agent_pose"]`` as [x, y, z, yaw_deg, horizon_deg], rounded to 6 decimals."""
    p = np.asarray(_host(info["agent_pose"]), dtype=np.float64).reshape(-1)
    if p.size != 5:
        raise ValueError(f"info['agent_pose'] must have 5 values [x,y,z,yaw,horizon], got {p.size}")
    return [round(float(v), 6) for v in p]


@dataclass
class Trajectory:
    """Per observation (reset, then each step): the pose, the geodesic distance to the goal and the
    horizontal distance to the target; whether the target was ever in view; the action counts."""

    poses: list[list[float]] = field(default_factory=list)
    geodesic: list[float] = field(default_factory=list)
    horizontal: list[float] = field(default_factory=list)
    target_ever_seen: bool = False
    steps: int = 0
    """Actions taken, valid or not."""
    invalid_actions: int = 0

    def observe(self, info: Mapping[str, Any]) -> None:
        """Append the state in ``info`` (after reset or a step)."""
        self.poses.append(info_pose(info))
        self.geodesic.append(float(info_scalar(info, "distance_to_goal")))
        self.horizontal.append(float(info_scalar(info, "horizontal_distance")))
        self.target_ever_seen = self.target_ever_seen or bool(
            info_scalar(info, "target_in_view", False)
        )

    def repeat_last(self) -> None:
        """An invalid action: nothing happened, so the last state repeats."""
        self.invalid_actions += 1
        self.poses.append(list(self.poses[-1]))
        self.geodesic.append(self.geodesic[-1])
        self.horizontal.append(self.horizontal[-1])

    @property
    def positions(self) -> list[list[float]]:
        """The [x, y, z] of each pose."""
        return [p[:3] for p in self.poses]
