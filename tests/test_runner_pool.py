"""Runner tests with spawned worker processes (fake corridor env, ``fake_nav`` fixture): they match
the in-process run, a worker that dies costs only its episode, a worker that cannot start stops the
run. The ``render`` ones run the real ``VistaObjectNav-v1`` on the ``mini`` split."""

from __future__ import annotations

import shutil

import pytest

from vista_mani.eval.run import EvalConfig, WorkerStartError, evaluate


def test_workers_spawned_match_inprocess(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=6)
    ref = evaluate(fake_nav.config(tmp_path / "w0", agent="forward"), episode_set=eps)
    w2 = evaluate(fake_nav.config(tmp_path / "w2", agent="forward", workers=2), episode_set=eps)
    assert fake_nav.strip_times(w2.records) == fake_nav.strip_times(ref.records)


def test_worker_crash_is_reported_and_run_goes_on(tmp_path, capfd, fake_nav):
    eps = fake_nav.episodes(["a", "crash", "b", "c"])
    res = evaluate(fake_nav.config(tmp_path / "run", workers=1), episode_set=eps)
    by_id = {r["episode_id"]: r for r in res.records}
    assert set(by_id) == {"a", "crash", "b", "c"}
    assert by_id["crash"]["termination"] == "error"
    assert "exit code 3" in by_id["crash"]["error"]
    assert list(by_id["crash"]) == list(by_id["a"])
    assert res.worker_crashes == 1
    assert all(by_id[k]["success"] for k in "abc")
    assert "died with exit code 3" in capfd.readouterr().err


def test_worker_start_failure_is_an_error(tmp_path, fake_nav):
    config = fake_nav.config(
        tmp_path / "run", env_id=f"{fake_nav.__name__}:NoSuchEnv-v0", workers=1
    )
    with pytest.raises(WorkerStartError, match="could not start"):
        evaluate(config, episode_set=fake_nav.episodes())
    assert not (tmp_path / "run" / "episodes.jsonl").exists()


# --------------------------------------------------------------------------- the real environment

MINI_N = 4


def _mini():
    """The committed mini split; a missing data set is a failure, not a skip."""
    from vista_mani.envs.episodes.io import load_split

    return load_split("mini")


def real_cfg(out, **kw):
    base = dict(out=out, split="mini", agent="oracle", workers=1, progress=False)
    base.update(kw)
    return EvalConfig(**base)


@pytest.mark.render
def test_real_oracle_mini_success(tmp_path):
    es = _mini()
    res = evaluate(real_cfg(tmp_path / "run"))
    assert res.summary["episodes"] == len(es.episodes)
    bad = [(r["episode_id"], r["termination"], r["error"]) for r in res.records if not r["success"]]
    assert not bad
    assert res.summary["metrics"]["success"]["mean"] == 1.0
    assert all(r["env_success"] is True for r in res.records)


@pytest.mark.render
def test_real_workers_1_vs_2_identical(tmp_path, fake_nav):
    _mini()
    a = evaluate(real_cfg(tmp_path / "w1", agent="forward", episodes=MINI_N))
    b = evaluate(real_cfg(tmp_path / "w2", agent="forward", episodes=MINI_N, workers=2))
    assert fake_nav.strip_times(a.records) == fake_nav.strip_times(b.records)


@pytest.mark.render
def test_real_kill_and_resume(tmp_path, fake_nav):
    _mini()
    full = evaluate(real_cfg(tmp_path / "full", agent="random", episodes=MINI_N))
    part = tmp_path / "part"
    shutil.copytree(tmp_path / "full", part)
    fake_nav.truncate_after(part / "episodes.jsonl", 2)
    (part / "summary.json").unlink()
    res = evaluate(real_cfg(part, agent="random", episodes=MINI_N, resume=True))
    assert res.skipped == 2 and res.ran == MINI_N - 2
    assert fake_nav.strip_times(res.records) == fake_nav.strip_times(full.records)


@pytest.mark.render
def test_real_bad_policies_do_not_kill_run(tmp_path, fake_nav):
    es = _mini()
    g = evaluate(real_cfg(tmp_path / "g", agent=fake_nav.policy("GarbagePolicy"), episodes=2))
    assert all(r["invalid_actions"] == len(fake_nav.GarbagePolicy.JUNK) for r in g.records)
    victim = es.episodes[1]["id"]
    raising = fake_nav.policy("RaisingPolicy")
    config = real_cfg(tmp_path / "r", agent=raising, agent_options={"raise_on": victim}, episodes=3)
    terms = {x["episode_id"]: x["termination"] for x in evaluate(config).records}
    assert len(terms) == 3 and terms.pop(victim) == "error"
    assert set(terms.values()) == {"stop"}
