"""The Adaptive Imagination Scheduler (AIS): which imagination mode the agent uses each step.

Two signals, both measured every step whatever the mode:

* **u_t, trajectory uncertainty**: ``0.5 * H + 0.5 * deviation``, ``H`` the normalised entropy of
  the reasoner's latest action distribution and ``deviation`` the path's revisits and blocked moves
  (:func:`trajectory_deviation`). **Before the reasoner has run in the episode** there is no ``H``;
  then ``u_t = deviation`` (the deviation term alone, doubled to the full weight). Why not ``H = 1``:
  that put every initial-spin step at exactly ``u = 0.5``, on top of a median-calibrated ``tau_u``.
  Turning in place does not move the agent, so the scheduler records a position only when it
  differs from the previous one: a spin is no "revisit".
* **s_t, visual-semantic similarity**: the cosine of the filter encoder's embeddings of the current
  view O_t and I_SD, the imagination of the *final* goal (from the instruction; fixed within an
  episode). The agent sets it every step, before :meth:`ImaginationScheduler.update`, in every
  mode; it never comes from the image of the mode just chosen (which made a static step lower s_t
  and force dynamic mode next).

Mode: **static** iff ``u_t < tau_u`` and ``s_t > tau_s``; once static it stays static while
``u_t < tau_u`` and ``s_t > tau_s - margin`` (hysteresis; ``margin`` 0 by default, so the realised
static share matches the calibration). Else **dynamic** (``none`` without imagination; always
dynamic with ``ais=false``). Static mode aligns the view with I_SD and never inpaints; dynamic mode
inpaints the current view with the *immediate* goal (the furniture / room the goal is likely near),
redrawn on entering dynamic mode (unless redrawn less than ``period`` steps ago) and every
``period`` steps (:func:`refresh_due`).

Why: static imagination reuses one image per episode; an agent that is unsure or going in circles,
or that sees nothing like the goal, needs the fresh, local view; a confident one on course does not.

The thresholds are calibrated on TRAIN episodes to a stated share of static steps:
``vista-mani train ais --static-share`` (:mod:`vista_mani.offline.ais_calibrate`) writes the file
(schema 2; a schema 1 file of the older median calibration still loads), the agent only reads it, so
the runtime never imports the calibration pipeline.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vista_mani.paths import model_file

THRESHOLDS_FILE = model_file("ais_thresholds.json")
SCHEMA_VERSIONS = (1, 2)
"""1: medians of u and s (``quantiles``); 2: calibrated to ``static_share``."""
DEFAULT_TAU = 0.5
"""Either threshold when neither the option nor the calibration file gives one."""
DEFAULT_MARGIN = 0.0
"""Hysteresis on s_t when neither the option nor the calibration file gives one."""
DEVIATION_WINDOW = 12
"""Recent poses (steps) that count as the current stretch of the trajectory."""
REVISIT_RADIUS = 0.3
"""A recent pose within this many metres of an older one revisits it."""
BLOCKED_SATURATION = 3
"""Consecutive blocked moves that make the deviation 1 on their own."""
MODES = ("static", "dynamic", "none")


class ThresholdsError(ValueError):
    """A malformed AIS calibration file (the message names the file and the field)."""


def load_thresholds(path: str | Path = THRESHOLDS_FILE) -> dict:
    """The calibration file's content ({"tau_u", "tau_s", ...}), or {} if it was never written.

    Accepts schema 1 (median calibration) and 2 (``static_share`` target, optional ``s_margin``).
    """
    p = Path(path)
    if not p.is_file():
        return {}
    try:
        cal = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ThresholdsError(f"{p}: not valid JSON ({e})") from e
    version = cal.get("schema_version")
    if version not in SCHEMA_VERSIONS:
        raise ThresholdsError(f"{p}: schema_version={version!r}, expected one of {SCHEMA_VERSIONS}")
    for key in ("tau_u", "tau_s") + (("static_share",) if version >= 2 else ()):
        if not isinstance(cal.get(key), int | float):
            raise ThresholdsError(f"{p}: field {key!r}={cal.get(key)!r} is not a number")
    return cal


def resolve_thresholds(tau_u: float | None, tau_s: float | None) -> tuple[float, float]:
    """The (tau_u, tau_s) in force: the given option, else the calibration, else the default."""
    cal = load_thresholds()
    return (
        float(tau_u if tau_u is not None else cal.get("tau_u", DEFAULT_TAU)),
        float(tau_s if tau_s is not None else cal.get("tau_s", DEFAULT_TAU)),
    )


def resolve_margin(margin: float | None) -> float:
    """The hysteresis margin on s_t: the option, else the calibration's ``s_margin``, else 0."""
    if margin is not None:
        return float(margin)
    return float(load_thresholds().get("s_margin", DEFAULT_MARGIN))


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


