"""Per-episode navigation metrics (SPEC section 4), as small pure numpy functions.

Each function is one named measure, in the style of habitat-lab's Success / SPL / SoftSPL:

- ``objectnav_success``  S = stopped AND target visible AND horizontal distance < 1.0 m
- ``r2r_success``        S = stopped AND geodesic distance < 3.0 m
- ``path_length``        p = sum_t ||x_{t+1} - x_t||_2 (3-D; turns add 0)
- ``spl``                S * l / max(l, p)                      (l = 0: S if p = 0 else 0)
- ``soft_spl``           max(0, 1 - d_T / l) * l / max(l, p)    (l = 0: 1 if p = 0 and d_T = 0 else 0)
- ``oracle_success``     1 if the distance part of success held at any step
- ``dtw`` / ``ndtw`` / ``sdtw``  exact dynamic time warping, exp(-DTW / (|R| * d_th)), S * nDTW
- ``failure_mode``       success / exploration / planning / vision / error (SPEC section 3)
- ``episode_metrics``    all of the above for one ObjectNav episode, as a dict

Thresholds are strict (``<``); their defaults are the task constants of
:mod:`vista_mani.envs.episodes.schema`. Nothing here returns NaN: invalid inputs raise
``ValueError`` that names the offending argument. Unreachable episodes (l = inf) must be rejected
upstream; ``spl`` and ``soft_spl`` raise on them rather than return a silent 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from vista_mani.envs.episodes.schema import (
    OBJECTNAV_SUCCESS_DISTANCE,
    R2R_NDTW_THRESHOLD,
    R2R_SUCCESS_DISTANCE,
)
from vista_mani.envs.trajectory import drop_consecutive_duplicates, dtw, ndtw, points_array

_points = points_array
__all__ = ["dtw", "drop_consecutive_duplicates", "ndtw"]  # path fidelity, defined with the paths

TERMINATIONS = ("stop", "timeout", "error")
FAILURE_MODES = ("success", "exploration", "planning", "vision", "error")


# --------------------------------------------------------------------------- validation helpers


def _finite_nonneg(name: str, value: float) -> float:
    v = float(value)
    if math.isnan(v):
        raise ValueError(f"{name} is NaN")
    if math.isinf(v):
        raise ValueError(f"{name} is infinite")
    if v < 0:
        raise ValueError(f"{name} must be >= 0, got {v}")
    return v


def _distance(name: str, value: float) -> float:
    """A distance: >= 0, +inf allowed (e.g. off the navigation grid), NaN rejected."""
    v = float(value)
    if math.isnan(v):
        raise ValueError(f"{name} is NaN")
    if v < 0:
        raise ValueError(f"{name} must be >= 0, got {v}")
    return v


def _shortest_path_length(value: float) -> float:
    v = float(value)
    if math.isinf(v):
        raise ValueError(
            "shortest_path_length is infinite: the episode is unreachable and must be rejected "
            "when the dataset is generated or loaded, not scored"
        )
    return _finite_nonneg("shortest_path_length", v)


# --------------------------------------------------------------------------- success


def objectnav_success(
    stopped: bool,
    horizontal_distance: float,
    target_visible: bool,
    threshold: float = OBJECTNAV_SUCCESS_DISTANCE,
) -> bool:
    """RoboTHOR ObjectNav success: S = stopped AND target_visible AND horizontal_distance < threshold.

    ``horizontal_distance`` is from the agent's vertical axis to the target (metres). Without Stop
    there is no success, even at the target. The threshold is strict: 1.0 m exactly fails.
    """
    d = _distance("horizontal_distance", horizontal_distance)
    return bool(stopped) and bool(target_visible) and d < float(threshold)


def r2r_success(
    stopped: bool, geodesic_distance: float, threshold: float = R2R_SUCCESS_DISTANCE
) -> bool:
    """R2R-style success: S = stopped AND geodesic_distance < threshold (strict, 3.0 m)."""
    d = _distance("geodesic_distance", geodesic_distance)
    return bool(stopped) and d < float(threshold)


def oracle_success(
    distances_per_step: Sequence[float], threshold: float, strict: bool = True
) -> bool:
    """Oracle success: 1 if the distance part of success held at any step.

    OS = any_t d_t < threshold (``strict=True``) or any_t d_t <= threshold (``strict=False``).
    Stop and visibility are ignored. An empty sequence gives False; NaN raises.
    """
    d = np.asarray(distances_per_step, dtype=np.float64).reshape(-1)
    if d.size == 0:
        return False
    if np.any(np.isnan(d)):
        raise ValueError("distances_per_step contains NaN")
    hit = d < threshold if strict else d <= threshold
    return bool(np.any(hit))


# --------------------------------------------------------------------------- path efficiency


def path_length(positions) -> float:
    """Trajectory length p = sum_{t=1}^{T-1} ||x_t - x_{t-1}||_2 over (T, 3) positions.

    Turns and look actions leave the position unchanged and add 0; a single position gives 0.
    """
    x = _points("positions", positions)
    if x.shape[0] < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(x, axis=0), axis=1).sum())


def spl(success: bool, shortest_path_length: float, path_length: float) -> float:
    """Success weighted by Path Length: SPL = S * l / max(l, p).

    l = geodesic shortest-path length from the start to the nearest winning point, p = the agent's
    trajectory length. When l = 0 (the start already wins): SPL = S if p = 0 else 0 (AllenAct's
    rule; any movement is infinitely longer than the optimum). Never NaN. Raises ``ValueError`` for
    negative / NaN inputs and for l = inf (unreachable episodes must be rejected upstream).
    """
    l_ = _shortest_path_length(shortest_path_length)
    p = _finite_nonneg("path_length", path_length)
    s = 1.0 if bool(success) else 0.0
    if l_ == 0.0:
        return s if p == 0.0 else 0.0
    return s * l_ / max(l_, p)


def soft_spl(final_distance: float, shortest_path_length: float, path_length: float) -> float:
    """Soft SPL: max(0, 1 - d_T / l) * l / max(l, p), d_T = final geodesic distance to the goal.

    Success is replaced by progress 1 - d_T / l (clipped at 0; d_T = inf gives 0).
    l = 0 rule (chosen here, consistent with ``spl``'s AllenAct rule): the progress term is 1 if
    d_T = 0 else 0 and the efficiency term is 1 if p = 0 else 0, so soft_spl = 1.0 if p = 0 and
    d_T = 0, else 0.0. (With l = 0 the start is a winning point, so an agent that never moves has
    d_T = 0 and scores 1; any movement scores 0, as in SPL.) Never NaN; raises ``ValueError`` for
    negative / NaN inputs and for l = inf.
    """
    d = _distance("final_distance", final_distance)
    l_ = _shortest_path_length(shortest_path_length)
    p = _finite_nonneg("path_length", path_length)
    if l_ == 0.0:
        return 1.0 if (p == 0.0 and d == 0.0) else 0.0
    progress = max(0.0, 1.0 - d / l_)
    return progress * l_ / max(l_, p)


# --------------------------------------------------------------------------- path fidelity


def sdtw(success: bool, P, R, threshold: float = R2R_NDTW_THRESHOLD) -> float:
    """Success weighted by nDTW: SDTW = S * nDTW(P, R)."""
    return ndtw(P, R, threshold) if bool(success) else 0.0


# --------------------------------------------------------------------------- failure taxonomy


def failure_mode(termination: str, success: bool, target_ever_seen: bool) -> str:
    """CoWs failure taxonomy (SPEC section 3) for one episode.

    - termination "error"                  -> "error"
    - success (requires termination "stop") -> "success"
    - "stop" without success               -> "vision" (stopped at a wrong place)
    - "timeout", target never seen         -> "exploration"
    - "timeout", target seen               -> "planning"
    """
    if termination not in TERMINATIONS:
        raise ValueError(f"termination must be one of {TERMINATIONS}, got {termination!r}")
    if termination == "error":
        return "error"
    if success:
        if termination != "stop":
            raise ValueError(f"success requires termination 'stop', got {termination!r}")
        return "success"
    if termination == "stop":
        return "vision"
    return "planning" if target_ever_seen else "exploration"


# --------------------------------------------------------------------------- one episode


def episode_metrics(
    *,
    stopped: bool,
    horizontal_distance: float,
    target_visible: bool,
    shortest_path_length: float,
    positions,
    geodesic_distances: Sequence[float],
    horizontal_distances: Sequence[float],
    target_ever_seen: bool,
    termination: str,
    success_distance: float = OBJECTNAV_SUCCESS_DISTANCE,
    steps: int | None = None,
    reference_path=None,
    ndtw_threshold: float = R2R_NDTW_THRESHOLD,
) -> dict:
    """All per-episode ObjectNav metrics.

    Arguments (keyword only):
    - ``stopped``, ``horizontal_distance``, ``target_visible``: the state at the end of the episode.
    - ``shortest_path_length`` l (m, finite).
    - ``positions`` (T, 3): agent positions at reset and after every action, so T = steps + 1.
    - ``geodesic_distances`` (T,): geodesic distance to the goal per step; the last is d_T.
    - ``horizontal_distances`` (T,): horizontal distance to the target per step (oracle success).
    - ``target_ever_seen``: the target was in view at some step (failure taxonomy).
    - ``termination``: "stop", "timeout" or "error"; must agree with ``stopped``.
    - ``steps``: number of actions taken; defaults to T - 1.
    - ``reference_path`` (N, 3), optional: adds "ndtw" and "sdtw".

    Returns {success, spl, soft_spl, distance_to_goal, oracle_success, trajectory_length, steps,
    failure_mode} (+ ndtw, sdtw).
    """
    if termination not in TERMINATIONS:
        raise ValueError(f"termination must be one of {TERMINATIONS}, got {termination!r}")
    if bool(stopped) != (termination == "stop"):
        raise ValueError(f"stopped={stopped} disagrees with termination={termination!r}")
    pos = _points("positions", positions)
    geo = np.asarray(geodesic_distances, dtype=np.float64).reshape(-1)
    if geo.size == 0:
        raise ValueError("geodesic_distances is empty")
    d_t = _distance("geodesic_distances[-1]", geo[-1])
    p = path_length(pos)
    s = objectnav_success(stopped, horizontal_distance, target_visible, success_distance)
    out = {
        "success": s,
        "spl": spl(s, shortest_path_length, p),
        "soft_spl": soft_spl(d_t, shortest_path_length, p),
        "distance_to_goal": d_t,
        "oracle_success": oracle_success(horizontal_distances, success_distance, strict=True),
        "trajectory_length": p,
        "steps": int(pos.shape[0] - 1 if steps is None else steps),
        "failure_mode": failure_mode(termination, s, target_ever_seen),
    }
    if reference_path is not None:
        out["ndtw"] = ndtw(pos, reference_path, ndtw_threshold)
        out["sdtw"] = out["ndtw"] if s else 0.0
    return out
