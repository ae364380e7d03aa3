"""Route following for R2R-style instructions on top of the CoW stack (:mod:`.cow`).

Why: CoW (and VISTA, which inherits it) searches only for the stopping clause's landmark, so it
explores in whatever order the frontiers come and stops at the first lookalike, often in the start
room. Here the instruction is parsed once (:mod:`.route_parser`) into sub-instructions, their
progress is tracked (:mod:`.route_progress`) and the exploration decisions follow the current one:

* **orientation**: a look around (``spin_steps`` x RotateLeft, as CoW's spin: it maps the start
  room and its doorways), then an initial ``turn`` is executed in place (around 180 deg, left /
  right 90, sharp 135) instead of ending the spin wherever it started;
* **route heading** ``H``: the start heading plus that turn; after a doorway crossing the passage
  direction through it; after a later turn is executed (:mod:`.route_progress`), the heading it
  was measured from plus its nominal angle. Frontiers are ranked by travel distance +
  ``direction_weight`` m per 90 deg between their direction and the nearest of ``H`` and (while a
  turn is current) ``H`` + its angle, + ``behind_penalty`` m when they lie behind the wall line of
  the last doorway the route went through (minus ``stick_bonus`` for the one chosen last: the
  explorer has no hysteresis under a scorer). A base scorer's ranking (commonsense, VISTA's
  reasoner) adds ``base_weight`` m from its first to its last;
* **doorways**: while a ``leave`` / ``enter`` is current, the doorways of the map
  (:func:`find_doorways`: :func:`.route_progress.gap_test` at free cells whose clearance fits a
  doorway) not already crossed are candidates; the cheapest is the waypoint, a point
  ``door_beyond`` m past its gap. Cost: travel distance plus the same costs (the headings after
  every turn before the next doorway count) minus ``cue_bonus`` per *route cue* seen beyond it
  (within 60 deg of its passage direction): the furniture of the room the next ``enter`` names
  (:data:`ROOM_FURNITURE`) and the landmarks named after it, detected in every frame, the look
  around included. A doorway not reached within ``door_patience`` steps, or unreachable, is
  dropped;
* **the stop landmark** keeps driving CoW's goal map. An instance is only *admitted* (a target and a
  Stop for CoW's own rules) once no ``leave`` / ``enter`` remains, and when a doorway was crossed,
  only beyond its wall line (the room the route ends in); from ``release_step`` on every instance
  is admitted again (a monitor that missed a doorway must not cost the episode);
* **route-level Stop** (optional, off by default): success needs < 3 m and the stop landmark lies
  within 1.5 m of the goal, so a confirmed admitted instance within ``stop_radius`` of the agent
  could end the episode without CoW's close look; measured on train routes it did not help (a
  stop farther from the landmark is farther from the goal as often as not).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from vista_mani.agents.api import PolicyOptionError, TaskSpec
from vista_mani.agents.nav.frontier import Frontier, FrontierContext, FrontierScorer
from vista_mani.agents.nav.goal_map import GoalInstance, GoalMap
from vista_mani.agents.nav.mapping import OccupancyMap, Pose2D, backproject, body_to_map
from vista_mani.agents.nav.planning import (
    PlanFollower,
    PlanGrid,
    PlannerConfig,
    choose_action,
    disc_mask,
)
from vista_mani.agents.nav.route_progress import (
    TURN_ANGLES,
    ProgressConfig,
    RouteProgress,
    gap_test,
    wall_orientation,
    wrap_deg,
)
from vista_mani.agents.nav.sub_instructions import SubInstruction
from vista_mani.envs.actions import ROTATE_LEFT, ROTATE_RIGHT

#: (obs, landmark text) -> (H, W) relevance in [0, 1] (0.5 = the localizer's calibrated threshold)
Detector = Callable[[dict, str], np.ndarray]


#: Furniture every room of a type has in the scene generator's furniture plan (train-time knowledge
#: of the domain, as the commonsense priors are): what shows that a doorway leads into that room.
def _head(text: str) -> str:
    """The head noun of a landmark text (its last word, lower case): cue keys are one per head."""
    words = text.lower().split()
    return words[-1] if words else ""


ROOM_FURNITURE: dict[str, tuple[str, ...]] = {
    "kitchen": ("counter", "table"),
    "bedroom": ("bed", "dresser"),
    "office": ("desk",),
    "living room": ("sofa", "TV stand"),
    "bathroom": (),
}


@dataclass(frozen=True)
class FollowConfig:
    """Route-following knobs (metres, degrees, steps). ``spin_steps`` and ``stop_radius`` were
    compared on TRAIN routes 0-23 (``vista-mani eval --split train --episodes 24``, CoW + learned
    localizer); the rest are first settings, not tuned."""

    spin_steps: int = 12
    """RotateLefts of the look-around (CoW passes its own ``spin_steps`` option); 0 (turn only)
    on train routes 0-23: SR 0.708 / nDTW 0.633 against 0.750 / 0.651."""
    direction_weight: float = 2.0
    stick_bonus: float = 1.0
    base_weight: float = 1.0
    door_beyond: float = 0.6
    door_patience: int = 50
    door_every: int = 4
    """Steps between re-detections of the map's doorways while one is needed."""
    landmark_pixels: int = 40
    landmark_range: float = 5.0
    gate: bool = True
    behind_margin: float = 0.3
    behind_penalty: float = 4.0
    release_step: int = 170
    stop_radius: float = 0.0
    """Route-level Stop radius; 0 = off. On train routes 0-23: 1.0 m changed nothing (SR 0.750 both,
    SPL 0.683 vs 0.682), 1.5 m cost 2 successes (stopping farther from the landmark)."""
    cue_bonus: float = 2.0
    """Metres off a doorway's cost per route cue (module docstring) seen beyond it."""
    cue_min_points: int = 10
    cue_range: float = 6.0
    progress: ProgressConfig = field(default_factory=ProgressConfig)


