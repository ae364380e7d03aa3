"""The Ray backend (``run_ray``) on a 2-CPU local Ray instance with the fake corridor env
(``fake_nav``): its records equal the local pool's, a hung ``act()`` is cut at the episode timeout, a
dying actor costs only its episode, an actor that cannot start stops the run, an actor over the
memory limit is replaced. One Ray instance serves the whole module (start-up takes seconds)."""

from __future__ import annotations

import dataclasses
import time

import pytest

from vista_mani.agents import BasePolicy
from vista_mani.eval.run import EvalConfigError, WorkerStartError, evaluate, prepare
from vista_mani.eval.run.pool import run_in_process, run_pool
from vista_mani.eval.run.ray_pool import check_ray_address, init_ray, run_ray


class SleepyPolicy(BasePolicy):
    """Turns twice and stops; on episode ``sleep_on`` it hangs in its third ``act()``."""

    def __init__(self, sleep_on: str = "ep1"):
        self.sleep_on = sleep_on

    def reset(self, task):
        super().reset(task)
        self.eid, self.t = task.episode_id, 0

    def act(self, observation):
        self.t += 1
        if self.eid == self.sleep_on and self.t == 3:
            time.sleep(3600)
        return "RotateLeft" if self.t <= 2 else "Stop"


@pytest.fixture(scope="module")
def ray_cluster():
    """A private local Ray instance with 2 CPUs for the module; shut down after it."""
    import ray

    started = init_ray(None, 2)
    yield ray
    if started:
        ray.shutdown()


def _plan(tmp_path, fake_nav, eps, **kw):
    plan = prepare(fake_nav.config(tmp_path, **kw), episode_set=eps)
    return plan.setup, list(enumerate(plan.selected))


def _collect(fn, *args, **kw) -> tuple[list[dict], int]:
    """(records as JSON dicts in episode order, fn's return value)."""
    out: list = []
    ret = fn(*args, out.append, **kw)
    return sorted((r.to_json() for r in out), key=lambda r: r["episode_index"]), ret


def test_ray_records_equal_local_pool(tmp_path, fake_nav, ray_cluster):
    eps = fake_nav.episodes(n=6)
    setup, jobs = _plan(tmp_path / "run", fake_nav, eps, agent="forward")
    local, local_crashes = _collect(run_pool, setup, jobs, 2)
    remote, ray_crashes = _collect(run_ray, setup, jobs, 2)
    assert len(remote) == 6 and local_crashes == ray_crashes == 0
    assert fake_nav.strip_times(remote) == fake_nav.strip_times(local)
    assert ray_cluster.is_initialized()  # joined the module's instance, did not shut it down


@pytest.mark.slow
def test_evaluate_backend_ray_streams_and_resumes_like_local(tmp_path, fake_nav, ray_cluster):
    eps = fake_nav.episodes(n=5)
    local = evaluate(fake_nav.config(tmp_path / "local", agent="random", workers=2), eps)
    config = fake_nav.config(tmp_path / "ray", agent="random", workers=2, backend="ray")
    full = evaluate(config, episode_set=eps)
    assert fake_nav.strip_times(full.records) == fake_nav.strip_times(local.records)
    lines = fake_nav.read_lines(tmp_path / "ray" / "episodes.jsonl")
    assert sorted(r["episode_id"] for r in lines) == [f"ep{i}" for i in range(5)]
    fake_nav.truncate_after(tmp_path / "ray" / "episodes.jsonl", 2)
    res = evaluate(dataclasses.replace(config, resume=True), episode_set=eps)
    assert res.skipped == 2 and res.ran == 3
    assert fake_nav.strip_times(res.records) == fake_nav.strip_times(local.records)


