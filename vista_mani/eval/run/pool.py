"""Worker processes (``multiprocessing`` *spawn* context), each with one :class:`EpisodeRunner`.

Each worker starts with the single-thread variables of :data:`THREAD_ENV` (and
``torch.set_num_threads(1)``) set before sapien or torch is imported, builds the environment and the
policy once, then runs one episode per request. A worker that dies mid-episode is reported: its
episode gets an ``"error"`` record with the exit code, a fresh worker takes over and the run goes on.
A worker that cannot even start aborts the run with :class:`WorkerStartError` and its traceback.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
from collections import deque
from collections.abc import Callable, Iterator
from multiprocessing.connection import wait as mp_wait
from typing import Any

from vista_mani.eval.run.config import WorkerSetup, WorkerStartError
from vista_mani.eval.run.loop import EpisodeRunner, crash_record, short_traceback
from vista_mani.eval.run.records import EpisodeRecord

THREAD_ENV = {
    "LP_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
"""Set in each worker before sapien, torch or numpy's BLAS start their thread pools."""

Job = tuple[int, dict]
"""(episode index in the selection, episode)."""


def worker_main(conn: Any, setup: WorkerSetup) -> None:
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
        conn.send(("setup_error", short_traceback(e)))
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
        self.proc = ctx.Process(
            target=worker_main, args=(child, setup), name=f"vista-mani-worker-{wid}", daemon=True
        )
        with _thread_env():
            self.proc.start()
        child.close()
        self.ready = False
        self.job: Job | None = None
        self.gone = False

    def send(self, job: Job | None) -> None:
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


def run_in_process(
    setup: WorkerSetup, jobs: list[Job], on_record: Callable[[EpisodeRecord], None]
) -> None:
    """Run ``jobs`` in this process (``workers=0``: debugging, tests)."""
    runner = EpisodeRunner(setup)
    try:
        for index, ep in jobs:
            on_record(runner.run_episode_safe(ep, index))
    finally:
        runner.close()


def run_pool(
    setup: WorkerSetup,
    jobs: list[Job],
    n_workers: int,
    on_record: Callable[[EpisodeRecord], None],
) -> int:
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
