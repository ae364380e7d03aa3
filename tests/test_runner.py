"""Runner tests, in-process on the fake corridor env (``fake_nav`` fixture, tests/fake_nav.py): the
records and summaries, the episode record's schema, the scorer table, and the ``eval`` command line.
Spawned workers and the real environment: tests/test_runner_pool.py."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from vista_mani.eval import results as R
from vista_mani.eval.run import (
    SCORERS,
    EpisodeRecord,
    EvalConfigError,
    UnknownTaskError,
    episode_seed,
    evaluate,
    prepare,
    scorer_for,
)
from vista_mani.eval.run.loop import crash_record

# --------------------------------------------------------------------------- records and summaries


def test_episode_seed_stable_and_distinct():
    assert episode_seed(0, "ep0") == episode_seed(0, "ep0")
    assert episode_seed(0, "ep0") != episode_seed(1, "ep0")
    assert episode_seed(0, "ep0") != episode_seed(0, "ep1")
    assert 0 <= episode_seed(123, "x") < 2**31
    # frozen: changing the hash silently would change every published record
    assert episode_seed(0, "ep0") == 1593482073


def test_oracle_inprocess(tmp_path, fake_nav):
    res = evaluate(fake_nav.config(tmp_path / "run"), episode_set=fake_nav.episodes())
    assert res.ran == 6 and res.errors == 0
    assert [r["episode_id"] for r in res.records] == [f"ep{i}" for i in range(6)]
    for r in res.records:
        assert r["success"] is True and r["termination"] == "stop" and r["env_success"] is True
        assert r["privileged"] is True and r["failure_mode"] == "success"
        assert r["trajectory"][0][:3] == [0.0, 0.0, 0.0]
        assert len(r["trajectory"]) == r["steps"] + 1
        assert r["seed"] == episode_seed(0, r["episode_id"])
    # odd episodes start rotated by 30 deg: the oracle turns (11 rotations) first, SPL still 1
    assert all(r["spl"] == pytest.approx(1.0) for r in res.records)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["schema_version"] == R.RESULTS_SCHEMA_VERSION
    assert s["episodes"] == 6 and s["metrics"]["success"]["mean"] == 1.0
    assert s["metrics"]["success"]["ci95"] == pytest.approx([0.6097, 1.0], abs=1e-4)
    assert set(s["per_category"]) == {"Mug", "Apple", "Vase"}
    assert s["provenance"]["preset"]["name"] == "cow" and s["provenance"]["privileged"] is True
    md = (tmp_path / "run" / "summary.md").read_text()
    assert "preset: **cow**" in md and "max_steps=250" in md


def test_required_record_fields(tmp_path, fake_nav):
    res = evaluate(fake_nav.config(tmp_path / "run", episodes=2), episode_set=fake_nav.episodes())
    need = (
        "episode_id scene split task preset agent agent_options privileged seed success spl soft_spl "
        "distance_to_goal oracle_success trajectory_length steps termination error invalid_actions "
        "failure_mode shortest_path_length target_category target_position trajectory wall_time_s"
    ).split()
    lines = fake_nav.read_lines(tmp_path / "run" / "episodes.jsonl")
    assert len(lines) == 2 == len(res.records)
    for rec in lines:
        missing = [k for k in need if k not in rec]
        assert not missing
        assert len(rec["target_position"]) == 3
        assert all(len(p) == 5 for p in rec["trajectory"])


def test_garbage_actions_counted_and_run_goes_on(tmp_path, fake_nav):
    res = evaluate(
        fake_nav.config(tmp_path / "run", agent=fake_nav.policy("GarbagePolicy"), episodes=3),
        episode_set=fake_nav.episodes(),
    )
    assert len(res.records) == 3
    for r in res.records:
        junk = len(fake_nav.GarbagePolicy.JUNK)
        assert r["invalid_actions"] == junk
        assert r["steps"] == junk + 2 and r["termination"] == "stop"
        # invalid steps repeat the pose; the one valid RotateRight changes yaw
        assert all(p == r["trajectory"][0] for p in r["trajectory"][: junk + 1])
        assert r["privileged"] is False


def test_timeout_uses_preset_max_steps(tmp_path, fake_nav):
    config = fake_nav.config(
        tmp_path / "run", agent="random", agent_options={"include_stop": "false"}, episodes=1
    )
    (r,) = evaluate(config, episode_set=fake_nav.episodes()).records
    assert r["termination"] == "timeout" and r["steps"] == 250 and r["success"] is False
    assert r["failure_mode"] in ("exploration", "planning")


def test_policy_exception_ends_only_that_episode(tmp_path, fake_nav):
    config = fake_nav.config(tmp_path / "run", agent=fake_nav.policy("RaisingPolicy"))
    res = evaluate(config, episode_set=fake_nav.episodes())
    by_id = {r["episode_id"]: r for r in res.records}
    assert by_id["ep1"]["termination"] == "error" and "policy exploded" in by_id["ep1"]["error"]
    assert by_id["ep1"]["failure_mode"] == "error" and by_id["ep1"]["steps"] == 2
    assert all(r["termination"] == "stop" for k, r in by_id.items() if k != "ep1")
    assert res.summary["terminations"]["error"] == 1


def test_env_exception_recorded(tmp_path, fake_nav):
    res = evaluate(
        fake_nav.config(tmp_path / "run"), episode_set=fake_nav.episodes(["a", "boom", "b"])
    )
    by_id = {r["episode_id"]: r for r in res.records}
    assert by_id["boom"]["termination"] == "error"
    assert "simulated simulator failure" in by_id["boom"]["error"]
    assert by_id["a"]["success"] and by_id["b"]["success"]


def test_privileged_keys_hidden_from_plain_policy(tmp_path, fake_nav):
    # the fake env is made with privileged=False for this policy, but strip defensively anyway
    config = fake_nav.config(tmp_path / "run", agent=fake_nav.policy("PeekingPolicy"))
    res = evaluate(config, episode_set=fake_nav.episodes())
    assert all(r["termination"] == "stop" for r in res.records)


def test_bad_input_writes_nothing(tmp_path, fake_nav):
    out = tmp_path / "run"
    eps = fake_nav.episodes()
    with pytest.raises(EvalConfigError, match="no option 'bogus'"):
        evaluate(fake_nav.config(out, agent="forward", agent_options={"bogus": "1"}), eps)
    with pytest.raises(EvalConfigError, match="unknown policy 'nope'"):
        evaluate(fake_nav.config(out, agent="nope"), episode_set=eps)
    with pytest.raises(EvalConfigError, match="preset"):
        evaluate(fake_nav.config(out, preset="habitat"), episode_set=eps)
    with pytest.raises(EvalConfigError, match="--episodes"):
        evaluate(fake_nav.config(out, episodes=0), episode_set=eps)
    with pytest.raises(EvalConfigError, match=r"--episode-ids: \['nope'\]"):
        evaluate(fake_nav.config(out, episode_ids=["nope"]), episode_set=eps)
    eps.episodes[2]["task"] = "pointnav"
    with pytest.raises(EvalConfigError, match="episode 'ep2': no scorer for task 'pointnav'"):
        evaluate(fake_nav.config(out), episode_set=eps)
    assert not out.exists()


def test_episode_ids_select_in_split_order(tmp_path, fake_nav):
    eps = fake_nav.episodes()
    want = [eps.episodes[3]["id"], eps.episodes[1]["id"]]
    res = evaluate(fake_nav.config(tmp_path / "run", episode_ids=want), episode_set=eps)
    assert [r["episode_id"] for r in res.records] == [want[1], want[0]]


def test_existing_results_need_resume_and_same_config(tmp_path, fake_nav):
    out = tmp_path / "run"
    eps = fake_nav.episodes()
    evaluate(fake_nav.config(out, episodes=2), episode_set=eps)
    with pytest.raises(EvalConfigError, match="--resume"):
        evaluate(fake_nav.config(out, episodes=4), episode_set=eps)
    with pytest.raises(EvalConfigError, match="agent="):
        evaluate(fake_nav.config(out, agent="random", episodes=4, resume=True), episode_set=eps)
    with pytest.raises(EvalConfigError, match="seed_base="):
        evaluate(fake_nav.config(out, seed=5, episodes=4, resume=True), episode_set=eps)


def test_resume_after_kill_equals_uninterrupted(tmp_path, fake_nav):
    eps = fake_nav.episodes(n=8)
    full = evaluate(fake_nav.config(tmp_path / "full", agent="random"), episode_set=eps)
    part = tmp_path / "part"
    evaluate(fake_nav.config(part, agent="random"), episode_set=eps)
    fake_nav.truncate_after(part / "episodes.jsonl", 3)
    (part / "summary.json").unlink()
    res = evaluate(fake_nav.config(part, agent="random", resume=True), episode_set=eps)
    assert res.skipped == 3 and res.ran == 5
    assert fake_nav.strip_times(res.records) == fake_nav.strip_times(full.records)
    # the half line is gone: every line parses
    lines = (part / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 8 and all(json.loads(x) for x in lines)
    a = json.loads((tmp_path / "full" / "summary.json").read_text())
    b = json.loads((part / "summary.json").read_text())
    assert a["metrics"] == b["metrics"] and a["per_category"] == b["per_category"]


# --------------------------------------------------------------------------- the episode record


def test_episode_record_round_trip(tmp_path, fake_nav):
    evaluate(fake_nav.config(tmp_path / "on", episodes=2), episode_set=fake_nav.episodes())
    evaluate(fake_nav.config(tmp_path / "r2r", episodes=2), episode_set=fake_nav.r2r_episodes())
    for run in ("on", "r2r"):
        for line in fake_nav.read_lines(tmp_path / run / "episodes.jsonl"):
            record = EpisodeRecord.from_json(line)
            assert list(record.to_json().items()) == list(line.items())  # same keys, same order
            again = EpisodeRecord.from_json(json.loads(R.dumps(record.to_json())))
            assert again == record
    assert EpisodeRecord.from_json({**line, "schema_version": 1}) == record
    with pytest.raises(ValueError, match="schema_version 2"):
        EpisodeRecord.from_json({**line, "schema_version": 2})
    with pytest.raises(ValueError, match=r"unknown fields \['colour'\]"):
        EpisodeRecord.from_json({**line, "colour": "red"})
    with pytest.raises(ValueError, match="spl"):
        EpisodeRecord.from_json({k: v for k, v in line.items() if k != "spl"})


@pytest.mark.parametrize("r2r", [False, True], ids=["objectnav", "r2r"])
def test_error_records_have_the_keys_of_a_normal_record(tmp_path, fake_nav, r2r):
    eps = fake_nav.r2r_episodes() if r2r else fake_nav.episodes()
    config = fake_nav.config(tmp_path / "run", agent=fake_nav.policy("RaisingPolicy"))
    by_id = {r["episode_id"]: r for r in evaluate(config, episode_set=eps).records}
    assert by_id["ep1"]["termination"] == "error" and by_id["ep0"]["termination"] == "stop"
    setup = prepare(dataclasses.replace(config, out=tmp_path / "plan"), eps).setup
    crashed = crash_record(eps.episodes[2], 2, setup, "died").to_json()
    assert crashed["termination"] == "error" and crashed["trajectory"] == []
    assert list(by_id["ep1"]) == list(by_id["ep0"]) == list(crashed)
    assert crashed["distance_to_goal"] == eps.episodes[2]["shortest_path_length"]
    if r2r:
        assert crashed["ndtw"] == crashed["sdtw"] == by_id["ep1"]["sdtw"] == 0.0


def test_scorer_table_by_task_name():
    from vista_mani.envs.episodes.schema import TASKS

    assert set(SCORERS) == set(TASKS)
    assert scorer_for("langobjectnav").task_metrics == scorer_for("objectnav").task_metrics == ()
    assert [m.name for m in scorer_for("r2r").task_metrics] == ["ndtw", "sdtw"]
    with pytest.raises(UnknownTaskError, match=r"'pointnav' \(known tasks: objectnav, langobj"):
        scorer_for("pointnav")


# --------------------------------------------------------------------------- R2R scoring


def test_r2r_oracle_records_and_summary(tmp_path, fake_nav):
    res = evaluate(fake_nav.config(tmp_path / "run"), episode_set=fake_nav.r2r_episodes())
    assert res.errors == 0 and len(res.records) == 4
    for r in res.records:
        assert r["task"] == "r2r" and r["success"] is True and r["failure_mode"] == "success"
        assert r["ndtw"] == pytest.approx(1.0) and r["sdtw"] == pytest.approx(1.0)
        assert r["spl"] == pytest.approx(1.0) and r["oracle_success"] is True
        assert r["instruction"].startswith("walk ")
        assert r["reference_path"][0] == [0.0, 0.0, 0.0] and len(r["reference_path"][0]) == 3
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["metrics"]["ndtw"]["mean"] == pytest.approx(1.0) and s["metrics"]["ndtw"]["n"] == 4
    assert s["metrics"]["sdtw"]["mean"] == pytest.approx(1.0)
    md = (tmp_path / "run" / "summary.md").read_text()
    assert "## Path fidelity (R2R, threshold 3.0 m)" in md
    assert "ndtw (nDTW)" in md and "sdtw (SDTW)" in md


def test_r2r_success_is_geodesic_within_3m(tmp_path, fake_nav):
    """Stop at the start: success iff the goal is < 3.0 m away (strict); nDTW by hand."""
    es = fake_nav.r2r_episodes(n=1)
    ep = es.episodes[0]
    ep["id"] = "near"
    far = json.loads(json.dumps(ep))
    far.update({"id": "far", "shortest_path_length": 3.0, "goal_position": [3.0, 0.0, 0.0]})
    far["reference_path"] = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]
    es.episodes.append(far)
    config = fake_nav.config(tmp_path / "run", agent=fake_nav.policy("InstructionPolicy"))
    by_id = {r["episode_id"]: r for r in evaluate(config, episode_set=es).records}
    near, far_r = by_id["near"], by_id["far"]
    assert near["termination"] == "stop" and near["steps"] == 1
    # l = 0.25: stopping at the start (d = 0.25 < 3) succeeds, p = 0 <= l so SPL = 1
    assert near["success"] is True and near["spl"] == 1.0
    # d = 3.0 exactly fails; nDTW = exp(-DTW / (|R| * 3)), DTW = 0 + 3 (P = [0], R = [0, 3])
    assert far_r["success"] is False and far_r["failure_mode"] == "vision"
    assert far_r["oracle_success"] is False and far_r["sdtw"] == 0.0
    assert far_r["ndtw"] == pytest.approx(np.exp(-3.0 / (2 * 3.0)))


def test_objectnav_records_have_no_r2r_fields(tmp_path, fake_nav):
    res = evaluate(fake_nav.config(tmp_path / "run", episodes=2), episode_set=fake_nav.episodes())
    for r in res.records:
        assert not {"ndtw", "sdtw", "reference_path"} & set(r)
    assert "ndtw" not in res.summary["metrics"]


# --------------------------------------------------------------------------- the command line


def test_cli_eval_resume_and_report(tmp_path, capsys, fake_nav):
    from vista_mani.cli import main

    root = tmp_path / "data"
    fake_nav.write_split(root)
    out = tmp_path / "run"
    argv = [
        *"eval --split val --agent random --agent-opt include_stop=no --episodes 3".split(),
        *["--workers", "0", "--no-progress", "--env", fake_nav.ENV_ID],
        *["--out", str(out), "--dataset-root", str(root)],
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "preset: **cow**" in text and "3 episodes (3 run now" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["episodes"] == 3 and s["provenance"]["agent_options"] == {"include_stop": False}
    assert s["provenance"]["command_line"] == ["vista-mani", *argv]
    # same command again without --resume refuses, with it skips everything
    assert main(argv) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0
    assert "0 run now, 3 resumed" in capsys.readouterr().out
    assert main(["report", str(out), "--out", str(tmp_path / "report.md")]) == 0
    report = (tmp_path / "report.md").read_text()
    assert "| run | random (include_stop=False) | cow | val | 3 |" in report


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--agent", "nope"], "unknown policy 'nope'"),
        (["--agent-opt", "include_stop"], "expected key=value"),
        (["--agent-opt", "speed=3"], "no option 'speed'"),
        (["--preset", "habitat"], "preset 'habitat'"),
        (["--split", "nosuchsplit"], "nosuchsplit"),
    ],
)
def test_cli_bad_input_exits_nonzero_without_output(tmp_path, capsys, fake_nav, extra, needle):
    from vista_mani.cli import main

    root = tmp_path / "data"
    fake_nav.write_split(root)
    out = tmp_path / "run"
    argv = [
        *["eval", "--env", fake_nav.ENV_ID, "--agent", "random", "--workers", "0"],
        *["--out", str(out), "--dataset-root", str(root), "--no-progress", *extra],
    ]
    assert main(argv) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_cli_bad_episode_count(capsys):
    from vista_mani.cli import main

    with pytest.raises(SystemExit) as ei:
        main(["eval", "--out", "x", "--episodes", "0"])
    assert ei.value.code == 2 and "positive integer" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, needle",
    [
        ([], "eval"),
        (["eval"], "--agent-opt"),
        (["report"], "RUN_DIR"),
        (["agents"], "list"),
        (["agents", "list"], "entry-point"),
        (["datasets"], "generate"),
        (["datasets", "generate"], "--splits"),
        (["datasets", "verify"], "--root"),
    ],
)
def test_cli_help(capsys, argv, needle):
    from vista_mani.cli import main

    with pytest.raises(SystemExit) as ei:
        main([*argv, "--help"])
    assert ei.value.code == 0 and needle in capsys.readouterr().out


def test_cli_agents_list(capsys):
    from vista_mani.cli import main

    assert main(["agents", "list"]) == 0
    out = capsys.readouterr().out
    assert "oracle" in out and "[privileged]" in out and "random" in out and "forward" in out


def test_cli_datasets_delegate(monkeypatch):
    import sys
    import types

    from vista_mani.cli import main

    seen = {}
    fake = types.ModuleType("vista_mani.envs.episodes.gen.commands")
    fake.generate_cli = lambda args: (
        seen.setdefault("gen", (args.splits, args.root, args.workers)) and 0
    )
    fake.verify_cli = lambda args: 1
    monkeypatch.setitem(sys.modules, "vista_mani.envs.episodes.gen.commands", fake)
    argv = ["datasets", "generate", "--splits", "mini", "val", "--root", "/tmp/x", "--workers", "2"]
    assert main(argv) == 0
    assert seen["gen"] == (["mini", "val"], "/tmp/x", 2)
    assert main(["datasets", "verify"]) == 1
