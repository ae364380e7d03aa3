"""Stage 3's step in before Stop: when part of the verified detection lies beyond reach, one more
MoveAhead towards it first.

Why: the goal map verifies an instance when the median horizontal distance of its detected pixels
is below ``stop_distance`` (:meth:`GoalMap.verify`). A learned mask that bleeds onto the front of
the table a small goal stands on puts that median at 0.8 m while the goal itself, at the far part
of the mask, is 1.1-1.3 m away: success needs < 1.0 m to its surface. On the held-out TRAIN sets
of issue 14 (``python -m vista_mani.offline.heldout --per-apartment 12 --episode 4 5 --repaint``
and ``--episode 6``) that was 4 of VISTA's 15 wrong-place stops (an alarm clock three times, a
mug), each 0.03-0.26 m (geodesic) short of a winning cell, with the mask's 0.9 quantile at
1.3-1.4 m. So before Stop the agent steps in, at most ``steps`` times per instance, while the
detection's ``far_quantile`` distance is >= ``stop_distance`` + one step (less is the fringe a
mask has on the wall or floor behind a goal within reach), the nearest detected point stays
>= ``min_gap`` after the step (a goal right in front would leave the view) and the map says the
step is safe; each step in is followed by a new close look (stage 2 again) before Stop.

Chosen on those sets and two fresh ones (``--episode 7``, 72 unpainted; ``--episode 8
--repaint``, 72): with a far threshold of ``stop_distance`` alone the agent stepped in in 116 of
288 episodes, won 3 and lost none, at 2.5-3.2 SPL points on the fresh sets; every win had the far
part at >= 1.30 m and no step in below 1.2 m won, hence the extra step. With it: 46 of the 288
trajectories change, 3 won (SR 91.7 -> 93.1, 93.1 -> 94.4, 95.8 -> 95.8), none lost, SPL +0.5,
-0.3, -1.7. On by default (VISTA option ``reach``; part of stage 3, so off with ``cot=false``).
"""

from __future__ import annotations

import math

import numpy as np

from vista_mani.agents.nav.goal_map import FrameEvidence
from vista_mani.agents.nav.mapping import OccupancyMap, Pose2D
from vista_mani.agents.nav.planning import PlanGrid, PlannerConfig


class Reach:
    """How many steps in each instance got this episode (see the module docstring)."""

    def __init__(
        self,
        enabled: bool = True,
        steps: int = 2,
        far_quantile: float = 0.9,
        min_gap: float = 0.35,
        stop_distance: float = 0.95,
        step_size: float = 0.25,
    ) -> None:
        self.enabled, self.steps = bool(enabled), int(steps)
        self.far_quantile, self.min_gap = float(far_quantile), float(min_gap)
        self.stop_distance, self.step_size = float(stop_distance), float(step_size)
        self.reset()

    def reset(self, step_size: float | None = None) -> None:
        """A new episode; ``step_size``: its preset's MoveAhead length (default: unchanged)."""
        if step_size is not None:
            self.step_size = float(step_size)
        self.taken: dict[int, int] = {}  # instance id -> steps in so far
        self.why = ""  # the distances behind the last step in, for the trace

    @property
    def total(self) -> int:
        """Steps in taken this episode."""
        return sum(self.taken.values())

    def wanted(self, distances: np.ndarray, instance_id: int) -> bool:
        """The pure rule on the horizontal distances of the instance's detected pixels."""
        if not self.enabled or len(distances) == 0:
            return False
        if self.taken.get(instance_id, 0) >= self.steps:
            return False
        far = float(np.quantile(distances, self.far_quantile))
        beyond = far >= self.stop_distance + self.step_size  # a step beyond reach, not a fringe
        return beyond and float(np.min(distances)) - self.step_size >= self.min_gap

    def step_in(
        self,
        instance_id: int,
        evidence: FrameEvidence,
        pose: Pose2D,
        occupancy: OccupancyMap,
        planner: PlannerConfig,
    ) -> bool:
        """Whether to MoveAhead before Stop now (counted as taken when True)."""
        pts = evidence.points[evidence.owner == instance_id]
        d = np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y)
        if not self.wanted(d, instance_id):
            return False
        step = self.step_size
        end = [pose.x + step * math.cos(pose.yaw_rad), pose.y + step * math.sin(pose.yaw_rad)]
        grid = PlanGrid(occupancy, planner)
        if not bool(grid.moves_ok(np.array([[pose.x, pose.y]]), np.array([end]))[0]):
            return False
        self.taken[instance_id] = self.taken.get(instance_id, 0) + 1
        q = np.quantile(d, [0.0, 0.5, self.far_quantile])
        self.why = f"the detection spans {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} m"
        return True
