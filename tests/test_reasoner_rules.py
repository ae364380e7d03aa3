"""The ``rules`` reasoner: its verification stage changes decisions; cot=false scores raw cues."""

from __future__ import annotations

import math

from vista_mani.agents.nav.goal_grounding import ground_instruction
from vista_mani.agents.vista.reasoning.base import STAGES, Candidate, ReasoningInput
from vista_mani.agents.vista.reasoning.rules import RulesReasoner


def _inp(evidence_a: float) -> ReasoningInput:
    a = Candidate("A", "left", (("attention", 0.5), ("evidence", evidence_a), ("distance_m", 2.0)))
    b = Candidate("B", "right", (("attention", 0.35), ("evidence", 0.3), ("distance_m", 2.0)))
    return ReasoningInput(instruction="the red mug", candidates=(a, b), caption="a mug")


def test_verification_discounts_uncorroborated_attention():
    r = RulesReasoner()
    # A has more attention but the text detector does not see it there: the CoT path distrusts it
    out = r.reason(_inp(evidence_a=0.0), cot=True)
    raw = r.reason(_inp(evidence_a=0.0), cot=False)
    assert out.choice == "B" and raw.choice == "A"
    assert "does not confirm A" in out.trace[STAGES[1]]
    assert raw.trace == {} and math.isclose(sum(raw.probs.values()), 1.0)
    # corroborated: both paths agree
    assert r.reason(_inp(evidence_a=0.4), cot=True).choice == "A"
    assert set(out.trace) == set(STAGES)


def test_goal_grounding_of_route_instructions():
    g = ground_instruction(
        "Leave the kitchen and go by the sofa. Stop beside the red chair in the bedroom."
    )
    assert (g.landmark, g.room, g.rule) == ("red chair", "bedroom", "stop clause")
    g = ground_instruction("Walk past the shelf, then halt near the open-base counter")
    assert (g.landmark, g.room) == ("open-base counter", None)
    assert ground_instruction("Go to the lamp.").rule == "last noun phrase"
    for bad in ("", "   "):
        try:
            ground_instruction(bad)
        except ValueError as e:
            assert "empty" in str(e)
        else:
            raise AssertionError("an empty instruction must raise")
