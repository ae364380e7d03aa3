"""The per-episode loop: :class:`EpisodeRunner` owns one environment and one policy and turns each
episode into an :class:`~vista_mani.eval.run.records.EpisodeRecord`.

Per step the policy sees the env's observation as the flat dict of
:func:`vista_mani.envs.observation.policy_observation` (either env layout), without the privileged
keys and sensors it was not granted (``privileged``, ``sensors``: :mod:`vista_mani.agents.api`), the
episode's instruction added, and returns an action. An invalid action
(``None``, unknown name or index) is a step in which nothing happens: the env is not stepped, the last
state repeats in the trajectory and ``invalid_actions`` counts it. ``Stop`` ends the episode with
termination ``"stop"``, the preset's ``max_steps`` with ``"timeout"``, an exception in the policy or
the simulator (``SystemExit`` included) or an action that cannot even be classified with ``"error"``
and a traceback summary in ``error``. The task's scorer (:mod:`vista_mani.eval.run.tasks`) fills in
the metrics. A :class:`Progress` sink sees the trajectory grow, so that an episode whose worker dies
or is killed keeps the steps it took (:func:`crash_record`).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from vista_mani.agents.api import (
    ACTION_NAMES,
    PRIVILEGED_KEYS,
    SENSOR_KEYS,
    TaskSpec,
    action_to_index,
)
from vista_mani.agents.registry import make_policy
from vista_mani.envs.observation import policy_observation
from vista_mani.eval.run.config import WorkerSetup, check_instance, episode_seed
from vista_mani.eval.run.records import EpisodeRecord, Score
from vista_mani.eval.run.tasks import episode_task, scorer_for
from vista_mani.eval.run.trajectory import Trajectory, info_scalar

STOP = ACTION_NAMES.index("Stop")
ERROR_MAX_CHARS = 4000
"""The longest traceback summary kept in a record's ``error``."""


def short_traceback(exc: BaseException) -> str:
    """The last frames of ``exc``'s traceback, at most :data:`ERROR_MAX_CHARS` characters. The
    frame that caught it (the runner's, or the batch driver's) is left out when it has callees, so
    that the text does not depend on which of them ran the episode."""
    tb = exc.__traceback__
    if tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    text = "".join(traceback.format_exception(type(exc), exc, tb, limit=-4))
    return text[-ERROR_MAX_CHARS:]