def trajectory_uncertainty(entropy: float | None, deviation: float) -> float:
    """u_t: the mean of the reasoner's (normalised) entropy and the trajectory deviation; the
    deviation alone when the reasoner has not run yet (``entropy is None``)."""
    if entropy is None:
        return float(deviation)
    return 0.5 * entropy + 0.5 * deviation


def choose_mode(
    u: float,
    s: float,
    tau_u: float,
    tau_s: float,
    *,
    imagination: bool = True,
    adaptive: bool = True,
    previous: str | None = None,
    margin: float = 0.0,
) -> str:
    """``"static"`` iff adaptive and ``u < tau_u`` and ``s > tau_s`` (``s > tau_s - margin`` when
    ``previous`` was static); else ``"dynamic"`` (``"none"`` without imagination)."""
    if not imagination:
        return "none"
    floor = tau_s - margin if previous == "static" else tau_s
    if adaptive and u < tau_u and s > floor:
        return "static"
    return "dynamic"


def refresh_due(
    mode: str,
    previous_mode: str,
    step: int,
    period: int,
    have_view: bool,
    last_refresh: int | None = None,
) -> bool:
    """Whether dynamic imagination redraws the current view (I_inpaint) now. Static mode (and
    ``none``) never inpaints. Dynamic mode redraws when it has no view yet and every ``period``
    steps: counted from ``last_refresh`` when given, else at ``step % period == 0``. Entering
    dynamic mode redraws at once unless the last redraw is less than ``period`` steps old. Why
    that exception: the two modes alternate every few steps, and a redraw on every switch made
    inpainting (0.5-0.8 s per image on one CPU thread) the larger part of a decision's cost, while
    on 48 held-out train episodes this rule (period 16) changed 5 trajectories and no success."""
    if mode != "dynamic":
        return False
    if not have_view:
        return True
    if last_refresh is not None:
        return step - last_refresh >= period
    return previous_mode != "dynamic" or step % period == 0


class ImaginationScheduler:
    """The AIS state of one episode (see the module docstring for the rules).

    Per step: the agent sets :attr:`similarity` (s_t of the current view against I_SD) or passes it
    to :meth:`update`, which records the position (and the reasoner's latest entropy, when given)
    and picks the step's mode; then :meth:`refresh_due` says whether dynamic mode redraws. The
    agent may also assign :attr:`entropy` directly after the reasoner ran; it counts from the next
    :meth:`update` on. Before any update, ``uncertainty`` is 1 (unknown) and ``similarity`` 0.
    """

    def __init__(
        self,
        tau_u: float,
        tau_s: float,
        *,
        imagination: bool = True,
        adaptive: bool = True,
        margin: float = DEFAULT_MARGIN,
    ) -> None:
        if margin < 0:
            raise ValueError(f"ImaginationScheduler: margin={margin!r} must be >= 0")
        self.tau_u, self.tau_s = float(tau_u), float(tau_s)
        self.imagination, self.adaptive = bool(imagination), bool(adaptive)
        self.margin = float(margin)
        self.reset()

    def reset(self) -> None:
        self.positions: list[tuple[float, float]] = []
        self.uncertainty = 1.0
        self.deviation = 0.0
        self.similarity = 0.0
        self.entropy: float | None = None
        self.mode = "dynamic"
        self.previous_mode = "dynamic"
        self.last_refresh: int | None = None
        self.steps = 0
        self.static_steps = 0

    def update(
        self,
        position: tuple[float, float],
        blocked_streak: int,
        entropy: float | None = None,
        similarity: float | None = None,
    ) -> str:
        """Record this step's position (when it moved), ``entropy`` (the reasoner's latest
        normalised entropy, when given) and ``similarity`` (this step's s_t, when given); pick
        the step's mode from u_t and s_t."""
        if entropy is not None:
            self.entropy = float(entropy)
        if similarity is not None:
            self.similarity = float(similarity)
        self.previous_mode = self.mode
        pos = (float(position[0]), float(position[1]))
        if not self.positions or self.positions[-1] != pos:
            self.positions.append(pos)
        self.deviation = trajectory_deviation(self.positions, blocked_streak)
        self.uncertainty = trajectory_uncertainty(self.entropy, self.deviation)
        self.mode = choose_mode(
            self.uncertainty,
            self.similarity,
            self.tau_u,
            self.tau_s,
            imagination=self.imagination,
            adaptive=self.adaptive,
            previous=self.previous_mode,
            margin=self.margin,
        )
        self.steps += 1
        self.static_steps += self.mode == "static"
        return self.mode

    def refresh_due(self, step: int, period: int, have_view: bool) -> bool:
        """:func:`refresh_due` for this step's mode, the period counted from the last redraw it
        announced (a True answer is taken to mean the agent redraws now)."""
        due = refresh_due(
            self.mode, self.previous_mode, step, period, have_view, last_refresh=self.last_refresh
        )
        if due:
            self.last_refresh = int(step)
        return due
