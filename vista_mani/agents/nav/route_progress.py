"""Route progress: which sub-instruction of an R2R-style route is current, from the agent's own map
and motion (pure numpy; nothing privileged).

Why: a route instruction is a sequence ("turn around, leave the kitchen, pass the sofa on your left,
enter the bedroom, stop by the desk"). An agent that only searches for the last landmark stops at
the first lookalike in the start room; one that knows how far along the route it is can look for
the right doorway now and accept the stop landmark only in the room the route ends in.

Advance rules (each advance is logged with its reason, :meth:`RouteProgress.state`):

* ``turn``: the heading changed, relative to the heading when the turn became current, by its
  nominal angle (left / right 90 deg, sharp 135, around 180) less ``turn_tolerance``, towards its
  side ("around": either way): 60 / 120 / 150 deg on the 30 deg lattice. Not executed within
  ``turn_budget_m`` m of travel: skipped (the agent followed the route's corridor anyway).
* ``leave`` / ``enter``: a doorway crossing. A MoveAhead's segment is sampled every half cell; at
  each sample :func:`gap_test` looks across the motion along the apartment's two wall orientations
  (:func:`wall_orientation`: walls are axis-aligned in the world and start yaws multiples of 30
  deg, so in the start frame they lie at 0, 30 or 60 deg mod 90; a gap between two corners at
  another angle is no doorway) for a *doorway*: occupied cells on both sides ``min_width`` ..
  ``max_width`` apart (the rays look within one cell of their line: a wall seen from one side is
  one cell thick in the map), each side a wall going on along the gap line for ``wall_length``
  (>= ``wall_fill`` of it occupied) and thin across it at the jamb (no occupied cell
  ``max_thickness``/2 in front of or behind it: furniture beside a furniture gap is deep, a 0.1
  m wall is not; testing further along the wall too lost real doorways with furniture beside
  them on train routes). A
  crossing within ``same_door`` of an earlier one is the same doorway. A crossing completes the
  next ``enter`` at or after the current step and everything before it (a ``leave`` and the first
  ``enter`` are one doorway; passes and turns before a doorway were in the room just left). No
  crossing within ``door_budget_m``: skipped.
* ``pass``: the caller reports where it sees the landmark (map xy of its detected points); it is
  passed once the agent is within ``pass_near`` of it, or level with or past it (along-track <= 0)
  with it within ``pass_lateral`` to the side. Side = sign of the cross product of the heading and
  the landmark direction (positive = left); a wrong side is logged, the step still advances. Not
  seen within ``pass_budget_steps`` steps or ``pass_budget_m`` m: skipped; seen but not passed
  within twice that: skipped.
* ``stop``: never advances (the agent's Stop ends the route).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vista_mani.agents.nav.mapping import OccupancyMap, Pose2D
from vista_mani.agents.nav.sub_instructions import SubInstruction

XY = tuple[float, float]

#: Nominal signed heading change (deg, CCW positive) of each turn direction.
TURN_ANGLES: dict[str, float] = {
    "left": 90.0,
    "right": -90.0,
    "around": 180.0,
    "sharp left": 135.0,
    "sharp right": -135.0,
}


def wrap_deg(a: float) -> float:
    """An angle in [-180, 180)."""
    return (a + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class DoorwayConfig:
    """What counts as a doorway in the occupancy map (metres); see the module docstring."""

    min_width: float = 0.6
    max_width: float = 1.4
    wall_length: float = 0.4
    """Doors are >= 0.4 m from the ends of their wall (the generator's rule); a small object
    beside a gap is not a wall this long."""
    wall_fill: float = 0.85
    max_thickness: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.min_width < self.max_width:
            w = (self.min_width, self.max_width)
            raise ValueError(f"DoorwayConfig: need 0 < min_width < max_width, got {w}")


@dataclass(frozen=True)
class ProgressConfig:
    """Advance rules and recovery budgets of :class:`RouteProgress` (metres, degrees, steps)."""

    turn_tolerance: float = 35.0
    turn_budget_m: float = 3.0
    door_budget_m: float = 12.0
    pass_budget_steps: int = 40
    pass_budget_m: float = 4.0
    pass_near: float = 1.0
    pass_lateral: float = 2.5
    same_door: float = 0.8
    doorway: DoorwayConfig = field(default_factory=DoorwayConfig)

    def __post_init__(self) -> None:
        if not 0 <= self.turn_tolerance < 90:
            raise ValueError(
                f"ProgressConfig.turn_tolerance={self.turn_tolerance}: must be in [0, 90) deg"
            )


@dataclass(frozen=True)
class Crossing:
    """A doorway the agent went through: gap centre (map m), the passage direction through it in the
    sense of the motion (deg, the wall's normal), the gap width (m), the step."""

    xy: tuple[float, float]
    heading: float
    width: float
    t: int


def _occupied_at(occ: OccupancyMap, grid: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Whether map points (..., 2) fall in occupied cells (outside the grid: no)."""
    rc = occ.to_cell(xy)
    ok = occ.inside(rc)
    out = np.zeros(ok.shape, dtype=bool)
    out[ok] = grid[rc[ok][:, 0], rc[ok][:, 1]]
    return out


def gap_test(
    occ: OccupancyMap,
    xy: np.ndarray,
    along_deg: np.ndarray,
    config: DoorwayConfig | None = None,
    occupied: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Doorway test at points ``xy`` (N, 2) for passages in directions ``along_deg`` (N,).

    Returns ``(ok, centre, width)``: whether a doorway (module docstring) crosses each point, the
    midpoint between its jambs (N, 2) and its width (N,). ``occupied`` is ``occ.occupied`` when the
    caller has it already."""
    cfg = config or DoorwayConfig()
    grid = occ.occupied if occupied is None else occupied
    cs = occ.config.cell_size
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    a = np.radians(np.asarray(along_deg, dtype=np.float64).reshape(-1))
    v = np.stack([np.cos(a), np.sin(a)], axis=1)
    u = np.stack([-v[:, 1], v[:, 0]], axis=1)  # across the passage (left of it)
    s = np.arange(cs / 2, cfg.max_width + 1e-9, cs / 2)
    hits, firsts = [], []
    for sign in (1.0, -1.0):
        pts = p[:, None, :] + sign * s[None, :, None] * u[:, None, :]
        occ_s = np.zeros(pts.shape[:2], dtype=bool)
        for off in (-cs, 0.0, cs):  # a wall seen from one side is one cell thick: a 3-cell band
            occ_s |= _occupied_at(occ, grid, pts + off * v[:, None, :])
        hit = occ_s.any(axis=1)
        first = np.where(hit, s[np.argmax(occ_s, axis=1)], np.inf)
        hits.append(hit)
        firsts.append(first)
    width = firsts[0] + firsts[1]
    ok = hits[0] & hits[1] & (width >= cfg.min_width) & (width <= cfg.max_width)
    half_diff = (np.where(ok, firsts[0], 0.0) - np.where(ok, firsts[1], 0.0)) / 2
    centre = p + half_diff[:, None] * u
    if not np.any(ok):
        return ok, centre, width
    t = np.arange(0.0, cfg.wall_length + 1e-9, cs / 2)
    half = cfg.max_thickness / 2
    for sign, first in ((1.0, firsts[0]), (-1.0, firsts[1])):
        f = np.where(np.isfinite(first), first, 0.0)
        jamb = p + (sign * f)[:, None] * u  # the first occupied sample on this side
        outward = sign * u
        line = jamb[:, None, :] + t[None, :, None] * outward[:, None, :]
        wall = np.zeros(line.shape[:2], dtype=bool)
        for off in (-cs, 0.0, cs):  # the wall face may sit a cell off the sampled line
            wall |= _occupied_at(occ, grid, line + off * v[:, None, :])
        ok &= wall.mean(axis=1) >= cfg.wall_fill
        inside = jamb + (cs / 2) * outward  # thin at the jamb (furniture may stand beside it)
        for side in (1.0, -1.0):
            ok &= ~_occupied_at(occ, grid, inside + side * (half + cs) * v)
    return ok, centre, width


def wall_orientation(occ: OccupancyMap, occupied: np.ndarray | None = None) -> float:
    """The map's wall orientation mod 90 deg, one of 0 / 30 / 60: the one along which occupied
    cells continue most often 0.2 m further (walls and furniture are axis-aligned in the world)."""
    grid = occ.occupied if occupied is None else occupied
    r0, c0, r1, c1 = occ.bbox
    if r1 < r0:
        return 0.0
    sub = grid[r0 : r1 + 1, c0 : c1 + 1]
    k = 0.2 / occ.config.cell_size
    best, best_score = 0.0, -1
    for theta in (0.0, 30.0, 60.0):
        score = 0
        for phi in (theta, theta + 90.0):
            dc = int(round(k * math.cos(math.radians(phi))))
            dr = int(round(k * math.sin(math.radians(phi))))
            h, w = sub.shape
            a = sub[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
            b = sub[max(0, dr) : h - max(0, -dr), max(0, dc) : w - max(0, -dc)]
            score += int(np.count_nonzero(a & b))
        if score > best_score:
            best, best_score = theta, score
    return best


class RouteProgress:
    """Tracks the current sub-instruction (module docstring). Call :meth:`update` once per step."""

    def __init__(
        self,
        steps: Sequence[SubInstruction],
        config: ProgressConfig | None = None,
        start: Pose2D | None = None,
    ) -> None:
        self.steps = list(steps)
        self.config = config or ProgressConfig()
        self.index = 0
        self.advances: list[dict] = []
        self.crossings: list[Crossing] = []
        self.route_crossings: list[Crossing] = []
        """The crossings that completed a ``leave`` / ``enter`` (the others led off the route)."""
        self.landmark_xy: tuple[float, float] | None = None
        self.pose = start or Pose2D()
        self.travelled = 0.0
        self.t = 0
        self._begin_current()

    # ------------------------------------------------------------------ queries
    @property
    def current(self) -> SubInstruction | None:
        """The current step (None once every step advanced)."""
        return self.steps[self.index] if self.index < len(self.steps) else None

    @property
    def at_stop(self) -> bool:
        """Every step before the final stop has advanced (or there are no steps left)."""
        cur = self.current
        return cur is None or (cur.kind == "stop" and self.index == len(self.steps) - 1)

    @property
    def last_route_crossing(self) -> Crossing | None:
        """The doorway of the last completed ``leave`` / ``enter`` (into the current room)."""
        return self.route_crossings[-1] if self.route_crossings else None

    def state(self) -> dict:
        """A JSON-ready snapshot for traces: current index and step, each advance's reason."""
        cur, lm = self.current, self.landmark_xy
        crossings = [
            {"xy": [round(v, 2) for v in c.xy], "heading": c.heading, "t": c.t}
            for c in self.crossings
        ]
        return {
            "index": self.index,
            "current": cur.describe() if cur is not None else None,
            "steps": [s.describe() for s in self.steps],
            "advances": list(self.advances),
            "crossings": crossings,
            "landmark_xy": None if lm is None else [round(v, 2) for v in lm],
        }

    # ------------------------------------------------------------------ update
    def update(
        self,
        pose: Pose2D,
        occ: OccupancyMap,
        t: int,
        landmark_xy: tuple[float, float] | None = None,
    ) -> list[dict]:
        """Advance from this step's pose (the previous one is remembered), the map and, while a
        ``pass`` is current, where its landmark is seen (None: not in this frame). Returns the
        advances made now."""
        prev = self.pose
        moved = math.hypot(pose.x - prev.x, pose.y - prev.y)
        self.pose, self.t = pose, int(t)
        self.travelled += moved
        before = len(self.advances)
        if moved > 1e-6:
            crossing = self._detect_crossing(prev, pose, occ)
            if crossing is not None:
                self.crossings.append(crossing)
                if self._on_crossing():
                    self.route_crossings.append(crossing)
        for _ in range(len(self.steps)):  # several steps may complete in one frame
            cur = self.current
            if cur is None or cur.kind == "stop":
                break
            reason = self._check(cur, pose, landmark_xy if cur.kind == "pass" else None)
            if reason is None:
                break
            self._advance(reason)
            landmark_xy = None  # this frame's detection was of the landmark just passed
        return self.advances[before:]

    # ---------------------------------------------------------------- internal
    def _begin_current(self) -> None:
        self._yaw0 = self.pose.yaw
        self._t0 = self.t
        self._m0 = self.travelled
        self.landmark_xy = None

    def _advance(self, reason: str) -> None:
        cur = self.current
        rec = {"t": self.t, "index": self.index, "step": cur.describe(), "reason": reason}
        if cur.kind == "turn":
            rec["from_yaw"] = self._yaw0  # the heading the turn is measured from
        self.advances.append(rec)
        self.index += 1
        self._begin_current()

    def _on_crossing(self) -> bool:
        """A doorway completes the next ``enter`` (or, with none left, the next ``leave``); False
        when no such step is left."""
        rest = range(self.index, len(self.steps))
        j = next((k for k in rest if self.steps[k].kind == "enter"), None)
        if j is None:
            j = next((k for k in rest if self.steps[k].kind == "leave"), None)
        if j is None:
            return False
        while self.index <= j:
            kind = self.steps[self.index].kind
            done = kind in ("leave", "enter")
            self._advance("doorway crossed" if done else "skipped: a doorway was crossed")
        return True

    def _check(
        self, step: SubInstruction, pose: Pose2D, landmark_xy: tuple[float, float] | None
    ) -> str | None:
        cfg = self.config
        metres = self.travelled - self._m0
        steps = self.t - self._t0
        if step.kind == "turn":
            nominal = TURN_ANGLES.get(step.direction or "", 0.0)
            d = wrap_deg(pose.yaw - self._yaw0)
            need = abs(nominal) - cfg.turn_tolerance
            if nominal and (
                abs(d) >= need
                if step.direction == "around"
                else (d * nominal > 0 and abs(d) >= need)
            ):
                return f"heading changed {d:+.0f} deg"
            if metres >= cfg.turn_budget_m:
                return f"skipped: not turned within {metres:.1f} m"
            return None
        if step.kind in ("leave", "enter"):
            if metres >= cfg.door_budget_m:
                return f"skipped: no doorway within {metres:.1f} m"
            return None
        if step.kind == "pass":
            return self._check_pass(step, pose, landmark_xy, metres, steps)
        return None

    def _check_pass(
        self, step: SubInstruction, pose: Pose2D, landmark_xy: XY | None, metres: float, steps: int
    ) -> str | None:
        cfg = self.config
        if landmark_xy is not None:
            self.landmark_xy = (float(landmark_xy[0]), float(landmark_xy[1]))
        if self.landmark_xy is None:
            if steps >= cfg.pass_budget_steps or metres >= cfg.pass_budget_m:
                return f"skipped: not seen in {steps} steps / {metres:.1f} m"
            return None
        dx, dy = self.landmark_xy[0] - pose.x, self.landmark_xy[1] - pose.y
        c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        along, lateral = c * dx + s * dy, c * dy - s * dx
        if math.hypot(dx, dy) <= cfg.pass_near or (along <= 0 and abs(lateral) <= cfg.pass_lateral):
            side = "left" if lateral > 0 else "right"
            named = f"named {step.side}" if step.side else "no side named"
            wrong = ", wrong side" if step.side and step.side != side else ""
            return f"passed on the {side} ({named}{wrong})"
        if steps >= 2 * cfg.pass_budget_steps or metres >= 2 * cfg.pass_budget_m:
            return f"skipped: seen, not passed in {steps} steps / {metres:.1f} m"
        return None

    def _detect_crossing(self, prev: Pose2D, pose: Pose2D, occ: OccupancyMap) -> Crossing | None:
        """The doorway the straight move prev -> pose went through, if any (module docstring)."""
        cfg = self.config
        cs = occ.config.cell_size
        length = math.hypot(pose.x - prev.x, pose.y - prev.y)
        n = max(2, int(math.ceil(length / (cs / 2))) + 1)
        f = np.linspace(0.0, 1.0, n)
        seg = np.array([prev.x, prev.y]) + f[:, None] * np.array([pose.x - prev.x, pose.y - prev.y])
        heading = math.degrees(math.atan2(pose.y - prev.y, pose.x - prev.x))
        occupied = occ.occupied
        theta = wall_orientation(occ, occupied)
        dirs = np.array([theta, theta + 90.0])
        xy = np.repeat(seg, len(dirs), axis=0)
        along = np.tile(dirs, len(seg))
        ok, centre, width = gap_test(occ, xy, along, cfg.doorway, occupied)
        if not np.any(ok):
            return None
        i = int(np.flatnonzero(ok)[np.argmin(width[ok])])  # the wall's own orientation: narrowest
        c = (float(centre[i, 0]), float(centre[i, 1]))
        for old in self.crossings:
            if math.hypot(c[0] - old.xy[0], c[1] - old.xy[1]) < cfg.same_door:
                return None
        normal = (
            float(along[i]) if math.cos(math.radians(along[i] - heading)) >= 0 else along[i] + 180
        )
        return Crossing(c, round(wrap_deg(normal), 1), round(float(width[i]), 3), self.t)
