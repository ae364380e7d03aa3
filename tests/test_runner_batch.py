"""Sensor opt-in, per-key privileged grants and batched driving (``--batch-size``), on the fake
corridor env (``fake_nav``; ``batch_policies:FakeNavSensors-v0`` adds ``gps_compass`` and
``last_action_success``): a policy sees exactly the keys it was granted and its records say which,
old records and run directories still load, and batched runs give the unbatched records."""

from __future__ import annotations

import dataclasses
import json
import time

import batch_policies as BP
import pytest
import robust_policies as RP

from vista_mani.agents.api import PRIVILEGED_KEYS
from vista_mani.eval import results as R
from vista_mani.eval.merge import merge_runs
from vista_mani.eval.run import EpisodeRecord, EvalConfigError, evaluate, prepare, rundir
from vista_mani.eval.run.pool import run_in_process, run_pool

BASE = frozenset({"rgb", "depth", "intrinsics", "camera_pose", "horizon"})
"""The keys every policy sees (the fake envs' camera)."""


def _keys(tmp_path, fake_nav, cls, env_id=BP.SENSOR_ENV_ID):
    cls.seen.clear()
    res = evaluate(
        fake_nav.config(tmp_path / cls.__name__, env_id=env_id, agent=BP.spec(cls.__name__)),
        episode_set=fake_nav.episodes(n=2),
    )
    assert res.errors == 0
    return set(cls.seen), res.records


# --------------------------------------------------------------------------- grants


def test_gps_compass_sensor_without_privileged_keys(tmp_path, fake_nav):
    seen, records = _keys(tmp_path, fake_nav, BP.GpsKeys)
    assert seen == {BASE | {"gps_compass"}}
    for r in records:
        assert r["sensors"] == ["gps_compass"] and r["privileged_keys"] == []
        assert r["privileged"] is False


def test_one_privileged_key_only(tmp_path, fake_nav):
    seen, records = _keys(tmp_path, fake_nav, BP.PoseKeys)
    assert seen == {BASE | {"agent_pose"}}  # the env gives oracle_action too: removed
    for r in records:
        assert r["privileged"] is True and r["privileged_keys"] == ["agent_pose"]
        assert r["sensors"] == []


@pytest.mark.parametrize("cls", [BP.PlainKeys, BP.AllPrivilegedKeys])
def test_existing_policies_see_the_keys_they_saw_before(tmp_path, fake_nav, cls):
    """On today's flat env and on the one with the new sensors: the key sets of the old rule
    (privileged: everything the env gives; else all but the privileged keys)."""
    priv = cls.privileged is True
    env = fake_nav.FakeNav(privileged=priv)
    obs, _ = env.reset(options={"episode": fake_nav.episodes(n=1).episodes[0]})
    before = set(obs) if priv else set(obs) - set(PRIVILEGED_KEYS)
    for env_id in (fake_nav.ENV_ID, BP.SENSOR_ENV_ID):
        seen, records = _keys(tmp_path / env_id.split(":")[1], fake_nav, cls, env_id)
        assert seen == {frozenset(before)}, env_id
        assert records[0]["privileged_keys"] == (sorted(PRIVILEGED_KEYS) if priv else [])
        assert records[0]["sensors"] == []


@pytest.mark.parametrize(
    "cls, needle",
    [
        (BP.BadSensor, "policy batch_policies:BadSensor: sensors=('gps',) names unknown keys"),
        (BP.BadKey, "privileged=('agent_pos',) names unknown keys ['agent_pos']"),
        (BP.InstanceBatch, "act_batch=<function InstanceBatch.act_batch"),
    ],
)
def test_unknown_grants_are_refused_up_front(tmp_path, fake_nav, cls, needle):
    with pytest.raises(EvalConfigError) as e:
        prepare(fake_nav.config(tmp_path / "run", agent=BP.spec(cls.__name__)), fake_nav.episodes())
    assert needle in str(e.value) and "\n" not in str(e.value)
    assert not (tmp_path / "run").exists()


def test_provenance_says_what_was_granted(tmp_path, fake_nav):
    _, _ = _keys(tmp_path, fake_nav, BP.PoseKeys)
    out = tmp_path / BP.PoseKeys.__name__
    ident = json.loads((out / rundir.RUN_JSON).read_text())["identity"]
    assert ident["privileged_keys"] == ["agent_pose"] and ident["sensors"] == []
    extra = json.loads((out / R.SUMMARY_JSON).read_text())["provenance"]["extra"]
    assert extra["privileged_keys"] == ["agent_pose"] and extra["batch_size"] == 1


