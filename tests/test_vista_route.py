"""VISTA on routes: dynamic mode imagines the current sub-instruction's place; the reasoner reads
how many metres the route adds to a frontier."""

from __future__ import annotations

from vista_mani.agents.nav.sub_instructions import SubInstruction
from vista_mani.agents.vista.reasoning.base import Candidate, ReasoningInput
from vista_mani.agents.vista.reasoning.rules import RulesReasoner
from vista_mani.agents.vista.route_goal import next_place, route_immediate

ROOMS = {"sofa": "living room", "counter": "kitchen", "bed": "bedroom", "TV stand": "living room"}
STEPS = [
    SubInstruction("turn", direction="around"),
    SubInstruction("leave", room="kitchen"),
    SubInstruction("enter", room="living room"),
    SubInstruction("pass", landmark="red sofa", side="left"),
    SubInstruction("stop", landmark="small vase"),
]


def test_next_place_skips_turns_and_leaves():
    assert next_place(STEPS, 0) == STEPS[2]
    assert next_place(STEPS, 3) == STEPS[3]
    assert next_place(STEPS, 4) == STEPS[4]
    assert next_place(STEPS[:2], 0) is None


def test_route_immediate_follows_the_current_sub_instruction():
    caps = [route_immediate(STEPS, i, ROOMS) for i in range(len(STEPS))]
    assert caps[0] == ("living room", "a living room with a TV stand")
    assert caps[3] == ("red sofa", "a living room with a red sofa")
    assert caps[4] == ("small vase", "a room with a small vase")
    # the sub-goal changes as the route advances: three different images over this route
    assert len({c[1] for c in caps}) == 3
    assert route_immediate(STEPS[:2], 0, ROOMS) == ("", "")


def test_stop_room_named_in_the_instruction_wins():
    steps = [SubInstruction("stop", landmark="blue counter", room="office")]
    assert route_immediate(steps, 0, ROOMS) == ("blue counter", "an office with a blue counter")


def _frontiers(route_a: float, route_b: float) -> ReasoningInput:
    """Two frontiers 2 m away; ``route_*`` = metres the route adds to each (off its heading)."""

    def cand(key, route):
        cues = (("distance_m", 2.0), ("route_cost_m", route))
        return Candidate(key, f"frontier {key}", cues)

    return ReasoningInput(
        instruction="leave the kitchen and stop by the vase",
        candidates=(cand("A", route_a), cand("B", route_b)),
        attention="",
        map="",
        history=(),
        mode="static",
        caption="",
        decision="explore",
    )


def test_route_cue_changes_the_frontier_choice():
    r = RulesReasoner()
    assert r.reason(_frontiers(0.0, 2.0)).choice == "A"
    assert r.reason(_frontiers(2.0, 0.0)).choice == "B"
    # weighed like distance: 2 m off the route = 2 m further away
    assert r.w["route_cost_m"] == r.w["distance_m"]
    flat = RulesReasoner(route_weight=0.0)
    assert (
        flat.reason(_frontiers(0.0, 2.0)).probs["A"] == flat.reason(_frontiers(2.0, 0.0)).probs["A"]
    )
