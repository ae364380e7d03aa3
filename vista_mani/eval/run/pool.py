"""Worker processes (``multiprocessing`` *spawn* context; the worker side is :mod:`.worker`), each
with one :class:`EpisodeRunner`, or with ``--batch-size N`` a
:class:`~vista_mani.eval.run.batch.BatchDriver` of N slots in lockstep.

Each worker starts with the single-thread variables of :data:`THREAD_ENV` (and
``torch.set_num_threads(1)``) set before sapien or torch is imported, builds the environment and the
policy once, then runs the episodes the parent sends (one at a time, or up to N in flight); jobs go
out scene by scene (:mod:`.schedule`), so a worker rebuilds its scene only when the scene changes.
What can go wrong costs one episode at most:

- a worker that dies mid-episode (``os._exit``, a segfault): its episode gets an ``"error"`` record
  with the exit code and the steps it had taken (mirrored into shared memory as they happen), a fresh
  worker takes over and the run goes on;
- an episode that runs past ``setup.episode_timeout`` seconds (a hung ``reset`` or ``act``; with N
  slots, N times that, since the slots share the worker): the parent kills the worker (SIGTERM, then
  SIGKILL), records the episode as an ``"error"`` naming the timeout, and replaces the worker;
- when a batched worker dies or is killed with several episodes in flight, the parent cannot tell
  which one did it: each of them runs again alone (on an empty worker, with the plain timeout), so
  the culprit gets the record it would have had unbatched and the others their normal records
  (``stats["rerun"]`` counts them);
- a worker whose resident memory exceeds ``setup.max_worker_rss_mb`` after an episode gets no new
  episode and is replaced once those in flight are done (the records are unaffected).

A worker that cannot start (or is not ready within ``max(episode_timeout, MIN_START_TIMEOUT_S)``)
aborts the run with :class:`WorkerStartError`. SIGTERM to the parent stops every worker and raises
:class:`RunInterrupted` (the records written so far stay: ``--resume`` continues the run). Workers
ignore SIGINT (the parent handles Ctrl-C) and exit by themselves when the parent dies, even when it
was ``kill -9``'d.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from multiprocessing.connection import wait as mp_wait
from typing import Any

from vista_mani.eval.run.batch import BatchDriver
from vista_mani.eval.run.config import WorkerSetup, WorkerStartError
from vista_mani.eval.run.loop import EpisodeRunner, crash_record
from vista_mani.eval.run.records import EpisodeRecord
from vista_mani.eval.run.schedule import Job, SceneScheduler
from vista_mani.eval.run.trajectory import Trajectory
from vista_mani.eval.run.worker import (
    THREAD_ENV,
    SharedProgress,
    peak_rss_mb,
    rss_mb,
    worker_main,
)

__all__ = [
    "THREAD_ENV",
    "Job",
    "RunInterrupted",
    "peak_rss_mb",
    "rss_mb",
    "run_in_process",
    "run_pool",
    "worker_main",
]

POLL_S = 5.0
"""Longest wait for a worker message before the deadlines are checked again."""
MIN_START_TIMEOUT_S = 600.0
"""A worker must be ready within ``max(episode_timeout, this)`` seconds (loading a policy's models
may take longer than one of its episodes)."""


class RunInterrupted(KeyboardInterrupt):
    """SIGTERM reached the process running the episodes: the workers are stopped, the records
    already handed to ``on_record`` stay (``--resume`` continues the run)."""


# --------------------------------------------------------------------------- parent side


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


def over_rss_limit(
    wid: int, pid: int | None, now_mb: float | None, limit: float | None, jobs_left: int
) -> bool:
    """Whether a worker that just finished an episode must be replaced before its next one
    (``--max-worker-rss``); says so on stderr. Both backends recycle by this rule."""
    if limit is None or now_mb is None or now_mb <= limit or not jobs_left:
        return False
    print(
        f"[vista-mani] worker {wid} (pid {pid}) uses {now_mb:.0f} MiB > "
        f"--max-worker-rss {limit:g} MiB: replaced before its next episode",
        file=sys.stderr,
    )
    return True


def note_rss(track: list[float], now_mb: float | None, peak_mb: float | None = None) -> None:
    """Update a worker's ``[start, peak, end]`` RSS in MiB (``stats["rss_mb"]``) in place; both
    backends report the same three numbers."""
    if now_mb is None:
        return
    if not track:
        track[:] = [now_mb, now_mb, now_mb]
    track[1] = max(track[1], now_mb, peak_mb or 0.0)
    track[2] = now_mb


class _Worker:
    """The parent's handle on one worker: its process, pipe, progress buffers (one per slot), the
    jobs in flight and RSS."""

    def __init__(self, ctx: Any, setup: WorkerSetup, wid: int) -> None:
        self.wid = wid
        self.conn, child = ctx.Pipe(duplex=True)
        self.capacity = max(1, int(setup.batch_size))
        bufs = [SharedProgress.create(ctx, setup.max_steps) for _ in range(self.capacity)]
        self.progress_bufs = bufs
        self.proc = ctx.Process(
            target=worker_main,
            args=(child, setup, bufs if self.capacity > 1 else bufs[0]),
            name=f"vista-mani-worker-{wid}",
            daemon=True,
        )
        with _thread_env():
            self.proc.start()
        child.close()
        self.spawned_at = time.monotonic()
        self.ready = False
        self.jobs: dict[int, Job] = {}
        """In flight, by episode index."""
        self.deadlines: dict[int, float] = {}
        """When each job in flight times out (monotonic clock; inf without a limit)."""
        self.solo = False
        """It runs a job alone (one that was in flight when a batched worker died)."""
        self.draining = False
        """Over ``--max-worker-rss``: no new jobs; replaced once its jobs are done."""
        self.gone = False
        self.ready_rss: float | None = None
        self.rss: list[float] = []
        """[start, peak, end] MiB: after its first episode (env, policy and first scene built),
        the most, after its last episode."""

    def send(self, job: Job, timeout: float | None) -> None:
        """Send ``job``; with slots, an episode may take ``capacity`` times the timeout (it shares
        the worker with the others), alone the timeout itself."""
        scale = 1 if self.solo else self.capacity
        self.jobs[job[0]] = job
        self.deadlines[job[0]] = time.monotonic() + (
            math.inf if timeout is None else timeout * scale
        )
        self.conn.send(job)

    def done(self, index: int) -> None:
        self.jobs.pop(index, None)
        self.deadlines.pop(index, None)
        self.solo = self.solo and bool(self.jobs)

    def note_rss(self, now_mb: float | None, peak_mb: float | None = None) -> None:
        note_rss(self.rss, now_mb, peak_mb)

    def progress(self, index: int) -> Trajectory | None:
        for buf in self.progress_bufs:
            try:
                traj = SharedProgress(buf).read(index)
            except Exception:  # a torn buffer must not cost the record
                continue
            if traj is not None:
                return traj
        return None

    def _close(self) -> None:
        self.gone = True
        with contextlib.suppress(Exception):
            self.conn.close()

    def stop(self, timeout: float = 10.0) -> None:
        """Ask an idle worker to exit (it closes its env), then make sure it did."""
        if self.gone:
            return
        with contextlib.suppress(Exception):
            if self.proc.is_alive():
                self.conn.send(None)
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.kill()
        self._close()

    def kill(self) -> None:
        """End the worker now: SIGTERM, then SIGKILL if it is still there after 2 s."""
        with contextlib.suppress(Exception):
            self.proc.terminate()
            self.proc.join(2.0)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(5.0)
        self._close()


@contextlib.contextmanager
def _sigterm_raises(state: dict) -> Iterator[None]:
    """While the block runs, SIGTERM raises :class:`RunInterrupted`: at once while the parent waits
    for its workers (``state["waiting"]``), else at the next check of ``state["term"]`` (so that a
    record is never half handed to ``on_record``). The previous handler is restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum: int, frame: Any) -> None:
        state["term"] = True
        if state.get("waiting"):
            raise RunInterrupted("SIGTERM: the workers were stopped")

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_in_process(
    setup: WorkerSetup, jobs: list[Job], on_record: Callable[[EpisodeRecord], None]
) -> None:
    """Run ``jobs`` in this process (``workers=0``: debugging, tests), scene by scene. SIGTERM
    raises :class:`RunInterrupted` between episodes or inside one. ``setup.batch_size > 1`` runs
    that many slots in lockstep (:class:`~vista_mani.eval.run.batch.BatchDriver`)."""
    batched = setup.batch_size > 1
    runner: Any = BatchDriver(setup, setup.batch_size) if batched else EpisodeRunner(setup)
    sched = SceneScheduler(jobs)
    state = {"waiting": True}

    def hand(record: EpisodeRecord) -> None:
        state["waiting"] = False
        on_record(record)
        state["waiting"] = True
        if state.get("term"):
            raise RunInterrupted("SIGTERM")

    try:
        with _sigterm_raises(state):
            if not batched:
                while (job := sched.take(0)) is not None:
                    hand(runner.run_episode_safe(job[1], job[0]))
                return
            while True:
                while runner.free_slot() is not None and (job := sched.take(0)) is not None:
                    runner.start(job)
                if runner.idle():
                    break
                for record in runner.round():
                    hand(record)
    finally:
        runner.close()