# --------------------------------------------------------------------------- old records


def _make_old(out):
    """Turn a run directory into one written before schema 1.1 (no grants in records, run.json)."""
    lines = [json.loads(x) for x in (out / R.EPISODES_FILE).read_text().splitlines()]
    for r in lines:
        for k in ("schema_version", "privileged_keys", "sensors"):
            r.pop(k)
    (out / R.EPISODES_FILE).write_text("".join(json.dumps(r) + "\n" for r in lines))
    run = json.loads((out / rundir.RUN_JSON).read_text())
    for k in ("privileged_keys", "sensors"):
        run["identity"].pop(k)
    (out / rundir.RUN_JSON).write_text(json.dumps(run))
    return lines


def test_old_records_load_resume_and_merge(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=4)
    new = evaluate(fake_nav.config(tmp_path / "new"), episode_set=eps).records
    assert all(r["schema_version"] == "1.1" for r in new)
    out = tmp_path / "old"
    evaluate(fake_nav.config(out, episodes=2), episode_set=eps)
    old = _make_old(out)
    for line, rec in zip(old, new, strict=False):  # the oracle's grants: every privileged key
        assert EpisodeRecord.from_json(line).to_json() == rec | {"wall_time_s": line["wall_time_s"]}
    res = evaluate(fake_nav.config(out, resume=True), episode_set=eps)  # no provenance difference
    assert (res.ran, res.skipped) == (2, 2)
    assert json.loads((out / rundir.RUN_JSON).read_text())["forced_resumes"] == []
    shards = []
    for i in range(2):
        d = tmp_path / f"s{i}"
        evaluate(fake_nav.config(d, shard=(i, 2)), episode_set=eps)
        shards.append(d)
    _make_old(shards[0])
    merged = merge_runs(tmp_path / "merged", shards)
    assert len(merged.records) == 4 and merged.summary["metrics"]["success"]["mean"] == 1.0
    with pytest.raises(ValueError, match="schema_version '1.2'"):
        EpisodeRecord.from_json({**new[0], "schema_version": "1.2"})


# --------------------------------------------------------------------------- batched driving


def _strip(records):
    """Records without timing fields (everything else is deterministic)."""
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


@pytest.mark.parametrize("agent", ["oracle", "random", BP.spec("BatchedWalker")])
def test_batched_records_equal_unbatched(tmp_path, fake_nav, agent):
    eps = fake_nav.episodes(n=6)
    ref = evaluate(fake_nav.config(tmp_path / "b1", agent=agent), episode_set=eps)
    BP.BatchedWalker.sizes.clear()
    b3 = evaluate(fake_nav.config(tmp_path / "b3", agent=agent, batch_size=3), episode_set=eps)
    assert _strip(b3.records) == _strip(ref.records)
    if "Walker" in agent:
        assert max(BP.BatchedWalker.sizes) == 3 and min(BP.BatchedWalker.sizes) >= 1
        assert any(r["termination"] == "stop" and r["steps"] > 3 for r in ref.records)


def test_batched_workers_drive_act_batch_in_batches(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=6)
    agent = BP.spec("BatchedWalker")
    ref = evaluate(fake_nav.config(tmp_path / "ref", agent=agent), episode_set=eps)
    out = tmp_path / "w2"
    res = evaluate(fake_nav.config(out, agent=agent, workers=2, batch_size=3), episode_set=eps)
    assert _strip(res.records) == _strip(ref.records)
    sizes = [
        row["batch"] for p in (out / "traces").glob("*.jsonl") for row in fake_nav.read_lines(p)
    ]
    assert max(sizes) > 1  # each worker ran its scene's 3 episodes as one batch
    ref_sizes = [
        row["batch"]
        for p in (tmp_path / "ref" / "traces").glob("*.jsonl")
        for row in fake_nav.read_lines(p)
    ]
    assert set(ref_sizes) == {1}  # --batch-size 1 never calls act_batch


