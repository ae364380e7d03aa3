"""Batch evaluation of a policy on an episode split: ``evaluate(EvalConfig(...)) -> EvalResult``.

How a run goes:

1. Everything that can be checked up front is checked before anything is written: the preset
   (``vista_mani.envs.presets.get_preset``), the policy spec and its options (registry), the split
   (``vista_mani.envs.episodes.io.load_split``), ``--episodes N`` (the first N episodes in the split's
   fixed order), and, for ``--resume``, that ``DIR/episodes.jsonl`` was written by the same
   configuration. Bad input raises :class:`EvalConfigError` naming the field and the value.
2. Episodes run in ``workers`` processes (``multiprocessing`` *spawn* context). Each worker starts
   with ``LP_NUM_THREADS=1 OMP_NUM_THREADS=1`` (and ``torch.set_num_threads(1)``) set before sapien
   or torch is imported, makes the environment once (``gym.make(env_id, preset=, split=,
   privileged=, width=, height=)`` wrapped in ManiSkill's ``CPUGymWrapper``) and the policy once, and
   then runs one episode per request with ``env.reset(seed=episode_seed, options={"episode": ep})``.
   ``workers=0`` runs everything in the calling process (debugging, tests).
3. The per-episode seed is :func:`episode_seed` (a hash of the base seed and the episode id): it
   seeds the environment's reset and the policy (``TaskSpec.seed``), so a record depends neither on
   the worker count nor on the order in which episodes ran.
4. The main process shows a progress bar and appends each record to ``DIR/episodes.jsonl`` the
   moment it arrives (flush + fsync); at the end it writes ``summary.json`` / ``summary.md`` from the
   file, sorted by the split's order (:mod:`vista_mani.eval.results`).

Per step: the policy sees the observation (privileged keys removed unless it declared
``privileged = True``) and returns an action. An invalid action (``None``, unknown name or index)
is counted as a step in which nothing happens: the environment is not stepped, the pose is
repeated in the trajectory and ``invalid_actions`` is incremented. ``Stop`` ends the episode with
termination ``"stop"``; reaching the preset's ``max_steps`` ends it with ``"timeout"``. An exception
in the policy (or in the simulator) ends the episode with ``"error"`` and a traceback summary in
``error``; the run goes on. A worker process that dies is reported: its episode is recorded as an
``"error"`` with the exit code, a fresh worker takes over, and the evaluation continues. A worker
that cannot even start (environment or policy construction fails) aborts the run with its traceback.

The trajectory is ``info["agent_pose"]`` ([x, y, z, yaw_deg, horizon_deg]) after reset and after every
step; the runner reads it for bookkeeping, the policy never sees ``info``.

Tasks: the split is loaded for the environment's task (:func:`env_task`: the class attribute ``TASK`` of
a registered ManiSkill env, else ``"objectnav"``). An episode whose ``task`` is ``"r2r"`` is scored
with the R2R rules (:func:`r2r_metrics`: success = Stop with geodesic ``distance_to_goal`` < 3.0 m,
oracle success = that distance < 3.0 m at some step, SPL with the episode's ``shortest_path_length``,
nDTW / SDTW against ``reference_path``), its record adds ``reference_path``, ``ndtw`` and ``sdtw``, and
the summary adds ``ndtw`` / ``sdtw``. When an episode has an ``instruction`` (or ``description``), the
policy gets it in ``TaskSpec.instruction`` and as ``observation["instruction"]`` at every step.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import multiprocessing as mp
import os
import sys
import time
import traceback
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import wait as mp_wait
from pathlib import Path
from typing import Any

import numpy as np

from vista_mani.agents.api import (
    ACTION_NAMES,
    PRIVILEGED_KEYS,
    PolicyOptionError,
    TaskSpec,
    action_to_index,
)
from vista_mani.agents.registry import (
    UnknownPolicyError,
    coerce_options,
    make_policy,
    policy_is_privileged,
    resolve_policy,
)
from vista_mani.eval import results as R

THREAD_ENV = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}  # fmt: skip
STOP = ACTION_NAMES.index("Stop")
#: Fields a resumed run must share with the records already in episodes.jsonl.
RESUME_KEYS = ("env", "split", "preset", "resolution", "agent", "agent_options", "seed_base")
_ERROR_MAX_CHARS = 4000
#: R2R success / oracle success / nDTW threshold (SPEC section 4), metres.
R2R_SUCCESS_DISTANCE = 3.0
#: Per-episode metrics added to R2R records and summaries.
R2R_SUMMARY_METRICS = ("ndtw", "sdtw")


class EvalConfigError(ValueError):
    """Bad evaluation input; the message names the option / file / field and the value."""


class WorkerStartError(RuntimeError):
    """A worker could not create the environment or the policy; carries the worker's traceback."""


