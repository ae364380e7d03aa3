"""The navigational chain-of-thought interface: structured prompt in, reasoning trace and action out.

Every reasoner backend (``rules``, ``hf``, ``openai``) reads one :class:`ReasoningInput` and returns
one :class:`ReasoningOutput`. The prompt text (:func:`build_prompt`) and the answer parser
(:func:`parse_response`) are shared, so the LM backends see exactly the same text, and the traces
used to fine-tune the ``hf`` backend are written in exactly the format it must produce.

The three stages (the seed's navigational CoT):

1. **goal grounding**: what the goal is and which imagined cues stand for it;
2. **perceptual verification**: which candidate the attention map / detections support;
3. **decision justification**: why the chosen candidate (or Stop) is the next step.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

STAGES = ("goal grounding", "perceptual verification", "decision justification")
STOP = "STOP"
EXPLORE = "EXPLORE"
CLOSER = "CLOSER"
KINDS = ("frontier", "instance", "explore", "stop", "closer")
"""What a candidate is: a frontier to explore, a goal-map instance to approach, the explore
option against the instances, Stop at a verified instance, or a closer look instead of Stop."""
VERDICTS = ("accept", "closer", "reject")
"""Stage 2's verdict on an instance or a Stop: trust it, look again from closer / another
viewpoint, or give it up."""


class ReasonerError(ValueError):
    """Unknown backend, bad option, unreachable endpoint or unloadable model (message says which)."""


@dataclass(frozen=True)
class Candidate:
    """One option: a letter key ("A".."D") for a frontier or an instance, ``EXPLORE``, ``STOP``."""

    key: str
    description: str
    cues: tuple[tuple[str, float], ...] = ()
    """Numeric cues behind the description (attention, commonsense, distance_m, ...) for the
    ``rules`` backend; the LM backends read the description text only."""
    kind: str = "frontier"
    """One of :data:`KINDS`."""

    def cue(self, name: str, default: float = 0.0) -> float:
        return dict(self.cues).get(name, default)


@dataclass(frozen=True)
class ReasoningInput:
    instruction: str
    candidates: tuple[Candidate, ...]
    attention: str = ""
    """Textual summary of A_t, e.g. "the mask highlights the left side of the view (12 % of pixels)"."""
    depth: str = ""
    map: str = ""
    history: tuple[str, ...] = ()
    mode: str = "static"
    """The scheduler's imagination mode this step (static / dynamic)."""
    caption: str = ""
    decision: str = "explore"
    """Which decision this is: ``explore`` (choose a frontier), ``approach`` (an instance or keep
    exploring) or ``stop`` (Stop at a verified instance or look closer)."""
    immediate: str = ""
    """The immediate goal of dynamic imagination (furniture the goal is likely near), if any."""

    @property
    def keys(self) -> list[str]:
        return [c.key for c in self.candidates]


@dataclass
class ReasoningOutput:
    choice: str
    probs: dict[str, float]
    trace: dict[str, str] = field(default_factory=dict)
    text: str = ""
    backend: str = ""
    verdicts: dict[str, str] = field(default_factory=dict)
    """Stage 2's verdict (:data:`VERDICTS`) per instance / Stop candidate key."""

    def entropy(self) -> float:
        """Normalised entropy of ``probs`` in [0, 1] (the scheduler's uncertainty term)."""
        p = [v for v in self.probs.values() if v > 0]
        if len(self.probs) < 2:
            return 0.0
        return -sum(v * math.log(v) for v in p) / math.log(len(self.probs))


class Reasoner:
    """Base class of reasoner backends."""

    name = "base"

    def reason(self, inp: ReasoningInput, cot: bool = True) -> ReasoningOutput:
        raise NotImplementedError

    def describe(self) -> dict:
        return {"backend": self.name}


SYSTEM = (
    "You are the navigation reasoner of a robot that searches a home for a described object. "
    "Choose the next candidate, or STOP only when the object is within one metre and in view."
)


def build_prompt(inp: ReasoningInput, cot: bool = True) -> str:
    """The user prompt shared by every LM backend (and by the fine-tuning traces)."""
    lines = [f"Instruction: {inp.instruction}"]
    if inp.decision != "explore":
        lines.append(f"Decision: {inp.decision}")
    if inp.caption:
        lines.append(f"Imagined goal ({inp.mode} imagination): {inp.caption}")
    if inp.immediate:
        lines.append(f"Immediate goal: the {inp.immediate}")
    if inp.attention:
        lines.append(f"Attention map: {inp.attention}")
    if inp.depth:
        lines.append(f"Depth: {inp.depth}")
    if inp.map:
        lines.append(f"Map: {inp.map}")
    if inp.history:
        lines.append("History: " + "; ".join(inp.history[-5:]))
    lines.append("Candidates:")
    lines += [f"{c.key}. {c.description}" for c in inp.candidates]
    if cot:
        lines.append(
            "Reason in three stages, one line each, then answer with one candidate key:\n"
            "Goal grounding: ...\nPerceptual verification: ...\nDecision justification: ...\n"
            "Answer: <key>"
        )
    else:
        lines.append("Answer with one candidate key only.\nAnswer: <key>")
    return "\n".join(lines)


def format_response(trace: dict[str, str], choice: str, cot: bool = True) -> str:
    """The answer text in the exact format :func:`parse_response` reads (used for fine-tuning)."""
    lines = [f"{s.capitalize()}: {trace.get(s, '')}" for s in STAGES] if cot else []
    return "\n".join([*lines, f"Answer: {choice}"])


_ANSWER = re.compile(r"answer\s*[:\-]\s*\**\s*([A-Za-z]+)", re.I)


def parse_response(text: str, keys: list[str]) -> tuple[dict[str, str], str | None]:
    """(trace per stage, chosen key or None). The last "Answer: X" with a valid key wins; failing
    that, a lone valid key on the last non-empty line."""
    trace = {}
    for s in STAGES:
        m = re.search(rf"{s}\s*:\s*(.+)", text, re.I)
        if m:
            trace[s] = m.group(1).strip()
    valid = {k.upper(): k for k in keys}
    choice = None
    for m in _ANSWER.finditer(text):
        k = m.group(1).upper()
        if k in valid:
            choice = valid[k]
    if choice is None:
        lines = [ln.strip(" .*") for ln in text.strip().splitlines() if ln.strip()]
        if lines and lines[-1].upper() in valid:
            choice = valid[lines[-1].upper()]
    return trace, choice
