"""Alignment memory: the Perceptual Alignment Filter's A_t back-projected into a 2-D log-odds map.

Why: A_t lives in image space and is gone when the agent turns; a frontier or a goal candidate
outside the current view would carry nothing of what the filter saw there. Here every frame's A_t
lands in a map layer in the start frame (the geometry of
:class:`~vista_mani.agents.nav.goal_map.GoalMap`: ``size_m`` square, row = y, col = x, the same
:mod:`~vista_mani.agents.nav.mapping` helpers), so "the filter once saw the goal over there" and
"the filter looked there and saw nothing" both persist.

Per frame (:meth:`AlignmentMemory.update`; observation conventions of ``GoalMap.update``: OpenCV
z-depth, pixel centres at u + 0.5, ``camera_pose`` camera -> body, ``pose`` the dead-reckoned body
pose): every ``pixel_stride``-th valid depth pixel is back-projected; points farther than
``max_range`` (horizontally from the camera) or outside the height band [``min_height``,
``max_height``] (the floor-to-furniture-top column where goals stand; the ceiling says nothing
about them) add nothing. Each cell hit by the remaining points takes **one** update per frame:

- **hit**: some of its pixels have attention >= ``threshold``: + ``hit_logodds`` x their mean
  attention;
- **miss** (negative evidence): all of its pixels are below ``threshold``: + ``miss_logodds``;

then the log-odds are clamped to ``clamp``. Cells never seen stay unknown (log-odds 0, and they do
not count in :meth:`peak_near`, :meth:`support`, :meth:`cells_above`).

Cost: about 1.3 ms per update at 224 x 224 with stride 2 (12.5k points) on one core, 10 ms at
stride 1; ``benchmarks/bench_alignment_memory.py`` measures it against a 3 ms budget on rendered
train frames (3.0 ms median on this 2-core machine, 2026-12-18).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vista_mani.agents.nav.mapping import (
    Pose2D,
    backproject,
    body_to_map,
    cell_to_xy,
    grid_origin,
    xy_to_cell,
)


class AlignmentMemoryError(ValueError):
    """A bad alignment-memory setting or input (the message names the field or array)."""


@dataclass(frozen=True)
class AlignmentMemoryConfig:
    """Alignment-memory knobs (metres, log-odds, pixels); see the module docstring for the rules."""

    cell_size: float = 0.1
    hit_logodds: float = 0.8
    miss_logodds: float = -0.4
    max_range: float = 4.0
    threshold: float = 0.5
    clamp: tuple[float, float] = (-4.0, 4.0)
    size_m: float = 30.0
    pixel_stride: int = 2
    min_height: float = -0.05
    max_height: float = 2.2

    def __post_init__(self) -> None:
        lo, hi = self.clamp
        checks = (
            ("cell_size", self.cell_size > 0, "> 0"),
            ("size_m", self.size_m >= self.cell_size, ">= cell_size"),
            ("hit_logodds", self.hit_logodds > 0, "> 0"),
            ("miss_logodds", self.miss_logodds <= 0, "<= 0"),
            ("max_range", self.max_range > 0, "> 0"),
            ("threshold", 0 < self.threshold <= 1, "in (0, 1]"),
            ("clamp", lo < 0 < hi, "(lo, hi) with lo < 0 < hi"),
            ("pixel_stride", self.pixel_stride >= 1, ">= 1"),
            ("min_height", self.min_height < self.max_height, "< max_height"),
        )
        for name, ok, rule in checks:
            if not ok:
                raise AlignmentMemoryError(
                    f"AlignmentMemory {name}={getattr(self, name)!r}: must be {rule}"
                )

    @property
    def n(self) -> int:
        return int(math.ceil(self.size_m / self.cell_size))


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


class AlignmentMemory:
    """The A_t map layer (see the module docstring). Call :meth:`reset` per episode and
    :meth:`update` per frame that has an A_t."""

    def __init__(
        self,
        cell_size: float = 0.1,
        hit_logodds: float = 0.8,
        miss_logodds: float = -0.4,
        max_range: float = 4.0,
        threshold: float = 0.5,
        clamp: tuple[float, float] = (-4.0, 4.0),
        *,
        size_m: float = 30.0,
        pixel_stride: int = 2,
        min_height: float = -0.05,
        max_height: float = 2.2,
    ) -> None:
        self.config = AlignmentMemoryConfig(
            float(cell_size),
            float(hit_logodds),
            float(miss_logodds),
            float(max_range),
            float(threshold),
            (float(clamp[0]), float(clamp[1])),
            float(size_m),
            int(pixel_stride),
            float(min_height),
            float(max_height),
        )
        self.n = self.config.n
        self.origin = grid_origin(self.n, self.config.cell_size)
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.logodds = np.zeros((n, n), dtype=np.float32)
        self.observed = np.zeros((n, n), dtype=bool)
        self.frames = 0

    # ------------------------------------------------------------- coordinates
    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Metres (..., 2) -> (row, col) (..., 2); may lie outside the grid."""
        return xy_to_cell(xy, self.origin, self.config.cell_size)

    def to_xy(self, rc: np.ndarray) -> np.ndarray:
        """(row, col) (..., 2) -> metres of the cell centre (..., 2)."""
        return cell_to_xy(rc, self.origin, self.config.cell_size)

    def _inside(self, rc: np.ndarray) -> np.ndarray:
        return (rc[..., 0] >= 0) & (rc[..., 0] < self.n) & (rc[..., 1] >= 0) & (rc[..., 1] < self.n)

    # ------------------------------------------------------------------ update
    def update(
        self,
        attention: np.ndarray,
        depth: np.ndarray,
        intrinsics: np.ndarray,
        camera_pose: np.ndarray,
        pose: Pose2D,
    ) -> None:
        """Add one frame's A_t (H, W) in [0, 1], seen with ``depth`` (H, W) from ``pose``."""
        cfg = self.config
        depth = np.asarray(depth, dtype=np.float32)
        if depth.ndim == 3:
            depth = depth[..., 0]
        att = np.asarray(attention, dtype=np.float32)
        if att.shape != depth.shape:
            raise AlignmentMemoryError(
                f"AlignmentMemory.update: attention shape {att.shape} != depth shape {depth.shape}"
            )
        T = np.asarray(camera_pose, dtype=np.float64)
        self.frames += 1
        body, pix = backproject(depth, intrinsics, T, stride=cfg.pixel_stride)
        if len(body) == 0:
            return
        pts = body_to_map(body, pose)
        cam = body_to_map(T[None, :3, 3], pose)[0, :2]
        rng = np.hypot(pts[:, 0] - cam[0], pts[:, 1] - cam[1])
        keep = (
            (rng <= cfg.max_range) & (pts[:, 2] >= cfg.min_height) & (pts[:, 2] <= cfg.max_height)
        )
        rc = self.to_cell(pts[keep, :2])
        a = att[pix[keep, 0], pix[keep, 1]].astype(np.float64)
        ok = self._inside(rc)
        flat, a = rc[ok, 0] * self.n + rc[ok, 1], a[ok]
        if len(flat) == 0:
            return
        cells, inv = np.unique(flat, return_inverse=True)
        hit = a >= cfg.threshold
        n_hit = np.bincount(inv, weights=hit, minlength=len(cells))
        a_hit = np.bincount(inv, weights=np.where(hit, a, 0.0), minlength=len(cells))
        delta = np.where(
            n_hit > 0, cfg.hit_logodds * a_hit / np.maximum(n_hit, 1.0), cfg.miss_logodds
        )
        L = self.logodds.reshape(-1)
        L[cells] = np.clip(L[cells] + delta, *cfg.clamp)
        self.observed.reshape(-1)[cells] = True

    # ------------------------------------------------------------------ queries
    def value(self, xy: tuple[float, float] | np.ndarray) -> float:
        """Log-odds of the cell at ``xy`` (0 when unknown or outside the grid)."""
        rc = self.to_cell(np.asarray(xy, dtype=np.float64).reshape(2))
        if not self._inside(rc):
            return 0.0
        return float(self.logodds[rc[0], rc[1]])

    def _near(self, points_xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of the observed cells whose centre lies within ``radius`` of a point."""
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        cs = self.config.cell_size
        k = int(math.ceil(max(radius, 0.0) / cs)) + 1
        dr, dc = np.mgrid[-k : k + 1, -k : k + 1]
        rc = self.to_cell(pts)[:, None, :] + np.stack([dr.ravel(), dc.ravel()], 1)[None]
        d = np.hypot(*(self.to_xy(rc) - pts[:, None, :]).transpose(2, 0, 1))
        rc = rc[(d <= radius) & self._inside(rc)]
        if len(rc) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        rc = np.unique(rc, axis=0)
        rc = rc[self.observed[rc[:, 0], rc[:, 1]]]
        return rc[:, 0], rc[:, 1]

    def peak_near(self, xy: tuple[float, float] | np.ndarray, radius: float) -> float:
        """Highest probability (sigmoid of the log-odds) of the observed cells within ``radius``
        metres of ``xy``; 0 when none of them was observed."""
        rr, cc = self._near(np.asarray(xy, dtype=np.float64), radius)
        if len(rr) == 0:
            return 0.0
        return float(_sigmoid(float(self.logodds[rr, cc].max())))

    def support(self, points_xy: np.ndarray, radius: float) -> float:
        """Mean probability of the observed cells within ``radius`` of any of ``points_xy`` (N, 2)
        (an instance's footprint); 0 when none was observed."""
        rr, cc = self._near(points_xy, radius)
        if len(rr) == 0:
            return 0.0
        return float(_sigmoid(self.logodds[rr, cc].astype(np.float64)).mean())

    def cells_above(self, p: float) -> np.ndarray:
        """Map xy (N, 2) of the observed cells with probability >= ``p``."""
        if not 0.0 < p < 1.0:
            raise AlignmentMemoryError(f"AlignmentMemory.cells_above: p={p!r} must be in (0, 1)")
        lo = math.log(p / (1.0 - p))
        rr, cc = np.nonzero(self.observed & (self.logodds >= lo))
        return self.to_xy(np.stack([rr, cc], axis=1)).reshape(-1, 2)
