"""Frontier exploration on the agent's own map, planned with :mod:`vista_mani.agents.nav.planning`.

- Frontiers (:func:`detect_frontiers`): known-free traversable cells with an unknown 4-neighbour,
  grouped into 8-connected clusters (``scipy.ndimage.label``); clusters smaller than
  ``min_frontier_cells`` are dropped. Their order is deterministic and depends only on the map and
  the pose: geodesic distance from the agent, then absolute bearing off the heading, then the cell
  index of the cluster's nearest cell. Nothing depends on how many episodes ran before (CoW's
  original alternated its exploration direction on every reset).
- An optional ``frontier_scorer(frontiers, context) -> scores`` (:class:`FrontierScorer`) reorders
  them (highest score first, ties keep the default order); the commonsense (ESC-style) scorer plugs
  in here.
- :class:`FrontierExplorer` keeps the chosen frontier across steps and drives to it with
  :func:`vista_mani.agents.nav.planning.choose_action`. Once no frontier is left (small ones and
  pockets included), it revisits places far from the agent's trail (:func:`find_revisits`, scored
  like frontiers), and when even those are out of reach it plans once more with the tight
  inflation: turning on the spot for the rest of the episode finds nothing new.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from scipy import ndimage

from vista_mani.agents.nav.mapping import OccupancyMap, Pose2D
from vista_mani.agents.nav.planning import (
    PlanFollower,
    PlanGrid,
    PlannerConfig,
    choose_action,
    disc_mask,
)

# --------------------------------------------------------------------------- frontiers


def detect_frontiers(
    free: np.ndarray, unknown: np.ndarray, traversable: np.ndarray | None = None
) -> np.ndarray:
    """Frontier cells: known-free (and traversable, if given) cells with an unknown 4-neighbour."""
    near_unknown = ndimage.binary_dilation(
        unknown, structure=ndimage.generate_binary_structure(2, 1)
    )
    out = free & near_unknown & ~unknown
    if traversable is not None:
        out &= traversable
    return out


def near_pockets(unknown: np.ndarray, min_cells: float) -> np.ndarray:
    """Cells 4-adjacent to small enclosed unknown components (fewer than ``min_cells`` cells and not
    touching the crop border)."""
    labels, n = ndimage.label(unknown)
    if n == 0:
        return np.zeros(unknown.shape, dtype=bool)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    small = sizes < min_cells
    small[0] = False
    small[border] = False
    pocket = small[labels]
    return ndimage.binary_dilation(pocket, structure=ndimage.generate_binary_structure(2, 1))


def cluster_frontiers(mask: np.ndarray, min_cells: int = 1) -> list[np.ndarray]:
    """8-connected clusters of ``mask`` with at least ``min_cells`` cells, as (N, 2) cell arrays in
    row-major order; the list is ordered by each cluster's first cell (deterministic)."""
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return []
    flat = labels.ravel()
    idx = np.flatnonzero(flat)
    lab = flat[idx]
    order = np.argsort(lab, kind="stable")
    idx, lab = idx[order], lab[order]
    splits = np.flatnonzero(np.diff(lab)) + 1
    out = []
    for group in np.split(idx, splits):
        if len(group) >= min_cells:
            out.append(np.stack(np.unravel_index(group, mask.shape), axis=1))
    return out


@dataclass(frozen=True)
class Frontier:
    """One frontier cluster as a scorer sees it. Positions are map metres (start frame)."""

    centroid_xy: tuple[float, float]
    size: int
    """Number of cells."""
    goal_xy: tuple[float, float]
    """The cluster cell the agent would drive to (its geodesically nearest one)."""
    goal_cell: tuple[int, int]
    """That cell as global (row, col) of the occupancy map."""
    distance: float
    """Travel distance (m, speed-weighted) from the agent to ``goal_xy``."""
    bearing_deg: float
    """Direction of ``goal_xy`` relative to the agent's heading (deg, CCW positive, in (-180, 180])."""
    cells: np.ndarray = field(repr=False, compare=False)
    """All cells, global (row, col), (N, 2)."""
    cells_xy: np.ndarray = field(repr=False, compare=False)
    """Their centres in map metres, (N, 2)."""
    kind: str = "frontier"
    """``frontier`` (known free next to unknown) or ``revisit`` (:func:`find_revisits`)."""