@dataclass(frozen=True)
class Doorway:
    """A gap in a wall in the map: centre (m), passage direction (deg, either sense), width."""

    xy: tuple[float, float]
    along: float
    width: float


def find_doorways(grid: PlanGrid, config: ProgressConfig | None = None) -> list[Doorway]:
    """Doorways of the planning crop: :func:`gap_test` at every other free cell whose clearance fits
    half a doorway, at the map's two wall orientations; passing tests within 0.3 m are one
    doorway."""
    dcfg = (config or ProgressConfig()).doorway
    cs = grid.cell_size
    lo, hi = dcfg.min_width / 2 - cs, dcfg.max_width / 2 + cs
    cand = grid.free & (grid.clearance >= lo) & (grid.clearance <= hi)
    sub = np.zeros_like(cand)
    sub[::2, ::2] = True
    rr, cc = np.nonzero(cand & sub)
    if len(rr) == 0:
        return []
    xy = grid.occ.to_xy(np.stack([rr + grid.r0, cc + grid.c0], axis=1))
    occupied = grid.occ.occupied
    theta = wall_orientation(grid.occ, occupied)
    dirs = np.array([theta, theta + 90.0])
    pts = np.repeat(xy, len(dirs), axis=0)
    along = np.tile(dirs, len(xy))
    ok, centre, width = gap_test(grid.occ, pts, along, dcfg, occupied)
    ok &= np.hypot(*(centre - pts).T) <= dcfg.min_width / 2  # inside the gap, not beside it
    if not np.any(ok):
        return []
    centre, along, width = centre[ok], along[ok], width[ok]
    mark = np.zeros(grid.shape, dtype=np.int32)
    loc = grid.cells_of(centre)
    inside = grid.inside_local(loc)
    centre, along, width, loc = centre[inside], along[inside], width[inside], loc[inside]
    mark[loc[:, 0], loc[:, 1]] = 1
    labels, n = ndimage.label(ndimage.binary_dilation(mark > 0, iterations=int(0.15 / cs)))
    lab = labels[loc[:, 0], loc[:, 1]]
    out = []
    for k in range(1, n + 1):
        sel = lab == k
        if not np.any(sel):
            continue
        j = np.flatnonzero(sel)[np.argmin(width[sel])]
        m = centre[sel].mean(axis=0)
        out.append(Doorway((float(m[0]), float(m[1])), float(along[j]), float(width[j])))
    return out


