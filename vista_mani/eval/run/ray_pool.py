"""The Ray backend (``--backend ray``): the contract of :func:`vista_mani.eval.run.pool.run_pool` on
Ray actors, so that one evaluation can use the cores of several machines.

Each actor holds one :class:`EpisodeRunner` (env and policy built once, with the single-thread
variables of :data:`~vista_mani.eval.run.pool.THREAD_ENV` set before sapien or torch is imported) and
runs one episode per call. A free actor gets the next job of the scene it holds
(:class:`~vista_mani.eval.run.schedule.SceneScheduler`, as the local pool does). Records come back to
the driver, which hands each to ``on_record`` (the caller appends it to ``episodes.jsonl`` with
fsync), so ``--resume`` works as with the local backend and the records are the same. What can go
wrong costs one episode at most:

- a call past ``setup.episode_timeout``: the driver takes the steps the episode had taken from the
  actor, kills it, records the episode as an ``"error"`` naming the timeout and starts a new actor;
- an actor that dies (``os._exit``, a segfault, a lost node): an ``"error"`` record (without the
  steps: they died with the actor) and a new actor;
- an actor whose resident memory exceeds ``setup.max_worker_rss_mb`` after an episode is replaced
  before its next one.

Ray is imported only here, when the backend is used. Without ``address`` a private local instance is
started (``num_cpus=n_workers``) and shut down at the end; with one, the run joins that cluster.
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from vista_mani.eval.ray_start import QUIET, claim_early, ray_environment, start_local_ray
from vista_mani.eval.run.config import EvalConfigError, WorkerSetup, WorkerStartError
from vista_mani.eval.run.loop import EpisodeRunner, crash_record, short_traceback
from vista_mani.eval.run.pool import (
    MIN_START_TIMEOUT_S,
    THREAD_ENV,
    note_rss,
    over_rss_limit,
    peak_rss_mb,
    rss_mb,
)
from vista_mani.eval.run.records import EpisodeRecord
from vista_mani.eval.run.schedule import Job, SceneScheduler
from vista_mani.eval.run.trajectory import Trajectory

POLL_S = 5.0
"""Longest wait for a result before the deadlines are checked again."""
PROBE_S = 10.0
"""How long ``--ray-address HOST:PORT`` may take to accept a TCP connection, and a timed-out actor
to hand over the steps of its episode before it is killed."""


class _Latest:
    """The actor's :class:`~vista_mani.eval.run.loop.Progress` sink: the running episode's
    trajectory (the runner's own object, which grows in place)."""

    def __init__(self) -> None:
        self.index = -1
        self.traj: Trajectory | None = None

    def begin(self, index: int) -> None:
        self.traj, self.index = None, index

    def update(self, traj: Trajectory) -> None:
        self.traj = traj


class EpisodeActor:
    """The body of one Ray actor. Construction never raises, so that :meth:`ready` can hand the
    traceback to the driver (an exception in ``__init__`` reaches it only as a dead actor).
    :meth:`progress` has its own thread (concurrency group ``probe``), so it answers while
    :meth:`run` hangs."""

    def __init__(self, setup: WorkerSetup, sys_path: list[str]) -> None:
        os.environ.update(THREAD_ENV)
        # the driver's import path (a spawned worker inherits it): a policy or env named
        # "module:Class" from the driver's folders imports here too; a node without the folder skips it
        for p in sys_path:
            if p and p not in sys.path and os.path.isdir(p):
                sys.path.append(p)
        self.runner: EpisodeRunner | None = None
        self.setup_error: str | None = None
        self.latest = _Latest()
        try:
            self.runner = EpisodeRunner(setup, in_worker=True, progress=self.latest)
            torch = sys.modules.get("torch")  # OMP_NUM_THREADS=1 was set before its import; no
            if torch is not None:  # import here, as a policy without torch need not pay for one
                torch.set_num_threads(1)
        except BaseException as e:  # reported by ready(); SystemExit of a policy included
            self.setup_error = short_traceback(e)

    def ready(self) -> tuple[str, Any, float | None]:
        """``("ready", pid, resident MiB)`` or ``("setup_error", traceback, None)``."""
        if self.setup_error is not None:
            return "setup_error", self.setup_error, None
        return "ready", os.getpid(), rss_mb()

    def run(self, index: int, ep: dict) -> tuple[EpisodeRecord, float | None, float | None]:
        """(the episode's record, resident MiB after it, peak resident MiB so far)."""
        assert self.runner is not None
        return self.runner.run_episode_safe(ep, index), rss_mb(), peak_rss_mb()

    def progress(self, index: int) -> Trajectory | None:
        """A copy of what episode ``index`` has observed so far (None when another one runs)."""
        t = self.latest.traj
        if self.latest.index != index or t is None:
            return None
        n = min(len(t.poses), len(t.geodesic), len(t.horizontal))
        return Trajectory(
            poses=[list(p) for p in t.poses[:n]],
            geodesic=list(t.geodesic[:n]),
            horizontal=list(t.horizontal[:n]),
            target_ever_seen=bool(t.target_ever_seen),
            steps=int(t.steps),
            invalid_actions=int(t.invalid_actions),
        )


def check_ray_address(address: str) -> None:
    """Refuse a malformed ``--ray-address`` or a ``HOST:PORT`` nobody listens on, in one line and at
    once (``ray.init`` would retry for minutes). ``auto`` and ``ray://`` addresses pass unchecked."""
    if address in ("auto", "local") or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise EvalConfigError(f"--ray-address {address!r}: expected HOST:PORT, 'auto' or ray://...")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=PROBE_S).close()
    except OSError as e:
        raise EvalConfigError(
            f"--ray-address {address!r}: nothing answers there ({e.strerror or e}); start the head "
            "with `ray start --head` (docs/cluster.md)"
        ) from None


