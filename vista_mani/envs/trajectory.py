"""Path fidelity between polylines: dynamic time warping and nDTW (Ilharco et al., 2019).

Pure numpy, shared by the R2R episode generator (the oracle follower's nDTW in the manifest) and the
evaluation's measures (:mod:`vista_mani.eval.metrics` re-exports them beside SDTW), so one definition
scores both.
"""

from __future__ import annotations

import math

import numpy as np

from vista_mani.envs.episodes.schema import R2R_NDTW_THRESHOLD


def points_array(name: str, pts) -> np.ndarray:
    """``pts`` as a finite, non-empty (N, D) float64 array; ``ValueError`` naming ``name`` otherwise."""
    a = np.asarray(pts, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{name} must be a non-empty (N, D) array of points, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf")
    return a


def dtw(P, R) -> float:
    """Exact dynamic time warping with Euclidean point distance.

    DTW(P, R) = D[|P|, |R|] with D[0, 0] = 0, D[i, 0] = D[0, j] = inf and
    D[i, j] = ||P_i - R_j||_2 + min(D[i-1, j], D[i, j-1], D[i-1, j-1]).
    O(|P||R|) time; computed along anti-diagonals (each diagonal depends only on the previous two,
    so the update is vectorised and bit-identical to the textbook recursion).
    """
    p = points_array("P", P)
    r = points_array("R", R)
    if p.shape[1] != r.shape[1]:
        raise ValueError(f"P and R must have the same point dimension, got {p.shape} and {r.shape}")
    n, m = p.shape[0], r.shape[0]
    cost = np.linalg.norm(p[:, None, :] - r[None, :, :], axis=2)
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for s in range(2, n + m + 1):  # s = i + j, 1-based indices into acc
        i = np.arange(max(1, s - m), min(n, s - 1) + 1)
        j = s - i
        best = np.minimum(np.minimum(acc[i - 1, j], acc[i, j - 1]), acc[i - 1, j - 1])
        acc[i, j] = cost[i - 1, j - 1] + best
    return float(acc[n, m])


def drop_consecutive_duplicates(points, tol: float = 1e-6) -> np.ndarray:
    """Drop points closer than ``tol`` (m) to the last kept point (turns do not add DTW terms)."""
    a = points_array("points", points)
    keep = [0]
    for k in range(1, a.shape[0]):
        if np.linalg.norm(a[k] - a[keep[-1]]) > tol:
            keep.append(k)
    return a[keep]


def ndtw(P, R, threshold: float = R2R_NDTW_THRESHOLD) -> float:
    """Normalised DTW: nDTW = exp(-DTW(P', R) / (|R| * threshold)), P' = P without consecutive
    duplicate points. In (0, 1]; 1 iff P' follows R exactly point by point."""
    if not float(threshold) > 0:
        raise ValueError(f"threshold must be > 0, got {threshold}")
    p = drop_consecutive_duplicates(P)
    r = points_array("R", R)
    return float(math.exp(-dtw(p, r) / (r.shape[0] * float(threshold))))
