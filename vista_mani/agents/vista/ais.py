"""The Adaptive Imagination Scheduler (AIS): which imagination mode the agent uses each step.

The mode comes from the previous step's trajectory uncertainty
``u_t = 0.5 * H(reasoner distribution) + 0.5 * deviation`` and visual-semantic similarity ``s_t``
(cosine of the filter encoder's embeddings of I_SD and O_t): **static** iff ``u_t < tau_u`` and
``s_t > tau_s``, else **dynamic** (``none`` without imagination; always dynamic with ``ais=false``).
Why: static imagination reuses one image per episode, dynamic redraws the current view; an agent
that is unsure or going in circles needs the fresh view, a confident one on course does not.

The thresholds are calibrated on TRAIN episodes: ``vista-mani train ais``
(:mod:`vista_mani.offline.ais_calibrate`) writes the file, the agent only reads it, so the runtime
never imports the calibration pipeline.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vista_mani.paths import model_file

THRESHOLDS_FILE = model_file("ais_thresholds.json")
DEFAULT_TAU = 0.5
"""Either threshold when neither the option nor the calibration file gives one."""
DEVIATION_WINDOW = 12
"""Recent poses (steps) that count as the current stretch of the trajectory."""
REVISIT_RADIUS = 0.3
"""A recent pose within this many metres of an older one revisits it."""
BLOCKED_SATURATION = 3
"""Consecutive blocked moves that make the deviation 1 on their own."""


def load_thresholds(path: str | Path = THRESHOLDS_FILE) -> dict:
    """{"tau_u": ..., "tau_s": ...} from the calibration file, or {} if it was never run."""
    p = Path(path)
    return json.loads(p.read_text()) if p.is_file() else {}


def resolve_thresholds(tau_u: float | None, tau_s: float | None) -> tuple[float, float]:
    """The (tau_u, tau_s) in force: the given option, else the calibration, else the default."""
    cal = load_thresholds()
    return (
        float(tau_u if tau_u is not None else cal.get("tau_u", DEFAULT_TAU)),
        float(tau_s if tau_s is not None else cal.get("tau_s", DEFAULT_TAU)),
    )


def trajectory_deviation(poses: Sequence[tuple[float, float]], blocked_streak: int) -> float:
    """In [0, 1]: the share of the last :data:`DEVIATION_WINDOW` positions that revisit an earlier
    spot, plus the blocked-move streak (saturating at :data:`BLOCKED_SATURATION`)."""
    recent = poses[-DEVIATION_WINDOW:]
    older = np.asarray(poses[:-DEVIATION_WINDOW]) if len(poses) > DEVIATION_WINDOW else None
    revisit = 0.0
    if older is not None and len(older):
        d = np.hypot(*(np.asarray(recent)[:, None, :] - older[None]).transpose(2, 0, 1))
        revisit = float((d.min(1) < REVISIT_RADIUS).mean())
    blocked = min(1.0, blocked_streak / BLOCKED_SATURATION)
    return min(1.0, revisit + blocked)


def trajectory_uncertainty(entropy: float, deviation: float) -> float:
    """u_t: the mean of the reasoner's (normalised) entropy and the trajectory deviation."""
    return 0.5 * entropy + 0.5 * deviation


def choose_mode(
    u: float,
    s: float,
    tau_u: float,
    tau_s: float,
    *,
    imagination: bool = True,
    adaptive: bool = True,
) -> str:
    """``"static"`` iff adaptive and ``u < tau_u`` and ``s > tau_s``; else ``"dynamic"``
    (``"none"`` without imagination)."""
    if not imagination:
        return "none"
    if adaptive and u < tau_u and s > tau_s:
        return "static"
    return "dynamic"


def refresh_due(mode: str, previous_mode: str, step: int, period: int, have_view: bool) -> bool:
    """Whether dynamic imagination redraws the current view (I_inpaint) now: on the first step,
    every ``period`` steps and whenever the scheduler switches to dynamic mode."""
    return not have_view or (
        mode == "dynamic" and (step % period == 0 or previous_mode != "dynamic")
    )


class ImaginationScheduler:
    """The AIS state of one episode: the positions so far and the latest u_t, s_t, entropy, mode.

    :meth:`update` runs once per step (before imagining); the perception sets :attr:`similarity`
    and the reasoner :attr:`entropy` for the next step's decision.
    """

    def __init__(
        self, tau_u: float, tau_s: float, *, imagination: bool = True, adaptive: bool = True
    ) -> None:
        self.tau_u, self.tau_s = float(tau_u), float(tau_s)
        self.imagination, self.adaptive = bool(imagination), bool(adaptive)
        self.reset()

    def reset(self) -> None:
        self.positions: list[tuple[float, float]] = []
        self.uncertainty = 1.0
        self.similarity = 0.0
        self.entropy = 1.0
        self.mode = "dynamic"
        self.previous_mode = "dynamic"

    def update(self, position: tuple[float, float], blocked_streak: int) -> str:
        """Record this step's position and pick its mode from u_t and the last s_t."""
        self.previous_mode = self.mode
        self.positions.append(position)
        deviation = trajectory_deviation(self.positions, blocked_streak)
        self.uncertainty = trajectory_uncertainty(self.entropy, deviation)
        self.mode = choose_mode(
            self.uncertainty,
            self.similarity,
            self.tau_u,
            self.tau_s,
            imagination=self.imagination,
            adaptive=self.adaptive,
        )
        return self.mode

    def refresh_due(self, step: int, period: int, have_view: bool) -> bool:
        return refresh_due(self.mode, self.previous_mode, step, period, have_view)