def init_ray(address: str | None, n_workers: int) -> bool:
    """Connect to Ray unless already connected: join the cluster at ``address``, or start a private
    local instance with ``n_workers`` CPUs. True when this call connected (so the caller shuts Ray
    down). Usage statistics stay off unless ``RAY_USAGE_STATS_ENABLED`` says otherwise."""
    import ray

    if address is None and claim_early(n_workers):  # started while the CLI imported the rest
        return True
    if ray.is_initialized():
        return False
    if address is not None:
        check_ray_address(address)
    ray_environment()
    quiet = dict(QUIET)
    main = threading.current_thread() is threading.main_thread()
    sigterm = signal.getsignal(signal.SIGTERM) if main else None
    try:
        if address is None:
            start_local_ray(n_workers, **quiet)
        else:
            ray.init(address=address, **quiet)
    except (ConnectionError, ValueError, RuntimeError) as e:
        if address is None:
            raise
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise EvalConfigError(
            f"--ray-address {address!r}: cannot join a Ray cluster: {first}"
        ) from e
    finally:  # ray.init installs its own SIGTERM handler; the caller's (a resumable stop) stays
        if main and sigterm is not None:
            signal.signal(signal.SIGTERM, sigterm)
    return True


@dataclass
class _Slot:
    """The driver's view of one actor: its handle, the call in flight, its job and its RSS."""

    wid: int
    handle: Any
    spawned_at: float
    ref: Any = None
    job: Job | None = None
    job_started: float = 0.0
    pid: int | None = None
    ready: bool = False
    gone: bool = False
    rss: list[float] = field(default_factory=list)
    """[start, peak, now] MiB, as the local pool's ``stats["rss_mb"]``."""

    def note_rss(self, now_mb: float | None, peak_mb: float | None = None) -> None:
        note_rss(self.rss, now_mb, peak_mb)


