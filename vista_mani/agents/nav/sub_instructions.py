"""Sub-instructions: the ordered steps of an R2R-style route instruction, as an agent acts on them.

Why a type of its own: the parser (:mod:`.route_parser`) produces them from the public instruction
text, the progress monitor (:mod:`.route_progress`) tracks which one is current, and the pages score
a parser by comparing them with the data sets' gold labels (``sub_instructions`` in the R2R episode
files, written by the instruction generator). All three must agree on one form.

Kinds and their fields (unused fields are ``None``):

* ``turn``: ``direction`` in :data:`DIRECTIONS` ("turn around", "take a sharp left");
* ``leave``: ``room`` ("leave the kitchen");
* ``enter``: ``room`` ("go through the doorway into the living room", "enter the office");
* ``pass``: ``landmark`` and ``side`` in :data:`SIDES` or None ("keep the red sofa on your left");
* ``stop``: ``landmark`` and ``room`` or None ("stop beside the vase in the bedroom").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

KINDS: tuple[str, ...] = ("turn", "leave", "enter", "pass", "stop")
DIRECTIONS: tuple[str, ...] = ("left", "right", "around", "sharp left", "sharp right")
SIDES: tuple[str, ...] = ("left", "right")
FIELDS: tuple[str, ...] = ("direction", "room", "landmark", "side")


@dataclass(frozen=True)
class SubInstruction:
    """One step of a route instruction (see the module docstring for the fields of each kind)."""

    kind: str
    direction: str | None = None
    room: str | None = None
    landmark: str | None = None
    side: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"SubInstruction: kind {self.kind!r} is not one of {KINDS}")
        if self.direction is not None and self.direction not in DIRECTIONS:
            raise ValueError(f"SubInstruction: direction {self.direction!r} not in {DIRECTIONS}")
        if self.side is not None and self.side not in SIDES:
            raise ValueError(f"SubInstruction: side {self.side!r} not in {SIDES}")

    @classmethod
    def from_dict(cls, d: dict) -> SubInstruction:
        """From a gold label or a JSON record (extra keys such as ``clause`` are ignored)."""
        return cls(str(d["kind"]), **{f: d.get(f) for f in FIELDS})

    def to_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        """A short readable form for traces and pages ("pass red sofa (left)")."""
        arg = self.direction or self.landmark or self.room or ""
        extra = []
        if self.kind == "pass" and self.side:
            extra.append(self.side)
        if self.kind == "stop" and self.room:
            extra.append(f"in {self.room}")
        return f"{self.kind} {arg}" + (f" ({', '.join(extra)})" if extra else "")
