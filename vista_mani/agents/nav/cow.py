"""``cow``: a CLIP-on-Wheels style zero-shot ObjectNav agent (Gadre et al. 2023) with pluggable localizers.

The agent builds everything from its own sensors (depth, intrinsics, camera pose, the horizon it
reads back) and dead reckoning of its actions (:mod:`vista_mani.agents.nav.mapping`); the only thing
that may be privileged is the localizer (``gt`` reads the target mask; the agent then declares
itself privileged, see :meth:`CowPolicy.privileged_for`).

Per step:

1. update the pose (a MoveAhead after which the frame did not change was blocked: the pose stays and
   a short bar ahead is marked blocked), add the depth frame to the map;
2. run the localizer and add its map to the goal map (:mod:`vista_mani.agents.nav.goal_map`):
   log-odds with negative evidence, 3-D instances, candidate -> confirmed (seen again from another
   viewpoint, or in several frames) -> rejected;
3. **Stop** only when a confirmed instance passes verification in this frame: >= ``min_stop_pixels``
   of its detected pixels now (and, if ``min_stop_share`` > 0, covering that share of the surface
   seen in its cells; off by default: a small object on a large table covers < 0.1 of its cells'
   surface even in a perfect mask, which cost ``gt`` 2 of 180 val episodes -- a val run informed
   this default, see docs/baselines.md; on train episodes 0-35 0.2 had turned one wrong Stop of the
   learned localizer into a success), the median of their horizontal distances from the agent
   (``stop_quantile`` 0.5) < ``stop_distance`` (success needs Stop, < 1.0 m to the target's surface
   and the target in view). Not the nearest point: a learned mask that bleeds onto the floor or the
   furniture edge in front of the goal made the nearest too near, and two of 72 held-out TRAIN
   episodes stopped at 1.1-1.3 m from the goal's centre; the median turned both into successes and
   cost none (SR 69.4 -> 72.2, ``python -m vista_mani.offline.heldout --per-apartment 12``). An
   unconfirmed candidate never triggers Stop;
4. otherwise, go for a confirmed instance (the current one while it lasts, else the strongest),
   or, with ``approach_candidates``, for a candidate (approaching it is how it gets the second
   view that confirms or the negative evidence that erases it): drive to a cell within
   ``approach_distance``, turn and tilt to face it. Facing a candidate that is still unconfirmed,
   the agent first glances aside once (RotateLeft: a second viewpoint of what is right in front of
   it). A close view that does not verify is a failed attempt: the viewpoint is excluded and another
   tried; after ``max_verify_attempts`` the instance is rejected for good. A target that cannot be
   reached (or not within ``exploit_patience`` steps) is only set aside for ``reject_steps``: that
   is a planning failure, not evidence against it; after ``max_suspensions`` it is rejected too;
5. otherwise: the initial spin (``spin_steps`` x RotateLeft; 12 = the full circle), then frontier
   exploration (:mod:`vista_mani.agents.nav.frontier`) in a deterministic order that depends only on the
   map and the pose (never on the episode count).

Moves always happen at ``explore_horizon`` (a tilted-down camera sees floor that looks the same
after every step, which would defeat the blocked-move test); the camera is tilted only to face the
target.
"""

from __future__ import annotations

import importlib
import inspect
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import ndimage

from vista_mani.agents.api import BasePolicy, PolicyOptionError, TaskSpec
from vista_mani.agents.localizers.base import (
    Localizer,
    LocalizerError,
    goal_text,
    localizer_class,
    make_localizer,
)
from vista_mani.agents.nav.frontier import FrontierContext, FrontierExplorer, FrontierScorer
from vista_mani.agents.nav.goal_map import (
    CANDIDATE,
    FrameEvidence,
    GoalInstance,
    GoalMap,
    GoalMapConfig,
    GoalMapError,
)
from vista_mani.agents.nav.mapping import MapConfig, OccupancyMap, Pose2D, PoseTracker
from vista_mani.agents.nav.planning import (
    PlanFollower,
    PlanGrid,
    PlannerConfig,
    choose_action,
    disc_mask,
)
from vista_mani.agents.nav.route_follow import FollowConfig, RouteFollower, build_route_follower
from vista_mani.envs.actions import (
    HORIZON_LIMITS_DEG,
    LOOK_DOWN,
    LOOK_UP,
    MOVE_AHEAD,
    ROTATE_LEFT,
    ROTATE_RIGHT,
    STOP,
)