@dataclass
class EvalConfig:
    """One evaluation run. ``out`` is the run directory. ``episodes=None`` takes the whole split.

    ``agent_options`` are the policy's constructor options (strings from the command line are
    converted to the constructor's types). ``width`` / ``height`` override the preset's resolution.
    ``workers=0`` runs in-process. ``dataset_root`` is passed to ``load_split(split, root=...)``.
    """

    out: str | os.PathLike
    env_id: str = "VistaObjectNav-v1"
    split: str = "val"
    agent: str = "oracle"
    agent_options: dict[str, Any] = field(default_factory=dict)
    episodes: int | None = None
    workers: int = 1
    preset: str = "cow"
    seed: int = 0
    resume: bool = False
    video: bool = False
    width: int | None = None
    height: int | None = None
    dataset_root: str | None = None
    progress: bool = True
    command_line: list[str] | None = None
    episode_ids: list[str] | None = None
    """Run only these episodes (split order); with ``episodes``, taken from that prefix."""


@dataclass
class EvalResult:
    """What :func:`evaluate` did: the run directory, all records of the selected episodes (split
    order), the summary written, and counts of this invocation's work."""

    out: Path
    records: list[dict]
    summary: dict
    ran: int
    skipped: int
    errors: int
    worker_crashes: int


def episode_seed(base_seed: int, episode_id: str) -> int:
    """Stable per-episode seed in [0, 2**31): sha256 of ``"<base_seed>/<episode_id>"``.

    Independent of worker count, order and Python's hash randomisation.
    """
    digest = hashlib.sha256(f"vista-mani/{int(base_seed)}/{episode_id}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


# --------------------------------------------------------------------------- worker side


@dataclass
class WorkerSetup:
    """Everything a worker needs; picklable (sent to spawned processes)."""

    env_id: str
    split: str
    preset_name: str
    preset: dict
    max_steps: int
    success_distance: float
    privileged: bool
    width: int | None
    height: int | None
    agent: str
    agent_options: dict
    base_seed: int
    video_dir: str | None
    trace_dir: str | None = None
    """Where a policy's per-step trace goes (policies with ``episode_trace() -> list[dict]``)."""


def _short_traceback(exc: BaseException) -> str:
    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__, limit=-4))
    return text[-_ERROR_MAX_CHARS:]


def _is_maniskill_env(env: Any) -> bool:
    return any(c.__module__.startswith("mani_skill") for c in type(env.unwrapped).__mro__)


def env_task(env_id: str) -> str:
    """The task of an environment id: ``TASK`` of its registered ManiSkill class, else "objectnav"."""
    if ":" in env_id:
        return "objectnav"
    try:
        from mani_skill.utils.registration import REGISTERED_ENVS

        import vista_mani.envs  # noqa: F401  (registers the environments)
    except ImportError:
        return "objectnav"
    spec = REGISTERED_ENVS.get(env_id)
    return str(getattr(getattr(spec, "cls", None), "TASK", "objectnav"))


def _episode_instruction(ep: Mapping[str, Any]) -> str | None:
    v = ep.get("instruction", ep.get("description"))
    return None if v is None else str(v)


def _make_env(setup: WorkerSetup) -> Any:
    import gymnasium as gym

    if ":" not in setup.env_id:
        import vista_mani.envs  # noqa: F401  (registers VistaObjectNav-v1)
    env = gym.make(
        setup.env_id,
        preset=setup.preset_name,
        split=setup.split,
        privileged=setup.privileged,
        width=setup.width,
        height=setup.height,
    )
    if _is_maniskill_env(env):
        from mani_skill.utils.wrappers import CPUGymWrapper

        env = CPUGymWrapper(env)
    return env


def _pose(info: Mapping[str, Any]) -> list[float]:
    p = np.asarray(info["agent_pose"], dtype=np.float64).reshape(-1)
    if p.size != 5:
        raise ValueError(f"info['agent_pose'] must have 5 values [x,y,z,yaw,horizon], got {p.size}")
    return [round(float(v), 6) for v in p]


def _scalar(info: Mapping[str, Any], key: str, default: Any = None) -> Any:
    if key not in info:
        if default is None:
            raise KeyError(f"env info has no {key!r}")
        return default
    v = np.asarray(info[key]).reshape(-1)
    return v[0].item() if v.size else default


