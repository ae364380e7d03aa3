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

    from vista_mani.eval.ray_start import start_local_ray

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


def test_early_start_is_claimed_once_and_shut_down_by_its_owner():
    from vista_mani.eval import ray_start
    from vista_mani.eval.run.ray_pool import init_ray

    assert not ray.is_initialized()
    ray_start.start_early(1)
    assert init_ray(None, 1) is True  # claimed: this caller owns the shut-down
    try:
        assert ray.is_initialized()
        assert ray.cluster_resources().get("CPU") == 1.0
        assert ray_start.claim_early(1) is False  # once only
        assert init_ray(None, 1) is False  # already connected: not ours to shut down
    finally:
        ray.shutdown()
    ray_start.start_early(1)
    ray_start.discard_early()  # nobody claimed it (e.g. bad input): shut down
    assert not ray.is_initialized()


def test_cli_ray_run_refused_after_early_start_leaves_no_ray(tmp_path, capsys):
    """A run refused after the early start (here: --batch-size with Ray) shuts the instance down."""
    from vista_mani.cli import main

    code = main(
        ["eval", "--agent", "random", "--backend", "ray", "--workers", "1", "--batch-size", "2"]
        + ["--episodes", "1", "--out", str(tmp_path / "r")]
    )
    assert code == 2 and "--batch-size" in capsys.readouterr().err
    assert not ray.is_initialized()
