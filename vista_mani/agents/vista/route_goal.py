"""The immediate goal of VISTA's dynamic imagination on a route: the current sub-instruction's place.

Why: on a route the seed's dynamic mode imagines the *next* sub-goal (the room to enter, the
landmark to pass) and inpaints the current view with it, while static mode keeps the final goal's
image. The current sub-instruction (:class:`~vista_mani.agents.nav.route_progress.RouteProgress`)
says what comes next; this module turns it into a noun and a caption in the imagination data's
grammar ("a living room with a sofa"), so the diffusion model gets the kind of text it was trained
on.

Rule: from the current sub-instruction on, the first one that names a place: ``pass`` and
``stop`` name a landmark, ``enter`` a room; ``leave`` and ``turn`` name none (the next named place
is where they lead). A landmark's room is the one the instruction says (``stop ... in the
kitchen``), else the train captions' room of its furniture noun (``room_of_furniture`` of
``caption_priors.json``); a room's furniture is the first furniture noun whose room it is. When no
place is left (a route that ends in a bare ``stop``), the final goal's static caption is used.
"""

from __future__ import annotations

from collections.abc import Sequence

from vista_mani.agents.nav.sub_instructions import SubInstruction
from vista_mani.agents.vista.captions.template import _FURNITURE, article


def _furniture_noun(landmark: str) -> str | None:
    words = f" {landmark.lower()}"
    return next((f for f in _FURNITURE if words.endswith(" " + f.lower())), None)


def next_place(steps: Sequence[SubInstruction], index: int) -> SubInstruction | None:
    """The first sub-instruction from ``index`` on that names a landmark or a room to enter."""
    for s in steps[max(0, index) :]:
        if s.kind in ("pass", "stop") and s.landmark:
            return s
        if s.kind == "enter" and s.room:
            return s
    return None


def route_immediate(
    steps: Sequence[SubInstruction], index: int, room_of_furniture: dict[str, str]
) -> tuple[str, str]:
    """(the place, its caption) for dynamic imagination at sub-instruction ``index``; ("", "")
    when no place is left (the caller then imagines the final goal)."""
    place = next_place(steps, index)
    if place is None:
        return "", ""
    if place.kind == "enter":
        room = place.room or "room"
        furn = next((f for f in _FURNITURE if room_of_furniture.get(f) == room), None)
        caption = f"{article(room)} with {article(furn)}" if furn else article(room)
        return room, caption
    lm = place.landmark or ""
    noun = _furniture_noun(lm)
    room = place.room or (room_of_furniture.get(noun, "room") if noun else "room")
    return lm, f"{article(room)} with {article(lm)}"
