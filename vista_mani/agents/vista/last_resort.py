"""Stage 3's last resort: when the step budget is about to run out, go back to the instance that
stage 2 rejected with the most doubt and Stop there instead of timing out.

Why: a timeout and a Stop at a wrong place both fail, so a Stop at a rejected instance can only
turn a failure into a success, and it does whenever the rejection was wrong. The crop verifier
rejects some true goals (small ones seen from odd angles, unseen palettes around them), and after a
wrong rejection the agent searched on until the budget ended. The last resort waits until the
remaining steps only just suffice to walk back (``detour`` x the straight-line distance at
``step_m`` per step, plus ``margin`` steps to turn, face and stop), so it never cuts short a search
that might still find the goal, and it does nothing while a confirmed instance is still to try.
The constants are derived, not tuned: the agent's 0.25 m step, a 1.5 detour factor for paths
around furniture, 12 turns for a full look around plus the three facing turns and the Stop.
"""

from __future__ import annotations

from vista_mani.agents.nav.goal_map import REJECTED, GoalMap
from vista_mani.agents.nav.mapping import Pose2D


class LastResort:
    """Which rejected instance to restore, and when (see the module docstring)."""

    def __init__(
        self, enabled: bool = True, step_m: float = 0.25, detour: float = 1.5, margin: int = 16
    ) -> None:
        self.enabled, self.step_m, self.detour, self.margin = enabled, step_m, detour, margin
        self.reset(None)

    def reset(self, max_steps: int | None) -> None:
        self.max_steps = max_steps
        self.rejected: dict[int, float] = {}  # instance id -> stage 2's p(goal) when rejected
        self.active: int | None = None  # the restored instance the agent now goes for

    def note_reject(self, instance_id: int, p_goal: float) -> None:
        """Stage 2 rejected this instance at a Stop with this p(goal) (-1 without a verifier)."""
        self.rejected[instance_id] = float(p_goal)

    def steps_back(self, goal_map: GoalMap, instance_id: int, pose: Pose2D) -> float:
        inst = goal_map.instance(instance_id)
        return self.detour * inst.distance(pose) / self.step_m + self.margin

    def due(self, t: int, goal_map: GoalMap, pose: Pose2D) -> int | None:
        """At step ``t``: restore the most doubtful rejected instance as confirmed when the budget
        only just allows going back to it; its id, or None."""
        if (
            not (self.enabled and self.rejected)
            or self.active is not None
            or self.max_steps is None
        ):
            return None
        live = {
            k: p
            for k, p in self.rejected.items()
            if (i := goal_map.instance(k)) is not None and i.state == REJECTED
        }
        if not live or goal_map.targets(pose):
            return None
        best = max(live, key=lambda k: (live[k], -k))
        if self.max_steps - t > self.steps_back(goal_map, best, pose):
            return None
        goal_map.restore(best)
        self.active = best
        return best