@dataclass(frozen=True)
class FrontierContext:
    """What a frontier scorer gets besides the frontiers."""

    agent_xy: tuple[float, float]
    agent_yaw_deg: float
    goal_text: str
    step: int
    cell_size: float
    occupancy: OccupancyMap | None = None
    observation: Mapping[str, Any] | None = None


class FrontierScorer(Protocol):
    """``scorer(frontiers, context) -> one score per frontier``; the highest is explored first."""

    def __call__(
        self, frontiers: Sequence[Frontier], context: FrontierContext
    ) -> Sequence[float]: ...


def frontier_sort_key(fr: Frontier, n_cols: int, cell_size: float) -> tuple[int, int, int]:
    """Deterministic default order: distance (in cells), then |bearing| (deg), then cell index."""
    return (
        int(round(fr.distance / cell_size)),
        int(round(abs(fr.bearing_deg))),
        fr.goal_cell[0] * n_cols + fr.goal_cell[1],
    )


def _bearing(pose: Pose2D, xy: np.ndarray) -> float:
    """Direction of ``xy`` off the agent's heading (deg, CCW positive, in [-180, 180))."""
    bearing = math.degrees(math.atan2(xy[1] - pose.y, xy[0] - pose.x)) - pose.yaw
    return float((bearing + 180.0) % 360.0 - 180.0)


def find_frontiers(
    grid: PlanGrid,
    agent_field: np.ndarray,
    pose: Pose2D,
    excluded_xy: Sequence[tuple[float, float]] = (),
    exclusion_radius: float = 0.4,
    relaxed: bool = False,
) -> list[Frontier]:
    """Reachable frontier clusters in the default order (:func:`frontier_sort_key`).

    ``agent_field`` is the travel field from the agent (:meth:`PlanGrid.field_from_xy`). Frontier
    cells within ``exclusion_radius`` of an ``excluded_xy`` point (visited or abandoned) are ignored.
    ``relaxed`` keeps small clusters and unknown pockets too (the last resort once the rest is
    explored: the target may sit on a shelf that only shows from a spot next to such a pocket).
    """
    cfg = grid.config
    mask = detect_frontiers(grid.free, grid.unknown, grid.traversable)
    if cfg.min_pocket_m2 > 0 and np.any(mask) and not relaxed:
        mask &= ~near_pockets(grid.unknown, cfg.min_pocket_m2 / grid.cell_size**2)
    if excluded_xy:
        rr, cc = np.nonzero(mask)
        if len(rr):
            xy = grid.occ.to_xy(np.stack([rr + grid.r0, cc + grid.c0], axis=1))
            ex = np.asarray(excluded_xy, dtype=np.float64)
            d2 = ((xy[:, None, :] - ex[None, :, :]) ** 2).sum(-1).min(axis=1)
            drop = d2 < exclusion_radius**2
            mask[rr[drop], cc[drop]] = False
    out = []
    for cells in cluster_frontiers(mask, 1 if relaxed else cfg.min_frontier_cells):
        d = agent_field[cells[:, 0], cells[:, 1]]
        if not np.any(np.isfinite(d)):
            continue
        # nearest cell; ties by row-major order (cells are row-major already)
        i = int(np.argmin(d))
        g = cells[i] + np.array([grid.r0, grid.c0])
        gxy = grid.occ.to_xy(g)
        gcells = cells + np.array([grid.r0, grid.c0])
        cells_xy = grid.occ.to_xy(gcells)
        cxy = cells_xy.mean(axis=0)
        out.append(
            Frontier(
                centroid_xy=(float(cxy[0]), float(cxy[1])),
                size=len(cells),
                goal_xy=(float(gxy[0]), float(gxy[1])),
                goal_cell=(int(g[0]), int(g[1])),
                distance=float(d[i]),
                bearing_deg=_bearing(pose, gxy),
                cells=gcells,
                cells_xy=cells_xy,
            )
        )
    n_cols = grid.occ.n
    out.sort(key=lambda f: frontier_sort_key(f, n_cols, grid.cell_size))
    return out


