"""One run per folder (``vista_mani.eval.run.rundir``) on the fake corridor env (``fake_nav``): the
lock refuses a second run or a resume beside a live one, ``run.json`` is written at the start and a
resume of another provenance is refused (``--force`` goes on and is recorded), ``--retry-errors``
runs error episodes again without counting them twice, shards merge into the unsharded run, and a
run killed with SIGKILL (or stopped with SIGTERM) resumes to the records of an uninterrupted run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vista_mani.agents import BasePolicy
from vista_mani.agents.baselines import RandomPolicy
from vista_mani.cli import main
from vista_mani.eval import results as R
from vista_mani.eval.merge import merge_runs
from vista_mani.eval.run import EvalConfigError, WorkerStartError, evaluate, rundir

TESTS = Path(__file__).resolve().parent


class FlakyPolicy(BasePolicy):
    """Raises on episode ep1 while ``$H2_FLAKY`` is 1 (a transient failure); else turns, stops."""

    def reset(self, task):
        super().reset(task)
        self.eid, self.t = task.episode_id, 0

    def act(self, observation):
        self.t += 1
        if self.eid == "ep1" and os.environ.get("H2_FLAKY") == "1":
            raise RuntimeError("transient failure")
        return "RotateLeft" if self.t == 1 else "Stop"


class WeightedPolicy(RandomPolicy):
    """The random policy with a weights file option (only hashed into run.json)."""

    def __init__(self, weights: str = "", include_stop: bool = True):
        super().__init__(include_stop=include_stop)
        self.weights = weights


class SlowRandomPolicy(RandomPolicy):
    """The random policy, 0.4 s per reset (so a run can be killed midway); writes its pid to
    ``$H2_PID_DIR`` when built."""

    def __init__(self, include_stop: bool = True):
        super().__init__(include_stop=include_stop)
        if os.environ.get("H2_PID_DIR"):
            Path(os.environ["H2_PID_DIR"], str(os.getpid())).touch()

    def reset(self, task):
        time.sleep(0.4)
        super().reset(task)


def _strip(records):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


# --------------------------------------------------------------------------- lock and run.json


def test_locked_run_dir_refuses_a_second_run_and_a_resume(tmp_path, fake_nav):
    out = tmp_path / "run"
    eps = fake_nav.episodes(n=2)
    with rundir.RunLock(out):
        for resume in (False, True):
            with pytest.raises(EvalConfigError) as ei:
                evaluate(fake_nav.config(out, resume=resume), episode_set=eps)
            msg = str(ei.value)
            assert f"--out {out}:" in msg and f"(pid {os.getpid()} " in msg and "\n" not in msg
        assert not (out / R.EPISODES_FILE).exists()
    assert evaluate(fake_nav.config(out), episode_set=eps).ran == 2  # released: runs


def test_run_json_is_written_before_the_first_episode(tmp_path, fake_nav):
    out = tmp_path / "run"
    config = fake_nav.config(out, env_id=f"{fake_nav.__name__}:NoSuchEnv-v0", workers=1, seed=3)
    with pytest.raises(WorkerStartError):
        evaluate(config, episode_set=fake_nav.episodes(n=2))
    run = json.loads((out / rundir.RUN_JSON).read_text())
    ident = run["identity"]
    assert set(ident) == set(rundir.IDENTITY_KEYS)
    assert ident["seed"] == 3 and ident["dataset_sha256"] == "f" * 64 and ident["agent"] == "oracle"
    assert ident["shard"] is None and ident["package_version"]
    assert any(k.startswith("models/") for k in ident["weights"])
    assert not any("measurements" in k for k in ident["weights"])
    assert run["order"] == [f"ep{i}" for i in range(2)] and run["started"]["workers"] == 1
    assert not (out / R.EPISODES_FILE).exists()


def test_resume_refuses_another_provenance_and_force_is_recorded(tmp_path, fake_nav, monkeypatch):
    out = tmp_path / "run"
    weights = tmp_path / "w.bin"
    weights.write_bytes(b"one")
    agent = f"{__name__}:WeightedPolicy"
    cfg = dict(agent=agent, agent_options={"weights": str(weights)}, episodes=2)
    evaluate(fake_nav.config(out, **cfg), episode_set=fake_nav.episodes(n=4))
    other = fake_nav.episodes(n=4)
    other.sha256 = "e" * 64
    with pytest.raises(EvalConfigError, match=r'dataset_sha256="f{64}", this run has dataset'):
        evaluate(fake_nav.config(out, resume=True, **cfg), episode_set=other)
    weights.write_bytes(b"two")
    with pytest.raises(EvalConfigError, match=r"has weights/option weights=\"[0-9a-f]{64}\""):
        evaluate(fake_nav.config(out, resume=True, **cfg), episode_set=fake_nav.episodes(n=4))
    weights.write_bytes(b"one")
    commit, dirty = R.git_state()
    monkeypatch.setattr(R, "git_state", lambda path=None: ("0" * 40, dirty))
    with pytest.raises(
        EvalConfigError, match=f'git_commit="{commit}", this run has git_commit="0+"'
    ):
        evaluate(fake_nav.config(out, resume=True, **cfg), episode_set=fake_nav.episodes(n=4))
    assert len(fake_nav.read_lines(out / R.EPISODES_FILE)) == 2  # nothing ran
    res = evaluate(
        fake_nav.config(out, resume=True, force=True, **{**cfg, "episodes": 4}),
        episode_set=fake_nav.episodes(n=4),
    )
    assert res.ran == 2 and res.skipped == 2
    run = json.loads((out / rundir.RUN_JSON).read_text())
    assert run["identity"]["git_commit"] == commit  # the first run's identity stays
    [forced] = run["forced_resumes"]
    assert forced["differences"] == [
        {"key": "git_commit", "run_json": commit, "this_run": "0" * 40}
    ]
    assert len(run["resumes"]) == 1


def test_resume_with_more_episodes_and_same_provenance_goes_on(tmp_path, fake_nav):
    out = tmp_path / "run"
    evaluate(fake_nav.config(out, episodes=2), episode_set=fake_nav.episodes(n=4))
    res = evaluate(fake_nav.config(out, resume=True), episode_set=fake_nav.episodes(n=4))
    assert (res.ran, res.skipped) == (2, 2)
    assert json.loads((out / rundir.RUN_JSON).read_text())["forced_resumes"] == []


def test_retry_errors_reruns_error_records_once(tmp_path, fake_nav, monkeypatch):
    eps = fake_nav.episodes(n=4)
    agent = f"{__name__}:FlakyPolicy"
    ref = evaluate(fake_nav.config(tmp_path / "ref", agent=agent), episode_set=eps)
    out = tmp_path / "run"
    monkeypatch.setenv("H2_FLAKY", "1")
    first = evaluate(fake_nav.config(out, agent=agent), episode_set=eps)
    assert [r["termination"] for r in first.records] == ["stop", "error", "stop", "stop"]
    monkeypatch.setenv("H2_FLAKY", "0")
    plain = evaluate(fake_nav.config(out, agent=agent, resume=True), episode_set=eps)
    assert plain.ran == 0 and plain.records[1]["termination"] == "error"  # kept without the flag
    res = evaluate(fake_nav.config(out, agent=agent, resume=True, retry_errors=True), eps)
    assert (res.retried, res.ran, res.skipped) == (1, 1, 3)
    lines = fake_nav.read_lines(out / R.EPISODES_FILE)
    assert sorted(r["episode_id"] for r in lines) == ["ep0", "ep1", "ep2", "ep3"]  # once each
    assert _strip(res.records) == _strip(ref.records)
    assert res.summary["terminations"]["error"] == 0 and res.summary["episodes"] == 4


# --------------------------------------------------------------------------- shards and merge


def test_shards_merge_into_the_unsharded_run(tmp_path, fake_nav, capsys):
    eps = fake_nav.episodes(n=7)
    full = evaluate(fake_nav.config(tmp_path / "full", agent="random"), episode_set=eps)
    shards = []
    for i in range(3):
        d = tmp_path / f"s{i}"
        res = evaluate(fake_nav.config(d, agent="random", shard=(i, 3)), episode_set=eps)
        assert [r["episode_index"] for r in res.records] == list(range(i, 7, 3))
        assert json.loads((d / rundir.RUN_JSON).read_text())["identity"]["shard"] == [i, 3]
        shards.append(str(d))
    merged = tmp_path / "merged"
    assert main(["merge", str(merged), *reversed(shards)]) == 0
    assert "7 episodes from 3 shards" in capsys.readouterr().out
    lines = fake_nav.read_lines(merged / R.EPISODES_FILE)
    assert _strip(lines) == _strip(full.records)
    a = json.loads((tmp_path / "full" / R.SUMMARY_JSON).read_text())
    b = json.loads((merged / R.SUMMARY_JSON).read_text())
    for key in ("episodes", "metrics", "per_category", "terminations", "failure_taxonomy"):
        assert a[key] == b[key], key
    assert json.loads((merged / rundir.RUN_JSON).read_text())["identity"]["shard"] is None
    with pytest.raises(EvalConfigError, match="not an empty directory"):
        merge_runs(merged, shards)


def test_merge_refuses_mixed_provenance_and_duplicates(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=4)
    s0, s1 = tmp_path / "s0", tmp_path / "s1"
    evaluate(fake_nav.config(s0, agent="random", shard=(0, 2)), episode_set=eps)
    evaluate(fake_nav.config(s1, agent="random", shard=(1, 2), seed=1), episode_set=eps)
    with pytest.raises(EvalConfigError, match=f"{s0} has seed=0 but {s1} has seed=1"):
        merge_runs(tmp_path / "m1", [s0, s1])
    shutil.copytree(s0, tmp_path / "s0copy")
    with pytest.raises(EvalConfigError, match="shard 0/2 is given twice"):
        merge_runs(tmp_path / "m2", [s0, tmp_path / "s0copy"])
    a, b = tmp_path / "a", tmp_path / "b"  # sharded by hand, overlapping
    evaluate(fake_nav.config(a, agent="random", episode_ids=["ep0", "ep1"]), episode_set=eps)
    evaluate(fake_nav.config(b, agent="random", episode_ids=["ep1", "ep2"]), episode_set=eps)
    with pytest.raises(EvalConfigError, match=f"episode 'ep1' is in both {a} and {b}"):
        merge_runs(tmp_path / "m3", [a, b])
    with rundir.RunLock(s0), pytest.raises(EvalConfigError, match="holds this run directory"):
        merge_runs(tmp_path / "m4", [s0])
    assert not any((tmp_path / m).exists() for m in ("m1", "m2", "m3", "m4"))


# --------------------------------------------------------------------------- killed runs


def _start_cli(tmp_path, root, out, pids, n):
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
        "LP_NUM_THREADS": "1",
        "OMP_NUM_THREADS": "1",
        "H2_PID_DIR": str(pids),
    }
    argv = [
        *[sys.executable, "-m", "vista_mani.cli", "eval", "--env", "fake_nav:FakeNav-v0"],
        *[
            "--split",
            "val",
            "--dataset-root",
            str(root),
            "--agent",
            "test_run_dir:SlowRandomPolicy",
        ],
        *["--episodes", str(n), "--workers", "1", "--out", str(out), "--no-progress"],
    ]
    log = open(tmp_path / f"{out.name}.log", "w")  # noqa: SIM115
    return subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)


def _wait_lines(path: Path, k: int, proc, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.exists() and path.read_bytes().count(b"\n") >= k:
            return
        assert proc.poll() is None, "the run ended before it could be interrupted"
        time.sleep(0.05)
    raise AssertionError(f"{path}: fewer than {k} records after {timeout} s")


def _gone(pid: int, timeout: float = 20.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["kill-9", "sigterm"])
def test_interrupted_cli_run_resumes_to_the_uninterrupted_records(tmp_path, fake_nav, sig):
    n = 10
    root = tmp_path / "data"
    fake_nav.write_split(root, n=n)
    pids = tmp_path / "pids"
    pids.mkdir()
    agent = f"{__name__}:SlowRandomPolicy"
    kw = dict(env_id=fake_nav.ENV_ID, dataset_root=str(root), agent=agent, episodes=n)
    out = tmp_path / "part"
    proc = _start_cli(tmp_path, root, out, pids, n)
    try:
        _wait_lines(out / R.EPISODES_FILE, 2, proc)
        with pytest.raises(EvalConfigError, match=f"pid {proc.pid} "):  # a resume beside it
            evaluate(fake_nav.config(out, resume=True, **kw))
        proc.send_signal(sig)
        rc = proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == (-9 if sig == signal.SIGKILL else 128 + signal.SIGTERM)
    workers = [int(p.name) for p in pids.iterdir() if int(p.name) != proc.pid]
    assert workers and all(_gone(pid) for pid in workers)  # no orphaned worker
    done = len(fake_nav.read_lines(out / R.EPISODES_FILE)) if sig == signal.SIGTERM else None
    res = evaluate(fake_nav.config(out, resume=True, workers=1, **kw))
    assert res.ran >= 1 and res.skipped >= 2 and res.ran + res.skipped == n
    if done is not None:
        assert res.skipped == done  # SIGTERM left only whole records
    full = evaluate(fake_nav.config(tmp_path / "full", **kw))
    assert _strip(res.records) == _strip(full.records)
    lines = fake_nav.read_lines(out / R.EPISODES_FILE)
    assert len(lines) == n and len({r["episode_id"] for r in lines}) == n
