"""Size words ("small" / "medium" / "large") judged from a detected component's 3-D points.

Why a range gate: a mask that bleeds past an object's silhouette lands on whatever is behind it (a
wall 0.5 m back) or in front, and the world-axis box of those points is then mostly depth, so every
object looks large. Points whose horizontal range differs from the component's median range by more
than ``depth_gate`` x the class's size reference cannot belong to an object of that class and are
dropped before the box is taken. The rest is the generator's rule (see :mod:`.describe`).
"""

from __future__ import annotations

import numpy as np

SIZE_LABELS: tuple[str, ...] = ("small", "medium", "large")


def size_extent(
    pts: np.ndarray, ref: float, robust_pct: float, depth_gate: float, min_points: int = 3
) -> float | None:
    """Largest side (m) of the robust world-axis box of ``pts`` (N, 3; body frame, x forward, y left)
    after the range gate (``depth_gate`` <= 0: no gate), untrimmed back to the full extent; None when
    fewer than ``min_points`` pass (a component of two surfaces far apart)."""
    pts = np.asarray(pts, np.float64)
    if depth_gate > 0 and len(pts):
        rng = np.hypot(pts[:, 0], pts[:, 1])
        pts = pts[np.abs(rng - np.median(rng)) <= depth_gate * ref]
    if len(pts) < max(1, min_points):
        return None
    lo, hi = np.percentile(pts, [robust_pct, 100.0 - robust_pct], axis=0)
    return float(np.max(hi - lo)) / (1.0 - 2.0 * robust_pct / 100.0)


def judge_size(
    size: str,
    extent: float,
    ref: float,
    cut: bool,
    scales: tuple[float, float, float],
    slack: int = 0,
) -> tuple[str, str]:
    """("holds" | "contradicted" | "unknown", detail): the extent / reference ratio cut at the
    geometric midpoints of the generator's ``scales``; a component cut by the image border is a
    lower bound and cannot contradict a larger word; a word at most ``slack`` steps from the seen
    one is "unknown", not contradicted (adjacent scales differ by ~20 %, a mask's extent by more)."""
    r = extent / ref
    s, m, lg = scales
    lo, hi = float(np.sqrt(s * m)), float(np.sqrt(m * lg))
    seen = "small" if r < lo else "large" if r > hi else "medium"
    lower_bound_only = cut and SIZE_LABELS.index(seen) < SIZE_LABELS.index(size)
    near = abs(SIZE_LABELS.index(seen) - SIZE_LABELS.index(size)) <= slack
    status = "holds" if seen == size else "unknown" if lower_bound_only or near else "contradicted"
    bound = " (lower bound: cut by the image border)" if cut else ""
    return status, f"extent {extent:.3f} m = {r:.2f} x ref, {seen}{bound}"