def find_revisits(
    grid: PlanGrid,
    agent_field: np.ndarray,
    pose: Pose2D,
    excluded_xy: Sequence[tuple[float, float]] = (),
    exclusion_radius: float = 0.4,
) -> list[Frontier]:
    """Places to revisit once the map has no frontier left, as ``kind="revisit"`` frontiers in the
    default order (:func:`frontier_sort_key`).

    A place is a reachable clear cell at least ``revisit_gap`` from every visited cell; the farthest
    such cell is picked first (ties: row-major), cells within ``revisit_spacing`` of it are dropped,
    and so on, up to 8 places. Each place's ``cells`` are the candidate cells within ``frontier_reach`` of it, so a
    scorer sees an area, not a point. Places near an ``excluded_xy`` point are skipped.
    """
    cfg = grid.config
    cs = grid.cell_size
    visited = grid.occ.visited[grid.r0 : grid.r1, grid.c0 : grid.c1]
    if not np.any(visited):
        return []
    gap = ndimage.distance_transform_edt(~visited) * cs
    ok = np.isfinite(agent_field) & grid.clear & (gap >= cfg.revisit_gap)
    if excluded_xy:
        ok &= ~disc_mask(grid, np.asarray(excluded_xy, dtype=np.float64), exclusion_radius)
    score = np.where(ok, gap, -1.0)
    out = []
    while len(out) < 8:
        i = int(np.argmax(score))
        if score.flat[i] < 0:
            break
        lrc = np.array(np.unravel_index(i, score.shape))
        g = lrc + np.array([grid.r0, grid.c0])
        gxy = grid.occ.to_xy(g)
        near = disc_mask(grid, gxy, cfg.frontier_reach) & ok
        cells = np.argwhere(near) + np.array([grid.r0, grid.c0])
        score[disc_mask(grid, gxy, cfg.revisit_spacing)] = -1.0
        out.append(
            Frontier(
                centroid_xy=(float(gxy[0]), float(gxy[1])),
                size=len(cells),
                goal_xy=(float(gxy[0]), float(gxy[1])),
                goal_cell=(int(g[0]), int(g[1])),
                distance=float(agent_field[lrc[0], lrc[1]]),
                bearing_deg=_bearing(pose, gxy),
                cells=cells,
                cells_xy=grid.occ.to_xy(cells),
                kind="revisit",
            )
        )
    out.sort(key=lambda f: frontier_sort_key(f, grid.occ.n, cs))
    return out


def apply_scorer(
    frontiers: list[Frontier], scorer: FrontierScorer | None, context: FrontierContext
) -> list[Frontier]:
    """Reorder by the scorer's scores (highest first; a stable sort keeps the default order on ties)."""
    if scorer is None or not frontiers:
        return frontiers
    scores = [float(s) for s in scorer(frontiers, context)]
    if len(scores) != len(frontiers):
        raise ValueError(
            f"frontier scorer returned {len(scores)} scores for {len(frontiers)} frontiers"
        )
    order = sorted(range(len(frontiers)), key=lambda i: -scores[i])
    return [frontiers[i] for i in order]


# --------------------------------------------------------------------------- explorer


@dataclass
class ExploreStep:
    """What :meth:`FrontierExplorer.step` decided (for the policy and for debugging)."""

    action: int | None
    frontier: Frontier | None
    frontiers: int