def test_act_batch_exception_ends_that_batch_only(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=6)
    cfg = fake_nav.config(tmp_path / "run", agent=BP.spec("BatchRaiser"), batch_size=3)
    by_id = {r["episode_id"]: r for r in evaluate(cfg, episode_set=eps).records}
    bad = {k for k, r in by_id.items() if r["termination"] == "error"}
    # the scheduler batches one scene: ep1 runs with ep3 and ep5 (scene1)
    assert bad == {"ep1", "ep3", "ep5"}
    for k in bad:
        assert "policy.act_batch (3 slots) raised" in by_id[k]["error"]
        assert "batched model exploded" in by_id[k]["error"]
    assert all(by_id[k]["termination"] == "stop" for k in ("ep0", "ep2", "ep4"))
    short = fake_nav.config(tmp_path / "short", agent=BP.spec("ShortBatch"), batch_size=2)
    recs = evaluate(short, episode_set=fake_nav.episodes(n=2)).records
    assert all("returned 1 actions for 2 observations" in r["error"] for r in recs)


def test_per_slot_failures_stay_in_their_slot(tmp_path, fake_nav):
    """Without act_batch: a raising act, a broken env step cost their own episode only."""
    eps = fake_nav.episodes(["a", "boom", "b", "c", "d"])
    for agent, kw in (
        (fake_nav.policy("RaisingPolicy"), {"agent_options": {"raise_on": "b"}}),
        ("oracle", {}),
    ):
        ref = evaluate(fake_nav.config(tmp_path / f"{agent}1", agent=agent, **kw), eps)
        b3 = evaluate(fake_nav.config(tmp_path / f"{agent}3", agent=agent, batch_size=3, **kw), eps)
        assert _strip(b3.records) == _strip(ref.records)
        assert sum(r["termination"] == "error" for r in b3.records) >= 1


def _plan(tmp_path, fake_nav, eps, **kw):
    plan = prepare(fake_nav.config(tmp_path / "plan", **kw), episode_set=eps)
    return plan.setup, list(enumerate(plan.selected))


def _collect(fn, *args, **kw):
    out: list = []
    ret = fn(*args, out.append, **kw)
    return sorted((r.to_json() for r in out), key=lambda r: r["episode_index"]), ret


def _no_error_text(records):
    return [{k: v for k, v in r.items() if k not in ("wall_time_s", "error")} for r in records]


def test_batched_worker_crash_costs_only_the_crashing_episode(tmp_path, capfd, fake_nav):
    eps = fake_nav.episodes(["a", "crash", "b", "c", "d"])
    setup, jobs = _plan(tmp_path, fake_nav, eps, agent="forward")
    ref, lost1 = _collect(run_pool, setup, jobs, 1)
    stats: dict = {}
    b3, lost3 = _collect(run_pool, dataclasses.replace(setup, batch_size=3), jobs, 1, stats=stats)
    assert lost1 == lost3 == 1 and stats["crashes"] == 1 and stats["rerun"] >= 2
    assert _no_error_text(b3) == _no_error_text(ref)
    crash = next(r for r in b3 if r["episode_id"] == "crash")
    assert "died with exit code 3" in crash["error"]
    assert "each runs again alone" in capfd.readouterr().err


def test_batched_hung_act_is_cut_and_the_others_run_again(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=4)
    setup, jobs = _plan(
        tmp_path, fake_nav, eps, agent=RP.spec("SleepyPolicy"), agent_options={"on": "ep1"}
    )
    setup = dataclasses.replace(setup, episode_timeout=2.0, batch_size=2)
    stats: dict = {}
    t0 = time.monotonic()
    records, lost = _collect(run_pool, setup, jobs, 1, stats=stats)
    assert time.monotonic() - t0 < 90
    assert lost == 1 and stats["timeouts"] == 1 and stats["rerun"] == 2
    hung = records.pop(1)
    assert hung["termination"] == "error" and "episode timed out after 2 s" in hung["error"]
    assert hung["steps"] == 2 and len(hung["trajectory"]) == 3  # its own solo run's steps
    ref, _ = _collect(run_in_process, setup, [j for j in jobs if j[1]["id"] != "ep1"])
    assert _strip(records) == _strip(ref)


@pytest.mark.render
@pytest.mark.parametrize("agent", ["oracle", "random"])
def test_real_env_batched_records_equal_unbatched(tmp_path, agent):
    """VistaObjectNav-v1 on 6 mini episodes (64x64): 3 envs in lockstep in one process."""
    from vista_mani.eval.run import EvalConfig

    def run(b):
        cfg = EvalConfig(
            out=tmp_path / f"b{b}",
            split="mini",
            agent=agent,
            episodes=6,
            workers=0,
            batch_size=b,
            progress=False,
            width=64,
            height=64,
        )
        return _strip(evaluate(cfg).records)

    one = run(1)
    assert len(one) == 6 and all(r["termination"] == "stop" for r in one)
    assert run(3) == one