class EpisodeRunner:
    """Owns one environment and one policy; runs episodes one at a time."""

    def __init__(self, setup: WorkerSetup) -> None:
        self.setup = setup
        self.policy = make_policy(setup.agent, setup.agent_options)
        declared = bool(getattr(self.policy, "privileged", False))
        if declared != setup.privileged:
            raise RuntimeError(
                f"policy {setup.agent!r} instance says privileged={declared}, but its class/factory "
                f"declared privileged={setup.privileged}; declare it on the class"
            )
        self.env = _make_env(setup)
        self._env_broken = False
        self._topdowns: dict[str, Any] = {}
        self._warned_topdown = False
        self._instruction: str | None = None

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.env.close()

    def _policy_obs(self, obs: Mapping[str, Any]) -> dict:
        if self.setup.privileged:
            out = dict(obs)
        else:
            out = {k: v for k, v in obs.items() if k not in PRIVILEGED_KEYS}
        if self._instruction is not None:
            out["instruction"] = self._instruction
        return out

    def _video(self, ep: dict) -> Any:
        if not self.setup.video_dir:
            return None
        from vista_mani.eval.video import EpisodeVideo, load_topdown

        scene = str(ep.get("scene"))
        if scene not in self._topdowns:
            try:
                self._topdowns[scene] = load_topdown(scene)
            except Exception as e:  # a missing map must not cost the episode
                print(f"[vista-mani] top-down map for {scene} failed: {e}", file=sys.stderr)
                self._topdowns[scene] = None
            if self._topdowns[scene] is None and not self._warned_topdown:
                self._warned_topdown = True
                print("[vista-mani] no top-down map available; videos show the RGB view only", file=sys.stderr)  # fmt: skip
        path = Path(self.setup.video_dir) / f"{_safe_name(str(ep['id']))}.mp4"
        return EpisodeVideo(path, ep, self._topdowns[scene])

    def _overlay(self) -> tuple[list | None, list | None]:
        """The policy's ``video_overlay()`` (panels, text lines), or (None, None) without one."""
        overlay = getattr(self.policy, "video_overlay", None)
        return overlay() if callable(overlay) else (None, None)

    def _write_trace(self, ep: dict) -> str | None:
        """The policy's per-step trace as ``traces/<episode>.jsonl`` (relative path), if it has one."""
        get = getattr(self.policy, "episode_trace", None)
        if not self.setup.trace_dir or not callable(get):
            return None
        try:
            rows = get()
            if not rows:
                return None
            d = Path(self.setup.trace_dir)
            d.mkdir(parents=True, exist_ok=True)
            name = f"{_safe_name(str(ep['id']))}.jsonl"
            tmp = d / (name + ".tmp")
            with open(tmp, "w") as f:
                for row in rows:
                    f.write(json.dumps(row, default=float) + "\n")
            tmp.replace(d / name)
            return f"traces/{name}"
        except Exception as e:  # a trace must not cost the episode
            print(f"[vista-mani] trace for {ep.get('id')} failed: {e}", file=sys.stderr)
            return None

    def run_episode(self, ep: dict, index: int) -> dict:
        """Run one episode and return its record (never raises for policy or env failures)."""
        t0 = time.perf_counter()
        s = self.setup
        seed = episode_seed(s.base_seed, str(ep["id"]))
        traj: list[list[float]] = []
        geo: list[float] = []
        hdist: list[float] = []
        seen = False
        invalid = 0
        steps = 0
        termination: str | None = None
        error: str | None = None
        info: Mapping[str, Any] = {}
        video = None
        video_path = None
        self._instruction = _episode_instruction(ep)

        def observe(info_: Mapping[str, Any]) -> None:
            nonlocal seen
            traj.append(_pose(info_))
            geo.append(float(_scalar(info_, "distance_to_goal")))
            hdist.append(float(_scalar(info_, "horizontal_distance")))
            seen = seen or bool(_scalar(info_, "target_in_view", False))

        try:
            if self._env_broken:
                self.env.close()
                self.env = _make_env(s)
                self._env_broken = False
            obs, info = self.env.reset(seed=seed, options={"episode": ep})
            observe(info)
        except Exception as e:
            self._env_broken = True
            termination, error = "error", "env.reset failed: " + _short_traceback(e)
        if termination is None:
            try:
                self.policy.reset(self._task(ep, seed))
            except Exception as e:
                termination, error = "error", "policy.reset raised: " + _short_traceback(e)
        if termination is None:
            try:  # after the reset, so the first frame already has the policy's overlay layout
                video = self._video(ep)
                if video is not None:
                    video.add(obs["rgb"], traj[-1], f"{ep['id']} step 0", *self._overlay())
            except Exception as e:
                print(f"[vista-mani] video for {ep['id']} disabled: {e}", file=sys.stderr)
                video = None
        while termination is None:
            if steps >= s.max_steps:
                termination = "timeout"
                break
            try:
                action = self.policy.act(self._policy_obs(obs))
            except Exception as e:
                termination, error = "error", "policy.act raised: " + _short_traceback(e)
                break
            idx = action_to_index(action)
            steps += 1
            if idx is None:
                invalid += 1
                traj.append(list(traj[-1]))
                geo.append(geo[-1])
                hdist.append(hdist[-1])
            else:
                try:
                    obs, _, _, _, info = self.env.step(idx)
                    observe(info)
                except Exception as e:
                    self._env_broken = True
                    termination, error = "error", "env.step failed: " + _short_traceback(e)
                    break
                if idx == STOP:
                    termination = "stop"
            if video is not None:
                try:
                    name = ACTION_NAMES[idx] if idx is not None else f"invalid {action!r}"[:40]
                    video.add(
                        obs["rgb"], traj[-1], f"{ep['id']} step {steps}: {name}", *self._overlay()
                    )
                except Exception as e:
                    print(f"[vista-mani] video for {ep['id']} stopped: {e}", file=sys.stderr)
                    video.abort()
                    video = None
        if video is not None:
            try:
                p = video.close()
                video_path = None if p is None else f"videos/{p.name}"
            except Exception as e:
                print(f"[vista-mani] video for {ep['id']} failed: {e}", file=sys.stderr)
        record = self._record(ep, index, seed, traj, geo, hdist, seen, invalid, steps, termination, error, info)  # fmt: skip
        record["video"] = video_path
        trace_path = self._write_trace(ep)
        if trace_path is not None:
            record["trace"] = trace_path
        record["wall_time_s"] = round(time.perf_counter() - t0, 4)
        return record

    def run_episode_safe(self, ep: dict, index: int) -> dict:
        """:meth:`run_episode`, but a failure of the bookkeeping itself becomes an error record too."""
        try:
            return self.run_episode(ep, index)
        except Exception as e:
            self._env_broken = True
            msg = "runner failed: " + _short_traceback(e)
            print(f"[vista-mani] episode {ep.get('id')}: {msg}", file=sys.stderr)
            return crash_record(ep, index, self.setup, msg)

    def _task(self, ep: dict, seed: int) -> TaskSpec:
        return TaskSpec(
            task=str(ep.get("task", "objectnav")),
            target_category=str(ep["object_type"]),
            instruction=_episode_instruction(ep),
            preset=dict(self.setup.preset),
            episode_id=str(ep["id"]),
            action_names=ACTION_NAMES,
            seed=seed,
        )

    def _record(self, ep, index, seed, traj, geo, hdist, seen, invalid, steps, termination, error, info):  # fmt: skip
        s = self.setup
        base = base_record(ep, index, s, seed)
        metrics = None
        env_success = None
        if traj:
            try:
                final_visible = bool(_scalar(info, "target_visible", False)) if info else False
                env_success = bool(_scalar(info, "success", False)) if info else None
                from vista_mani.eval.metrics import episode_metrics

                if _is_r2r(ep):
                    metrics = r2r_metrics(ep, traj, geo, termination, steps)
                else:
                    metrics = episode_metrics(
                        stopped=termination == "stop",
                        horizontal_distance=hdist[-1],
                        target_visible=final_visible,
                        shortest_path_length=float(ep["shortest_path_length"]),
                        positions=[p[:3] for p in traj],
                        geodesic_distances=geo,
                        horizontal_distances=hdist,
                        target_ever_seen=seen,
                        termination=termination,
                        success_distance=s.success_distance,
                        steps=steps,
                    )
            except Exception as e:
                termination = "error"
                error = (error + "\n" if error else "") + "metrics failed: " + _short_traceback(e)
                metrics = None
        if metrics is None:
            metrics = error_metrics(ep, traj, geo, steps)
        base.update(
            {
                "success": bool(metrics["success"]),
                "spl": metrics["spl"],
                "soft_spl": metrics["soft_spl"],
                "distance_to_goal": metrics["distance_to_goal"],
                "oracle_success": bool(metrics["oracle_success"]),
                "trajectory_length": metrics["trajectory_length"],
                "steps": int(steps),
                "termination": termination,
                "error": error,
                "invalid_actions": int(invalid),
                "failure_mode": metrics["failure_mode"],
                "target_ever_seen": bool(seen),
                "env_success": env_success,
                "trajectory": traj,
            }
        )
        if _is_r2r(ep):
            base.update({k: metrics.get(k, 0.0) for k in R2R_SUMMARY_METRICS})
        return base


