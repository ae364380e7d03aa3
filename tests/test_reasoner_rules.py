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


def _stop(agreement: float, memory: float = -1.0, attempts: int = 0) -> ReasoningInput:
    stop = Candidate(
        "STOP",
        "stop",
        (("agreement", agreement), ("memory", memory), ("attempts", float(attempts))),
        kind="stop",
    )
    closer = Candidate("CLOSER", "look closer", (), kind="closer")
    return ReasoningInput(instruction="mug", candidates=(stop, closer), decision="stop")


def test_stop_happens_only_when_stage_two_accepts():
    r = RulesReasoner(reject_support=0.1)
    assert r.reason(_stop(0.8)).choice == "STOP"
    low = r.reason(_stop(0.0))
    assert low.choice == "CLOSER" and low.verdicts["STOP"] == "closer"
    # after the closer looks: a filter that still sees nothing rejects, a lukewarm one accepts
    assert r.reason(_stop(0.0, attempts=2)).verdicts["STOP"] == "reject"
    assert r.reason(_stop(0.2, attempts=2)).choice == "STOP"
    assert r.reason(_stop(0.0, memory=0.9)).choice == "STOP"  # the memory saw it aligned
    # no filter at all (agreement and memory unknown): the localizer's close look decides
    assert r.reason(_stop(-1.0)).choice == "STOP"
    # the shipped default never rejects on the filter alone: after the closer looks it accepts
    assert RulesReasoner().reason(_stop(0.0, attempts=2)).choice == "STOP"
    assert RulesReasoner().reason(_stop(0.0)).choice == "CLOSER"
    # cot=false: no verification stage, Stop whenever offered
    assert r.reason(_stop(0.0), cot=False).choice == "STOP"
    assert "filter agrees" in low.trace[STAGES[1]]


def _approach(
    filter_a: float, confirmed_a: float, frames: float = 3.0, dist: float = 3.0
) -> ReasoningInput:
    a = Candidate(
        "A",
        "instance",
        (
            ("confirmed", confirmed_a),
            ("logodds", 2.0),
            ("filter", filter_a),
            ("frames", frames),
            ("distance_m", dist),
        ),
        kind="instance",
    )
    e = Candidate("EXPLORE", "keep exploring", (), kind="explore")
    return ReasoningInput(instruction="mug", candidates=(a, e), decision="approach")


def test_approach_or_explore_follows_the_filter():
    r = RulesReasoner(reject_support=0.1)
    assert r.reason(_approach(0.9, 1.0)).choice == "A"
    # the filter looked at the instance and saw nothing: rejected, keep exploring
    out = r.reason(_approach(0.02, 1.0))
    assert out.verdicts["A"] == "reject" and out.choice == "EXPLORE"
    assert math.isclose(sum(out.probs.values()), 1.0) and out.probs["A"] == 0.0
    # seen once only: not enough to reject
    assert r.reason(_approach(0.02, 1.0, frames=1.0)).verdicts["A"] != "reject"
    # cot=false: raw scores, no rejection
    assert r.reason(_approach(0.02, 1.0), cot=False).choice == "A"
    # the shipped default (reject_support 0) never rejects; a weak filter only lowers the score,
    # so a far unconfirmed instance the filter does not support loses to exploring
    d = RulesReasoner()
    assert d.reason(_approach(0.02, 1.0)).choice == "A"
    assert d.reason(_approach(0.02, 0.0, dist=7.0)).choice == "EXPLORE"
    assert d.reason(_approach(0.9, 0.0, dist=7.0)).choice == "A"


def _frontiers(mode: str) -> ReasoningInput:
    a = Candidate("A", "a", (("attention", 0.6), ("evidence", 0.6), ("distance_m", 2.0)))
    b = Candidate("B", "b", (("immediate", 1.0), ("distance_m", 2.0)))
    return ReasoningInput(
        instruction="mug", candidates=(a, b), mode=mode, immediate="counter", caption="x"
    )


def test_the_imagination_mode_grounds_the_weights():
    r = RulesReasoner()
    # static: the final goal's alignment leads; dynamic: the immediate goal (the counter) leads
    assert r.reason(_frontiers("static")).choice == "A"
    dyn = r.reason(_frontiers("dynamic"))
    assert dyn.choice == "B" and "counter" in dyn.trace[STAGES[0]]
    assert r.reason(_frontiers("dynamic"), cot=False).choice == "A"  # no grounding stage


def test_dynamic_mode_follows_the_goal_priors_static_the_alignment():
    # no immediate furniture seen yet: dynamic mode still ranks by where the goal is likely
    # (commonsense), static by what the filter aligned; the same input, two choices
    a = Candidate("A", "a", (("attention", 0.6), ("evidence", 0.6), ("commonsense", -0.5)))
    b = Candidate("B", "b", (("commonsense", 1.0),))
    inp = {"instruction": "mug", "candidates": (a, b), "caption": "x"}
    r = RulesReasoner()
    assert r.reason(ReasoningInput(**inp, mode="static")).choice == "A"
    assert r.reason(ReasoningInput(**inp, mode="dynamic")).choice == "B"
    # with the static commonsense weight in both modes the difference is gone
    same = RulesReasoner(dynamic_commonsense=0.5)
    assert same.reason(ReasoningInput(**inp, mode="dynamic")).choice == "A"
