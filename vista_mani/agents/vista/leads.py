"""Stage 3's follow-up of a "look closer": the place of a goal instance that the goal map forgot
before the agent looked at it from close by.

Why: a small goal seen once from 1-2.5 m is a one-frame candidate; when the next frame, from closer
or turned a little, misses it, the goal map's negative evidence erases it (which is what keeps one
spurious frame from becoming a target), and the explorer then leads the agent elsewhere. On the
repainted held-out TRAIN set (``python -m vista_mani.offline.heldout --per-apartment 12 --episode 4
5 --repaint``) that was 4 of VISTA's 7 timeouts, in apartments where ``cow`` found the goal in 51-104
steps. The agent chose to approach the instance, so the place is worth one close look: the lead is
a copy of the instance, approached and faced like any target, and dropped after that look (a miss
from close by is real evidence), when the goal map sees an instance again (which then takes over),
after ``patience`` steps, or when it cannot be reached. Each place is followed up once.

Off by default (VISTA option ``leads``): on those 144 held-out episodes it won 4 and lost 7 (SR
88.9 -> 86.8; the lost ones followed leads of false detections and ran out of steps), while the
localizer's 2x look at the frame's centre (``zoom``, :mod:`vista_mani.agents.localizers.zoom`)
removed the same timeouts by detecting the goal again (SR 88.9 -> 91.7). With ``zoom`` on, leads
won 0 and lost 1 of the first 44 episodes; the run was stopped there.
"""

from __future__ import annotations

import math
from dataclasses import replace

from vista_mani.agents.nav.goal_map import CONFIRMED, GoalInstance, GoalMap

LEAD_ID = -1
"""The id the lead's instance copy carries (goal-map ids are positive)."""


class Leads:
    """The forgotten instance to look at from close by (see the module docstring)."""

    def __init__(self, enabled: bool = True, patience: int = 40, radius: float = 0.5) -> None:
        self.enabled, self.patience, self.radius = bool(enabled), int(patience), float(radius)
        self.reset()

    def reset(self) -> None:
        self.chosen: GoalInstance | None = None  # the instance stage 3 last chose to approach
        self.lead: GoalInstance | None = None  # its copy, once the goal map forgot it
        self.since = -1
        self.looked: list[tuple[float, float]] = []  # places followed up already
        self.followed = 0  # leads taken up this episode

    def note(self, inst: GoalInstance) -> None:
        """Stage 3 chose to approach ``inst``; a new choice replaces an older one or a lead."""
        if not self.enabled or inst.id == LEAD_ID:
            return
        self.chosen, self.lead = inst, None

    def pursue(self, goal_map: GoalMap, t: int) -> GoalInstance | None:
        """With no instance to approach at step ``t``: the lead to follow up, or None."""
        if not self.enabled:
            return None
        c = self.chosen
        if self.lead is None and c is not None and goal_map.instance(c.id) is None:
            xy = (float(c.centroid[0]), float(c.centroid[1]))
            self.chosen = None
            if all(math.dist(xy, p) >= self.radius for p in self.looked):
                self.lead = replace(c, id=LEAD_ID, state=CONFIRMED, xy=c.xy.copy())
                self.since, self.followed = t, self.followed + 1
        if self.lead is not None and t - self.since > self.patience:
            self.done()
        return self.lead

    def done(self) -> None:
        """The lead was looked at from close by, or given up: never follow this place again."""
        if self.lead is not None:
            self.looked.append((float(self.lead.centroid[0]), float(self.lead.centroid[1])))
        self.lead = None
