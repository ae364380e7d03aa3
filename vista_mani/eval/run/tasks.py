"""One scorer per task, looked up by the episode's ``task`` name: the only place the runner's output
depends on the task.

A scorer turns (episode, trajectory, final info, termination) into the metric fields of the record
(:class:`~vista_mani.eval.run.records.Score`), gives the zero metrics of an episode that could not be
scored, adds the task's own episode fields to the record and names the task's extra summary metrics.
The formulas are the small measures of :mod:`vista_mani.eval.metrics`; the thresholds are the task
constants of :mod:`vista_mani.envs.episodes.schema`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from vista_mani.envs.episodes.schema import (
    LANGOBJECTNAV,
    OBJECTNAV,
    R2R,
    R2R_NDTW_THRESHOLD,
    R2R_SUCCESS_DISTANCE,
)
from vista_mani.eval import metrics as M
from vista_mani.eval.run.records import Score
from vista_mani.eval.run.trajectory import Trajectory, info_scalar

Episode = Mapping[str, Any]
Info = Mapping[str, Any]


class UnknownTaskError(ValueError):
    """No scorer for a task name; the message names the task and the known ones."""


@dataclass(frozen=True)
class TaskMetric:
    """A task's own per-episode metric: the record field and summary.json metric ``name``, shown in
    summary.md as ``name (label)``."""

    name: str
    label: str


class TaskScorer(ABC):
    """What every task's scorer does alike; a task's subclass implements :meth:`score`."""

    task_metrics: tuple[TaskMetric, ...] = ()
    """The task's extra per-episode metrics, averaged into summary.json / summary.md."""
    summary_title: str = ""
    """The summary.md section heading of :attr:`task_metrics`."""

    def episode_fields(self, ep: Episode) -> dict[str, Any]:
        """The task's own record fields copied from the episode (none for ObjectNav)."""
        return {}

    @abstractmethod
    def score(
        self, ep: Episode, traj: Trajectory, info: Info, termination: str, success_distance: float
    ) -> Score:
        """Score an episode that ended with ``termination``; ``info`` is the env's last info and
        ``success_distance`` the preset's (ObjectNav's radius; a task with its own ignores it)."""

    def error_score(self, ep: Episode, traj: Trajectory) -> Score:
        """An episode that could not be scored (reset failed, worker died, metric inputs broken): no
        success, SPL 0, soft SPL 0, the last known geodesic distance (else the episode's shortest-path
        length), the length walked so far, the task metrics 0. Plain arithmetic, so that it cannot
        fail on the inputs that made scoring fail."""
        walked = 0.0
        for a, b in zip(traj.poses, traj.poses[1:], strict=False):
            walked += math.dist(a[:3], b[:3])
        last = (
            traj.geodesic[-1] if traj.geodesic else float(ep.get("shortest_path_length", math.nan))
        )
        return Score(
            success=False,
            spl=0.0,
            soft_spl=0.0,
            distance_to_goal=last,
            oracle_success=False,
            trajectory_length=walked,
            failure_mode="error",
            task_metrics={m.name: 0.0 for m in self.task_metrics},
        )


class ObjectNavScorer(TaskScorer):
    """ObjectNav and described objects (RoboTHOR): success = Stop with the target visible and its
    horizontal distance below the preset's ``success_distance``; oracle success = that distance was
    below it at some step; CoWs failure taxonomy (:func:`vista_mani.eval.metrics.episode_metrics`)."""

    def score(
        self, ep: Episode, traj: Trajectory, info: Info, termination: str, success_distance: float
    ) -> Score:
        visible = bool(info_scalar(info, "target_visible", False)) if info else False
        m = M.episode_metrics(
            stopped=termination == "stop",
            horizontal_distance=traj.horizontal[-1],
            target_visible=visible,
            shortest_path_length=float(ep["shortest_path_length"]),
            positions=traj.positions,
            geodesic_distances=traj.geodesic,
            horizontal_distances=traj.horizontal,
            target_ever_seen=traj.target_ever_seen,
            termination=termination,
            success_distance=success_distance,
            steps=traj.steps,
        )
        return Score(
            success=bool(m["success"]),
            spl=m["spl"],
            soft_spl=m["soft_spl"],
            distance_to_goal=m["distance_to_goal"],
            oracle_success=bool(m["oracle_success"]),
            trajectory_length=m["trajectory_length"],
            failure_mode=m["failure_mode"],
        )


class R2RScorer(TaskScorer):
    """R2R (SPEC section 4): success = Stop with the geodesic distance < R2R_SUCCESS_DISTANCE; spl /
    soft_spl with the episode's ``shortest_path_length``; oracle success = that distance was below the
    radius at some step; nDTW against ``reference_path`` (threshold R2R_NDTW_THRESHOLD), SDTW =
    success * nDTW. Failure taxonomy: a timeout that never came within the radius is "exploration",
    one that did is "planning", a Stop elsewhere is "vision"."""

    task_metrics = (TaskMetric("ndtw", "nDTW"), TaskMetric("sdtw", "SDTW"))
    summary_title = f"Path fidelity (R2R, threshold {R2R_NDTW_THRESHOLD} m)"

    def episode_fields(self, ep: Episode) -> dict[str, Any]:
        return {"reference_path": [[float(v) for v in p] for p in ep.get("reference_path") or []]}

    def score(
        self, ep: Episode, traj: Trajectory, info: Info, termination: str, success_distance: float
    ) -> Score:
        positions = traj.positions
        d_t = float(traj.geodesic[-1])
        walked = M.path_length(positions)
        shortest = float(ep["shortest_path_length"])
        success = M.r2r_success(termination == "stop", d_t, R2R_SUCCESS_DISTANCE)
        reached = M.oracle_success(traj.geodesic, R2R_SUCCESS_DISTANCE, strict=True)
        nd = M.ndtw(positions, ep["reference_path"], R2R_NDTW_THRESHOLD)
        return Score(
            success=success,
            spl=M.spl(success, shortest, walked),
            soft_spl=M.soft_spl(d_t, shortest, walked),
            distance_to_goal=d_t,
            oracle_success=reached,
            trajectory_length=walked,
            failure_mode=M.failure_mode(termination, success, reached),
            task_metrics={"ndtw": nd, "sdtw": nd if success else 0.0},
        )


SCORERS: dict[str, TaskScorer] = {
    OBJECTNAV: ObjectNavScorer(),
    LANGOBJECTNAV: ObjectNavScorer(),
    R2R: R2RScorer(),
}
"""Task name (an episode's ``task``) -> its scorer."""


def episode_task(ep: Episode) -> str:
    """An episode's task name (episodes without one are ObjectNav)."""
    return str(ep.get("task", OBJECTNAV))


def scorer_for(task: str) -> TaskScorer:
    """The scorer of ``task``; :class:`UnknownTaskError` names it and the known tasks."""
    try:
        return SCORERS[task]
    except KeyError:
        raise UnknownTaskError(
            f"no scorer for task {task!r} (known tasks: {', '.join(SCORERS)})"
        ) from None
