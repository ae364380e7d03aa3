"""The ``rules`` reasoner: deterministic three-stage reasoning over explore / approach / stop.

Why a rule backend: it needs no model, runs in microseconds, and is the baseline the ``hf`` backend
must beat closed-loop on held-out train episodes before a fine-tuned LM is shipped.

The three stages change decisions, not only the text:

1. **Goal grounding** picks what to look for now, and so the cue weights. In *static* imagination
   mode the target is the final goal: the alignment cues (``attention`` = A_t's peak in a
   direction, ``memory`` = the alignment memory's peak near a frontier, which also covers what is
   out of view) weigh fully. In *dynamic* mode the target is the immediate goal (the furniture the
   goal is likely near): ``immediate`` (that furniture was seen near the frontier) weighs
   ``immediate_weight``, ``commonsense`` (the priors of where the goal is likely, which is what
   the immediate goal stands for while that furniture is not yet seen) ``dynamic_commonsense``
   instead of ``commonsense_weight``, and the alignment cues ``dynamic_alignment`` of their
   weight. So the two modes rank frontiers differently: static follows what the filter aligned,
   dynamic where the goal's surroundings are likely. On a route
   the immediate goal is the current sub-instruction's place, and ``route_cost_m`` (the metres the
   route follower adds to a frontier's distance: 2 m per right angle off the route heading, 4 m
   back in the room the route left) weighs ``route_weight`` per metre in both modes, by default
   as distance does (0.25), so without other cues the reasoner ranks frontiers as the follower.
2. **Perceptual verification** cross-checks the two goal detectors. Frontiers: attention that the
   localizer's evidence in the same direction does not corroborate counts half. Instances (goal-map
   hypotheses): the filter's support at the instance (``filter``, -1 = never in the filter's view)
   gives *reject* (the filter looked and saw nothing: memory probability ``filter <
   reject_support`` after ``frames >= 2``), *accept* or *closer*. Stop: *accept* when the filter
   agrees on the detected pixels (``agreement >= accept_support``) or the memory holds the goal
   there (probability >= ``memory_accept``); else *closer* (another viewpoint) while ``attempts <
   closer_limit``; then *reject* if the filter still sees nothing (``agreement < reject_support``
   and no positive memory), else *accept* (the localizer's repeated close views outweigh a
   lukewarm filter). With a crop verifier (``verifier`` = its p(goal) for the detection, >= 0)
   the verifier decides instead: *accept* at ``verifier >= verifier_accept``, else *closer* while
   ``attempts < closer_limit``, then *reject* below ``verifier_reject``. Why it overrides the
   filter: on held-out train stops the filter's agreement was 0 as often at true stops as at
   false ones, while the verifier sees the crop at full resolution. ``verifier_reject`` 0.2 was
   chosen over 0.1 on the 144 held-out train episodes of ``heldout --per-apartment 12 --episode
   0 1`` (SR 66 + 62 vs 66 + 61 of 72 + 72).
3. **Decision justification** chooses the candidate with the best score; Stop is chosen only here,
   and only with an *accept* verdict.

``cot=False`` (the ablation) scores the raw cues with the static weights, no verification: Stop is
taken whenever it is offered (the localizer's close look alone, as ``cow`` does), no instance is
rejected and unverified attention is not discounted.
"""

from __future__ import annotations

import math

from vista_mani.agents.vista.reasoning.base import (
    CLOSER,
    EXPLORE,
    STAGES,
    STOP,
    Candidate,
    Reasoner,
    ReasoningInput,
    ReasoningOutput,
    format_response,
)


