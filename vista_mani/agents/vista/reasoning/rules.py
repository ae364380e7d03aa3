"""The ``rules`` reasoner: deterministic three-stage reasoning over the candidates' cues.

Why a rule backend: it needs no model, runs in microseconds, and is the baseline the ``hf`` backend
must beat on train-split validation before a fine-tuned LM is shipped. Score per candidate:
``attention_weight * attention + commonsense_weight * commonsense - distance_weight * distance_m +
consistency * previous``, where ``attention`` is the peak of the alignment map A_t in that
candidate's direction (0 when out of view), ``commonsense`` the ESC-style prior of what was seen near
it, and ``previous`` 1 for the candidate continuing the last choice. The distribution is a softmax of
the scores at ``temperature``; the choice is its argmax (ties: the earlier key).

The stages change the decision, not only its text. *Perceptual verification* cross-checks the
alignment map against the second, independent goal detector (the text localizer's ``evidence`` in
the same direction): attention that the evidence does not corroborate (evidence below
``verify_ratio`` x attention) counts only half. ``cot=False`` (the ablation) scores the raw cues
directly, without that stage and without the trace text.
"""

from __future__ import annotations

import math

from vista_mani.agents.vista.reasoning.base import (
    STAGES,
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
        commonsense_weight: float = 0.5,
        distance_weight: float = 0.25,
        consistency: float = 0.6,
        temperature: float = 0.5,
        verify_ratio: float = 0.5,
    ):
        self.w = {
            "attention": float(attention_weight),
            "commonsense": float(commonsense_weight),
            "distance_m": -float(distance_weight),
            "previous": float(consistency),
        }
        self.temperature = float(temperature)
        self.verify_ratio = float(verify_ratio)

    def describe(self) -> dict:
        return {
            "backend": self.name,
            **self.w,
            "temperature": self.temperature,
            "verify_ratio": self.verify_ratio,
        }

    def verified(self, c) -> bool:
        """Stage 2: does the text localizer's evidence corroborate this direction's attention?"""
        return c.cue("evidence") >= self.verify_ratio * c.cue("attention")

    def scores(self, inp: ReasoningInput, verify: bool = False) -> dict[str, float]:
        out = {}
        for c in inp.candidates:
            cues = dict(c.cues)
            if verify and not self.verified(c):
                cues["attention"] = 0.5 * cues.get("attention", 0.0)
            out[c.key] = sum(w * cues.get(k, 0.0) for k, w in self.w.items())
        return out

    def reason(self, inp: ReasoningInput, cot: bool = True) -> ReasoningOutput:
        sc = self.scores(inp, verify=cot)
        m = max(sc.values())
        ex = {k: math.exp((v - m) / self.temperature) for k, v in sc.items()}
        z = sum(ex.values())
        probs = {k: v / z for k, v in ex.items()}
        choice = max(inp.keys, key=lambda k: (probs[k], -inp.keys.index(k)))
        trace: dict[str, str] = {}
        if cot:
            best = next(c for c in inp.candidates if c.key == choice)
            att = max(inp.candidates, key=lambda c: c.cue("attention"))
            trace[STAGES[0]] = (
                f"the goal is '{inp.instruction}'; I imagine it as '{inp.caption}' "
                f"({inp.mode} imagination)"
                if inp.caption
                else f"the goal is '{inp.instruction}'"
            )
            unverified = [c.key for c in inp.candidates if not self.verified(c)]
            trace[STAGES[1]] = (
                f"{inp.attention or 'no attention summary'}; candidate {att.key} carries the most "
                f"attention ({att.cue('attention'):.2f}); "
                + (
                    f"the text detector does not confirm {', '.join(unverified)}, so I trust "
                    "that attention half"
                    if unverified
                    else "the text detector confirms the attention everywhere"
                )
            )
            why = []
            if best.cue("attention") > 0.05:
                why.append(f"the aligned map supports it ({best.cue('attention'):.2f})")
            if best.cue("commonsense") > 0:
                why.append(f"what was seen there fits the goal ({best.cue('commonsense'):.1f})")
            if best.cue("previous") > 0:
                why.append("it continues the current route")
            why.append(f"it is {best.cue('distance_m'):.1f} m away")
            trace[STAGES[2]] = f"choose {choice}: " + ", ".join(why)
        return ReasoningOutput(
            choice=choice,
            probs=probs,
            trace=trace,
            text=format_response(trace, choice, cot),
            backend=self.name,
        )