class FrontierExplorer:
    """Keeps the frontier being explored across steps, gives up on ones that do not work out.

    Deterministic: its state is reset per episode and every choice is a function of the map and
    the pose.
    """

    def __init__(self, config: PlannerConfig | None = None, scorer: FrontierScorer | None = None):
        self.config = config or PlannerConfig()
        self.scorer = scorer
        self.follower = PlanFollower()
        self.reset()

    def reset(self) -> None:
        self.excluded: list[tuple[float, float]] = []
        self.current: tuple[float, float] | None = None
        self._steps_on_current = 0
        self._best_on_current = math.inf
        self._since_progress = 0
        self.follower.clear()

    def exclude(self, xy: tuple[float, float]) -> None:
        self.excluded.append((float(xy[0]), float(xy[1])))

    def _give_up_current(self) -> None:
        self.follower.clear()
        if self.current is not None:
            self.exclude(self.current)
        self.current = None

    def _targets(
        self, occ: OccupancyMap, pose: Pose2D, fields: list[tuple[PlanGrid, np.ndarray]]
    ) -> tuple[PlanGrid | None, list[Frontier]]:
        """The grid and the places to go, in the order of the last resorts: frontiers, small
        frontiers and pockets, revisits; then the same with the tight inflation. ``fields`` caches
        each inflation's grid and travel field from the agent for one step (the map and the pose
        do not change between its attempts; only the exclusions do)."""
        cfg = self.config
        ex, r = self.excluded, cfg.frontier_reach
        tight = replace(cfg, inflation=min(cfg.inflation, cfg.tight_inflation))
        for k, c in enumerate((cfg, tight) if tight.inflation < cfg.inflation else (cfg,)):
            if k == len(fields):
                grid = PlanGrid(occ, c)
                fields.append((grid, grid.field_from_xy((pose.x, pose.y))))
            grid, agent_field = fields[k]
            frontiers = find_frontiers(grid, agent_field, pose, ex, r)
            if not frontiers:
                frontiers = find_frontiers(grid, agent_field, pose, ex, r, relaxed=True)
            if not frontiers:
                frontiers = find_revisits(grid, agent_field, pose, ex, r)
            if frontiers:
                return grid, frontiers
        return None, []

    def step(
        self, occ: OccupancyMap, pose: Pose2D, context: FrontierContext, scored: bool = True
    ) -> ExploreStep:
        """The next action; ``scored=False`` leaves the scorer out (default order, hysteresis):
        the way out of a scorer whose choice flips back and forth with the view."""
        cfg = self.config
        scorer = self.scorer if scored else None
        fields: list[tuple[PlanGrid, np.ndarray]] = []
        for _attempt in range(4):
            grid, frontiers = self._targets(occ, pose, fields)
            if grid is None:
                return ExploreStep(None, None, 0)
            ranked = apply_scorer(frontiers, scorer, context)
            chosen = ranked[0]
            keep = None
            if self.current is not None:
                keep = _frontier_near(frontiers, self.current, cfg.frontier_reach)
                if (
                    keep is not None
                    and scorer is None
                    and keep.distance <= chosen.distance + cfg.hysteresis
                ):
                    chosen = keep
            if keep is None or chosen is not keep:
                self.follower.clear()
                self._steps_on_current = 0
                self._best_on_current = math.inf
                self._since_progress = 0
            self.current = chosen.goal_xy
            # reached: close enough to the frontier cell -> mark visited and pick another
            if _dist((pose.x, pose.y), chosen.goal_xy) <= cfg.frontier_reach:
                self._give_up_current()
                continue
            goal = disc_mask(grid, chosen.goal_xy, 0.5 * cfg.frontier_reach) & grid.traversable
            if not np.any(goal):
                gl = grid.local(np.array(chosen.goal_cell))
                goal[gl[0], gl[1]] = grid.traversable[gl[0], gl[1]]
            fld = grid.travel_field(goal)
            action, _plan = choose_action(grid, fld, pose, self.follower)
            here = float(grid.lookup(fld, np.array([pose.x, pose.y]))[()])
            if here < self._best_on_current - 0.05:
                self._best_on_current = here
                self._since_progress = 0
            else:
                self._since_progress += 1
            self._steps_on_current += 1
            if (
                action is None
                or self._steps_on_current > cfg.goal_patience
                or self._since_progress > 12
            ):
                self._give_up_current()
                continue
            return ExploreStep(action, chosen, len(frontiers))
        return ExploreStep(None, None, 0)


def _dist(a: Sequence[float], b: Sequence[float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _frontier_near(
    frontiers: Sequence[Frontier], xy: tuple[float, float], radius: float
) -> Frontier | None:
    """The first frontier with a cell within ``radius`` of ``xy`` (the one being explored), if any."""
    p = np.asarray(xy, dtype=np.float64)
    for f in frontiers:
        if float(np.min(((f.cells_xy - p) ** 2).sum(axis=1))) <= radius**2:
            return f
    return None
