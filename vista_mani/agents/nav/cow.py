"""``cow``: a CLIP-on-Wheels style zero-shot ObjectNav agent (Gadre et al. 2023) with pluggable localizers.

The agent builds everything from its own sensors (depth, intrinsics, camera pose, the horizon it
reads back) and dead reckoning of its actions (:mod:`vista_mani.agents.nav.mapping`); the only thing
that may be privileged is the localizer (``gt`` reads the target mask; the agent then declares
itself privileged, see :meth:`CowPolicy.privileged_for`).

Per step:

1. update the pose (a MoveAhead after which the frame did not change was blocked: the pose stays and
   a short bar ahead is marked blocked), add the depth frame to the map;
2. run the localizer; pixels with relevance >= ``threshold`` are back-projected into the map
   (per-cell max confidence);
3. **Stop** when the localizer sees the target *now* (>= ``min_stop_pixels`` confident pixels) and
   the nearest of those points is < ``stop_distance`` horizontally from the agent's axis (success
   needs Stop, < 1.0 m to the target's surface and the target in view; the visible points are never
   nearer than the surface, so the estimate errs on the safe side);
4. otherwise, if confident target cells are on the map: drive to a cell within
   ``approach_distance`` of the nearest target cluster, turn and tilt to face it; a viewpoint from
   which the target does not show up is excluded and another one tried (after
   ``max_viewpoints`` the cluster is dropped as a false detection);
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
from dataclasses import dataclass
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
from vista_mani.agents.nav.mapping import MapConfig, OccupancyMap, Pose2D, PoseTracker
from vista_mani.agents.nav.planning import (
    PlanFollower,
    PlanGrid,
    PlannerConfig,
    choose_action,
    disc_mask,
)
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
    """A frame's confident pixels only count (map and stop) when there are at least this many."""
    max_viewpoints: int = 6
    viewpoint_exclusion: float = 0.3
    exploit_patience: int = 80
    reject_steps: int = 60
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
    ``explore_horizon``, ``approach_distance``, ``stop_distance``, ``min_stop_pixels``,
    ``min_target_pixels``, ``cell_size``, ``inflation``.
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
        min_stop_pixels: int = 12,
        min_target_pixels: int = 1,
        cell_size: float = 0.05,
        inflation: float = 0.18,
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
        )
        self.map_config = MapConfig(cell_size=float(cell_size))
        self.planner_config = PlannerConfig(inflation=float(inflation))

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
        self.explorer = FrontierExplorer(self.planner, self.frontier_scorer)
        if callable(getattr(self.frontier_scorer, "reset", None)):
            self.frontier_scorer.reset(self.goal, task)
        self.rejected_until = np.zeros((self.map.n, self.map.n), dtype=np.int32)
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
        self.last_target_pixels = 0
        self.last_target_distance = math.inf

    # --------------------------------------------------------------------- step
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

        pts = self._localize(obs, pose)
        if self._should_stop(pts, pose):
            return STOP

        targets = (self.map.confidence >= self.threshold) & (self.rejected_until <= self.t)
        if np.any(targets):
            self.mode = "exploit"
            a = self._exploit(targets, pose, horizon)
            if a is not None:
                return a
        if self.mode == "exploit":  # gave up on the detection: back to exploring
            self.mode = "explore"
            self.follower.clear()
        if self.spun < cfg.spin_steps:
            self.mode = "spin"
            if abs(horizon - cfg.explore_horizon) > 1e-3:
                return LOOK_DOWN if cfg.explore_horizon > horizon else LOOK_UP
            self.spun += 1
            return ROTATE_LEFT
        self.mode = "explore"
        return self._explore(obs, pose, horizon)

    # --------------------------------------------------------------- perception
    def _localize(self, obs: dict, pose: Pose2D) -> np.ndarray:
        rel = np.asarray(self.localizer.relevance(obs), dtype=np.float32)
        depth = np.asarray(obs["depth"], dtype=np.float32)
        n = int(np.count_nonzero((rel >= self.threshold) & (depth > 0)))
        self.last_target_pixels = n
        if n < self.config.min_target_pixels:
            self.last_target_distance = math.inf
            return np.zeros((0, 3))
        pts = self.map.integrate_relevance(
            rel, depth, obs["intrinsics"], obs["camera_pose"], pose, self.threshold
        )
        if len(pts):
            self.last_target_distance = float(
                np.min(np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y))
            )
        return pts

    def _should_stop(self, pts: np.ndarray, pose: Pose2D) -> bool:
        """The target is in view now, with enough pixels, and its nearest point is close enough."""
        return (
            self.last_target_pixels >= self.config.min_stop_pixels
            and len(pts) > 0
            and self.last_target_distance < self.config.stop_distance
        )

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
        ctx = FrontierContext(
            agent_xy=(pose.x, pose.y),
            agent_yaw_deg=pose.yaw,
            goal_text=self.goal,
            step=self.t,
            cell_size=self.map.config.cell_size,
            occupancy=self.map,
            observation=obs,
        )
        step = self.explorer.step(self.map, pose, ctx)
        if step.action is None:
            # nothing left to explore (or reachable): look around, then retry excluded frontiers
            self._idle_turns += 1
            if self._idle_turns % 12 == 0:
                self.explorer.reset()
            return ROTATE_LEFT
        self._idle_turns = 0
        return self._level_then(step.action, horizon)

    # ----------------------------------------------------------------- exploit
    def _target_cluster(self, targets: np.ndarray, pose: Pose2D) -> np.ndarray:
        """Cells (N, 2) of the confident cluster to go for: highest confidence, then nearest."""
        rr, cc = np.nonzero(targets)
        r0, r1, c0, c1 = rr.min(), rr.max() + 1, cc.min(), cc.max() + 1
        sub = targets[r0:r1, c0:c1]
        merged = ndimage.binary_dilation(sub, iterations=2)
        labels, n = ndimage.label(merged, structure=np.ones((3, 3), dtype=bool))
        labels = np.where(sub, labels, 0)
        best, best_key = None, None
        conf = self.map.confidence[r0:r1, c0:c1]
        for lab in range(1, n + 1):
            cells = np.argwhere(labels == lab)
            if len(cells) == 0:
                continue
            g = cells + np.array([r0, c0])
            xy = self.map.to_xy(g)
            d = float(np.min(np.hypot(xy[:, 0] - pose.x, xy[:, 1] - pose.y)))
            key = (-round(float(conf[cells[:, 0], cells[:, 1]].max()), 2), round(d, 2), lab)
            if best_key is None or key < best_key:
                best, best_key = g, key
        return best

    def _reject(self, cells: np.ndarray) -> None:
        """Set a detection aside for ``reject_steps``: a false one is forgotten while exploring on,
        a true one that could not be reached yet gets another try from wherever the agent is then."""
        self.rejected_until[cells[:, 0], cells[:, 1]] = self.t + self.config.reject_steps
        self._viewpoints = []
        self._exploit_steps = 0
        self.follower.clear()

    def _exploit(self, targets: np.ndarray, pose: Pose2D, horizon: float) -> int | None:
        """Go to the target, face it. None = this detection was given up (explore instead)."""
        cfg = self.config
        cells = self._target_cluster(targets, pose)
        self._exploit_steps += 1
        if self._exploit_steps > cfg.exploit_patience:
            self._reject(cells)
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
            a = self._face(cells, pose, horizon)
            if a is not None:
                return a
            # facing it and still not a confident close view: try another viewpoint
            self._viewpoints.append((pose.x, pose.y))
            if len(self._viewpoints) > cfg.max_viewpoints:
                self._reject(cells)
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
                a = self._face(cells, pose, horizon)
                if a is not None:
                    return a
                self._viewpoints.append((pose.x, pose.y))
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
        self._reject(cells)
        return None

    def _face(self, cells: np.ndarray, pose: Pose2D, horizon: float) -> int | None:
        """Turn / tilt towards the cluster; None once facing it (on the action lattice)."""
        xy = self.map.to_xy(cells)
        heights = self.map.target_height()[cells[:, 0], cells[:, 1]]
        z = float(np.nanmean(heights)) if np.any(np.isfinite(heights)) else 0.5
        cx, cy = float(xy[:, 0].mean()), float(xy[:, 1].mean())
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