def _safe_name(s: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in s)


def base_record(ep: dict, index: int, s: WorkerSetup, seed: int) -> dict:
    """The record fields that do not depend on how the episode went."""
    tp = ep.get("target_position")
    return {
        "episode_id": str(ep["id"]),
        "episode_index": int(index),
        "scene": ep.get("scene"),
        "split": ep.get("split", s.split),
        "task": ep.get("task", "objectnav"),
        "env": s.env_id,
        "preset": s.preset_name,
        "resolution": [int(s.preset["width"]), int(s.preset["height"])],
        "agent": s.agent,
        "agent_options": dict(s.agent_options),
        "privileged": bool(s.privileged),
        "seed_base": int(s.base_seed),
        "seed": int(seed),
        "target_category": ep.get("object_type"),
        "target_instance_id": ep.get("target_instance_id"),
        "target_position": None if tp is None else [float(v) for v in tp],
        "instruction": ep.get("instruction", ep.get("description")),
        "shortest_path_length": float(ep["shortest_path_length"]),
        **(
            {"reference_path": [[float(v) for v in p] for p in ep.get("reference_path") or []]}
            if _is_r2r(ep)
            else {}
        ),
    }


def _is_r2r(ep: Mapping[str, Any]) -> bool:
    return ep.get("task") == "r2r"


