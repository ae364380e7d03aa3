"""The ``rules`` reasoner: deterministic three-stage reasoning over the candidates' cues.

Why a rule backend: it needs no model, runs in microseconds, and is the baseline the ``hf`` backend
must beat on train-split validation before a fine-tuned LM is shipped. Score per candidate:
``attention_weight * attention + commonsense_weight * commonsense - distance_weight * distance_m +
consistency * previous``, where ``attention`` is how much of the alignment map A_t falls in that
candidate's direction (0 when out of view), ``commonsense`` the ESC-style prior of what was seen near
it, and ``previous`` 1 for the candidate continuing the last choice. The distribution is a softmax of
the scores at ``temperature``; the choice is its argmax (ties: the earlier key). ``cot=False`` gives
the same choice without the stage texts (the ablation measures only what the stages cost/add).
"""

from __future__ import annotations

import math

from vista_mani.agents.vista.reasoning import (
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
    ):
        self.w = {
            "attention": float(attention_weight),
            "commonsense": float(commonsense_weight),
            "distance_m": -float(distance_weight),
            "previous": float(consistency),
        }
        self.temperature = float(temperature)

    def describe(self) -> dict:
        return {"backend": self.name, **self.w, "temperature": self.temperature}

    def scores(self, inp: ReasoningInput) -> dict[str, float]:
        return {c.key: sum(w * c.cue(k) for k, w in self.w.items()) for c in inp.candidates}

    def reason(self, inp: ReasoningInput, cot: bool = True) -> ReasoningOutput:
        sc = self.scores(inp)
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
            trace[STAGES[1]] = (
                f"{inp.attention or 'no attention summary'}; candidate {att.key} carries the most "
                f"attention ({att.cue('attention'):.2f})"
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