class RulesReasoner(Reasoner):
    name = "rules"

    def __init__(
        self,
        attention_weight: float = 3.0,
        memory_weight: float = 2.0,
        commonsense_weight: float = 0.5,
        immediate_weight: float = 1.5,
        route_weight: float = 0.25,
        dynamic_alignment: float = 0.5,
        dynamic_commonsense: float = 1.5,
        distance_weight: float = 0.25,
        consistency: float = 0.6,
        temperature: float = 0.5,
        verify_ratio: float = 0.5,
        accept_support: float = 0.35,
        reject_support: float = 0.0,
        memory_accept: float = 0.7,
        closer_limit: int = 2,
        verifier_accept: float = 0.5,
        verifier_reject: float = 0.2,
        explore_value: float = -2.0,
        confirmed_bonus: float = 2.0,
    ):
        self.w = {
            "attention": float(attention_weight),
            "memory": float(memory_weight),
            "commonsense": float(commonsense_weight),
            "immediate": float(immediate_weight),
            "route_cost_m": -float(route_weight),
            "distance_m": -float(distance_weight),
            "previous": float(consistency),
        }
        self.dynamic_alignment = float(dynamic_alignment)
        self.dynamic_commonsense = float(dynamic_commonsense)
        self.temperature = float(temperature)
        self.verify_ratio = float(verify_ratio)
        self.accept_support = float(accept_support)
        self.reject_support = float(reject_support)
        self.memory_accept = float(memory_accept)
        self.closer_limit = int(closer_limit)
        self.verifier_accept = float(verifier_accept)
        self.verifier_reject = float(verifier_reject)
        self.explore_value = float(explore_value)
        self.confirmed_bonus = float(confirmed_bonus)

    def describe(self) -> dict:
        return {
            "backend": self.name,
            **self.w,
            "dynamic_alignment": self.dynamic_alignment,
            "dynamic_commonsense": self.dynamic_commonsense,
            "temperature": self.temperature,
            "verify_ratio": self.verify_ratio,
            "accept_support": self.accept_support,
            "reject_support": self.reject_support,
            "memory_accept": self.memory_accept,
            "closer_limit": self.closer_limit,
            "verifier_accept": self.verifier_accept,
            "verifier_reject": self.verifier_reject,
            "explore_value": self.explore_value,
            "confirmed_bonus": self.confirmed_bonus,
        }

    # ------------------------------------------------------------------ stage 1
    def weights(self, inp: ReasoningInput, grounded: bool = True) -> dict[str, float]:
        """The frontier cue weights for what stage 1 grounds (see the module docstring)."""
        w = dict(self.w)
        if grounded and inp.mode == "dynamic":
            w["attention"] *= self.dynamic_alignment
            w["memory"] *= self.dynamic_alignment
            w["commonsense"] = self.dynamic_commonsense
        else:
            w["immediate"] = 0.0
        return w

    # ------------------------------------------------------------------ stage 2
    def verified(self, c: Candidate) -> bool:
        """Does the localizer's evidence corroborate this frontier direction's attention?"""
        return c.cue("evidence") >= self.verify_ratio * c.cue("attention")

    def verdict(self, c: Candidate) -> str:
        """Stage 2's verdict on an instance or Stop candidate (see the module docstring)."""
        if c.kind == "instance":
            f = c.cue("filter", -1.0)
            if 0.0 <= f < self.reject_support and c.cue("frames") >= 2:
                return "reject"
            return "accept" if f >= self.accept_support or c.cue("confirmed") else "closer"
        v = c.cue("verifier", -1.0)
        if v >= 0:  # the crop verifier's close look decides (see the module docstring)
            if v >= self.verifier_accept:
                return "accept"
            if c.cue("attempts") < self.closer_limit:
                return "closer"
            return "reject" if v < self.verifier_reject else "accept"
        agree, mem = c.cue("agreement", -1.0), c.cue("memory", -1.0)
        if agree < 0 and mem < 0:  # no filter at all: the localizer's close look decides
            return "accept"
        if agree >= self.accept_support or mem >= self.memory_accept:
            return "accept"
        if c.cue("attempts") < self.closer_limit:
            return "closer"
        return "reject" if agree < self.reject_support and mem < 0.5 else "accept"

    # ------------------------------------------------------------------ scores
    def _frontier_scores(self, inp: ReasoningInput, cot: bool) -> dict[str, float]:
        w = self.weights(inp, grounded=cot)
        out = {}
        for c in inp.candidates:
            cues = dict(c.cues)
            if cot and not self.verified(c):
                cues["attention"] = 0.5 * cues.get("attention", 0.0)
            out[c.key] = sum(wk * cues.get(k, 0.0) for k, wk in w.items())
        return out

    def _approach_scores(self, inp: ReasoningInput, verdicts: dict[str, str]) -> dict[str, float]:
        out = {}
        for c in inp.candidates:
            if c.kind == "explore":
                out[c.key] = self.explore_value
                continue
            f = c.cue("filter", -1.0)
            support = (f - 0.5) * self.w["memory"] if f >= 0 else 0.0
            out[c.key] = (
                self.confirmed_bonus * c.cue("confirmed")
                + min(c.cue("logodds"), 4.0) / 4.0
                + support
                + self.w["distance_m"] * c.cue("distance_m")
                + self.w["previous"] * c.cue("previous")
            )
            if verdicts.get(c.key) == "reject":
                out[c.key] = -math.inf
        return out

    def _softmax(self, scores: dict[str, float]) -> dict[str, float]:
        finite = [v for v in scores.values() if math.isfinite(v)]
        m = max(finite) if finite else 0.0
        ex = {
            k: math.exp((v - m) / self.temperature) if math.isfinite(v) else 0.0
            for k, v in scores.items()
        }
        z = sum(ex.values()) or 1.0
        return {k: v / z for k, v in ex.items()}

    # ------------------------------------------------------------------ reason
    def reason(self, inp: ReasoningInput, cot: bool = True) -> ReasoningOutput:
        verdicts: dict[str, str] = {}
        if inp.decision == "stop":
            stop = next(c for c in inp.candidates if c.kind == "stop")
            verdicts[stop.key] = self.verdict(stop) if cot else "accept"
            take = verdicts[stop.key] == "accept"
            agree = max(stop.cue("agreement", -1.0), stop.cue("memory", -1.0))
            p = 1.0 / (1.0 + math.exp(-8.0 * (agree - self.accept_support))) if agree >= 0 else 1.0
            p = max(p, 0.5 + 1e-6) if take else min(p, 0.5)
            probs = {c.key: (p if c.kind == "stop" else 1.0 - p) for c in inp.candidates}
            choice = stop.key if take else next(c.key for c in inp.candidates if c.key != stop.key)
        else:
            if inp.decision == "approach":
                if cot:
                    verdicts = {
                        c.key: self.verdict(c) for c in inp.candidates if c.kind == "instance"
                    }
                scores = self._approach_scores(inp, verdicts)
            else:
                scores = self._frontier_scores(inp, cot)
            probs = self._softmax(scores)
            choice = max(inp.keys, key=lambda k: (scores[k], -inp.keys.index(k)))
        trace = self._trace(inp, choice, verdicts) if cot else {}
        return ReasoningOutput(
            choice=choice,
            probs=probs,
            trace=trace,
            text=format_response(trace, choice, cot),
            backend=self.name,
            verdicts=verdicts,
        )

    # ------------------------------------------------------------------ text
    def _trace(self, inp: ReasoningInput, choice: str, verdicts: dict[str, str]) -> dict[str, str]:
        best = next(c for c in inp.candidates if c.key == choice)
        if inp.mode == "dynamic" and inp.immediate:
            ground = (
                f"the goal is '{inp.instruction}'; first I look for the {inp.immediate} it is "
                f"likely near, imagined as '{inp.caption}' (dynamic imagination)"
            )
        elif inp.caption:
            ground = (
                f"the goal is '{inp.instruction}'; I imagine it as '{inp.caption}' "
                f"({inp.mode} imagination) and follow the aligned map"
            )
        else:
            ground = f"the goal is '{inp.instruction}'"
        if inp.decision == "explore":
            att = max(inp.candidates, key=lambda c: c.cue("attention"))
            unverified = [c.key for c in inp.candidates if not self.verified(c)]
            verify = (
                f"{inp.attention or 'no attention summary'}; candidate {att.key} carries the most "
                f"attention ({att.cue('attention'):.2f}); "
                + (
                    f"the localizer does not confirm {', '.join(unverified)}, so I trust that "
                    "attention half"
                    if unverified
                    else "the localizer confirms the attention everywhere"
                )
            )
            why = []
            if best.cue("memory") > 0.05:
                why.append(f"the alignment memory points there ({best.cue('memory'):.2f})")
            if best.cue("attention") > 0.05:
                why.append(f"the aligned map supports it ({best.cue('attention'):.2f})")
            if best.cue("immediate") > 0 and inp.mode == "dynamic":
                why.append(f"the {inp.immediate} was seen there")
            if best.cue("commonsense") > 0:
                why.append(f"what was seen there fits the goal ({best.cue('commonsense'):.1f})")
            if best.cue("previous") > 0:
                why.append("it continues the current route")
            why.append(f"it is {best.cue('distance_m'):.1f} m away")
            decide = f"explore {choice}: " + ", ".join(why)
        elif inp.decision == "approach":
            verify = "; ".join(f"{k}: {v}" for k, v in verdicts.items()) or "no instance"
            verify = f"instances checked against the filter and memory ({verify})"
            decide = (
                "no instance is worth the detour: keep exploring"
                if best.kind == "explore"
                else f"approach {choice}: {best.description}"
            )
        else:
            stop = next(c for c in inp.candidates if c.kind == "stop")
            verify = (
                f"the localizer verifies an instance {stop.cue('distance_m'):.2f} m away; the "
                f"filter agrees on {max(stop.cue('agreement', -1.0), 0.0):.2f} of its pixels, the "
                f"memory {max(stop.cue('memory', -1.0), 0.0):.2f}"
            )
            if stop.cue("verifier", -1.0) >= 0:
                verify += (
                    f", the crop verifier {stop.cue('verifier'):.2f} "
                    f"(look {int(stop.cue('attempts')) + 1})"
                )
            verify += f": {verdicts.get(stop.key)}"
            decide = (
                "stop: the goal is verified within reach"
                if best.kind == "stop"
                else "do not stop yet: look from closer / another viewpoint"
                if verdicts.get(stop.key) == "closer"
                else "do not stop: the instance is rejected"
            )
        return {STAGES[0]: ground, STAGES[1]: verify, STAGES[2]: decide}


__all__ = ["CLOSER", "EXPLORE", "STOP", "RulesReasoner"]