def r2r_metrics(
    ep: Mapping[str, Any],
    traj: Sequence[Sequence[float]],
    geo: Sequence[float],
    termination: str,
    steps: int,
) -> dict:
    """Per-episode metrics of an R2R episode (SPEC section 4).

    success = Stop and final geodesic distance < 3.0 m; spl / soft_spl with l = the episode's
    ``shortest_path_length`` (geodesic, start to goal point); oracle_success = the geodesic distance
    was < 3.0 m at some step; ndtw = nDTW of the trajectory positions against ``reference_path``
    (threshold 3.0 m), sdtw = success * ndtw. Failure taxonomy: a timeout that never came within
    3.0 m is "exploration", one that did is "planning", a Stop elsewhere is "vision".
    """
    from vista_mani.eval import metrics as M

    stopped = termination == "stop"
    positions = [p[:3] for p in traj]
    d_t = float(geo[-1])
    p = M.path_length(positions)
    l_ = float(ep["shortest_path_length"])
    success = M.r2r_success(stopped, d_t, R2R_SUCCESS_DISTANCE)
    reached = M.oracle_success(geo, R2R_SUCCESS_DISTANCE, strict=True)
    nd = M.ndtw(positions, ep["reference_path"], R2R_SUCCESS_DISTANCE)
    return {
        "success": success,
        "spl": M.spl(success, l_, p),
        "soft_spl": M.soft_spl(d_t, l_, p),
        "distance_to_goal": d_t,
        "oracle_success": reached,
        "trajectory_length": p,
        "steps": int(steps),
        "failure_mode": M.failure_mode(termination, success, reached),
        "ndtw": nd,
        "sdtw": nd if success else 0.0,
    }


def error_metrics(
    ep: dict, traj: Sequence[Sequence[float]], geo: Sequence[float], steps: int
) -> dict:
    """Metrics for an episode that could not be scored normally (reset failed, worker died, metric
    inputs broken): no success, SPL 0, soft SPL 0, the last known geodesic distance (else the
    episode's shortest-path length), the trajectory length walked so far."""
    tl = 0.0
    for a, b in zip(traj, traj[1:], strict=False):
        tl += math.dist(a[:3], b[:3])
    dtg = geo[-1] if geo else float(ep.get("shortest_path_length", float("nan")))
    return {
        "success": False,
        "spl": 0.0,
        "soft_spl": 0.0,
        "distance_to_goal": dtg,
        "oracle_success": False,
        "trajectory_length": tl,
        "steps": int(steps),
        "failure_mode": "error",
    }


def crash_record(ep: dict, index: int, s: WorkerSetup, message: str) -> dict:
    """Record for an episode whose worker process died while running it."""
    rec = base_record(ep, index, s, episode_seed(s.base_seed, str(ep["id"])))
    m = error_metrics(ep, [], [], 0)
    rec.update(
        {
            **{
                k: m[k]
                for k in ("success", "spl", "soft_spl", "distance_to_goal", "oracle_success")
            },
            "trajectory_length": 0.0,
            "steps": 0,
            "termination": "error",
            "error": message,
            "invalid_actions": 0,
            "failure_mode": "error",
            "target_ever_seen": False,
            "env_success": None,
            "trajectory": [],
            "video": None,
            "wall_time_s": 0.0,
        }
    )
    if _is_r2r(ep):
        rec.update({k: 0.0 for k in R2R_SUMMARY_METRICS})
    return rec