#: Constructor parameter names under which a model-loading localizer may take ``localizer_path``.
PATH_PARAMS = ("path", "model_path", "checkpoint", "weights", "localizer_path")


@dataclass(frozen=True)
class CowConfig:
    """Behaviour knobs of :class:`CowPolicy` (metres, degrees, steps, pixels)."""

    spin_steps: int = 12
    explore_horizon: float = 0.0
    approach_distance: float = 0.8
    stop_distance: float = 0.95
    min_stop_pixels: int = 12
    min_target_pixels: int = 1
    """A frame's confident pixels only add goal evidence when there are at least this many."""
    approach_candidates: bool = True
    viewpoint_exclusion: float = 0.3
    exploit_patience: int = 80
    reject_steps: int = 60
    max_suspensions: int = 2
    stall_steps: int = 24
    """This many steps on one spot outside the look-around: caught between two decisions (a detection
    that vanishes as it turns to it, a frontier scorer whose choice flips with the view); explore
    ``stall_explore_steps`` steps approaching nothing, nearest frontier first (no scorer)."""
    stall_explore_steps: int = 16
    camera_height: float = 0.88
    agent_radius: float = 0.18
    step_size: float = 0.25
    rotate_deg: float = 30.0
    look_deg: float = 30.0


def _load_scorer() -> FrontierScorer:
    try:
        # through sys.modules, so a replaced or missing module is seen even after a real import
        commonsense = importlib.import_module("vista_mani.agents.nav.commonsense")
    except ImportError as e:
        raise PolicyOptionError(
            "option commonsense=true: no frontier scorer is available yet "
            f"(cannot import vista_mani.agents.nav.commonsense: {e})"
        ) from e
    factory = getattr(commonsense, "make_frontier_scorer", None)
    if not callable(factory):
        raise PolicyOptionError(
            "option commonsense=true: vista_mani.agents.nav.commonsense defines no "
            "make_frontier_scorer() -> FrontierScorer"
        )
    return factory()


def _build_localizer(name: str, path: str | None) -> Localizer:
    options: dict[str, Any] = {}
    if path is not None:
        params = inspect.signature(localizer_class(name).__init__).parameters
        key = next((p for p in PATH_PARAMS if p in params), None)
        if key is None:
            raise LocalizerError(
                f"localizer {name!r} loads no model: it takes none of {PATH_PARAMS}, "
                f"so localizer_path={path!r} cannot be used"
            )
        options[key] = path
    return make_localizer(name, options)


