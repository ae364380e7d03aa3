"""The local process pool against bad policies and bad luck (fake corridor env, no rendering): a hung
``act`` is cut at the episode timeout, a policy that kills its process, raises SystemExit /
KeyboardInterrupt or returns an unreadable action costs only its episode, a leaking worker is
recycled, SIGTERM or ``kill -9`` of the parent leaves no worker behind, and the per-scene schedule
changes no record. Policies: tests/robust_policies.py."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import robust_policies as RP

from vista_mani.eval.run import EpisodeRecord, prepare
from vista_mani.eval.run.loop import EpisodeRunner
from vista_mani.eval.run.pool import run_in_process, run_pool
from vista_mani.eval.run.schedule import SceneScheduler

TESTS = Path(__file__).resolve().parent


def _plan(tmp_path, fake_nav, eps, **kw):
    plan = prepare(fake_nav.config(tmp_path / "plan", **kw), episode_set=eps)
    return plan.setup, list(enumerate(plan.selected))


def _collect(fn, *args, **kw) -> tuple[list[dict], object]:
    """(records as JSON dicts in episode order, fn's return value)."""
    out: list = []
    ret = fn(*args, out.append, **kw)
    return sorted((r.to_json() for r in out), key=lambda r: r["episode_index"]), ret


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (an orphan's zombie may never be reaped here)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def _wait_for(cond, seconds: float, what: str) -> None:
    end = time.monotonic() + seconds
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def test_hung_act_is_cut_at_the_timeout(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=6)
    agent = RP.spec("SleepyPolicy")
    setup, jobs = _plan(tmp_path, fake_nav, eps, agent=agent, agent_options={"on": "ep3"})
    setup = dataclasses.replace(setup, episode_timeout=3.0)
    stats: dict = {}
    t0 = time.monotonic()
    records, lost = _collect(run_pool, setup, jobs, 2, stats=stats)
    assert time.monotonic() - t0 < 90
    assert lost == 1 and stats["timeouts"] == 1 and stats["crashes"] == 0
    assert [r["episode_id"] for r in records] == [f"ep{i}" for i in range(6)]
    hung = records.pop(3)
    assert hung["termination"] == "error"
    assert "episode timed out after 3 s (--episode-timeout 3)" in hung["error"]
    assert "killed and replaced" in hung["error"]
    assert hung["steps"] == 2 and len(hung["trajectory"]) == 3  # the steps taken are kept
    assert list(EpisodeRecord.from_json(hung).to_json()) == list(records[0])
    ref, _ = _collect(run_in_process, setup, [j for j in jobs if j[1]["id"] != "ep3"])
    assert fake_nav.strip_times(records) == fake_nav.strip_times(ref)
    assert all(r["termination"] == "stop" for r in records)


def test_bad_policies_cost_one_episode_each(tmp_path, capfd, fake_nav):
    ids = ["a", "die", "exit", "interrupt", "unreadable", "junk", "b"]
    eps = fake_nav.episodes(ids)
    agent = RP.spec("MischiefPolicy")
    setup, jobs = _plan(tmp_path, fake_nav, eps, agent=agent)
    stats: dict = {}
    records, lost = _collect(run_pool, setup, jobs, 1, stats=stats)
    by_id = {r["episode_id"]: r for r in records}
    assert set(by_id) == set(ids)
    assert lost == 1 and stats["crashes"] == 1 and stats["timeouts"] == 0
    # one worker ran scene0 (a, exit, unreadable, b) and survived; "die" cost the second worker
    assert sorted(stats["rss_mb"]) == [0, 1]
    die = by_id["die"]
    assert die["termination"] == "error" and "died with exit code 7" in die["error"]
    assert die["steps"] == 2 and len(die["trajectory"]) == 3 and die["invalid_actions"] == 0
    assert "died with exit code 7" in capfd.readouterr().err
    assert "SystemExit: 4" in by_id["exit"]["error"] and by_id["exit"]["steps"] == 2
    assert by_id["interrupt"]["error"].startswith("policy.reset raised")
    assert "KeyboardInterrupt" in by_id["interrupt"]["error"]
    unreadable = by_id["unreadable"]["error"]
    assert "cannot be read: '" in unreadable and "type _BadStr" in unreadable
    assert "this action has no string" in unreadable
    for k in ("die", "exit", "interrupt", "unreadable"):
        assert by_id[k]["termination"] == "error" and not by_id[k]["success"]
        rec = EpisodeRecord.from_json(by_id[k]).to_json()
        assert list(rec) == list(by_id["a"])
    assert by_id["junk"]["termination"] == "stop" and by_id["junk"]["invalid_actions"] == 2
    assert by_id["junk"]["error"] is None
    assert by_id["a"]["termination"] == by_id["b"]["termination"] == "stop"


def test_in_process_system_exit_is_an_error_but_ctrl_c_stops(tmp_path, fake_nav):
    eps = fake_nav.episodes(["a", "exit", "interrupt"])
    setup, jobs = _plan(tmp_path, fake_nav, eps, agent=RP.spec("MischiefPolicy"))
    records, _ = _collect(run_in_process, setup, jobs[:2])
    assert [r["termination"] for r in records] == ["stop", "error"]
    assert "SystemExit: 4" in records[1]["error"]
    with pytest.raises(KeyboardInterrupt):  # in the user's own process Ctrl-C must still stop it
        run_in_process(setup, jobs[2:], lambda r: None)


def test_leaking_worker_is_recycled(tmp_path, capfd, fake_nav):
    eps = fake_nav.episodes(n=3)
    setup, jobs = _plan(tmp_path, fake_nav, eps, agent=RP.spec("LeakyPolicy"))
    first: dict = {}
    ref, _ = _collect(run_pool, setup, jobs, 1, stats=first)
    start, peak, end = first["rss_mb"][0]  # start: after the first episode
    assert end - start > 150 and peak >= end  # 2 more episodes x 100 MiB kept
    small = dataclasses.replace(setup, max_worker_rss_mb=start + 50)
    stats: dict = {}
    records, lost = _collect(run_pool, small, jobs, 1, stats=stats)
    assert lost == 0 and stats["recycled"] == 1 and sorted(stats["rss_mb"]) == [0, 1]
    assert fake_nav.strip_times(records) == fake_nav.strip_times(ref)
    assert capfd.readouterr().err.count("replaced before its next episode") == 1


CHILD = """
import json, sys
import fake_nav, robust_policies
from vista_mani.eval.run import prepare
from vista_mani.eval.run.pool import RunInterrupted, run_pool
out, pids = sys.argv[1], sys.argv[2]
config = fake_nav.config(out + "/plan", agent=robust_policies.spec("PidPolicy"),
                         agent_options={"pid_dir": pids})
plan = prepare(config, episode_set=fake_nav.episodes(n=6))
f = open(out + "/records.jsonl", "a")
def on_record(r):
    f.write(json.dumps(r.to_json()) + "\\n")
    f.flush()
try:
    run_pool(plan.setup, list(enumerate(plan.selected)), 2, on_record)
except RunInterrupted:
    print("interrupted", flush=True)
    sys.exit(143)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "kill9"])
def test_killed_parent_leaves_no_worker(tmp_path, sig):
    pids = tmp_path / "pids"
    pids.mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.getcwd()])}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path), str(pids)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    records = tmp_path / "records.jsonl"
    try:
        # scene0 = ep0, ep2, ep4 and scene1 = ep1, ep3, ep5: four records, then both workers hang
        _wait_for(
            lambda: records.exists() and len(records.read_text().splitlines()) == 4,
            120,
            "four records",
        )
        # (the parent may build the policy too, to check its options)
        workers = [int(p.name) for p in pids.iterdir() if int(p.name) != child.pid]
        assert len(workers) == 2 and all(_alive(p) for p in workers)
        child.send_signal(sig)
        out, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
    if sig == signal.SIGTERM:
        assert child.returncode == 143 and "interrupted" in out, err
    _wait_for(lambda: not any(_alive(p) for p in workers), 15, "the workers to exit")
    lines = [json.loads(x) for x in records.read_text().splitlines()]
    assert sorted(r["episode_id"] for r in lines) == ["ep0", "ep1", "ep2", "ep3"]


# --------------------------------------------------------------------------- the schedule


def test_scene_scheduler_keeps_each_worker_on_its_scene():
    jobs = [(i, {"id": f"e{i}", "scene": f"s{i % 3}"}) for i in range(13)]
    sched = SceneScheduler(jobs)
    assert len(sched) == 13
    got: dict[int, list] = {0: [], 1: []}
    turn = 0
    while (job := sched.take(turn)) is not None:
        got[turn].append(job)
        turn = 1 - turn
    assert len(sched) == 0 and sched.take(0) is None
    assert sorted(j[0] for w in got.values() for j in w) == list(range(13))
    for w, taken in got.items():
        scenes = [ep["scene"] for _, ep in taken]
        runs = [s for k, s in enumerate(scenes) if k == 0 or scenes[k - 1] != s]
        assert len(runs) == len(set(runs)), (w, scenes)  # never back to a scene it left
    assert got[0][0][1]["scene"] == "s0" and got[1][0][1]["scene"] == "s1"  # most jobs, unheld
    for scene in ("s0", "s1", "s2"):  # within a scene the split's order
        idx = [i for w in got.values() for i, ep in w if ep["scene"] == scene]
        assert sorted(idx) == [i for i, _ in jobs if jobs[i][1]["scene"] == scene]
    sched = SceneScheduler(jobs)
    a = sched.take("a")
    sched.put_back(a)
    sched.release("a")
    assert sched.take("b") == a


def test_scheduled_pool_records_equal_fixed_order(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=9)
    for i, ep in enumerate(eps.episodes):
        ep["scene"] = f"scene{i % 3}"
    setup, jobs = _plan(tmp_path, fake_nav, eps, agent="forward")
    runner = EpisodeRunner(setup)
    try:
        fixed = [runner.run_episode_safe(ep, i).to_json() for i, ep in jobs]  # no schedule
    finally:
        runner.close()
    pooled, lost = _collect(run_pool, setup, jobs, 2)
    assert lost == 0 and fake_nav.strip_times(pooled) == fake_nav.strip_times(fixed)