def _worker_main(conn: Any, setup: WorkerSetup) -> None:
    """Entry point of a spawned worker: build env + policy once, then serve episode requests."""
    os.environ.update(THREAD_ENV)
    try:
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:
            pass
        runner = EpisodeRunner(setup)
    except BaseException as e:
        conn.send(("setup_error", _short_traceback(e)))
        conn.close()
        return
    conn.send(("ready", os.getpid()))
    try:
        while True:
            try:
                msg = conn.recv()
            except EOFError:
                break
            if msg is None:
                break
            index, ep = msg
            conn.send(("record", runner.run_episode_safe(ep, index)))
    finally:
        runner.close()
        conn.close()


# --------------------------------------------------------------------------- main process side


@contextlib.contextmanager
def _thread_env() -> Iterator[None]:
    """Set the single-thread variables in os.environ while a worker is spawned (it inherits them,
    so even numpy's BLAS in the child starts single-threaded), then restore."""
    old = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _Worker:
    def __init__(self, ctx: Any, setup: WorkerSetup, wid: int) -> None:
        self.wid = wid
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, setup), name=f"vista-mani-worker-{wid}", daemon=True)  # fmt: skip
        with _thread_env():
            self.proc.start()
        child.close()
        self.ready = False
        self.job: tuple[int, dict] | None = None
        self.gone = False

    def send(self, job: tuple[int, dict] | None) -> None:
        self.job = job
        self.conn.send(job)

    def stop(self, timeout: float = 10.0) -> None:
        if self.gone:
            return
        self.gone = True
        with contextlib.suppress(Exception):
            if self.proc.is_alive():
                self.conn.send(None)
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5)
        with contextlib.suppress(Exception):
            self.conn.close()


def _run_pool(setup: WorkerSetup, jobs: list[tuple[int, dict]], n_workers: int, on_record) -> int:
    """Run ``jobs`` on ``n_workers`` spawned workers; ``on_record(record)`` for each. Returns the
    number of worker crashes (each one recorded as an error record)."""
    ctx = mp.get_context("spawn")
    pending = deque(jobs)
    workers: list[_Worker] = []
    next_wid = 0
    crashes = 0

    def spawn() -> _Worker:
        nonlocal next_wid
        w = _Worker(ctx, setup, next_wid)
        next_wid += 1
        workers.append(w)
        return w

    def feed(w: _Worker) -> None:
        if pending:
            w.send(pending.popleft())
        else:
            w.stop()

    try:
        for _ in range(min(n_workers, len(pending))):
            spawn()
        while any(not w.gone for w in workers):
            live = [w for w in workers if not w.gone]
            mp_wait([w.conn for w in live] + [w.proc.sentinel for w in live], timeout=5.0)
            for w in live:
                msgs = []
                try:
                    while w.conn.poll():
                        msgs.append(w.conn.recv())
                except (EOFError, OSError):
                    pass
                for kind, payload in msgs:
                    if kind == "setup_error":
                        raise WorkerStartError(
                            f"worker {w.wid} could not start (env {setup.env_id!r}, agent "
                            f"{setup.agent!r}):\n{payload}"
                        )
                    if kind == "ready":
                        w.ready = True
                        feed(w)
                    elif kind == "record":
                        w.job = None
                        on_record(payload)
                        feed(w)
                if not w.gone and not w.proc.is_alive():
                    w.proc.join()
                    code = w.proc.exitcode
                    w.gone = True
                    with contextlib.suppress(Exception):
                        w.conn.close()
                    if not w.ready:
                        raise WorkerStartError(
                            f"worker {w.wid} died during start-up with exit code {code} "
                            f"(env {setup.env_id!r}, agent {setup.agent!r})"
                        )
                    crashes += 1
                    if w.job is not None:
                        index, ep = w.job
                        msg = (
                            f"worker process {w.proc.pid} died with exit code {code} while running "
                            "this episode"
                        )
                        print(f"[vista-mani] episode {ep['id']}: {msg}", file=sys.stderr)
                        on_record(crash_record(ep, index, setup, msg))
                    if pending:
                        spawn()
    finally:
        for w in workers:
            w.stop()
    return crashes


def _load_episodes(config: EvalConfig) -> Any:
    try:
        from vista_mani.envs.episodes.io import load_split
    except ImportError as e:
        raise EvalConfigError(f"cannot load episode splits: {e}") from e
    task = env_task(config.env_id)
    try:
        if config.dataset_root is not None:
            return load_split(config.split, task=task, root=Path(config.dataset_root))
        return load_split(config.split, task=task)
    except (KeyError, FileNotFoundError, ValueError) as e:
        raise EvalConfigError(f"--split {config.split!r}: {e}") from e