def safe_name(s: str) -> str:
    """``s`` as a file name: anything but letters, digits and ``-_.`` becomes ``_``."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in s)


def _is_maniskill_env(env: Any) -> bool:
    return any(c.__module__.startswith("mani_skill") for c in type(env.unwrapped).__mro__)


def _episode_instruction(ep: Mapping[str, Any]) -> str | None:
    v = ep.get("instruction", ep.get("description"))
    return None if v is None else str(v)


def _accepts_episodes(env_id: str) -> bool:
    """Whether the registered env class takes ``episodes=`` (the Vista envs do)."""
    import inspect

    try:
        from mani_skill.utils.registration import REGISTERED_ENVS
    except ImportError:
        return False
    spec = REGISTERED_ENVS.get(env_id)
    cls = getattr(spec, "cls", None)
    if cls is None:
        return False
    try:
        return "episodes" in inspect.signature(cls.__init__).parameters
    except (TypeError, ValueError):
        return False


def make_env(setup: WorkerSetup, num_envs: int | None = None) -> Any:
    """``gym.make`` the setup's environment (ManiSkill envs wrapped in ``CPUGymWrapper``); with
    ``num_envs`` the batched env of that many GPU sub-scenes, unwrapped (the batch driver's).

    With ``setup.env_episodes`` (``--dataset-root`` / ``--episodes-file``) an env that takes
    ``episodes=`` is built with them, so it never reads the packaged split of ``setup.split``
    (which a user's data set root need not match); every reset still gets its own episode."""
    import gymnasium as gym

    if ":" not in setup.env_id:
        import vista_mani.envs  # noqa: F401  (registers VistaObjectNav-v1)
    kwargs: dict[str, Any] = {} if num_envs is None else {"num_envs": int(num_envs)}
    if setup.env_episodes and ":" not in setup.env_id and _accepts_episodes(setup.env_id):
        kwargs["episodes"] = list(setup.env_episodes)
    env = gym.make(
        setup.env_id,
        preset=setup.preset_name,
        split=setup.split,
        privileged=setup.privileged,
        width=setup.width,
        height=setup.height,
        **kwargs,
    )
    if num_envs is None and _is_maniskill_env(env):
        from mani_skill.utils.wrappers import CPUGymWrapper

        env = CPUGymWrapper(env)
    return env


def crash_record(
    ep: dict, index: int, setup: WorkerSetup, message: str, traj: Trajectory | None = None
) -> EpisodeRecord:
    """The record of an episode that never ran to an end: its worker died or was killed, or the
    bookkeeping failed. ``traj`` is what the episode had observed by then (its steps are kept)."""
    seed = episode_seed(setup.base_seed, str(ep["id"]))
    traj = traj if traj is not None else Trajectory()
    return EpisodeRecord(
        **setup.record_identity(ep, index, seed),
        **scorer_for(episode_task(ep)).error_score(ep, traj).record_fields(),
        steps=int(traj.steps),
        termination="error",
        error=message,
        invalid_actions=int(traj.invalid_actions),
        target_ever_seen=bool(traj.target_ever_seen),
        env_success=None,
        trajectory=[list(p) for p in traj.poses],
        video=None,
        wall_time_s=0.0,
    )


def safe_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters; the type name when even ``repr`` fails."""
    try:
        text = repr(value)
    except BaseException:
        return f"<{type(value).__name__} object>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


class Progress(Protocol):
    """Where a worker mirrors each episode's trajectory as it grows, so that the parent can keep the
    steps already taken when the worker dies or is killed mid-episode."""

    def begin(self, index: int) -> None:
        """Episode ``index`` (its position in the job list) starts; forget the previous one."""

    def update(self, traj: Trajectory) -> None:
        """``traj`` gained a state (after reset or a step)."""


POLICY_ERRORS: tuple[type[BaseException], ...] = (Exception, SystemExit)
"""What a policy or env may raise and cost only its episode in the caller's process: ``SystemExit``
too (``sys.exit`` in a policy must not end the run); ``KeyboardInterrupt`` (Ctrl-C) stops the run."""
WORKER_POLICY_ERRORS: tuple[type[BaseException], ...] = (*POLICY_ERRORS, KeyboardInterrupt)
"""In a worker process, which ignores SIGINT (the parent handles Ctrl-C), a ``KeyboardInterrupt`` can
only come from the policy itself, so it costs only the episode as well."""


@dataclass
class _Episode:
    """The running episode of an :class:`EpisodeRunner`: what its record is built from."""

    ep: dict
    index: int
    seed: int
    t0: float
    traj: Trajectory = field(default_factory=Trajectory)
    termination: str | None = None
    error: str | None = None
    info: Mapping[str, Any] = field(default_factory=dict)
    flat: dict = field(default_factory=dict)
    """The env's observation now, as :func:`policy_observation` gives it (every key)."""
    video: Any = None
    action: Any = None
    idx: int | None = None


class EpisodeRunner:
    """Owns one environment (or one sub-env of a batched one) and one policy: one episode slot.

    Runs an episode whole (:meth:`run_episode_safe`) or step by step for the batch driver
    (:mod:`.batch`): :meth:`begin`; while :meth:`observation` gives one, the policy's action goes to
    :meth:`decide` and, when that returns an env action, to :meth:`step_env` (or the result of a
    batched env step to :meth:`stepped`); :meth:`finish` gives the record. ``in_worker``: this runs
    in a worker process (see :data:`WORKER_POLICY_ERRORS`). ``progress`` mirrors each episode's
    trajectory as it grows (see :class:`Progress`). ``env`` (with ``env_index``): a view of one
    sub-env of a shared batched env instead of an own one (never rebuilt here)."""

    def __init__(
        self,
        setup: WorkerSetup,
        in_worker: bool = False,
        progress: Progress | None = None,
        env: Any = None,
        env_index: int = 0,
    ) -> None:
        self.setup = setup
        self.progress = progress
        self._catch = WORKER_POLICY_ERRORS if in_worker else POLICY_ERRORS
        self.policy = make_policy(setup.agent, setup.agent_options)
        problem = check_instance(setup.agent, self.policy, (setup.privileged_keys, setup.sensors))
        if problem:
            raise RuntimeError(problem)
        self._own_env = env is None
        self.env = make_env(setup) if env is None else env
        self.env_index = int(env_index)
        self._hidden = frozenset(PRIVILEGED_KEYS + SENSOR_KEYS) - frozenset(
            setup.privileged_keys + setup.sensors
        )
        self._env_broken = False
        self._topdowns: dict[str, Any] = {}
        self._warned_topdown = False
        self._instruction: str | None = None
        self._ep: _Episode | None = None
        self._traj: Trajectory | None = None
        """The running episode's trajectory (kept by :meth:`abandon`'s error record)."""

    def close(self) -> None:
        if self._own_env:
            with contextlib.suppress(Exception):
                self.env.close()

    def _policy_obs(self, flat: Mapping[str, Any]) -> dict:
        """The granted keys of the flat observation (others a custom env gives pass through)."""
        out = {k: v for k, v in flat.items() if k not in self._hidden}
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
                print(
                    "[vista-mani] no top-down map available; videos show the RGB view only",
                    file=sys.stderr,
                )
        path = Path(self.setup.video_dir) / f"{safe_name(str(ep['id']))}.mp4"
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
            name = f"{safe_name(str(ep['id']))}.jsonl"
            tmp = d / (name + ".tmp")
            with open(tmp, "w") as f:
                for row in rows:
                    f.write(json.dumps(row, default=float) + "\n")
            tmp.replace(d / name)
            return f"traces/{name}"
        except Exception as e:  # a trace must not cost the episode
            print(f"[vista-mani] trace for {ep.get('id')} failed: {e}", file=sys.stderr)
            return None

    # ------------------------------------------------------------------ one episode, step by step

    @property
    def running(self) -> bool:
        """An episode has begun and has not ended (it may still end at the step limit)."""
        return self._ep is not None and self._ep.termination is None

    def begin(self, ep: dict, index: int) -> None:
        """Reset the env and the policy for episode ``ep`` (a failure ends it as an error)."""
        s = self.setup
        seed = episode_seed(s.base_seed, str(ep["id"]))
        e = self._ep = _Episode(ep, index, seed, time.perf_counter())
        self._traj = e.traj
        self._instruction = _episode_instruction(ep)
        catch = self._catch
        if self.progress is not None:
            self.progress.begin(index)
        try:
            if self._env_broken and self._own_env:
                self.env.close()
                self.env = make_env(s)
                self._env_broken = False
            obs, info = self.env.reset(seed=seed, options={"episode": ep})
            self._observe(obs, info)
        except catch as ex:
            self._env_broken = True
            self.fail("env.reset failed: " + short_traceback(ex))
        if e.termination is None:
            try:
                self.policy.reset(self._task(ep, seed))
            except catch as ex:
                self.fail("policy.reset raised: " + short_traceback(ex))
        if e.termination is None:
            try:  # after the reset, so the first frame already has the policy's overlay layout
                e.video = self._video(ep)
                if e.video is not None:
                    label = f"{ep['id']} step 0"
                    e.video.add(e.flat["rgb"], e.traj.poses[-1], label, *self._overlay())
            except Exception as ex:
                print(f"[vista-mani] video for {ep['id']} disabled: {ex}", file=sys.stderr)
                e.video = None

    def _observe(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> None:
        e = self._ep
        e.flat = policy_observation(obs, self.env_index)
        e.info = info
        e.traj.observe(info)
        self._mirror(e.traj)

    def observation(self) -> dict | None:
        """The policy's observation for the next step; None once the episode is over (the step
        limit ends it here, ``"timeout"``)."""
        e = self._ep
        if e is None or e.termination is not None:
            return None
        if e.traj.steps >= self.setup.max_steps:
            e.termination = "timeout"
            return None
        return self._policy_obs(e.flat)

    def fail(self, message: str) -> None:
        """End the running episode as an error with ``message``."""
        self._ep.termination, self._ep.error = "error", message

    def decide(self, action: Any) -> int | None:
        """Count the policy's ``action`` as a step; the env action to send, or None: an invalid
        action repeats the state, an unreadable one ends the episode."""
        e = self._ep
        try:
            idx = action_to_index(action)
        except self._catch as ex:  # e.g. a str subclass whose __str__ raises
            self.fail(
                f"policy.act returned an action that cannot be read: {safe_repr(action)} "
                f"(type {type(action).__name__}): {safe_repr(ex, 200)}"
            )
            return None
        e.traj.steps += 1
        e.action, e.idx = action, idx
        if idx is None:
            e.traj.repeat_last()
            self._mirror(e.traj)
            self._video_frame()
        return idx

    def step_env(self, idx: int) -> None:
        """Step this runner's own env with ``idx`` (:meth:`decide`'s answer)."""
        try:
            obs, _, _, _, info = self.env.step(idx)
        except self._catch as ex:
            self.stepped(None, None, ex)
            return
        self.stepped(obs, info)

    def stepped(self, obs: Any, info: Any, exc: BaseException | None = None) -> None:
        """The env's answer to the action :meth:`decide` returned: its observation and info, or the
        exception the step raised (the episode ends as an error)."""
        if exc is None:
            try:
                self._observe(obs, info)
            except self._catch as ex:
                exc = ex
        if exc is not None:
            self._env_broken = True
            self.fail("env.step failed: " + short_traceback(exc))
            return
        if self._ep.idx == STOP:
            self._ep.termination = "stop"
        self._video_frame()

    def _video_frame(self) -> None:
        e = self._ep
        if e.video is None:
            return
        try:
            name = (
                ACTION_NAMES[e.idx] if e.idx is not None else f"invalid {safe_repr(e.action, 30)}"
            )
            label = f"{e.ep['id']} step {e.traj.steps}: {name}"
            e.video.add(e.flat["rgb"], e.traj.poses[-1], label, *self._overlay())
        except Exception as ex:
            print(f"[vista-mani] video for {e.ep['id']} stopped: {ex}", file=sys.stderr)
            e.video.abort()
            e.video = None

    def finish(self) -> EpisodeRecord:
        """The ended episode's record (video closed, scored, trace written)."""
        e, s = self._ep, self.setup
        video_path = None
        if e.video is not None:
            try:
                p = e.video.close()
                video_path = None if p is None else f"videos/{p.name}"
            except Exception as ex:
                print(f"[vista-mani] video for {e.ep['id']} failed: {ex}", file=sys.stderr)
        score, env_success, termination, error = self._score(
            e.ep, e.traj, e.info, e.termination, e.error
        )
        trace_path = self._write_trace(e.ep)
        self._ep = None
        return EpisodeRecord(
            **s.record_identity(e.ep, e.index, e.seed),
            **score.record_fields(),
            steps=int(e.traj.steps),
            termination=termination,
            error=error,
            invalid_actions=int(e.traj.invalid_actions),
            target_ever_seen=bool(e.traj.target_ever_seen),
            env_success=env_success,
            trajectory=e.traj.poses,
            video=video_path,
            trace=trace_path,
            wall_time_s=round(time.perf_counter() - e.t0, 4),
        )

    def run_episode(self, ep: dict, index: int) -> EpisodeRecord:
        """Run one episode and return its record (never raises for policy or env failures)."""
        self.begin(ep, index)
        while (obs := self.observation()) is not None:
            try:
                action = self.policy.act(obs)
            except self._catch as ex:
                self.fail("policy.act raised: " + short_traceback(ex))
                break
            idx = self.decide(action)
            if idx is not None:
                self.step_env(idx)
        return self.finish()

    def _mirror(self, traj: Trajectory) -> None:
        if self.progress is not None:
            self.progress.update(traj)

    def _score(
        self,
        ep: dict,
        traj: Trajectory,
        info: Mapping[str, Any],
        termination: str,
        error: str | None,
    ) -> tuple[Score, bool | None, str, str | None]:
        """(score, env_success, termination, error): the task's score, or its error score when the
        episode never observed a state or the scorer failed (which turns the episode into an error)."""
        scorer = scorer_for(episode_task(ep))
        env_success = None
        if traj.poses:
            try:
                env_success = bool(info_scalar(info, "success", False)) if info else None
                score = scorer.score(ep, traj, info, termination, self.setup.success_distance)
                return score, env_success, termination, error
            except Exception as e:
                termination = "error"
                error = (error + "\n" if error else "") + "metrics failed: " + short_traceback(e)
        return scorer.error_score(ep, traj), env_success, termination, error

    def abandon(self, ep: dict, index: int, exc: BaseException) -> EpisodeRecord:
        """The error record of an episode whose bookkeeping failed (or a policy's exception that
        escaped it, e.g. ``SystemExit`` from ``video_overlay``), with the steps it had taken."""
        self._env_broken = True
        self._ep = None
        msg = "runner failed: " + short_traceback(exc)
        print(f"[vista-mani] episode {ep.get('id')}: {msg}", file=sys.stderr)
        try:
            return crash_record(ep, index, self.setup, msg, self._traj)
        except Exception:  # the trajectory itself is what broke the bookkeeping
            return crash_record(ep, index, self.setup, msg)

    def run_episode_safe(self, ep: dict, index: int) -> EpisodeRecord:
        """:meth:`run_episode`, but a failure of the bookkeeping itself becomes an error record too
        (:meth:`abandon`)."""
        self._traj = None
        try:
            return self.run_episode(ep, index)
        except self._catch as e:
            return self.abandon(ep, index, e)

    def _task(self, ep: dict, seed: int) -> TaskSpec:
        return TaskSpec(
            task=episode_task(ep),
            target_category=str(ep["object_type"]),
            instruction=_episode_instruction(ep),
            preset=dict(self.setup.preset),
            episode_id=str(ep["id"]),
            action_names=ACTION_NAMES,
            seed=seed,
        )