def run_pool(
    setup: WorkerSetup,
    jobs: list[Job],
    n_workers: int,
    on_record: Callable[[EpisodeRecord], None],
    stats: dict | None = None,
) -> int:
    """Run ``jobs`` on ``n_workers`` spawned workers; ``on_record(record)`` for each, in the order
    they finish. Returns the number of episodes whose worker died or was killed at the timeout (each
    one recorded as an error record). ``stats``, when given, is filled with ``crashes``,
    ``timeouts``, ``recycled`` (workers replaced for memory) and ``rss_mb``: {worker id: [start,
    peak, end] MiB}, start being after the worker's first episode (when it has built a scene)."""
    if not isinstance(n_workers, int) or n_workers < 1:
        raise ValueError(f"--workers must be >= 1 for the process pool, got {n_workers!r}")
    ctx = mp.get_context("spawn")
    sched = SceneScheduler(jobs)
    workers: list[_Worker] = []
    timeout = None if setup.episode_timeout is None else float(setup.episode_timeout)
    start_timeout = None if timeout is None else max(timeout, MIN_START_TIMEOUT_S)
    limit = setup.max_worker_rss_mb
    out = stats if stats is not None else {}
    out.update(crashes=0, timeouts=0, recycled=0, rss_mb={})
    state: dict = {}
    warned_start_rss = False
    suspects: deque[Job] = deque()
    """Jobs that were in flight on a batched worker that died or was killed: each runs again alone,
    so that the episode that caused it gets the record it would have had unbatched."""
    out["rerun"] = 0

    def spawn() -> None:
        workers.append(_Worker(ctx, setup, len(workers)))

    def work_left() -> int:
        return len(sched) + len(suspects)

    def retire(w: _Worker, how: Callable[[], None]) -> None:
        how()
        sched.release(w.wid)
        rss = w.rss or ([w.ready_rss] * 3 if w.ready_rss is not None else [])
        if rss:
            out["rss_mb"][w.wid] = [round(v, 1) for v in rss]

    def feed(w: _Worker) -> None:
        """Fill ``w``'s free slots (a suspect only into an empty worker, alone); stop it when
        nothing is left for it, replace it when it drained for memory."""
        while not (w.draining or w.solo) and len(w.jobs) < w.capacity:
            if suspects:
                if not w.jobs:
                    w.solo = True
                    w.send(suspects.popleft(), timeout)
                break
            job = sched.take(w.wid)
            if job is None:
                break
            w.send(job, timeout)
        if not w.jobs:
            retire(w, w.stop)
            if w.draining and work_left():
                spawn()

    def lose(w: _Worker, why: str, kind: str) -> None:
        """``w`` died or was killed mid-episode: record the episode (several in flight: run each
        again alone), start a replacement."""
        jobs = sorted(w.jobs.values(), key=lambda j: j[0])
        w.jobs.clear()
        w.deadlines.clear()
        if len(jobs) == 1:
            ((index, ep),) = jobs
            print(f"[vista-mani] episode {ep['id']}: {why}", file=sys.stderr)
            on_record(crash_record(ep, index, setup, why, w.progress(index)))
            out[kind] += 1
        else:
            ids = [str(ep["id"]) for _, ep in jobs]
            print(f"[vista-mani] episodes {ids}: {why}; each runs again alone", file=sys.stderr)
            suspects.extend(jobs)
            out["rerun"] += len(jobs)
        if work_left():
            spawn()

    def handle(w: _Worker, msg: tuple) -> None:
        nonlocal warned_start_rss
        kind = msg[0]
        if kind == "setup_error":
            raise WorkerStartError(
                f"worker {w.wid} could not start (env {setup.env_id!r}, agent "
                f"{setup.agent!r}):\n{msg[1]}"
            )
        if kind == "ready":
            w.ready = True
            w.ready_rss = msg[2]
            if limit is not None and msg[2] is not None and msg[2] > limit and not warned_start_rss:
                warned_start_rss = True
                print(
                    f"[vista-mani] a fresh worker already uses {msg[2]:.0f} MiB > --max-worker-rss "
                    f"{limit:g} MiB: every worker will be replaced after each episode",
                    file=sys.stderr,
                )
            feed(w)
        elif kind == "record":
            _, record, now_mb, peak_mb = msg
            w.done(record.episode_index)
            w.note_rss(now_mb, peak_mb)
            if not w.draining and over_rss_limit(w.wid, w.proc.pid, now_mb, limit, work_left()):
                out["recycled"] += 1
                w.draining = True
            feed(w)  # before on_record: the worker goes on while the record is fsynced
            state["waiting"] = False
            on_record(record)
            state["waiting"] = True

    def check_exit(w: _Worker) -> None:
        if w.gone or w.proc.is_alive():
            return
        w.proc.join()
        code = w.proc.exitcode
        retire(w, w._close)
        if not w.ready:
            raise WorkerStartError(
                f"worker {w.wid} died during start-up with exit code {code} "
                f"(env {setup.env_id!r}, agent {setup.agent!r})"
            )
        if w.jobs:
            lose(
                w,
                f"worker process {w.proc.pid} died with exit code {code} while running this episode",
                "crashes",
            )

    def check_deadline(w: _Worker, now: float) -> None:
        if w.gone or timeout is None:
            return
        if not w.ready and now - w.spawned_at > start_timeout:
            raise WorkerStartError(
                f"worker {w.wid} did not start within {start_timeout:g} s (env {setup.env_id!r}, "
                f"agent {setup.agent!r}; the limit is max(--episode-timeout, "
                f"{MIN_START_TIMEOUT_S:g} s))"
            )
        if w.jobs and now > min(w.deadlines.values()):
            pid = w.proc.pid
            retire(w, w.kill)
            lose(
                w,
                f"episode timed out after {timeout:g} s (--episode-timeout {timeout:g}); worker "
                f"process {pid} killed and replaced",
                "timeouts",
            )

    def next_wait(live: list[_Worker]) -> float:
        if timeout is None:
            return POLL_S
        now = time.monotonic()
        ends = [min(w.deadlines.values()) for w in live if w.jobs]
        ends += [w.spawned_at + start_timeout for w in live if not w.ready]
        return min([POLL_S] + [max(0.0, t - now + 0.01) for t in ends])

    ok = False
    try:
        with _sigterm_raises(state):
            for _ in range(min(n_workers, len(sched))):
                spawn()
            while any(not w.gone for w in workers):
                live = [w for w in workers if not w.gone]
                state["waiting"] = True
                if state.get("term"):
                    raise RunInterrupted("SIGTERM: the workers were stopped")
                mp_wait([w.conn for w in live] + [w.proc.sentinel for w in live], next_wait(live))
                for w in live:
                    msgs = []
                    try:
                        while not w.gone and w.conn.poll():
                            msgs.append(w.conn.recv())
                    except (EOFError, OSError):
                        pass
                    for msg in msgs:
                        handle(w, msg)
                    check_exit(w)
                now = time.monotonic()
                for w in live:
                    check_deadline(w, now)
            ok = True
    finally:
        state["waiting"] = False
        for w in workers:
            if not w.gone:
                retire(w, w.stop if ok else w.kill)
        out["rss_mb"] = dict(sorted(out["rss_mb"].items()))
    return out["crashes"] + out["timeouts"]
