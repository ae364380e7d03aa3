"""What furniture each room type gets, in placement order, and the rule that places each piece.

A plan is a list of :class:`PlanStep`; a rule that refers to another piece (``of``) names its index in
the same plan. A step whose probability draw fails, or whose referenced piece is missing, is skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AgainstWall:
    """Back against a random wall of the room."""


@dataclass(frozen=True)
class AcrossFrom:
    """Against the wall opposite the one piece ``of`` stands at (80 % of the tries), else any wall."""

    of: int


@dataclass(frozen=True)
class InFrontOf:
    """In front of piece ``of``: a chair tucked in at a desk (facing it), a coffee table before a sofa."""

    of: int


@dataclass(frozen=True)
class AtSideOf:
    """At a long side of piece ``of`` (a dining table), facing it."""

    of: int


@dataclass(frozen=True)
class InCentre:
    """Free-standing in the room, axis-aligned, away from the walls where the room allows."""


PlacementRule = AgainstWall | AcrossFrom | InFrontOf | AtSideOf | InCentre
#: Rules that back a piece against a wall (the chosen side is remembered for :class:`AcrossFrom`).
WALL_RULES = (AgainstWall, AcrossFrom)


@dataclass(frozen=True)
class PlanStep:
    """One piece of a room's plan: furniture type, placement rule, probability, role (sizes, variant)."""

    ftype: str
    rule: PlacementRule
    prob: float = 1.0
    role: str | None = None


def furniture_plan(room_type: str, rng: np.random.Generator, studio: bool) -> list[PlanStep]:
    """The plan of one room; a bedroom draws whether it has a desk corner, a studio adds a kitchen."""
    if room_type == "living_room":
        plan = [
            PlanStep("sofa", AgainstWall()),
            PlanStep("tv_stand", AcrossFrom(of=0)),
            PlanStep("table", InFrontOf(of=0), 0.9, "coffee"),
            PlanStep("shelf", AgainstWall(), 0.9),
        ]
        if studio:
            plan += [
                PlanStep("counter", AgainstWall(), 0.9, "kitchen"),
                PlanStep("desk", AgainstWall(), 0.5),
            ]
        plan += [PlanStep("chair", AgainstWall(), 0.5, "armchair")]
        return plan
    if room_type == "kitchen":
        return [
            PlanStep("counter", AgainstWall(), 1.0, "kitchen"),
            PlanStep("counter", AgainstWall(), 0.6, "kitchen"),
            PlanStep("table", InCentre(), 0.9, "dining"),
            PlanStep("chair", AtSideOf(of=2), 0.9),
            PlanStep("chair", AtSideOf(of=2), 0.7),
            PlanStep("shelf", AgainstWall(), 0.3),
        ]
    if room_type == "bedroom":
        plan = [PlanStep("bed", AgainstWall()), PlanStep("dresser", AgainstWall())]
        if rng.random() < 0.5:
            plan += [
                PlanStep("desk", AgainstWall()),
                PlanStep("chair", InFrontOf(of=2), 0.8),
                PlanStep("shelf", AgainstWall(), 0.3),
            ]
        else:
            plan += [PlanStep("shelf", AgainstWall())]
        return plan
    if room_type == "office":
        return [
            PlanStep("desk", AgainstWall()),
            PlanStep("chair", InFrontOf(of=0)),
            PlanStep("shelf", AgainstWall()),
            PlanStep("shelf", AgainstWall(), 0.4),
            PlanStep("chair", AgainstWall(), 0.3, "armchair"),
        ]
    # bathroom
    return [
        PlanStep("counter", AgainstWall(), 1.0, "vanity"),
        PlanStep("shelf", AgainstWall(), 0.8),
    ]
