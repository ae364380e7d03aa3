"""The worker side of the local process pool (:mod:`.pool`): a spawned worker builds its env and
policy once (one :class:`~vista_mani.eval.run.loop.EpisodeRunner`, or a
:class:`~vista_mani.eval.run.batch.BatchDriver` of ``--batch-size`` slots), then serves the parent's
episode requests, mirroring each running episode's trajectory into shared memory
(:class:`SharedProgress`) so that the parent keeps the steps of an episode whose worker dies."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from vista_mani.eval.run.batch import BatchDriver
from vista_mani.eval.run.config import WorkerSetup
from vista_mani.eval.run.loop import EpisodeRunner, short_traceback
from vista_mani.eval.run.trajectory import Trajectory

THREAD_ENV = {
    "LP_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
"""Set in each worker before sapien, torch or numpy's BLAS start their thread pools."""

PARENT_CHECK_S = 1.0
"""How often a worker checks that its parent is still alive."""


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

    ``progress_buf``: one buffer, or one per slot with ``setup.batch_size > 1`` (:mod:`.batch`).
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
        bufs = progress_buf if isinstance(progress_buf, list) else [progress_buf]
        progress = [None if b is None else SharedProgress(b) for b in bufs]
        if setup.batch_size > 1:
            runner: Any = BatchDriver(setup, setup.batch_size, in_worker=True, progresses=progress)
        else:
            runner = EpisodeRunner(setup, in_worker=True, progress=progress[0])
    except BaseException as e:
        conn.send(("setup_error", short_traceback(e)))
        conn.close()
        return
    conn.send(("ready", os.getpid(), rss_mb()))
    try:
        if setup.batch_size > 1:
            _serve_batched(conn, runner)
            return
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


def _serve_batched(conn: Any, driver: BatchDriver) -> None:
    """The worker's loop with slots: start what the parent sent while a slot is free, run a round,
    send its records; wait for the parent only while nothing runs and nothing waits."""
    pending: deque = deque()
    while True:
        try:
            while conn.poll() or (driver.idle() and not pending):
                msg = conn.recv()
                if msg is None:
                    return
                pending.append(msg)
        except (EOFError, OSError):
            return
        while pending and driver.free_slot() is not None:
            driver.start(tuple(pending.popleft()))
        for record in driver.round():
            try:
                conn.send(("record", record, rss_mb(), peak_rss_mb()))
            except (BrokenPipeError, EOFError, OSError):  # the parent is gone
                return