def landmark_detector(localizer: object) -> Detector | None:
    """The localizer's ``relevance_many`` (the learned one's: it shares the goal's forward pass),
    or that of its ``text`` localizer (VISTA's perception wraps one); None without either."""
    for cand in (localizer, getattr(localizer, "text", None)):
        many = getattr(cand, "relevance_many", None)
        if callable(many):
            return lambda obs, text, _m=many: np.asarray(_m(obs, [text])[0], dtype=np.float32)
    return None


class RouteFollower:
    """Per-episode route following (module docstring); CoW calls :meth:`observe` every step."""

    def __init__(
        self,
        steps: Sequence[SubInstruction],
        config: FollowConfig | None = None,
        detector: Detector | None = None,
        rotate_deg: float = 30.0,
    ) -> None:
        self.config = cfg = config or FollowConfig()
        self.steps = list(steps)
        if not any(s.kind == "stop" for s in self.steps):
            self.steps.append(SubInstruction("stop"))
        self.progress = RouteProgress(self.steps, cfg.progress)
        self.detector = detector
        self.rotate_deg = float(rotate_deg)
        first = self.steps[0]
        self.initial_turn = (
            TURN_ANGLES.get(first.direction or "", 0.0) if first.kind == "turn" else 0.0
        )
        self.heading = self.initial_turn
        self.pose = Pose2D()
        self.t = 0
        self._spun = 0
        self.oriented = False
        self._last_frontier: tuple[float, float] | None = None
        self._doors: list[Doorway] = []
        self._doors_t = -(10**9)
        self._excluded: list[tuple[float, float]] = []
        self._door: Doorway | None = None
        self._door_target: tuple[float, float] | None = None
        self._door_steps = 0
        self._follower = PlanFollower()
        self._cues: dict[str, np.ndarray] = {}
        self._watched: list[str] = []
        self.mode = "orient"

    # ------------------------------------------------------------------ state
    @property
    def doors_pending(self) -> bool:
        """A ``leave`` / ``enter`` is current or still to come."""
        return any(s.kind in ("leave", "enter") for s in self.steps[self.progress.index :])

    def state(self) -> dict:
        """JSON-ready: the progress state plus the route heading, mode and doorway waypoint."""
        return {
            **self.progress.state(),
            "heading": round(self.heading, 1),
            "mode": self.mode,
            "door": None if self._door is None else [round(v, 2) for v in self._door.xy],
        }

    # -------------------------------------------------------------- per step
    def observe(self, obs: dict, pose: Pose2D, occ: OccupancyMap, t: int) -> None:
        """Update the progress from this step's pose, map and (``pass``) landmark detections."""
        self.pose, self.t = pose, int(t)
        self.mode = "orient" if not self.oriented else "follow"  # waypoint_action: "door"
        if self.detector is not None:
            texts = self.cue_texts() if self.config.cue_bonus > 0 else []
            for text in self._watched:
                if all(_head(text) != _head(t) for t in texts):
                    texts.append(text)
            for text in texts:
                pts = self._points(obs, pose, text, stride=4)
                if pts is not None:
                    self.note_cue(text, pts)
        if not self.oriented:
            aligned = abs(wrap_deg(self.heading - pose.yaw)) <= self.rotate_deg / 2
            if self._spun < self.config.spin_steps or not aligned:
                return
            self.oriented = True
        cur = self.progress.current
        seen = None
        if cur is not None and cur.kind == "pass" and cur.landmark and self.detector is not None:
            seen = self._see(obs, pose, cur.landmark)
        n_cross = len(self.progress.crossings)
        for adv in self.progress.update(pose, occ, t, seen):
            step = self.steps[adv["index"]]
            if adv["reason"] == "doorway crossed":
                self.heading = self.progress.crossings[-1].heading
            elif step.kind == "turn" and adv["reason"].startswith("heading changed"):
                turn = TURN_ANGLES.get(step.direction or "", 0.0)
                self.heading = wrap_deg(adv["from_yaw"] + turn)
        if len(self.progress.crossings) > n_cross:
            self._excluded.append(self.progress.crossings[-1].xy)
            self._drop_door()

    def _points(self, obs: dict, pose: Pose2D, text: str, stride: int = 2) -> np.ndarray | None:
        """Map xy (N, 2) of the pixels detected as ``text`` in this frame within
        ``landmark_range`` (None: fewer than ``landmark_pixels`` pixels)."""
        cfg = self.config
        mask = self.detector(obs, text) >= 0.5
        if int(np.count_nonzero(mask)) < cfg.landmark_pixels:
            return None
        pts, _ = backproject(obs["depth"], obs["intrinsics"], obs["camera_pose"], stride, mask)
        if len(pts) == 0:
            return None
        pts = body_to_map(pts, pose)
        keep = (pts[:, 2] >= 0.0) & (pts[:, 2] <= 2.0)
        keep &= np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y) <= cfg.landmark_range
        if int(np.count_nonzero(keep)) < max(1, cfg.landmark_pixels // stride**2):
            return None
        return pts[keep, :2]

    def _see(self, obs: dict, pose: Pose2D, text: str) -> tuple[float, float] | None:
        """Map xy (median of the detected points) of the landmark in this frame, if it shows."""
        pts = self._points(obs, pose, text)
        if pts is None:
            return None
        m = np.median(pts, axis=0)
        return float(m[0]), float(m[1])

    def note_cue(self, text: str, xy: np.ndarray) -> None:
        """Remember map points (N, 2) where a route cue was detected (the last 4000 per text)."""
        old = self._cues.get(text)
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        self._cues[text] = pts if old is None else np.concatenate([old, pts])[-4000:]

    def cue_points(self, text: str) -> np.ndarray:
        """Map points (N, 2) where ``text`` (a route cue, :meth:`cue_texts`) was detected so far."""
        return self._cues.get(text, np.zeros((0, 2)))

    def watch(self, texts: Sequence[str]) -> None:
        """Detect these texts every frame too (beside :meth:`cue_texts`), replacing the last set:
        VISTA watches its immediate goal's place so that :meth:`place_points` can say where it was
        seen. A room is watched through its furniture (:data:`ROOM_FURNITURE`)."""
        out: list[str] = []
        for text in texts:
            for t in ROOM_FURNITURE.get(text, (text,)) if text else ():
                if all(_head(t) != _head(o) for o in out):
                    out.append(t)
        self._watched = out

    def place_points(self, place: str) -> np.ndarray:
        """Map points (N, 2) where ``place`` was detected so far: a room's furniture
        (:data:`ROOM_FURNITURE`), else a landmark, matched by head noun (the cue keys are one text
        per head noun, so "the red vase" finds the points noted for "a blue vase")."""
        texts = ROOM_FURNITURE.get(place, (place,)) if place else ()
        heads = {_head(t) for t in texts}
        pts = [v for k, v in self._cues.items() if _head(k) in heads]
        return np.concatenate(pts) if pts else np.zeros((0, 2))

    def cue_texts(self) -> list[str]:
        """What shows the next doorway leads the right way: the furniture of the room it enters
        (:data:`ROOM_FURNITURE`) and the landmarks named after it, up to the following doorway
        (one text per head noun)."""
        rest = self.steps[self.progress.index :]
        j = next((k for k, s in enumerate(rest) if s.kind == "enter"), None)
        if j is None:
            return []
        texts = list(ROOM_FURNITURE.get(rest[j].room or "", ()))
        for s in rest[j + 1 :]:
            if s.kind == "enter":
                break
            if s.kind in ("pass", "stop") and s.landmark:
                texts.append(s.landmark)
        out, heads = [], set()
        for text in texts:
            head = _head(text)
            if head not in heads:
                heads.add(head)
                out.append(text)
        return out

    def _cue_count(self, xy: Sequence[float], away: np.ndarray) -> int:
        """How many route cues were seen beyond a doorway at ``xy`` (within 60 deg of ``away``, its
        direction from the agent's side, and ``cue_range``)."""
        cfg = self.config
        n = 0
        for text in self.cue_texts():
            pts = self._cues.get(text)
            if pts is None:
                continue
            rel = pts - np.asarray(xy, dtype=np.float64)
            d = np.hypot(rel[:, 0], rel[:, 1])
            ahead = rel @ away
            sel = (ahead > 0.3) & (d <= cfg.cue_range) & (ahead >= 0.5 * d)
            n += int(np.count_nonzero(sel) >= cfg.cue_min_points)
        return n

    def route_cost(self, xy: Sequence[float], agent_xy: Sequence[float]) -> float:
        """Metres the route adds to a waypoint's travel distance for the current sub-instruction
        (:meth:`_route_cost`: ``direction_weight`` per right angle off the route headings,
        ``behind_penalty`` back in the room the route left): VISTA's reasoner weighs it as it
        weighs distance, so it ranks waypoints as this follower does before its own cues."""
        return float(self._route_cost(xy, agent_xy, self._headings(through_door=False)))

    def orient_action(self) -> int | None:
        """The look-around, then the initial turn (in place); None once oriented."""
        if self.oriented:
            return None
        self.mode = "orient"
        if self._spun < self.config.spin_steps:
            self._spun += 1
            return ROTATE_LEFT
        d = wrap_deg(self.heading - self.pose.yaw)
        if abs(d) <= self.rotate_deg / 2:
            return None
        return ROTATE_LEFT if d > 0 else ROTATE_RIGHT

    # ----------------------------------------------------------------- stopping
    def admits(self, inst: GoalInstance) -> bool:
        """Whether a stop-landmark instance may be a target (module docstring)."""
        cfg = self.config
        if not cfg.gate or self.t >= cfg.release_step:
            return True
        if self.doors_pending:
            return False
        return not self.outside_room((float(inst.centroid[0]), float(inst.centroid[1])))

    def outside_room(self, xy: Sequence[float]) -> bool:
        """Whether ``xy`` lies behind the wall line of the last doorway the route went through
        (back in the room it left). Without a route crossing: never. Doorways crossed since do not
        bound the room: on train routes 0-23 that rule cost two successes, where the doorway
        the route was credited with had been a wrong one and the true one came later."""
        c = self.progress.last_route_crossing
        if c is None:
            return False
        h = math.radians(c.heading)
        ahead = (xy[0] - c.xy[0]) * math.cos(h) + (xy[1] - c.xy[1]) * math.sin(h)
        return ahead < -self.config.behind_margin

    def should_stop(
        self, goal_map: GoalMap, pose: Pose2D, active: Callable[[GoalInstance], bool]
    ) -> bool:
        """Route-level Stop: a confirmed, active (admitted) instance within ``stop_radius``."""
        r = self.config.stop_radius
        if r <= 0 or not self.oriented:
            return False
        return any(active(i) and i.distance(pose) <= r for i in goal_map.targets(pose))

    # -------------------------------------------------------------- exploration
    def scorer(self, base: FrontierScorer | None) -> FrontierScorer:
        """A frontier scorer that ranks by distance + direction cost (+ ``base``'s ranking)."""

        def score(frontiers: Sequence[Frontier], ctx: FrontierContext) -> list[float]:
            return self._score(frontiers, ctx, base)

        return score

    def _score(
        self, frontiers: Sequence[Frontier], ctx: FrontierContext, base: FrontierScorer | None
    ) -> list[float]:
        cfg = self.config
        n = len(frontiers)
        rank = np.zeros(n)
        if base is not None and n > 1:
            s = np.asarray([float(v) for v in base(frontiers, ctx)])
            order = sorted(range(n), key=lambda i: -s[i])
            rank[order] = np.arange(n) / (n - 1)
        costs = []
        headings = self._headings(through_door=False)
        for i, f in enumerate(frontiers):
            cost = f.distance + self._route_cost(f.centroid_xy, ctx.agent_xy, headings)
            cost += cfg.base_weight * rank[i]
            if self._last_frontier is not None:
                d = np.hypot(*(f.cells_xy - np.asarray(self._last_frontier)).T)
                if float(np.min(d)) < 0.5:
                    cost -= cfg.stick_bonus
            costs.append(cost)
        best = int(np.argmin(costs)) if costs else None
        self._last_frontier = frontiers[best].goal_xy if best is not None else None
        return [-c for c in costs]

    def _headings(self, through_door: bool) -> list[float]:
        """``H`` and the headings after the turns still to come: the current step's (frontiers) or
        every turn before the next doorway (doorways): the route may go on straight or turn. (The
        direction of a seen ``pass`` landmark as one more heading changed nothing on train routes
        0-23: nDTW 0.630 against 0.631.)"""
        out, h = [self.heading], self.heading
        for step in self.steps[self.progress.index :]:
            if step.kind == "turn":
                h = wrap_deg(h + TURN_ANGLES.get(step.direction or "", 0.0))
                out.append(h)
            if not through_door or step.kind in ("leave", "enter", "stop"):
                break
        return out

    def _route_cost(
        self, xy: Sequence[float], agent_xy: Sequence[float], headings: Sequence[float]
    ) -> float:
        """Metres added to a waypoint's travel distance: ``direction_weight`` per 90 deg between its
        direction and the nearest of ``headings``, ``behind_penalty`` back in the room the route
        left (:meth:`outside_room`)."""
        cfg = self.config
        bearing = math.degrees(math.atan2(xy[1] - agent_xy[1], xy[0] - agent_xy[0]))
        dev = min(abs(wrap_deg(bearing - h)) for h in headings)
        cost = cfg.direction_weight * dev / 90.0
        if self.outside_room(xy):
            cost += cfg.behind_penalty
        return cost

    def _drop_door(self, exclude: bool = False) -> None:
        if exclude and self._door is not None:
            self._excluded.append(self._door.xy)
        self._door, self._door_target, self._door_steps = None, None, 0
        self._follower.clear()

    def waypoint_action(
        self, occ: OccupancyMap, planner: PlannerConfig, pose: Pose2D
    ) -> int | None:
        """While a ``leave`` / ``enter`` is current: the next action towards (and through) a
        doorway; None = no doorway to go for (explore the frontiers instead)."""
        cur = self.progress.current
        if not self.oriented or cur is None or cur.kind not in ("leave", "enter"):
            if self._door is not None:
                self._drop_door()
            return None
        grid = PlanGrid(occ, planner)
        agent_fld = None
        if self._door is None:
            if self.t - self._doors_t >= self.config.door_every:
                self._doors, self._doors_t = find_doorways(grid, self.config.progress), self.t
            agent_fld = grid.field_from_xy((pose.x, pose.y))
            self._pick_door(grid, agent_fld, pose)
            if self._door is None:
                return None
        self._door_steps += 1
        if self._door_steps > self.config.door_patience:
            self._drop_door(exclude=True)
            return None
        goal = disc_mask(grid, self._door_target, 0.25) & grid.traversable
        fld = grid.travel_field(goal)
        action, _ = choose_action(grid, fld, pose, self._follower)
        if action is None:  # there (no crossing seen) or no way: not this doorway
            self._drop_door(exclude=True)
            return None
        self.mode = "door"
        return action

    def _pick_door(self, grid: PlanGrid, agent_fld: np.ndarray, pose: Pose2D) -> None:
        cfg = self.config
        same = cfg.progress.same_door
        best, best_cost = None, math.inf
        headings = self._headings(through_door=True)
        for d in self._doors:
            if any(math.hypot(d.xy[0] - x, d.xy[1] - y) < same for x, y in self._excluded):
                continue
            dist = float(grid.lookup(agent_fld, np.array(d.xy))[()])
            if not math.isfinite(dist):
                continue
            cost = dist + self._route_cost(d.xy, (pose.x, pose.y), headings)
            if cfg.cue_bonus > 0 and self._cues:
                cost -= cfg.cue_bonus * self._cue_count(d.xy, self._away(d, pose))
            if cost < best_cost:
                best, best_cost = d, cost
        if best is None:
            return
        tgt = np.asarray(best.xy) + cfg.door_beyond * self._away(best, pose)
        self._door, self._door_target, self._door_steps = best, (float(tgt[0]), float(tgt[1])), 0
        self._follower.clear()

    @staticmethod
    def _away(door: Doorway, pose: Pose2D) -> np.ndarray:
        """The unit passage direction of ``door`` that leads away from the agent."""
        a = math.radians(door.along)
        v = np.array([math.cos(a), math.sin(a)])
        to = np.array([door.xy[0] - pose.x, door.xy[1] - pose.y])
        return -v if float(to @ v) < 0 else v


def build_route_follower(
    task: TaskSpec,
    parser: object,
    localizer: object,
    config: FollowConfig | None = None,
    rotate_deg: float = 30.0,
) -> RouteFollower:
    """Parse the task's instruction once and set up its follower (``parser.parse(text)``)."""
    text = task.instruction or ""
    try:
        steps = list(parser.parse(text))
    except Exception as e:  # a parser bug must name the episode, not surface as a bare trace
        raise PolicyOptionError(
            f"option parser: parsing the instruction of episode {task.episode_id!r} failed: {e}"
        ) from e
    return RouteFollower(steps, config, landmark_detector(localizer), rotate_deg)
