"""The private local Ray instance starts without the autoscaler monitor (it would cost about 1 s of
every ``--backend ray`` run's shut-down), and still runs work; Ray's own start-up is left as it was
for any other ``ray.init`` of the process."""

from __future__ import annotations

import inspect

import pytest

ray = pytest.importorskip("ray")


def test_local_instance_has_no_autoscaler_monitor_and_runs_tasks():
    from ray._private import parameter, ray_constants
    from ray._private import worker as ray_worker

    from vista_mani.eval.run.ray_local import start_local_ray

    original = parameter.RayParams.__init__
    assert "no_monitor" in inspect.signature(original).parameters  # the pinned Ray has it
    assert not ray.is_initialized()
    start_local_ray(1, include_dashboard=False, log_to_driver=False)
    try:
        kinds = set(ray_worker._global_node.all_processes)
        assert ray_constants.PROCESS_TYPE_MONITOR not in kinds
        assert ray_constants.PROCESS_TYPE_RAYLET in kinds  # a real node, not a stand-in

        @ray.remote(num_cpus=1)
        def square(x: int) -> int:
            return x * x

        assert ray.get([square.remote(i) for i in range(4)]) == [0, 1, 4, 9]
    finally:
        ray.shutdown()
    assert parameter.RayParams.__init__ is original  # patched for that one call only
    assert parameter.RayParams().no_monitor is False
