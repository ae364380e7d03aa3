"""Start the private local Ray instance of ``--backend ray`` (no ``--ray-address``) lean.

``ray.init(address="local")`` also starts the autoscaler monitor, which a fixed one-machine instance
never uses: it costs a Python process at start-up and about 1 s at shut-down (it takes that long to
leave after SIGTERM, and ``ray.shutdown`` waits for it), which is a tenth of a short evaluation's
wall time (benchmarks/bench_ray.py). Ray's own head node has a ``no_monitor`` parameter for this
(``ray start --head`` sets it for KubeRay) that ``ray.init`` does not expose; it is set here, for the
duration of this one call only. On a Ray whose ``RayParams`` lacks it, the instance starts as usual.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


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

    with _head_without_monitor():
        ray.init(address="local", num_cpus=int(num_cpus), **init_kwargs)