def _death_reason(e: BaseException) -> str:
    """The first line of Ray's account of an actor's death."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return lines[0][:300] if lines else type(e).__name__


def run_ray(
    setup: WorkerSetup,
    jobs: list[Job],
    n_workers: int,
    on_record: Callable[[EpisodeRecord], None],
    stats: dict | None = None,
    *,
    address: str | None = None,
) -> int:
    """Run ``jobs`` on ``n_workers`` Ray actors; ``on_record(record)`` for each, in the order they
    finish. Returns the number of episodes whose actor died or was killed at the timeout (each one
    recorded as an error record); ``stats`` as for :func:`~vista_mani.eval.run.pool.run_pool`.
    Raises :class:`WorkerStartError` when an actor cannot start."""
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
        raise ValueError(f"--workers must be >= 1 with --backend ray, got {n_workers!r}")
    out = stats if stats is not None else {}
    out.update(crashes=0, timeouts=0, recycled=0, rss_mb={})
    if not jobs:
        return 0
    import ray
    from ray.exceptions import RayActorError, RayError

    started = init_ray(address, n_workers)
    remote_cls = ray.remote(
        num_cpus=1, max_restarts=0, max_task_retries=0, concurrency_groups={"probe": 1}
    )(EpisodeActor)
    sched = SceneScheduler(jobs)
    slots: list[_Slot] = []
    by_ref: dict[Any, _Slot] = {}
    driver_path = list(sys.path)
    timeout = None if setup.episode_timeout is None else float(setup.episode_timeout)
    start_timeout = None if timeout is None else max(timeout, MIN_START_TIMEOUT_S)
    limit = setup.max_worker_rss_mb

    def spawn() -> None:
        s = _Slot(len(slots), remote_cls.remote(setup, driver_path), time.monotonic())
        slots.append(s)
        s.ref = s.handle.ready.remote()
        by_ref[s.ref] = s

    def retire(s: _Slot) -> None:
        s.gone, s.job = True, None
        sched.release(s.wid)
        if s.ref is not None:
            by_ref.pop(s.ref, None)
            s.ref = None
        if s.rss:
            out["rss_mb"][s.wid] = [round(v, 1) for v in s.rss]
        ray.kill(s.handle, no_restart=True)

    def feed(s: _Slot) -> None:
        s.job = sched.take(s.wid)
        if s.job is None:
            retire(s)
            return
        s.ref = s.handle.run.remote(*s.job)
        by_ref[s.ref] = s
        s.job_started = time.monotonic()

    def lose(s: _Slot, why: str, kind: str, traj: Trajectory | None = None) -> None:
        """``s`` died or was killed mid-episode: record the episode, start a replacement."""
        index, ep = s.job
        retire(s)
        out[kind] += 1
        print(f"[vista-mani] episode {ep['id']}: {why}", file=sys.stderr)
        on_record(crash_record(ep, index, setup, why, traj))
        if len(sched):
            spawn()

    def collect(s: _Slot, ref: Any) -> None:
        by_ref.pop(ref, None)
        s.ref = None
        try:
            result = ray.get(ref)
        except RayError as e:  # RayActorError: the process died; else run() itself raised
            if not s.ready:
                raise WorkerStartError(
                    f"worker {s.wid} died during start-up (env {setup.env_id!r}, agent "
                    f"{setup.agent!r}): {_death_reason(e)}"
                ) from None
            what = "died" if isinstance(e, RayActorError) else "failed"
            why = f"worker process {s.pid} {what} while running this episode: {_death_reason(e)}"
            lose(s, why, "crashes")
            return
        if not s.ready:
            kind, payload, now_mb = result
            if kind == "setup_error":
                raise WorkerStartError(
                    f"worker {s.wid} could not start (env {setup.env_id!r}, agent "
                    f"{setup.agent!r}):\n{payload}"
                )
            s.ready, s.pid = True, payload
            s.note_rss(now_mb)
        else:
            record, now_mb, peak_mb = result
            s.job = None
            s.note_rss(now_mb, peak_mb)
            on_record(record)
            if over_rss_limit(s.wid, s.pid, now_mb, limit, len(sched)):
                out["recycled"] += 1
                retire(s)
                spawn()
                return
        feed(s)

    def time_out(s: _Slot) -> None:
        index = s.job[0]
        try:  # the steps taken so far, from the actor's probe thread
            probe = s.handle.progress.options(concurrency_group="probe")
            traj = ray.get(probe.remote(index), timeout=PROBE_S)
        except Exception:  # a dead or unresponsive actor: the record has no steps
            traj = None
        why = (
            f"episode timed out after {timeout:g} s (--episode-timeout {timeout:g}); worker "
            f"process {s.pid} killed and replaced"
        )
        lose(s, why, "timeouts", traj)

    def check_start(now: float) -> None:
        """No actor ready after the start limit: refuse (one that waits while others work may
        only be waiting for a free CPU of the cluster)."""
        if start_timeout is None or any(s.ready for s in slots):
            return
        waiting = [s for s in slots if not s.gone and now - s.spawned_at > start_timeout]
        if waiting:
            raise WorkerStartError(
                f"no worker started within {start_timeout:g} s (env {setup.env_id!r}, agent "
                f"{setup.agent!r}; the limit is max(--episode-timeout, {MIN_START_TIMEOUT_S:g} s)); "
                "is a CPU free in the Ray cluster?"
            )

    try:
        for _ in range(min(n_workers, len(sched))):
            spawn()
        # until no job waits or runs (an actor still waiting for a free CPU is not waited for)
        while len(sched) or any(s.job is not None for s in slots if not s.gone):
            now = time.monotonic()
            ends = [s.job_started + timeout for s in by_ref.values() if s.job and timeout]
            if start_timeout is not None and not any(s.ready for s in slots):
                ends += [s.spawned_at + start_timeout for s in slots if not s.gone]
            wait_s = min([POLL_S] + [max(0.0, t - now + 0.01) for t in ends])
            done, _ = ray.wait(list(by_ref), num_returns=1, timeout=wait_s)
            for ref in done:
                collect(by_ref[ref], ref)
            now = time.monotonic()
            for s in [s for s in by_ref.values() if s.job is not None and timeout is not None]:
                if now - s.job_started > timeout:
                    time_out(s)
            check_start(now)
    finally:
        for s in slots:
            if not s.gone:
                s.gone = True
                if s.rss:
                    out["rss_mb"][s.wid] = [round(v, 1) for v in s.rss]
                try:
                    ray.kill(s.handle, no_restart=True)
                except Exception:  # the actor is gone already, or Ray is shutting down
                    pass
        out["rss_mb"] = dict(sorted(out["rss_mb"].items()))
        if started:
            ray.shutdown()
    return out["crashes"] + out["timeouts"]