class CowPolicy(BasePolicy):
    """CoW frontier-exploration ObjectNav agent (see the module docstring).

    Options: ``localizer`` (name, default ``gt``), ``threshold`` (None = the localizer's default),
    ``commonsense`` (reorder frontiers with ``vista_mani.agents.nav.commonsense.make_frontier_scorer()``;
    a scorer with ``reset(goal, task)`` / ``observe(observation, pose, occupancy)`` gets those
    calls per episode / per step),
    ``localizer_path`` (model path for localizers that load one), ``spin_steps``,
    ``explore_horizon``, ``approach_distance``, ``stop_distance``, ``stop_quantile``, ``min_stop_pixels``,
    ``min_target_pixels``, ``cell_size``, ``inflation``; the goal map's (:class:`GoalMapConfig`):
    ``goal_cell_size``, ``hit_logodds``, ``miss_logodds``, ``miss_range``, ``merge_radius``,
    ``confirm_frames``, ``consistent_frames``, ``max_verify_attempts``; ``min_stop_share``,
    ``approach_candidates``. R2R only (:mod:`vista_mani.agents.nav.route_follow`): ``route``
    (follow the parsed instruction; false = search for the stop landmark alone), ``parser``
    (``learned`` / ``rules``, :mod:`vista_mani.agents.nav.route_parser`).
    """

    def __init__(
        self,
        localizer: str = "gt",
        threshold: float | None = None,
        commonsense: bool = False,
        localizer_path: str | None = None,
        spin_steps: int = 12,
        explore_horizon: float = 0.0,
        approach_distance: float = 0.8,
        stop_distance: float = 0.95,
        stop_quantile: float = 0.5,
        min_stop_pixels: int = 12,
        min_target_pixels: int = 1,
        cell_size: float = 0.05,
        inflation: float = 0.18,
        goal_cell_size: float = 0.1,
        hit_logodds: float = 1.0,
        miss_logodds: float = -0.8,
        miss_range: float = 4.0,
        merge_radius: float = 0.35,
        confirm_frames: int = 2,
        consistent_frames: int = 4,
        max_verify_attempts: int = 6,
        approach_candidates: bool = True,
        min_stop_share: float = 0.0,
        route: bool = True,
        parser: str = "learned",
    ) -> None:
        lo, hi = HORIZON_LIMITS_DEG
        if explore_horizon % 30 != 0 or not lo <= explore_horizon <= hi:
            raise PolicyOptionError(
                f"option explore_horizon={explore_horizon!r}: must be a multiple of 30 in [-30, 60]"
            )
        if stop_distance >= 1.0 or approach_distance >= 1.0:
            raise PolicyOptionError(
                "options stop_distance / approach_distance must be < 1.0 m (the success distance)"
            )
        self.localizer_name = localizer
        self.localizer = _build_localizer(localizer, localizer_path)
        self.privileged = bool(self.localizer.privileged)
        self.threshold = float(self.localizer.threshold if threshold is None else threshold)
        self.commonsense = bool(commonsense)
        self.frontier_scorer: FrontierScorer | None = _load_scorer() if commonsense else None
        self.config = CowConfig(
            spin_steps=int(spin_steps),
            explore_horizon=float(explore_horizon),
            approach_distance=float(approach_distance),
            stop_distance=float(stop_distance),
            min_stop_pixels=int(min_stop_pixels),
            min_target_pixels=int(min_target_pixels),
            approach_candidates=bool(approach_candidates),
        )
        try:
            self.goal_config = GoalMapConfig(
                cell_size=float(goal_cell_size),
                hit_logodds=float(hit_logodds),
                miss_logodds=float(miss_logodds),
                miss_range=float(miss_range),
                merge_radius=float(merge_radius),
                confirm_frames=int(confirm_frames),
                consistent_frames=int(consistent_frames),
                max_verify_attempts=int(max_verify_attempts),
                min_frame_pixels=int(min_target_pixels),
                verify_min_pixels=int(min_stop_pixels),
                verify_min_share=float(min_stop_share),
                stop_distance=float(stop_distance),
                stop_quantile=float(stop_quantile),
            )
        except GoalMapError as e:
            raise PolicyOptionError(f"goal-map option: {e}") from e
        self.map_config = MapConfig(cell_size=float(cell_size))
        self.planner_config = PlannerConfig(inflation=float(inflation))
        self.route, self.parser_name = bool(route), str(parser)
        self.route_config = FollowConfig()
        self._route_parser: Any = None
        self.route_follower: RouteFollower | None = None

    @classmethod
    def privileged_for(cls, options: dict) -> bool:
        """True iff the chosen localizer reads privileged observations (``gt``)."""
        return bool(localizer_class(str(options.get("localizer", "gt"))).privileged)

    # ------------------------------------------------------------------ episode
    def reset(self, task: TaskSpec) -> None:
        super().reset(task)
        preset = task.preset or {}
        cfg = self.config
        self.step_size = float(preset.get("step_size", cfg.step_size))
        self.rotate_deg = float(preset.get("rotate_deg", cfg.rotate_deg))
        self.look_deg = float(preset.get("look_deg", cfg.look_deg))
        self.camera_height = float(preset.get("camera_height", cfg.camera_height))
        self.agent_radius = float(preset.get("agent_radius", cfg.agent_radius))
        self.goal = goal_text(task)
        self.localizer.reset(self.goal, task)
        self.tracker = PoseTracker(self.step_size, self.rotate_deg)
        self.map = OccupancyMap(self.map_config)
        pc = self.planner_config
        self.planner = PlannerConfig(
            **{**pc.__dict__, "step_size": self.step_size, "rotate_deg": self.rotate_deg}
        )
        self.route_follower = None
        if task.task == "r2r" and self.route:
            rcfg = replace(self.route_config, spin_steps=cfg.spin_steps)  # one look-around option
            self.route_follower = build_route_follower(
                task, self._parser(), self.localizer, rcfg, self.rotate_deg
            )
        scorer = self.frontier_scorer
        if self.route_follower is not None:
            scorer = self.route_follower.scorer(scorer)
        self.explorer = FrontierExplorer(self.planner, scorer)
        if callable(getattr(self.frontier_scorer, "reset", None)):
            self.frontier_scorer.reset(self.goal, task)
        self.goal_map = GoalMap(self.goal_config)
        self._suspended_until: dict[int, int] = {}
        self._suspensions: dict[int, int] = {}
        self._target_id: int | None = None
        self._glanced = False
        self.follower = PlanFollower()
        self.t = 0
        self.spun = 0
        self.mode = "spin"
        self._last_action: int | None = None
        self._blocked_streak = 0
        self._prev_xy: tuple[float, float] | None = None
        self._viewpoints: list[tuple[float, float]] = []
        self._exploit_steps = 0
        self._idle_turns = 0
        self._still_xy: tuple[float, float] | None = None
        self._still = 0  # steps on the spot at _still_xy (outside the look-around)
        self._explore_until = 0  # no approach before this step (a stall was broken)
        self.last_target_pixels = 0
        self.last_target_distance = math.inf

    def _parser(self) -> Any:
        """The route parser, built on the first R2R episode (ObjectNav never needs its weights)."""
        if self._route_parser is None:
            from vista_mani.agents.nav.route_parser import make_route_parser

            try:
                self._route_parser = make_route_parser(self.parser_name)
            except Exception as e:  # missing weights, unknown name: say which option to change
                raise PolicyOptionError(
                    f"option parser={self.parser_name!r}: {e} (parser=rules needs no weights)"
                ) from e
        return self._route_parser

    @property
    def route_state(self) -> dict | None:
        """The route follower's state (R2R: current sub-instruction, advances), for traces."""
        return None if self.route_follower is None else self.route_follower.state()

    # --------------------------------------------------------------------- step
    @classmethod
    def act_batch(cls, policies: Sequence[CowPolicy], observations: Sequence[dict]) -> list[int]:
        """The batched path (``eval --batch-size N``): one localizer forward pass over the slots'
        frames (:meth:`Localizer.prefetch`, per localizer class), then each slot's own mapping and
        decision, as :meth:`act` takes them."""
        by_class: dict[type, list[int]] = {}
        for i, p in enumerate(policies):
            by_class.setdefault(type(p.localizer), []).append(i)
        for loc_cls, idx in by_class.items():
            loc_cls.prefetch([policies[i].localizer for i in idx], [observations[i] for i in idx])
        return [p.act(o) for p, o in zip(policies, observations, strict=True)]

    def act(self, observation: dict) -> int:
        action = self._decide(observation)
        self._last_action = action
        self.t += 1
        return action

    def _decide(self, obs: dict) -> int:
        cfg = self.config
        pose = self.tracker.update(self._last_action, obs)
        horizon = float(np.asarray(obs.get("horizon", 0.0)).reshape(-1)[0])
        if self.tracker.last_move_blocked:
            self._blocked_streak += 1
            self.map.mark_blocked_ahead(pose, distance=self.agent_radius + 0.12)
        else:
            self._blocked_streak = 0
        K, T, depth = obs["intrinsics"], obs["camera_pose"], obs["depth"]
        self.map.integrate(depth, K, T, pose)
        self.map.mark_free_disc((pose.x, pose.y), self.agent_radius)
        self.map.mark_visited((pose.x, pose.y), self._prev_xy)
        self._prev_xy = (pose.x, pose.y)
        if callable(getattr(self.frontier_scorer, "observe", None)):
            self.frontier_scorer.observe(obs, pose, self.map)
        rf = self.route_follower
        if rf is not None:
            rf.observe(obs, pose, self.map, self.t)

        evidence = self._localize(obs, pose)
        stop = self._stop_action(evidence, pose, horizon)
        if stop is not None:
            return stop
        if rf is not None and rf.should_stop(self.goal_map, pose, self._active):
            return STOP

        target = self._choose_target(pose) if not self._stalled(pose) else None
        if target is not None:
            self.mode = "exploit"
            a = self._exploit(target, pose, horizon)
            if a is not None:
                return a
        if self.mode == "exploit":  # gave up on the detection: back to exploring
            self.mode = "explore"
            self.follower.clear()
        if rf is not None and not rf.oriented:  # R2R: look around, then the initial turn
            self.mode = "spin"
            if abs(horizon - cfg.explore_horizon) > 1e-3:
                return LOOK_DOWN if cfg.explore_horizon > horizon else LOOK_UP
            turn = rf.orient_action()
            if turn is not None:
                return turn
        elif rf is None and self.spun < cfg.spin_steps:
            self.mode = "spin"
            if abs(horizon - cfg.explore_horizon) > 1e-3:
                return LOOK_DOWN if cfg.explore_horizon > horizon else LOOK_UP
            self.spun += 1
            return ROTATE_LEFT
        self.mode = "explore"
        return self._explore(obs, pose, horizon)

    def _stalled(self, pose: Pose2D) -> bool:
        """Whether a broken stall (``CowConfig.stall_steps``) still turns approaching off."""
        cfg = self.config
        here = (pose.x, pose.y)
        if self.mode == "spin" or self._still_xy is None or math.dist(here, self._still_xy) > 1e-6:
            self._still_xy, self._still = here, 0
        else:
            self._still += 1
        if self._still >= cfg.stall_steps:
            self._explore_until = self.t + cfg.stall_explore_steps
            self._still = 0
        return self.t < self._explore_until

    # --------------------------------------------------------------- perception
    def _localize(self, obs: dict, pose: Pose2D) -> FrameEvidence:
        """The localizer's map of this frame into the goal map; what it saw."""
        rel = np.asarray(self.localizer.relevance(obs), dtype=np.float32)
        ev = self.goal_map.update(
            rel, obs["depth"], obs["intrinsics"], obs["camera_pose"], pose, self.threshold, self.t
        )
        self.last_target_pixels = ev.pixels
        enough = ev.pixels >= self.config.min_target_pixels
        self.last_target_distance = ev.nearest if enough else math.inf
        return ev

    def _active(self, inst: GoalInstance) -> bool:
        rf = self.route_follower
        return self._suspended_until.get(inst.id, -1) <= self.t and (rf is None or rf.admits(inst))

    def _stop_action(self, evidence: FrameEvidence, pose: Pose2D, horizon: float) -> int | None:
        """STOP when :meth:`_should_stop`, else None (VISTA's reasoner may turn to it first)."""
        return STOP if self._should_stop(evidence, pose) else None

    def _should_stop(self, evidence: FrameEvidence, pose: Pose2D) -> bool:
        """A confirmed (not set aside) instance passes the close look in this frame."""
        return any(
            self.goal_map.verify(inst.id, evidence, pose)
            for inst in self.goal_map.targets(pose)
            if self._active(inst)
        )

    def _choose_target(self, pose: Pose2D) -> GoalInstance | None:
        """The current target while it is still one, else the first confirmed instance, else (with
        ``approach_candidates``) the current or first candidate."""
        pools = [self.goal_map.targets(pose)]
        if self.config.approach_candidates:
            pools.append(self.goal_map.candidates(pose))
        for pool in pools:
            pool = [i for i in pool if self._active(i)]
            if pool:
                pick = next((i for i in pool if i.id == self._target_id), pool[0])
                if pick.id != self._target_id:
                    self._target_id = pick.id
                    self._viewpoints, self._exploit_steps, self._glanced = [], 0, False
                    self.follower.clear()
                return pick
        return None

    # ------------------------------------------------------------------ motion
    def _level_then(self, action: int, horizon: float) -> int:
        """Moves happen at the exploration horizon (see the module docstring)."""
        want = self.config.explore_horizon
        if action == MOVE_AHEAD and abs(horizon - want) > 1e-3:
            return LOOK_DOWN if want > horizon else LOOK_UP
        return action

    def _explore(self, obs: dict, pose: Pose2D, horizon: float) -> int:
        if self._blocked_streak >= 3:  # the map does not explain why we cannot move: turn away
            return ROTATE_RIGHT
        if self.route_follower is not None:  # R2R: through the doorway a leave / enter asks for
            a = self.route_follower.waypoint_action(self.map, self.planner, pose)
            if a is not None:
                self.mode = "door"
                return self._level_then(a, horizon)
        ctx = FrontierContext(
            agent_xy=(pose.x, pose.y),
            agent_yaw_deg=pose.yaw,
            goal_text=self.goal,
            step=self.t,
            cell_size=self.map.config.cell_size,
            occupancy=self.map,
            observation=obs,
        )
        step = self.explorer.step(self.map, pose, ctx, scored=self.t >= self._explore_until)
        if step.action is None:
            # nothing left to explore (or reachable): look around, then retry excluded frontiers
            self._idle_turns += 1
            if self._idle_turns % 12 == 0:
                self.explorer.reset()
            return ROTATE_LEFT
        self._idle_turns = 0
        return self._level_then(step.action, horizon)

    # ----------------------------------------------------------------- exploit
    def _occ_cells(self, inst: GoalInstance) -> np.ndarray:
        """The occupancy-map cells (N, 2) covered by the instance's goal cells."""
        q = self.goal_map.config.cell_size / 4
        offs = np.array([[-q, -q], [-q, q], [q, -q], [q, q]])
        rc = self.map.to_cell((inst.xy[:, None, :] + offs[None]).reshape(-1, 2))
        return np.unique(rc[self.map.inside(rc)], axis=0)

    def _suspend(self, inst: GoalInstance) -> None:
        """Set a target aside for ``reject_steps`` (unreachable for now, or out of patience); a
        target set aside more than ``max_suspensions`` times is rejected."""
        n = self._suspensions.get(inst.id, 0) + 1
        self._suspensions[inst.id] = n
        if n > self.config.max_suspensions:
            self.goal_map.reject(inst.id)
        else:
            self._suspended_until[inst.id] = self.t + self.config.reject_steps
        self._drop_target()

    def _drop_target(self) -> None:
        self._target_id = None
        self._viewpoints = []
        self._exploit_steps = 0
        self.follower.clear()

    def _failed_look(self, inst: GoalInstance, pose: Pose2D) -> bool:
        """A close view that did not verify: exclude this viewpoint; True when the instance was
        rejected for it."""
        self._viewpoints.append((pose.x, pose.y))
        if self.goal_map.note_failed_attempt(inst.id):
            self._drop_target()
            return True
        return False

    def _exploit(self, inst: GoalInstance, pose: Pose2D, horizon: float) -> int | None:
        """Go to the instance, face it. None = it was given up (explore instead)."""
        cfg = self.config
        cells = self._occ_cells(inst)
        self._exploit_steps += 1
        if self._exploit_steps > cfg.exploit_patience or len(cells) == 0:
            self._suspend(inst)
            return None
        txy = self.map.to_xy(cells)
        d_agent = float(np.min(np.hypot(txy[:, 0] - pose.x, txy[:, 1] - pose.y)))
        grid = PlanGrid(self.map, self.planner, include=cells)
        lt = grid.local(cells)
        tmask = np.zeros(grid.shape, dtype=bool)
        tmask[lt[:, 0], lt[:, 1]] = True
        dist = ndimage.distance_transform_edt(~tmask) * grid.cell_size
        excluded = (
            disc_mask(grid, np.array(self._viewpoints), cfg.viewpoint_exclusion)
            if self._viewpoints
            else np.zeros(grid.shape, dtype=bool)
        )
        here_excluded = any(
            math.hypot(pose.x - x, pose.y - y) <= cfg.viewpoint_exclusion
            for x, y in self._viewpoints
        )
        ac = grid.cells_of(np.array([pose.x, pose.y]))
        d_cell = float(dist[ac[0], ac[1]]) if grid.inside_local(ac) else math.inf
        if min(d_agent, d_cell) <= cfg.approach_distance + 1e-6 and not here_excluded:
            a = self._face(inst, pose, horizon)
            if a is not None:
                return a
            if inst.state == CANDIDATE and not self._glanced:
                self._glanced = True  # a second viewpoint of what is right in front
                return ROTATE_LEFT
            # facing it and no verified close view: try another viewpoint
            if self._failed_look(inst, pose):
                return None
            excluded = disc_mask(grid, np.array(self._viewpoints), cfg.viewpoint_exclusion)
            here_excluded = True
        for radius in (cfg.approach_distance, cfg.stop_distance - 0.05):
            goal = (dist <= radius) & grid.traversable & ~excluded
            if not np.any(goal):
                continue
            fld = grid.travel_field(goal)
            here = float(grid.lookup(fld, np.array([pose.x, pose.y]))[()])
            if here == 0.0 and not here_excluded:  # in the wider ring: try the view from here
                a = self._face(inst, pose, horizon)
                if a is not None:
                    return a
                if self._failed_look(inst, pose):
                    return None
                here_excluded = True
                continue
            if not math.isfinite(here):
                agent_fld = grid.field_from_xy((pose.x, pose.y))
                if not np.any(np.isfinite(agent_fld[goal])):
                    continue
            action, _ = choose_action(grid, fld, pose, self.follower)
            if action is None:
                continue
            return self._level_then(action, horizon)
        self._suspend(inst)
        return None

    def _face(self, inst: GoalInstance, pose: Pose2D, horizon: float) -> int | None:
        """Turn / tilt towards the instance; None once facing it (on the action lattice)."""
        cx, cy = float(inst.centroid[0]), float(inst.centroid[1])
        z = inst.target_height
        dx, dy = cx - pose.x, cy - pose.y
        yaw = round(math.degrees(math.atan2(dy, dx)) / self.rotate_deg) * self.rotate_deg
        dyaw = (yaw - pose.yaw + 180.0) % 360.0 - 180.0
        if abs(dyaw) > self.rotate_deg / 2:
            return ROTATE_LEFT if dyaw > 0 else ROTATE_RIGHT
        down = math.degrees(math.atan2(self.camera_height - z, max(1e-6, math.hypot(dx, dy))))
        lo, hi = HORIZON_LIMITS_DEG
        want = min(hi, max(lo, round(down / self.look_deg) * self.look_deg))
        if abs(want - horizon) > 1e-3:
            return LOOK_DOWN if want > horizon else LOOK_UP
        return None
