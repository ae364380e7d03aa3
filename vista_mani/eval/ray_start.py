"""Start the private local Ray instance of ``--backend ray`` (no ``--ray-address``): lean, and early.

Lean: ``ray.init(address="local")`` also starts the autoscaler monitor, which a fixed one-machine
instance never uses; it costs a Python process at start-up and about 1 s at shut-down (it takes that
long to leave after SIGTERM, and ``ray.shutdown`` waits for it), a tenth of a short evaluation's wall
time (benchmarks/bench_ray.py). Ray's head node has a ``no_monitor`` parameter for this (``ray start
--head`` sets it for KubeRay) that ``ray.init`` does not expose; it is set for the duration of this
one call only. On a Ray whose ``RayParams`` lacks it, the instance starts as usual.

Early: Ray's daemons take about 2 s to come up, and the CLI's process spends about as long importing
torch, SAPIEN and the policy before it needs them. :func:`start_early` (called by ``vista-mani eval``
before those imports) starts the instance in a thread; the backend then :func:`claim_early` s it
instead of starting its own. This module imports nothing heavy, so the CLI can use it first.
"""

from __future__ import annotations

import inspect
import logging
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

QUIET: dict[str, Any] = dict(
    include_dashboard=False, logging_level=logging.WARNING, log_to_driver=True
)
"""``ray.init`` options of every connection the backend makes."""


def ray_environment() -> None:
    """Environment Ray reads when it starts: usage statistics off unless the user says otherwise,
    and workers at the driver's priority: Ray starts them at nice 15 (to favour its own daemons),
    so beside any other busy process they get a few percent of a core (16 oracle episodes took 5.5x
    the local backend's time with three busy loops on a 2-core machine)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_worker_niceness", "0")


@contextmanager
def _head_without_monitor() -> Iterator[bool]:
    """While active, head nodes started by this process skip the autoscaler monitor. Yields
    whether Ray supports it."""
    from ray._private import parameter

    original = parameter.RayParams.__init__
    if "no_monitor" not in inspect.signature(original).parameters:
        yield False
        return

    def init(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("no_monitor", True)
        original(self, *args, **kwargs)

    parameter.RayParams.__init__ = init  # type: ignore[method-assign]
    try:
        yield True
    finally:
        parameter.RayParams.__init__ = original  # type: ignore[method-assign]


def start_local_ray(num_cpus: int, **init_kwargs: Any) -> None:
    """``ray.init(address="local", num_cpus=num_cpus, **init_kwargs)`` without the autoscaler
    monitor."""
    import ray

    ray_environment()
    with _head_without_monitor():
        ray.init(address="local", num_cpus=int(num_cpus), **init_kwargs)


class _NoSigtermWarning(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("SIGTERM handler is not set")


_NO_SIGTERM_WARNING = _NoSigtermWarning()
"""One instance, so that repeated early starts add the filter once."""


class _EarlyStart:
    """A local instance being started in a thread; :meth:`join` re-raises its error."""

    def __init__(self, num_cpus: int) -> None:
        self.num_cpus = int(num_cpus)
        self.error: BaseException | None = None
        self.ready = threading.Event()
        # a daemon that stays alive: Ray's daemons die with the THREAD that started them (Linux's
        # parent-death signal follows the thread), so it must outlive the instance
        self.thread = threading.Thread(target=self._run, name="vista-mani-ray-start", daemon=True)

    def _run(self) -> None:
        # ray.init outside the main thread skips its SIGTERM handler (the runner keeps its own,
        # a resumable stop) and warns about it; that warning says nothing to a user
        logging.getLogger("ray._private.worker").addFilter(_NO_SIGTERM_WARNING)
        try:
            start_local_ray(self.num_cpus, **QUIET)
        except BaseException as e:  # handed to whoever joins
            self.error = e
        self.ready.set()
        if self.error is None:
            threading.Event().wait()  # until the process ends

    def join(self) -> None:
        self.ready.wait()
        if self.error is not None:
            raise self.error


_early: _EarlyStart | None = None
_lock = threading.Lock()


def start_early(num_cpus: int) -> None:
    """Start the private local instance with ``num_cpus`` CPUs in a thread (once per process)."""
    global _early
    with _lock:
        if _early is None:
            _early = _EarlyStart(num_cpus)
            _early.thread.start()


def claim_early(num_cpus: int) -> bool:
    """True when an early start with ``num_cpus`` CPUs was made: waits for it (raising its error)
    and hands its ownership (the shut-down) to the caller. False when there is none to claim; one
    with another CPU count is shut down, so the caller starts its own."""
    global _early
    with _lock:
        early, _early = _early, None
    if early is None:
        return False
    early.join()
    if early.num_cpus == int(num_cpus):
        return True
    import ray

    ray.shutdown()
    return False


def discard_early() -> None:
    """Shut down an early start nobody claimed (the run stopped before it reached its backend)."""
    global _early
    with _lock:
        early, _early = _early, None
    if early is None:
        return
    early.ready.wait()
    if early.error is None:
        import ray

        ray.shutdown()
