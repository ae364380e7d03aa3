"""Path planning and local control on the agent's own map (:mod:`vista_mani.agents.nav.mapping`).

- Planning grid (:class:`PlanGrid`): the observed part of the map (plus a margin) with obstacles
  inflated by ``inflation`` (0.18 m, the agent radius: the simulator allows a move when every point
  of it has clearance > 0.18 m on its own 5 cm grid, the same test on the same grid; 0.2 m closed
  real passages). Cells the agent has stood in count as traversable whatever the inflation says.
  Unknown cells are traversable but slow (``unknown_speed``), cells close to
  obstacles are slower too, so paths stay central in doorways. Geodesic travel distances come from
  fast marching (scikit-fmm) over the crop.
- Local control (:func:`choose_action`): among the 13 headings reachable by 0..6 turns either way,
  the one whose MoveAhead (with a one-move lookahead) lowers the travel distance most; turn towards
  it or move. When that greedy step makes no progress (a doorway at an unlucky heading), an exact
  A* over (x, y, heading) states of the real motion model on the map takes over, and its plan is
  replayed (:class:`PlanFollower`) while the agent is where the plan expects it.

Frontier detection and selection on top of this grid live in :mod:`vista_mani.agents.nav.frontier`.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import skfmm
from scipy import ndimage

from vista_mani.agents.nav.mapping import OccupancyMap, Pose2D, apply_action
from vista_mani.envs.actions import MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT


@dataclass(frozen=True)
class PlannerConfig:
    """Planning and exploration knobs (metres, degrees, steps). One config for both, because the
    frontier explorer (:mod:`vista_mani.agents.nav.frontier`) works on the same :class:`PlanGrid`
    and reads its frontier fields (``min_frontier_cells`` .. ``goal_patience``) from it."""

    inflation: float = 0.18
    comfort: float = 0.15
    """Beyond the inflation, travel slows linearly over this band (down to ``min_speed``)."""
    min_speed: float = 0.3
    unknown_speed: float = 0.5
    margin_m: float = 1.0
    """Planning crop margin around the observed area."""
    min_frontier_cells: int = 5
    min_pocket_m2: float = 0.3
    """Unknown pockets enclosed by the map (not reaching its edge) smaller than this are not worth a
    visit (the floor behind a sofa, under a bed); their frontiers are ignored."""
    frontier_reach: float = 0.4
    """A frontier counts as visited once the agent is this close to its nearest cell."""
    hysteresis: float = 1.0
    """Keep the current frontier unless another is this much (m) nearer."""
    goal_patience: int = 40
    """Steps spent on one frontier before it is given up."""
    revisit_gap: float = 1.0
    """Once no frontier is left, the explorer revisits reachable places at least this far (m) from
    every cell the agent has stood on (new close views: a small target is often missed from afar)."""
    revisit_spacing: float = 1.5
    """Revisit places are at least this far (m) apart."""
    tight_inflation: float = 0.12
    """The inflation of the last resort when nothing is reachable with ``inflation``: a start
    between furniture whose clearance (~0.2 m) a 5 cm map only just resolves (the inflated band
    closes the passage) would otherwise leave the agent turning on the spot."""
    step_size: float = 0.25
    rotate_deg: float = 30.0
    astar_expansions: int = 3000


# --------------------------------------------------------------------------- planning grid


class PlanGrid:
    """A crop of the occupancy map ready for planning: traversability, speed, travel fields.

    Cell arguments are global (row, col) of the :class:`OccupancyMap`; fields are crop-sized arrays
    (``inf`` = unreachable).
    """

    def __init__(self, occ: OccupancyMap, config: PlannerConfig, include: np.ndarray | None = None):
        self.occ = occ
        self.config = config
        cs = occ.config.cell_size
        self.cell_size = cs
        margin = int(math.ceil(config.margin_m / cs))
        self.r0, self.r1, self.c0, self.c1 = occ.crop_bounds(margin, include)
        sl = (slice(self.r0, self.r1), slice(self.c0, self.c1))
        self.occupied = occ.occupied[sl]
        self.free = occ.free[sl] & ~self.occupied
        self.unknown = ~(occ.free[sl] | self.occupied)
        clearance = ndimage.distance_transform_edt(~self.occupied) * cs
        self.clearance = clearance
        # where the agent has been is navigable for certain (its clearance > the agent radius), even
        # where the inflation (a little larger than the radius, for unseen obstacle parts) says no
        self.clear = clearance > config.inflation
        self.traversable = self.clear | (occ.visited[sl] & ~self.occupied)
        t = np.clip((clearance - config.inflation) / max(config.comfort, 1e-6), 0.0, 1.0)
        t = np.where(self.traversable, t, 0.0)
        speed = config.min_speed + (1.0 - config.min_speed) * t
        speed = np.where(self.unknown, np.minimum(speed, config.unknown_speed), speed)
        self.speed = np.where(self.traversable, speed, 0.0)

    @property
    def shape(self) -> tuple[int, int]:
        return self.traversable.shape

    def local(self, rc: np.ndarray) -> np.ndarray:
        """Global cells -> crop cells (same shape)."""
        rc = np.asarray(rc)
        return rc - np.array([self.r0, self.c0])

    def inside_local(self, lrc: np.ndarray) -> np.ndarray:
        h, w = self.shape
        return (lrc[..., 0] >= 0) & (lrc[..., 0] < h) & (lrc[..., 1] >= 0) & (lrc[..., 1] < w)

    def cells_of(self, xy: np.ndarray) -> np.ndarray:
        """Map metres (..., 2) -> crop cells (..., 2)."""
        return self.local(self.occ.to_cell(xy))

    def lookup(self, fld: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Field values at map points (..., 2); ``inf`` outside the crop."""
        lrc = self.cells_of(xy)
        ok = self.inside_local(lrc)
        out = np.full(ok.shape, np.inf)
        out[ok] = fld[lrc[ok][:, 0], lrc[ok][:, 1]]
        return out

    def travel_field(self, goal_local: np.ndarray) -> np.ndarray:
        """Travel distance (m at full speed) to the crop-cell mask ``goal_local``; 0 on the goal."""
        goal = goal_local & self.traversable
        if not np.any(goal):
            return np.full(self.shape, np.inf)
        if np.all(goal | ~self.traversable):
            return np.where(goal, 0.0, np.inf)
        phi = np.ma.MaskedArray(np.where(goal, -1.0, 1.0), mask=~self.traversable)
        try:
            t = skfmm.travel_time(phi, self.speed, dx=self.cell_size)
        except ValueError:  # no zero contour (degenerate masks)
            return np.where(goal, 0.0, np.inf)
        out = np.ma.filled(t.astype(np.float64), np.inf)
        out[goal] = 0.0
        out[~self.traversable] = np.inf
        return out

    def field_from_xy(self, xy: tuple[float, float]) -> np.ndarray:
        """Travel distance from the map point ``xy``: from its cell and, when that lies in the
        inflated band (the agent may stand there), also from the nearest clear cell."""
        lrc = self.cells_of(np.array(xy))
        goal = np.zeros(self.shape, dtype=bool)
        inside = bool(self.inside_local(lrc))
        if inside and self.traversable[lrc[0], lrc[1]]:
            goal[lrc[0], lrc[1]] = True
        if not (inside and self.clear[lrc[0], lrc[1]]):
            nearest = nearest_true(self.clear, lrc)
            if nearest is not None:
                goal[nearest[0], nearest[1]] = True
        if not np.any(goal):
            return np.full(self.shape, np.inf)
        return self.travel_field(goal)

    def moves_ok(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """Whether straight moves start (N, 2) -> end (N, 2) look safe on the map.

        No sample (1.25 cm apart) may touch an occupied cell; after the first sample in the clear
        (outside the inflated band) every sample must be traversable, and so must the end. The
        leading run may cross the band: the agent can stand in it (after a blocked move, or where
        the map's obstacles are a little off) and must be able to get out.
        """
        start = np.asarray(start, dtype=np.float64).reshape(-1, 2)
        end = np.asarray(end, dtype=np.float64).reshape(-1, 2)
        n = max(2, int(math.ceil(self.config.step_size / (self.cell_size * 0.25))) + 1)
        t = np.linspace(0.0, 1.0, n)[None, :, None]
        pts = start[:, None, :] + t * (end - start)[:, None, :]
        lrc = self.cells_of(pts)
        ok = self.inside_local(lrc)
        trav = np.zeros(ok.shape, dtype=bool)
        clear = np.zeros(ok.shape, dtype=bool)
        occ = np.ones(ok.shape, dtype=bool)
        idx = lrc[ok]
        trav[ok] = self.traversable[idx[:, 0], idx[:, 1]]
        clear[ok] = self.clear[idx[:, 0], idx[:, 1]]
        occ[ok] = self.occupied[idx[:, 0], idx[:, 1]]
        seen_clear = np.maximum.accumulate(clear, axis=1)
        return ~np.any(occ, axis=1) & ~np.any(seen_clear & ~trav, axis=1) & trav[:, -1]


def nearest_true(mask: np.ndarray, rc: np.ndarray, max_radius: int = 20) -> tuple[int, int] | None:
    """The True cell of ``mask`` nearest ``rc`` (ties: lowest row, then col), within ``max_radius``."""
    r, c = int(rc[0]), int(rc[1])
    h, w = mask.shape
    r0, r1, c0, c1 = (
        max(0, r - max_radius),
        min(h, r + max_radius + 1),
        max(0, c - max_radius),
        min(w, c + max_radius + 1),
    )
    if r0 >= r1 or c0 >= c1:
        return None
    sub = mask[r0:r1, c0:c1]
    rr, cc = np.nonzero(sub)
    if len(rr) == 0:
        return None
    d = (rr + r0 - r) ** 2 + (cc + c0 - c) ** 2
    i = int(np.lexsort((cc, rr, d))[0])
    return int(rr[i] + r0), int(cc[i] + c0)


# --------------------------------------------------------------------------- local control


def disc_mask(grid: PlanGrid, xy: Sequence[float] | np.ndarray, radius: float) -> np.ndarray:
    """Crop-cell mask of the cells whose centres lie within ``radius`` of the map point(s) ``xy``."""
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    mask = np.zeros(grid.shape, dtype=bool)
    k = int(math.ceil(radius / grid.cell_size))
    dr, dc = np.mgrid[-k : k + 1, -k : k + 1]
    for p in pts:
        c = grid.cells_of(p)
        rr, cc = dr + c[0], dc + c[1]
        cxy = grid.occ.to_xy(np.stack([rr + grid.r0, cc + grid.c0], axis=-1))
        keep = ((cxy - p) ** 2).sum(-1) <= radius**2
        rr, cc = rr[keep], cc[keep]
        ok = (rr >= 0) & (rr < grid.shape[0]) & (cc >= 0) & (cc < grid.shape[1])
        mask[rr[ok], cc[ok]] = True
    return mask


def _ends(grid: PlanGrid, xy: np.ndarray, yaws_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MoveAhead endpoints from each xy (N, 2) at each yaw (K,) -> (N, K, 2) and whether allowed."""
    yaw = np.radians(yaws_deg)
    d = grid.config.step_size * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    ends = xy[:, None, :] + d[None, :, :]
    starts = np.broadcast_to(xy[:, None, :], ends.shape)
    ok = grid.moves_ok(starts.reshape(-1, 2), ends.reshape(-1, 2)).reshape(ends.shape[:2])
    return ends, ok


class PlanFollower:
    """Replays an A* plan step by step while the agent is where the plan expects it and its moves
    still look safe on the map. Without it the greedy step retakes control the moment the agent
    backs out of a trap, and walks straight back in (seen in narrow diagonal corridors)."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.actions: list[int] = []
        self.expected: Pose2D | None = None

    def start(self, plan: Sequence[int], pose: Pose2D) -> None:
        self.actions = list(plan)
        self.expected = pose

    def next(self, grid: PlanGrid, pose: Pose2D) -> int | None:
        """The plan's next action, or None (and the plan dropped) if it no longer applies."""
        e = self.expected
        if (
            not self.actions
            or e is None
            or abs(e.x - pose.x) > 1e-4
            or abs(e.y - pose.y) > 1e-4
            or abs((e.yaw - pose.yaw + 180.0) % 360.0 - 180.0) > 1e-3
        ):
            self.clear()
            return None
        a = self.actions[0]
        cfg = grid.config
        new = apply_action(pose, a, cfg.step_size, cfg.rotate_deg)
        if (
            a == MOVE_AHEAD
            and not grid.moves_ok(np.array([[pose.x, pose.y]]), np.array([[new.x, new.y]]))[0]
        ):
            self.clear()
            return None
        self.actions.pop(0)
        self.expected = new
        return a


def choose_action(
    grid: PlanGrid,
    goal_field: np.ndarray,
    pose: Pose2D,
    follower: PlanFollower | None = None,
) -> tuple[int | None, list[int] | None]:
    """Next action towards the zero set of ``goal_field``.

    Returns ``(action, plan)``: ``action`` is None when the agent is already in the goal or no move
    leads anywhere; ``plan`` is the rest of the A* action list when the exact search was needed.
    With a ``follower``, an A* plan is remembered and replayed on the following calls.
    """
    cfg = grid.config
    xy = np.array([[pose.x, pose.y]])
    cur = float(grid.lookup(goal_field, xy)[0])
    if cur == 0.0:
        if follower is not None:
            follower.clear()
        return None, None
    if follower is not None:
        a = follower.next(grid, pose)
        if a is not None:
            return a, list(follower.actions)
    n = int(round(360.0 / cfg.rotate_deg))
    ks = np.arange(-(n // 2), n // 2 + 1)
    yaws = pose.yaw + ks * cfg.rotate_deg
    e1, ok1 = _ends(grid, xy, yaws)
    e1, ok1 = e1[0], ok1[0]
    c1 = np.where(ok1, grid.lookup(goal_field, e1), np.inf)
    e2, ok2 = _ends(grid, e1, yaws)
    c2 = np.where(ok2, grid.lookup(goal_field, e2.reshape(-1, 2)).reshape(ok2.shape), np.inf)
    c2 = c2 + 1e-3 * np.abs(ks - ks[:, None])
    cost = np.where(ok1, np.minimum(c1, c2.min(axis=1)), np.inf)
    cost = np.where(ok1 & (c1 == 0.0), 0.0, cost)
    # prefer fewer turns, then left (deterministic)
    order = sorted(range(len(ks)), key=lambda i: (abs(int(ks[i])), -int(ks[i])))
    best_i, best = None, math.inf
    for i in order:
        if cost[i] < best - 1e-9:
            best_i, best = i, float(cost[i])
    if best_i is None or not best < cur - 1e-6:
        plan = astar(grid, goal_field, pose)
        if plan:
            if follower is not None:
                follower.start(plan, pose)
                return follower.next(grid, pose), list(follower.actions)
            return plan[0], plan
        if best_i is None:
            return None, None
    k = int(ks[best_i])
    if k == 0:
        return MOVE_AHEAD, None
    return (ROTATE_LEFT if k > 0 else ROTATE_RIGHT), None


def astar(grid: PlanGrid, goal_field: np.ndarray, pose: Pose2D) -> list[int] | None:
    """Exact search over (x, y, heading) states of the discrete motion model on the map.

    Cost: the step length per MoveAhead, 0.02 per turn; heuristic: ``goal_field`` (admissible up to
    the speed weighting). Returns the action list, or None when nothing is found within
    ``astar_expansions``.
    """
    cfg = grid.config
    n = int(round(360.0 / cfg.rotate_deg))
    turn_cost = 0.02
    k0 = int(round(pose.yaw / cfg.rotate_deg)) % n
    start = (round(pose.x, 4), round(pose.y, 4), k0)

    def h(x: float, y: float) -> float:
        return float(grid.lookup(goal_field, np.array([x, y]))[()])

    h0 = h(start[0], start[1])
    heap: list = [(h0 if math.isfinite(h0) else 0.0, 0.0, 0, start)]
    parent: dict = {start: None}
    best_g = {start: 0.0}
    counter = 0
    expansions = 0
    while heap and expansions < cfg.astar_expansions:
        _, g, _, st = heapq.heappop(heap)
        if g > best_g.get(st, math.inf) + 1e-12:
            continue
        x, y, k = st
        if h(x, y) == 0.0:
            actions = []
            while parent[st] is not None:
                st, a = parent[st]
                actions.append(a)
            return actions[::-1] or None
        expansions += 1
        succ = [
            ((x, y, (k + 1) % n), ROTATE_LEFT, turn_cost),
            ((x, y, (k - 1) % n), ROTATE_RIGHT, turn_cost),
        ]
        yaw = math.radians(k * cfg.rotate_deg)
        nx, ny = x + cfg.step_size * math.cos(yaw), y + cfg.step_size * math.sin(yaw)
        if grid.moves_ok(np.array([[x, y]]), np.array([[nx, ny]]))[0]:
            succ.append(((round(nx, 4), round(ny, 4), k), MOVE_AHEAD, cfg.step_size))
        for ns, a, c in succ:
            ng = g + c
            if ng < best_g.get(ns, math.inf) - 1e-12:
                hv = h(ns[0], ns[1])
                if not math.isfinite(hv):
                    continue
                best_g[ns] = ng
                parent[ns] = (st, a)
                counter += 1
                heapq.heappush(heap, (ng + hv, ng, counter, ns))
    return None
