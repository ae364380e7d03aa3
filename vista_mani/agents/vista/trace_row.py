"""One row of VISTA's per-step trace (``traces/<episode>.jsonl``): what each stage saw and chose.

Why its own module: the row is the contract that the results pages, the reasoner's training data
(``vista-mani train reasoner`` labels the frontier decisions' inputs) and the readers of a trace rely
on; keeping it apart from the policy keeps the policy about deciding.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from vista_mani.envs.actions import ACTIONS


def trace_row(policy: Any, action: int, total_s: float) -> dict:
    """The row for the step that just chose ``action`` in ``total_s`` seconds."""
    decisions = policy._decisions
    explore = next((d for d in decisions if d["decision"] == "explore"), None)
    last = decisions[-1] if decisions else None
    return {
        "t": policy.t - 1,
        "mode": policy.ais.mode,
        "u": round(policy.ais.uncertainty, 4),
        "s": round(policy.ais.similarity, 4),
        "caption": policy.caption,
        "immediate": policy._immediate[0],
        "route": policy.route_state,
        "attention": policy._attention_text,
        "agent_mode": policy.mode,
        "decisions": [{k: d[k] for k in ("decision", "choice", "verdicts")} for d in decisions],
        "reasoning": last["text"] if last else None,
        "choice": explore["choice"] if explore else None,
        "probs": explore["probs"] if explore else None,
        # the frontier decision's full input and the candidates' positions in the agent's own map
        # frame (start pose = origin, facing +x): what `vista-mani train reasoner` labels with expert
        # choices (it converts them with the episode's start pose)
        "reasoning_input": asdict(policy._frontier_input) if explore else None,
        "candidates_xy": policy._candidates_xy if explore else None,
        "action": ACTIONS[action] if 0 <= action < len(ACTIONS) else action,
        "latency_ms": {
            k: round(1000 * v, 2) for k, v in {**policy.timer.seconds, "total": total_s}.items()
        },
    }
