"""Goal grounding for route instructions: the landmark (and room) an R2R-style instruction ends at.

Why: a goal-seeking agent (CoW, VISTA) searches for *one* thing. A route instruction ("Leave the
kitchen, go by the sofa, and stop beside the red armchair in the living room") names several; the
one that decides success is the last, stopping clause. The parser reads only the public instruction
text, so it is not privileged. It recognises the stopping verbs of this project's instruction
generator (``vista_mani.envs.episodes.language.instructions``: stop / wait / halt + beside / next to / by / near /
when you reach) and, failing those, the last "the <noun phrase>" of the text.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_STOP = re.compile(
    r"\b(?:stop|wait|halt)\s+(?:beside|next to|by|near|at|when you reach|when you get to)\s+"
    r"(?:the\s+)?(?P<lm>[^.,;]+?)(?:\s+in\s+the\s+(?P<room>[a-z ]+?))?\s*(?:[.,;]|$)",
    re.IGNORECASE,
)
_LAST_THE = re.compile(r"\bthe\s+([^.,;]+?)\s*(?:[.,;]|$)", re.IGNORECASE)


@dataclass(frozen=True)
class GroundedGoal:
    """``landmark``: the noun phrase to search for ("red armchair"); ``room``: where, if said."""

    landmark: str
    room: str | None
    rule: str  # "stop clause" or "last noun phrase": which rule found it (recorded in traces)


def ground_instruction(instruction: str) -> GroundedGoal:
    """The goal landmark of a route instruction (see the module docstring).

    Raises ValueError on an empty instruction or one with no noun phrase at all."""
    text = " ".join(str(instruction or "").split())
    if not text:
        raise ValueError("goal grounding: the instruction is empty")
    hits = list(_STOP.finditer(text))
    if hits:
        m = hits[-1]
        room = m.group("room")
        return GroundedGoal(
            m.group("lm").strip().lower(), room.strip().lower() if room else None, "stop clause"
        )
    hits = list(_LAST_THE.finditer(text))
    if hits:
        return GroundedGoal(hits[-1].group(1).strip().lower(), None, "last noun phrase")
    raise ValueError(f"goal grounding: no noun phrase in instruction {text!r}")
