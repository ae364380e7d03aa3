"""The RoboTHOR discrete action set (the one definition of the action indices and names) and the
pure-python motion model behind it.

Kept free of simulator imports so policies (which may only see public types) and the geometry code can
both use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "ACTIONS",
    "HORIZON_LIMITS_DEG",
    "LOOK_DOWN",
    "LOOK_UP",
    "MOVE_AHEAD",
    "ROTATE_LEFT",
    "ROTATE_RIGHT",
    "STOP",
    "AgentPose",
    "InvalidActionError",
    "action_index",
    "next_pose",
]

ACTIONS: tuple[str, ...] = ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Stop")
"""The action names in index order: action ``i`` is ``ACTIONS[i]``."""
MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, LOOK_UP, LOOK_DOWN, STOP = range(len(ACTIONS))
HORIZON_LIMITS_DEG: tuple[float, float] = (-30.0, 60.0)
"""LookUp/LookDown clamp the horizon (positive = down) to this range, as AI2-THOR does."""


class InvalidActionError(ValueError):
    """An action is neither an index in ``range(6)`` nor one of :data:`ACTIONS`."""


def action_index(action: int | str) -> int:
    """Map an action name or index to its index; raise :class:`InvalidActionError` otherwise."""
    if isinstance(action, bool):
        raise InvalidActionError(f"action {action!r} is a bool, not an action")
    if isinstance(action, str):
        if action in ACTIONS:
            return ACTIONS.index(action)
        raise InvalidActionError(f"action {action!r} is not one of {ACTIONS}")
    try:
        idx = int(action)
    except (TypeError, ValueError):
        raise InvalidActionError(f"action {action!r} is not an index or a name") from None
    if idx != action or not 0 <= idx < len(ACTIONS):
        raise InvalidActionError(f"action index {action!r} is not in range({len(ACTIONS)})")
    return idx


@dataclass(frozen=True)
class AgentPose:
    """Discrete agent state: floor position (x, y), yaw (deg, CCW from +x), horizon (deg, + = down)."""

    x: float
    y: float
    yaw: float
    horizon: float

    def as_list(self, z: float = 0.0) -> list[float]:
        return [self.x, self.y, z, self.yaw, self.horizon]


def next_pose(
    pose: AgentPose,
    action: int,
    *,
    step_size: float,
    rotate_deg: float,
    look_deg: float,
) -> AgentPose:
    """The pose an action *tries* to reach; collision checking is the caller's job (MoveAhead only)."""
    if action == MOVE_AHEAD:
        yaw = math.radians(pose.yaw)
        return AgentPose(
            round(pose.x + step_size * math.cos(yaw), 6),
            round(pose.y + step_size * math.sin(yaw), 6),
            pose.yaw,
            pose.horizon,
        )
    if action in (ROTATE_LEFT, ROTATE_RIGHT):
        sign = 1.0 if action == ROTATE_LEFT else -1.0
        return AgentPose(pose.x, pose.y, (pose.yaw + sign * rotate_deg) % 360.0, pose.horizon)
    if action in (LOOK_UP, LOOK_DOWN):
        sign = -1.0 if action == LOOK_UP else 1.0
        lo, hi = HORIZON_LIMITS_DEG
        return AgentPose(pose.x, pose.y, pose.yaw, min(hi, max(lo, pose.horizon + sign * look_deg)))
    if action == STOP:
        return pose
    raise InvalidActionError(f"action index {action!r} is not in range({len(ACTIONS)})")
