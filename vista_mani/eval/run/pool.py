"""Worker processes (``multiprocessing`` *spawn* context), each with one :class:`EpisodeRunner`.

Each worker starts with the single-thread variables of :data:`THREAD_ENV` (and
``torch.set_num_threads(1)``) set before sapien or torch is imported, builds the environment and the
policy once, then runs one episode per request; jobs go out scene by scene (:mod:`.schedule`), so a
worker rebuilds its scene only when the scene changes. What can go wrong costs one episode at most:

- a worker that dies mid-episode (``os._exit``, a segfault): its episode gets an ``"error"`` record
  with the exit code and the steps it had taken (mirrored into shared memory as they happen), a fresh
  worker takes over and the run goes on;
- an episode that runs past ``setup.episode_timeout`` seconds (a hung ``reset`` or ``act``): the parent
  kills the worker (SIGTERM, then SIGKILL), records the episode as an ``"error"`` naming the timeout,
  and replaces the worker;
- a worker whose resident memory exceeds ``setup.max_worker_rss_mb`` after an episode is replaced
  before its next one (the records are unaffected).

A worker that cannot start (or is not ready within ``max(episode_timeout, MIN_START_TIMEOUT_S)``)
aborts the run with :class:`WorkerStartError`. SIGTERM to the parent stops every worker and raises
:class:`RunInterrupted` (the records written so far stay: ``--resume`` continues the run). Workers
ignore SIGINT (the parent handles Ctrl-C) and exit by themselves when the parent dies, even when it
was ``kill -9``'d.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from multiprocessing.connection import wait as mp_wait
from typing import Any

import numpy as np

from vista_mani.eval.run.config import WorkerSetup, WorkerStartError
from vista_mani.eval.run.loop import EpisodeRunner, crash_record, short_traceback
from vista_mani.eval.run.records import EpisodeRecord
from vista_mani.eval.run.schedule import Job, SceneScheduler
from vista_mani.eval.run.trajectory import Trajectory

__all__ = ["THREAD_ENV", "Job", "RunInterrupted", "run_in_process", "run_pool", "worker_main"]

THREAD_ENV = {
    "LP_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
"""Set in each worker before sapien, torch or numpy's BLAS start their thread pools."""

POLL_S = 5.0
"""Longest wait for a worker message before the deadlines are checked again."""
PARENT_CHECK_S = 1.0
"""How often a worker checks that its parent is still alive."""
MIN_START_TIMEOUT_S = 600.0
"""A worker must be ready within ``max(episode_timeout, this)`` seconds (loading a policy's models
may take longer than one of its episodes)."""


class RunInterrupted(KeyboardInterrupt):
    """SIGTERM reached the process running the episodes: the workers are stopped, the records
    already handed to ``on_record`` stay (``--resume`` continues the run)."""


# --------------------------------------------------------------------------- worker side


class SharedProgress:
    """The running episode's trajectory in shared memory (one float64 buffer per worker slot).

    The worker writes each new state as it happens (a few array stores per step, no message); the
    parent reads it only after the worker died or was killed, so reads never race with writes. The
    row count is written after the row and the episode index after the reset of the counters, so a
    worker killed mid-write leaves a consistent prefix.
    """

    HEADER = 5  # episode index, rows, steps, invalid actions, target ever seen
    ROW = 7  # x, y, z, yaw, horizon, geodesic distance, horizontal distance

    def __init__(self, buf: Any) -> None:
        self.buf = buf
        self.arr = np.frombuffer(buf, dtype=np.float64)
        self.capacity = (len(self.arr) - self.HEADER) // self.ROW

    @classmethod
    def create(cls, ctx: Any, max_steps: int) -> Any:
        """A zeroed buffer for episodes of at most ``max_steps`` steps (passed to the worker)."""
        buf = ctx.RawArray("d", cls.HEADER + cls.ROW * (int(max_steps) + 2))
        np.frombuffer(buf, dtype=np.float64)[0] = -1.0
        return buf

    def begin(self, index: int) -> None:
        self.arr[1:5] = 0.0
        self.arr[0] = float(index)

    def update(self, traj: Trajectory) -> None:
        a, h, w = self.arr, self.HEADER, self.ROW
        n = min(len(traj.poses), len(traj.geodesic), len(traj.horizontal), self.capacity)
        for i in range(int(a[1]), n):
            a[h + i * w : h + i * w + 5] = traj.poses[i]
            a[h + i * w + 5] = traj.geodesic[i]
            a[h + i * w + 6] = traj.horizontal[i]
        a[2], a[3], a[4] = traj.steps, traj.invalid_actions, float(traj.target_ever_seen)
        a[1] = n

    def read(self, index: int) -> Trajectory | None:
        """What episode ``index`` had observed, or ``None`` when the buffer holds another episode."""
        a, h, w = self.arr, self.HEADER, self.ROW
        if int(a[0]) != index:
            return None
        n = int(a[1])
        rows = a[h : h + n * w].reshape(n, w)
        return Trajectory(
            poses=[[float(v) for v in r[:5]] for r in rows],
            geodesic=[float(v) for v in rows[:, 5]],
            horizontal=[float(v) for v in rows[:, 6]],
            target_ever_seen=bool(a[4]),
            steps=int(a[2]),
            invalid_actions=int(a[3]),
        )