def prepare(config: EvalConfig, episode_set: Any = None) -> dict:
    """Validate ``config`` (nothing is written) and return the resolved run plan."""
    try:
        from vista_mani.envs.presets import get_preset
    except ImportError as e:
        raise EvalConfigError(f"cannot load presets: {e}") from e
    try:
        preset = get_preset(config.preset)
    except KeyError as e:
        raise EvalConfigError(f"--preset: {e.args[0] if e.args else config.preset}") from None
    try:
        preset = preset.with_resolution(config.width, config.height)
    except ValueError as e:
        raise EvalConfigError(f"--width/--height: {e}") from None
    try:
        factory = resolve_policy(config.agent)
        options = coerce_options(factory, config.agent_options)
    except UnknownPolicyError as e:
        raise EvalConfigError(f"--agent: {e}") from None
    except PolicyOptionError as e:
        raise EvalConfigError(f"--agent-opt: {e}") from None
    if not isinstance(config.workers, int) or config.workers < 0:
        raise EvalConfigError(f"--workers must be an integer >= 0, got {config.workers!r}")
    eps = episode_set if episode_set is not None else _load_episodes(config)
    all_eps = list(eps.episodes)
    if config.episodes is not None:
        if config.episodes <= 0:
            raise EvalConfigError(f"--episodes must be > 0, got {config.episodes}")
        if config.episodes > len(all_eps):
            print(
                f"[vista-mani] --episodes {config.episodes} > {len(all_eps)} episodes in split "
                f"{config.split!r}; running all {len(all_eps)}",
                file=sys.stderr,
            )
        selected = all_eps[: config.episodes]
    else:
        selected = all_eps
    if config.episode_ids is not None:
        want = [str(x) for x in config.episode_ids]
        have = {str(ep["id"]) for ep in selected}
        missing = [x for x in want if x not in have]
        if missing:
            raise EvalConfigError(
                f"--episode-ids: {missing[:5]} not in split {config.split!r}"
                + (f" (first {config.episodes} episodes)" if config.episodes else "")
            )
        selected = [ep for ep in selected if str(ep["id"]) in set(want)]
    for i, ep in enumerate(selected):
        for key in ("id", "object_type", "shortest_path_length"):
            if key not in ep:
                raise EvalConfigError(f"split {config.split!r}: episode #{i} has no field {key!r}")
    ids = [str(ep["id"]) for ep in selected]
    if len(set(ids)) != len(ids):
        raise EvalConfigError(f"split {config.split!r}: duplicate episode ids")
    out = Path(config.out)
    if out.exists() and not out.is_dir():
        raise EvalConfigError(f"--out {out}: exists and is not a directory")
    privileged = policy_is_privileged(factory, options)
    setup = WorkerSetup(
        env_id=config.env_id,
        split=config.split,
        preset_name=preset.name,
        preset=preset.to_dict(),
        max_steps=int(preset.max_steps),
        success_distance=float(preset.success_distance),
        privileged=privileged,
        width=config.width,
        height=config.height,
        agent=config.agent,
        agent_options=options,
        base_seed=int(config.seed),
        video_dir=str(out / "videos") if config.video else None,
        trace_dir=str(out / "traces"),
    )
    jsonl = out / R.EPISODES_FILE
    done: dict[str, dict] = {}
    existing = R.read_jsonl(jsonl)
    if existing.records or existing.dropped_partial:
        if not config.resume:
            raise EvalConfigError(
                f"{jsonl} already holds {len(existing.records)} episode records; pass --resume to "
                "continue that run, or choose another --out"
            )
        expect = base_record(selected[0] if selected else {"id": "", "shortest_path_length": 0}, 0, setup, 0)  # fmt: skip
        for n, rec in enumerate(existing.records, 1):
            for key in RESUME_KEYS:
                if R.to_jsonable(rec.get(key)) != R.to_jsonable(expect[key]):
                    raise EvalConfigError(
                        f"{jsonl}: record {n} (episode {rec.get('episode_id')!r}) has {key}="
                        f"{rec.get(key)!r}, but this run has {key}={expect[key]!r}; --resume needs "
                        "the same configuration (or choose another --out)"
                    )
            done.setdefault(str(rec.get("episode_id")), rec)
    return {
        "preset": preset,
        "setup": setup,
        "episode_set": eps,
        "order": [str(ep["id"]) for ep in all_eps],
        "selected": selected,
        "done": done,
        "jsonl": jsonl,
        "dropped_partial": existing.dropped_partial,
        "privileged": privileged,
        "options": options,
    }