def test_ray_hung_act_is_cut_at_the_timeout(tmp_path, fake_nav, ray_cluster):
    eps = fake_nav.episodes(n=4)
    setup, jobs = _plan(tmp_path / "run", fake_nav, eps, agent=f"{__name__}:SleepyPolicy")
    setup = dataclasses.replace(setup, episode_timeout=3.0)
    t0 = time.monotonic()
    stats: dict = {}
    records, crashes = _collect(run_ray, setup, jobs, 2, stats=stats)
    assert time.monotonic() - t0 < 90
    assert crashes == 1 and stats["timeouts"] == 1 and stats["crashes"] == 0
    hung = records[1]
    assert hung["episode_id"] == "ep1" and hung["termination"] == "error"
    assert hung["error"].startswith("episode timed out after 3 s (--episode-timeout 3)")
    assert hung["steps"] == 2 and len(hung["trajectory"]) == 3  # the steps before the hang
    assert [r["termination"] for r in records] == ["stop", "error", "stop", "stop"]
    local, _ = _collect(run_pool, setup, jobs, 2)
    for r in records + local:
        r["error"] = r["error"] and r["error"].split(";")[0]  # the worker's pid aside
    assert fake_nav.strip_times(records) == fake_nav.strip_times(local)


def test_ray_dead_actor_costs_its_episode(tmp_path, capfd, fake_nav, ray_cluster):
    eps = fake_nav.episodes(["a", "crash", "b"])
    setup, jobs = _plan(tmp_path / "run", fake_nav, eps)
    stats: dict = {}
    records, crashes = _collect(run_ray, setup, jobs, 1, stats=stats)
    by_id = {r["episode_id"]: r for r in records}
    assert crashes == 1 == stats["crashes"] and set(by_id) == {"a", "crash", "b"}
    assert by_id["crash"]["termination"] == "error" and "died" in by_id["crash"]["error"]
    assert list(by_id["crash"]) == list(by_id["a"])
    assert by_id["a"]["success"] and by_id["b"]["success"]
    assert "died while running this episode" in capfd.readouterr().err


def test_ray_actor_start_failure_is_an_error(tmp_path, fake_nav, ray_cluster):
    eps = fake_nav.episodes(n=2)
    setup, jobs = _plan(tmp_path / "run", fake_nav, eps, env_id=f"{fake_nav.__name__}:NoSuch-v0")
    got: list = []
    with pytest.raises(WorkerStartError, match="could not start"):
        run_ray(setup, jobs, 1, got.append)
    assert got == []


def test_ray_actor_over_memory_limit_is_replaced(tmp_path, capfd, fake_nav, ray_cluster):
    eps = fake_nav.episodes(n=2)
    setup, jobs = _plan(tmp_path / "run", fake_nav, eps, agent="forward")
    ref, _ = _collect(run_in_process, setup, jobs)
    small = dataclasses.replace(setup, max_worker_rss_mb=1.0)
    stats: dict = {}
    records, crashes = _collect(run_ray, small, jobs, 1, stats=stats)
    assert crashes == 0 and fake_nav.strip_times(records) == fake_nav.strip_times(ref)
    assert stats["recycled"] == 1 and sorted(stats["rss_mb"]) == [0, 1]  # after all but the last
    assert all(start > 1.0 and peak >= end for start, peak, end in stats["rss_mb"].values())
    assert capfd.readouterr().err.count("replaced before its next episode") == 1


def test_ray_more_workers_than_cpus_still_finishes(tmp_path, fake_nav, ray_cluster):
    eps = fake_nav.episodes(n=3)
    setup, jobs = _plan(tmp_path / "run", fake_nav, eps, agent="forward")
    ref, _ = _collect(run_in_process, setup, jobs)
    records, crashes = _collect(run_ray, setup, jobs, 3)  # the module's instance has 2 CPUs
    assert crashes == 0 and fake_nav.strip_times(records) == fake_nav.strip_times(ref)


def test_ray_rejects_zero_workers(tmp_path, fake_nav):
    setup, jobs = _plan(tmp_path / "run", fake_nav, fake_nav.episodes(n=1))
    with pytest.raises(ValueError, match="--workers must be >= 1 with --backend ray, got 0"):
        run_ray(setup, jobs, 0, lambda r: None)


@pytest.mark.parametrize(
    "address, why",
    [("127.0.0.1:1", "nothing answers there"), ("headnode", "expected HOST:PORT"), ("h:x", "HOST")],
)
def test_bad_ray_address_is_refused_in_one_line(address, why):
    with pytest.raises(EvalConfigError, match=f"--ray-address '{address}': .*{why}") as e:
        check_ray_address(address)
    assert "\n" not in str(e.value)