def rss_mb() -> float | None:
    """This process's resident memory now, MiB (Linux ``/proc``, else psutil; None without)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        pass
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except Exception:
        return None


def peak_rss_mb() -> float | None:
    """This process's peak resident memory so far, MiB (``getrusage``; None where unavailable)."""
    try:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    except (ImportError, OSError):
        return None
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10


def _exit_with_parent() -> None:
    """Make this worker exit when its parent dies, even by SIGKILL: the kernel's parent-death signal
    (Linux), and a thread that watches ``os.getppid()`` (everywhere; covers the start-up race)."""
    ppid = os.getppid()
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG

    def watch() -> None:
        while True:
            if os.getppid() != ppid:
                os._exit(1)
            time.sleep(PARENT_CHECK_S)

    threading.Thread(target=watch, name="vista-mani-parent-watch", daemon=True).start()


def worker_main(conn: Any, setup: WorkerSetup, progress_buf: Any = None) -> None:
    """Entry point of a spawned worker: build env + policy once, then serve episode requests.

    Messages to the parent: ``("ready", pid, rss_mb)`` or ``("setup_error", traceback)`` once, then
    ``("record", record, rss_mb, peak_rss_mb)`` per episode."""
    os.environ.update(THREAD_ENV)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent()
    try:
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:
            pass
        progress = None if progress_buf is None else SharedProgress(progress_buf)
        runner = EpisodeRunner(setup, in_worker=True, progress=progress)
    except BaseException as e:
        conn.send(("setup_error", short_traceback(e)))
        conn.close()
        return
    conn.send(("ready", os.getpid(), rss_mb()))
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                break
            if msg is None:
                break
            index, ep = msg
            record = runner.run_episode_safe(ep, index)
            try:
                conn.send(("record", record, rss_mb(), peak_rss_mb()))
            except (BrokenPipeError, EOFError, OSError):  # the parent is gone
                break
    finally:
        runner.close()
        with contextlib.suppress(Exception):
            conn.close()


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
    """The parent's handle on one worker: its process, pipe, progress buffer, job and RSS."""

    def __init__(self, ctx: Any, setup: WorkerSetup, wid: int) -> None:
        self.wid = wid
        self.conn, child = ctx.Pipe(duplex=True)
        self.progress_buf = SharedProgress.create(ctx, setup.max_steps)
        self.proc = ctx.Process(
            target=worker_main,
            args=(child, setup, self.progress_buf),
            name=f"vista-mani-worker-{wid}",
            daemon=True,
        )
        with _thread_env():
            self.proc.start()
        child.close()
        self.spawned_at = time.monotonic()
        self.ready = False
        self.job: Job | None = None
        self.job_started = 0.0
        self.gone = False
        self.ready_rss: float | None = None
        self.rss: list[float] = []
        """[start, peak, end] MiB: after its first episode (env, policy and first scene built),
        the most, after its last episode."""

    def send(self, job: Job) -> None:
        self.job = job
        self.job_started = time.monotonic()
        self.conn.send(job)

    def note_rss(self, now_mb: float | None, peak_mb: float | None = None) -> None:
        note_rss(self.rss, now_mb, peak_mb)

    def progress(self, index: int) -> Trajectory | None:
        try:
            return SharedProgress(self.progress_buf).read(index)
        except Exception:  # a torn buffer must not cost the record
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
    raises :class:`RunInterrupted` between episodes or inside one."""
    runner = EpisodeRunner(setup)
    sched = SceneScheduler(jobs)
    state = {"waiting": True}
    try:
        with _sigterm_raises(state):
            while (job := sched.take(0)) is not None:
                index, ep = job
                record = runner.run_episode_safe(ep, index)
                state["waiting"] = False
                on_record(record)
                state["waiting"] = True
                if state.get("term"):
                    raise RunInterrupted("SIGTERM")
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

    def spawn() -> None:
        workers.append(_Worker(ctx, setup, len(workers)))

    def retire(w: _Worker, how: Callable[[], None]) -> None:
        how()
        sched.release(w.wid)
        rss = w.rss or ([w.ready_rss] * 3 if w.ready_rss is not None else [])
        if rss:
            out["rss_mb"][w.wid] = [round(v, 1) for v in rss]

    def feed(w: _Worker) -> None:
        job = sched.take(w.wid)
        if job is None:
            retire(w, w.stop)
        else:
            w.send(job)

    def lose(w: _Worker, why: str, kind: str) -> None:
        """``w`` died or was killed mid-episode: record the episode, start a replacement."""
        index, ep = w.job
        w.job = None
        print(f"[vista-mani] episode {ep['id']}: {why}", file=sys.stderr)
        on_record(crash_record(ep, index, setup, why, w.progress(index)))
        out[kind] += 1
        if len(sched):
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
            w.job = None
            w.note_rss(now_mb, peak_mb)
            if over_rss_limit(w.wid, w.proc.pid, now_mb, limit, len(sched)):
                out["recycled"] += 1
                retire(w, w.stop)
                spawn()
            else:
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
        if w.job is not None:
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
        if w.job is not None and now - w.job_started > timeout:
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
        ends = [w.job_started + timeout for w in live if w.job is not None]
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