def _add_path_fidelity(out: Path, summary: dict, records: list[dict], seed: int) -> dict:
    """Add nDTW / SDTW (R2R) to summary.json's metrics and a table of them to summary.md."""
    from vista_mani.eval import stats

    s = stats.summarize(records, list(R2R_SUMMARY_METRICS), seed=seed)
    summary = dict(summary)
    summary["metrics"] = {**summary.get("metrics", {}), **R.to_jsonable(s["metrics"])}
    summary["invalid"] = {**summary.get("invalid", {}), **s["invalid"]}
    R.atomic_write_json(out / R.SUMMARY_JSON, summary)
    rows = [
        {
            "metric": f"{name} ({name.upper() if name == 'sdtw' else 'nDTW'})",
            "estimate": summary["metrics"][name],
            "n": summary["metrics"][name].get("n"),
            "invalid": summary["invalid"].get(name, 0),
        }
        for name in R2R_SUMMARY_METRICS
    ]
    md = (
        R.render_summary_md(summary).rstrip("\n")
        + "\n\n## Path fidelity (R2R, threshold 3.0 m)\n\n"
    )
    md += stats.format_table(rows, ["metric", "estimate", "n", "invalid"]).rstrip("\n") + "\n"
    R.atomic_write_text(out / R.SUMMARY_MD, md)
    return summary


def evaluate(config: EvalConfig, episode_set: Any = None) -> EvalResult:
    """Run (or resume) an evaluation and write its results; see the module docstring.

    ``episode_set`` (an object with ``.episodes`` and ``.sha256``) replaces ``load_split`` (tests).
    Raises :class:`EvalConfigError` for bad input (before writing anything) and
    :class:`WorkerStartError` when no worker can start.
    """
    plan = prepare(config, episode_set)
    setup: WorkerSetup = plan["setup"]
    out = Path(config.out)
    selected = plan["selected"]
    done: dict[str, dict] = plan["done"]
    if plan["dropped_partial"]:
        R.repair_jsonl(plan["jsonl"])
        print(f"[vista-mani] {plan['jsonl']}: dropped a half-written last line", file=sys.stderr)
    jobs = [(i, ep) for i, ep in enumerate(selected) if str(ep["id"]) not in done]
    skipped = len(selected) - len(jobs)
    new_records: list[dict] = []
    bar = None
    if config.progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(selected), initial=skipped, desc=f"{config.agent}/{config.split}", unit="ep", dynamic_ncols=True)  # fmt: skip
    writer = R.JsonlWriter(plan["jsonl"])
    sr = {"n": 0, "s": 0}

    def on_record(rec: dict) -> None:
        writer.write(rec)
        new_records.append(rec)
        sr["n"] += 1
        sr["s"] += int(bool(rec.get("success")))
        if bar is not None:
            bar.set_postfix(SR=f"{sr['s'] / sr['n']:.3f}", refresh=False)
            bar.update(1)

    crashes = 0
    try:
        if jobs:
            if config.workers == 0:
                runner = EpisodeRunner(setup)
                try:
                    for index, ep in jobs:
                        on_record(runner.run_episode_safe(ep, index))
                finally:
                    runner.close()
            else:
                crashes = _run_pool(setup, jobs, config.workers, on_record)
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    all_records = R.read_jsonl(plan["jsonl"]).records
    wanted = {str(ep["id"]) for ep in selected}
    records = R.sort_records([r for r in all_records if str(r.get("episode_id")) in wanted], plan["order"])  # fmt: skip
    provenance = R.Provenance.collect(
        env_id=config.env_id,
        split=config.split,
        preset=plan["preset"].to_dict(),
        dataset_sha256=getattr(plan["episode_set"], "sha256", None),
        base_seed=config.seed,
        agent=config.agent,
        agent_options=plan["options"],
        privileged=plan["privileged"],
        workers=config.workers,
        episodes_requested=config.episodes,
        command_line=config.command_line,
        extra={"episodes_selected": len(selected), "resumed_records": skipped},
    )
    out.mkdir(parents=True, exist_ok=True)
    summary = R.write_summary(out, records, provenance, plan["order"], seed=config.seed)
    if any(_is_r2r(r) for r in records):
        summary = _add_path_fidelity(out, summary, records, config.seed)
    return EvalResult(
        out=out,
        records=records,
        summary=summary,
        ran=len(new_records),
        skipped=skipped,
        errors=sum(1 for r in new_records if r.get("termination") == "error"),
        worker_crashes=crashes,
    )
