"""Runner tests.

The fast ones use a tiny gymnasium stand-in for the environment (a straight corridor, defined here and
registered as ``<this module>:FakeNav-v0`` so spawned workers can import it). The ``render`` ones run
the real ``VistaObjectNav-v1`` on the ``mini`` split.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

from vista_mani.agents import BasePolicy
from vista_mani.eval import results as R
from vista_mani.eval.run.runner import EvalConfig, EvalConfigError, episode_seed, evaluate

ACTIONS = ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Stop")


# --------------------------------------------------------------------------- a fake environment


class FakeNav(gym.Env):
    """Corridor along +x. The winning region is x >= l (l = shortest_path_length); the target sits at
    x = l + 0.75, so the horizontal distance is < 1.0 exactly in the winning region. Episode id
    "crash" kills the process at reset, "boom" makes env.step raise."""

    def __init__(self, preset="cow", split="val", privileged=False, width=None, height=None):
        self.privileged = privileged
        self.action_space = gym.spaces.Discrete(6)
        self.observation_space = gym.spaces.Dict(
            {"rgb": gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)}
        )

    def _obs(self):
        v = int(self.x * 40) % 256
        obs = {
            "rgb": np.full((8, 8, 3), v, np.uint8),
            "depth": np.full((8, 8), self.tx - self.x, np.float32),
            "intrinsics": np.eye(3, dtype=np.float32),
            "camera_pose": np.eye(4, dtype=np.float32),
            "horizon": np.float32(0.0),
        }
        if self.privileged:
            if self.yaw != 0:
                a = 1
            elif self.x < self.l - 1e-9:
                a = 0
            else:
                a = 5
            obs["oracle_action"] = np.int64(a)
            obs["agent_pose"] = np.array([self.x, 0, 0, self.yaw, 0], np.float32)
        return obs

    def _info(self, stopped=False, ok=True):
        hd = self.tx - self.x
        visible = self.yaw == 0 and hd < 2.0
        return {
            "success": bool(stopped and visible and hd < 1.0),
            "stopped": stopped,
            "action_success": ok,
            "agent_pose": np.array([self.x, 0.0, 0.0, self.yaw, 0.0], np.float32),
            "distance_to_goal": max(0.0, self.l - self.x),
            "horizontal_distance": hd,
            "target_visible": visible,
            "target_pixels": 10 if visible else 0,
            "target_in_view": visible,
            "elapsed_steps": self.t,
        }

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        ep = options["episode"]
        self.ep = ep
        if ep["id"] == "crash":
            os._exit(3)
        self.l = float(ep["shortest_path_length"])
        self.tx = self.l + 0.75
        self.x, self.yaw, self.t = 0.0, int(ep.get("initial_orientation", 0)), 0
        return self._obs(), self._info()

    def step(self, action):
        if self.ep["id"] == "boom":
            raise RuntimeError("simulated simulator failure")
        self.t += 1
        ok = True
        a = int(action)
        if a == 0:
            if self.yaw == 0 and self.x + 0.25 <= self.tx - 0.25 + 1e-9:
                self.x = round(self.x + 0.25, 6)
            else:
                ok = False
        elif a in (1, 2):
            self.yaw = (self.yaw + (30 if a == 1 else -30)) % 360
        stopped = a == 5
        return self._obs(), 0.0, stopped, False, self._info(stopped, ok)


if "FakeNav-v0" not in gym.registry:
    gym.register("FakeNav-v0", entry_point=FakeNav, disable_env_checker=True)
FAKE_ENV = f"{__name__}:FakeNav-v0"
HERE = __name__


def fake_episodes(ids=None, n=6):
    ids = ids or [f"ep{i}" for i in range(n)]
    eps = []
    for i, eid in enumerate(ids):
        eps.append(
            {
                "id": eid,
                "scene": f"scene{i % 2}",
                "split": "val",
                "task": "objectnav",
                "object_type": ["Mug", "Apple", "Vase"][i % 3],
                "target_instance_id": f"t{i}",
                "target_position": [0.75 + 0.25 * (i + 1), 0.0, 0.5],
                "initial_position": {"x": 0.0, "y": 0.0, "z": 0.0},
                "initial_orientation": 0 if i % 2 == 0 else 30,
                "initial_horizon": 0,
                "shortest_path": [{"x": 0.0, "y": 0.0, "z": 0.0}],
                "shortest_path_length": 0.25 * (i + 1),
            }
        )
    return SimpleNamespace(episodes=eps, sha256="f" * 64, split="val")


def cfg(out, **kw):
    base = dict(out=out, env_id=FAKE_ENV, split="val", agent="oracle", workers=0, progress=False)
    base.update(kw)
    return EvalConfig(**base)


def strip_times(records):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


# --------------------------------------------------------------------------- policies for the tests


class GarbagePolicy(BasePolicy):
    """Returns junk, then one valid action, then Stop."""

    JUNK = [None, "Jump", 17, -1, 2.5, "stop", {"a": 1}, True]

    def reset(self, task):
        super().reset(task)
        self.t = 0

    def act(self, observation):
        self.t += 1
        if self.t <= len(self.JUNK):
            return self.JUNK[self.t - 1]
        return np.int64(2) if self.t == len(self.JUNK) + 1 else "Stop"


class RaisingPolicy(BasePolicy):
    """Raises on episode ``raise_on`` after two steps, otherwise turns twice and stops."""

    def __init__(self, raise_on: str = "ep1"):
        self.raise_on = raise_on

    def reset(self, task):
        super().reset(task)
        self.eid, self.t = task.episode_id, 0

    def act(self, observation):
        self.t += 1
        if self.eid == self.raise_on and self.t > 2:
            raise ValueError("policy exploded")
        return "RotateLeft" if self.t <= 2 else "Stop"


class PeekingPolicy(BasePolicy):
    """Non-privileged: fails loudly if it ever sees a privileged key."""

    def act(self, observation):
        leaked = {"segmentation", "target_mask", "agent_pose", "oracle_action"} & set(observation)
        if leaked:
            raise AssertionError(f"privileged keys leaked: {sorted(leaked)}")
        return "Stop"


# --------------------------------------------------------------------------- fast tests


def test_episode_seed_stable_and_distinct():
    assert episode_seed(0, "ep0") == episode_seed(0, "ep0")
    assert episode_seed(0, "ep0") != episode_seed(1, "ep0")
    assert episode_seed(0, "ep0") != episode_seed(0, "ep1")
    assert 0 <= episode_seed(123, "x") < 2**31
    # frozen: changing the hash silently would change every published record
    assert episode_seed(0, "ep0") == 1593482073


def test_oracle_inprocess(tmp_path):
    res = evaluate(cfg(tmp_path / "run"), episode_set=fake_episodes())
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
    assert s["metrics"]["success"]["ci95"] == [1.0, 1.0]
    assert set(s["per_category"]) == {"Mug", "Apple", "Vase"}
    assert s["provenance"]["preset"]["name"] == "cow" and s["provenance"]["privileged"] is True
    md = (tmp_path / "run" / "summary.md").read_text()
    assert "preset: **cow**" in md and "max_steps=250" in md


def test_required_record_fields(tmp_path):
    res = evaluate(cfg(tmp_path / "run", episodes=2), episode_set=fake_episodes())
    need = (
        "episode_id scene split task preset agent agent_options privileged seed success spl soft_spl "
        "distance_to_goal oracle_success trajectory_length steps termination error invalid_actions "
        "failure_mode shortest_path_length target_category target_position trajectory wall_time_s"
    ).split()
    lines = (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 2 == len(res.records)
    for line in lines:
        rec = json.loads(line)
        missing = [k for k in need if k not in rec]
        assert not missing
        assert len(rec["target_position"]) == 3
        assert all(len(p) == 5 for p in rec["trajectory"])


def test_garbage_actions_counted_and_run_goes_on(tmp_path):
    res = evaluate(
        cfg(tmp_path / "run", agent=f"{HERE}:GarbagePolicy", episodes=3),
        episode_set=fake_episodes(),
    )
    assert len(res.records) == 3
    for r in res.records:
        junk = len(GarbagePolicy.JUNK)
        assert r["invalid_actions"] == junk
        assert r["steps"] == junk + 2 and r["termination"] == "stop"
        # invalid steps repeat the pose; the one valid RotateRight changes yaw
        assert all(p == r["trajectory"][0] for p in r["trajectory"][: junk + 1])
        assert r["privileged"] is False


def test_timeout_uses_preset_max_steps(tmp_path):
    res = evaluate(
        cfg(tmp_path / "run", agent="random", agent_options={"include_stop": "false"}, episodes=1),
        episode_set=fake_episodes(),
    )
    (r,) = res.records
    assert r["termination"] == "timeout" and r["steps"] == 250 and r["success"] is False
    assert r["failure_mode"] in ("exploration", "planning")


def test_policy_exception_ends_only_that_episode(tmp_path):
    res = evaluate(
        cfg(tmp_path / "run", agent=f"{HERE}:RaisingPolicy"), episode_set=fake_episodes()
    )
    by_id = {r["episode_id"]: r for r in res.records}
    assert by_id["ep1"]["termination"] == "error" and "policy exploded" in by_id["ep1"]["error"]
    assert by_id["ep1"]["failure_mode"] == "error" and by_id["ep1"]["steps"] == 2
    assert all(r["termination"] == "stop" for k, r in by_id.items() if k != "ep1")
    assert res.summary["terminations"]["error"] == 1


def test_env_exception_recorded(tmp_path):
    res = evaluate(cfg(tmp_path / "run"), episode_set=fake_episodes(["a", "boom", "b"]))
    by_id = {r["episode_id"]: r for r in res.records}
    assert (
        by_id["boom"]["termination"] == "error"
        and "simulated simulator failure" in by_id["boom"]["error"]
    )
    assert by_id["a"]["success"] and by_id["b"]["success"]


def test_privileged_keys_hidden_from_plain_policy(tmp_path):
    # the fake env is made with privileged=False for this policy, but strip defensively anyway
    res = evaluate(
        cfg(tmp_path / "run", agent=f"{HERE}:PeekingPolicy"), episode_set=fake_episodes()
    )
    assert all(r["termination"] == "stop" for r in res.records)


def test_bad_input_writes_nothing(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(EvalConfigError, match="no option 'bogus'"):
        evaluate(
            cfg(out, agent="forward", agent_options={"bogus": "1"}), episode_set=fake_episodes()
        )
    with pytest.raises(EvalConfigError, match="unknown policy 'nope'"):
        evaluate(cfg(out, agent="nope"), episode_set=fake_episodes())
    with pytest.raises(EvalConfigError, match="preset"):
        evaluate(cfg(out, preset="habitat"), episode_set=fake_episodes())
    with pytest.raises(EvalConfigError, match="--episodes"):
        evaluate(cfg(out, episodes=0), episode_set=fake_episodes())
    with pytest.raises(EvalConfigError, match=r"--episode-ids: \['nope'\]"):
        evaluate(cfg(out, episode_ids=["nope"]), episode_set=fake_episodes())
    assert not out.exists()


def test_episode_ids_select_in_split_order(tmp_path):
    eps = fake_episodes()
    want = [eps.episodes[3]["id"], eps.episodes[1]["id"]]
    res = evaluate(cfg(tmp_path / "run", episode_ids=want), episode_set=eps)
    assert [r["episode_id"] for r in res.records] == [want[1], want[0]]


def test_existing_results_need_resume_and_same_config(tmp_path):
    out = tmp_path / "run"
    evaluate(cfg(out, episodes=2), episode_set=fake_episodes())
    with pytest.raises(EvalConfigError, match="--resume"):
        evaluate(cfg(out, episodes=4), episode_set=fake_episodes())
    with pytest.raises(EvalConfigError, match="agent="):
        evaluate(cfg(out, agent="random", episodes=4, resume=True), episode_set=fake_episodes())
    with pytest.raises(EvalConfigError, match="seed_base="):
        evaluate(cfg(out, seed=5, episodes=4, resume=True), episode_set=fake_episodes())


def _truncate_after(path: Path, k: int) -> None:
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(b"".join(lines[:k]) + lines[k][: len(lines[k]) // 2])


def test_resume_after_kill_equals_uninterrupted(tmp_path):
    eps = fake_episodes(n=8)
    full = evaluate(cfg(tmp_path / "full", agent="random"), episode_set=eps)
    part = tmp_path / "part"
    evaluate(cfg(part, agent="random"), episode_set=eps)
    _truncate_after(part / "episodes.jsonl", 3)
    (part / "summary.json").unlink()
    res = evaluate(cfg(part, agent="random", resume=True), episode_set=eps)
    assert res.skipped == 3 and res.ran == 5
    assert strip_times(res.records) == strip_times(full.records)
    # the half line is gone: every line parses
    lines = (part / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 8 and all(json.loads(x) for x in lines)
    a = json.loads((tmp_path / "full" / "summary.json").read_text())
    b = json.loads((part / "summary.json").read_text())
    assert a["metrics"] == b["metrics"] and a["per_category"] == b["per_category"]


def test_workers_spawned_match_inprocess(tmp_path):
    eps = fake_episodes(n=6)
    ref = evaluate(cfg(tmp_path / "w0", agent="forward"), episode_set=eps)
    w2 = evaluate(cfg(tmp_path / "w2", agent="forward", workers=2), episode_set=eps)
    assert strip_times(w2.records) == strip_times(ref.records)


def test_worker_crash_is_reported_and_run_goes_on(tmp_path, capfd):
    eps = fake_episodes(["a", "crash", "b", "c"])
    res = evaluate(cfg(tmp_path / "run", workers=1), episode_set=eps)
    by_id = {r["episode_id"]: r for r in res.records}
    assert set(by_id) == {"a", "crash", "b", "c"}
    assert by_id["crash"]["termination"] == "error"
    assert "exit code 3" in by_id["crash"]["error"]
    assert res.worker_crashes == 1
    assert all(by_id[k]["success"] for k in "abc")
    assert "died with exit code 3" in capfd.readouterr().err


def test_worker_start_failure_is_an_error(tmp_path):
    from vista_mani.eval.run.runner import WorkerStartError

    with pytest.raises(WorkerStartError, match="could not start"):
        evaluate(
            cfg(tmp_path / "run", env_id=f"{HERE}:NoSuchEnv-v0", workers=1),
            episode_set=fake_episodes(),
        )
    assert not (tmp_path / "run" / "episodes.jsonl").exists()


# --------------------------------------------------------------------------- the real environment

MINI_N = 4


def _real_env_or_skip():
    """The committed mini split; a missing data set is a failure, not a skip."""
    from vista_mani.envs.episodes.io import load_split

    return load_split("mini")


def real_cfg(out, **kw):
    base = dict(out=out, split="mini", agent="oracle", workers=1, progress=False)
    base.update(kw)
    return EvalConfig(**base)


@pytest.mark.render
def test_real_oracle_mini_success(tmp_path):
    es = _real_env_or_skip()
    res = evaluate(real_cfg(tmp_path / "run"))
    assert res.summary["episodes"] == len(es.episodes)
    bad = [(r["episode_id"], r["termination"], r["error"]) for r in res.records if not r["success"]]
    assert not bad
    assert res.summary["metrics"]["success"]["mean"] == 1.0
    assert all(r["env_success"] is True for r in res.records)


@pytest.mark.render
def test_real_workers_1_vs_2_identical(tmp_path):
    _real_env_or_skip()
    a = evaluate(real_cfg(tmp_path / "w1", agent="forward", episodes=MINI_N))
    b = evaluate(real_cfg(tmp_path / "w2", agent="forward", episodes=MINI_N, workers=2))
    assert strip_times(a.records) == strip_times(b.records)


@pytest.mark.render
def test_real_kill_and_resume(tmp_path):
    _real_env_or_skip()
    full = evaluate(real_cfg(tmp_path / "full", agent="random", episodes=MINI_N))
    part = tmp_path / "part"
    shutil.copytree(tmp_path / "full", part)
    _truncate_after(part / "episodes.jsonl", 2)
    (part / "summary.json").unlink()
    res = evaluate(real_cfg(part, agent="random", episodes=MINI_N, resume=True))
    assert res.skipped == 2 and res.ran == MINI_N - 2
    assert strip_times(res.records) == strip_times(full.records)


@pytest.mark.render
def test_real_bad_policies_do_not_kill_run(tmp_path):
    es = _real_env_or_skip()
    g = evaluate(real_cfg(tmp_path / "g", agent=f"{HERE}:GarbagePolicy", episodes=2))
    assert all(r["invalid_actions"] == len(GarbagePolicy.JUNK) for r in g.records)
    victim = es.episodes[1]["id"]
    r = evaluate(
        real_cfg(
            tmp_path / "r",
            agent=f"{HERE}:RaisingPolicy",
            agent_options={"raise_on": victim},
            episodes=3,
        )
    )
    terms = {x["episode_id"]: x["termination"] for x in r.records}
    assert len(terms) == 3 and terms.pop(victim) == "error"
    assert set(terms.values()) == {"stop"}


# --------------------------------------------------------------------------- the command line


def _write_fake_split(root: Path, n=4):
    from vista_mani.envs.episodes.io import write_split

    write_split(root / "objectnav" / "val.jsonl.gz", fake_episodes(n=n).episodes)


def test_cli_eval_resume_and_report(tmp_path, capsys):
    from vista_mani.cli import main

    root = tmp_path / "data"
    _write_fake_split(root)
    out = tmp_path / "run"
    argv = ["eval", "--env", FAKE_ENV, "--split", "val", "--agent", "random", "--agent-opt", "include_stop=no",
            "--episodes", "3", "--workers", "0", "--out", str(out), "--dataset-root", str(root), "--no-progress"]  # fmt: skip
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
    assert (
        "| run | random (include_stop=False) | cow | val | 3 |"
        in (tmp_path / "report.md").read_text()
    )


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
def test_cli_bad_input_exits_nonzero_without_output(tmp_path, capsys, extra, needle):
    from vista_mani.cli import main

    root = tmp_path / "data"
    _write_fake_split(root)
    out = tmp_path / "run"
    argv = ["eval", "--env", FAKE_ENV, "--agent", "random", "--workers", "0", "--out", str(out),
            "--dataset-root", str(root), "--no-progress", *extra]  # fmt: skip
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
    fake = types.ModuleType("vista_mani.envs.episodes.gen.objectnav")
    fake.generate_cli = lambda args: (
        seen.setdefault("gen", (args.splits, args.root, args.workers)) and 0
    )
    fake.verify_cli = lambda args: 1
    monkeypatch.setitem(sys.modules, "vista_mani.envs.episodes.gen.objectnav", fake)
    assert (
        main(
            [
                "datasets",
                "generate",
                "--splits",
                "mini",
                "val",
                "--root",
                "/tmp/x",
                "--workers",
                "2",
            ]
        )
        == 0
    )
    assert seen["gen"] == (["mini", "val"], "/tmp/x", 2)
    assert main(["datasets", "verify"]) == 1


# --------------------------------------------------------------------------- R2R scoring (fake env)


def fake_r2r_episodes(n=4):
    """R2R-task episodes on the fake corridor: the goal is x = l; the reference path is the lattice
    points the fake oracle walks, so its nDTW is exactly 1."""
    es = fake_episodes(n=n)
    for i, ep in enumerate(es.episodes):
        l_ = ep["shortest_path_length"]
        k = int(round(l_ / 0.25))
        ep.update(
            {
                "task": "r2r",
                "object_type": "route",
                "target_instance_id": "",
                "goal_position": [l_, 0.0, 0.0],
                "reference_path": [[0.25 * j, 0.0, 0.0] for j in range(k + 1)],
                "instruction": f"walk {l_} m along the corridor ({i})",
            }
        )
        ep["instructions"] = [ep["instruction"]] * 3
    return es


class InstructionPolicy(BasePolicy):
    """Checks that the instruction arrives in reset and in every observation; then stops at once."""

    def reset(self, task):
        super().reset(task)
        assert task.task == "r2r" and task.instruction.startswith("walk ")
        self.instruction = task.instruction

    def act(self, observation):
        assert observation["instruction"] == self.instruction
        return "Stop"


def test_r2r_oracle_records_and_summary(tmp_path):
    res = evaluate(cfg(tmp_path / "run"), episode_set=fake_r2r_episodes())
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
    assert "ndtw (nDTW)" in md and "sdtw (SDTW)" in md


def test_r2r_success_is_geodesic_within_3m(tmp_path):
    """Stop at the start: success iff the goal is < 3.0 m away (strict); nDTW by hand."""
    es = fake_r2r_episodes(n=1)
    ep = es.episodes[0]
    ep["id"] = "near"
    far = json.loads(json.dumps(ep))
    far.update({"id": "far", "shortest_path_length": 3.0, "goal_position": [3.0, 0.0, 0.0]})
    far["reference_path"] = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]
    es.episodes.append(far)
    res = evaluate(cfg(tmp_path / "run", agent=f"{HERE}:InstructionPolicy"), episode_set=es)
    by_id = {r["episode_id"]: r for r in res.records}
    near, far_r = by_id["near"], by_id["far"]
    assert near["termination"] == "stop" and near["steps"] == 1
    # l = 0.25: stopping at the start (d = 0.25 < 3) succeeds, p = 0 <= l so SPL = 1
    assert near["success"] is True and near["spl"] == 1.0
    # d = 3.0 exactly fails; nDTW = exp(-DTW / (|R| * 3)), DTW = 0 + 3 (P = [0], R = [0, 3])
    assert far_r["success"] is False and far_r["failure_mode"] == "vision"
    assert far_r["oracle_success"] is False and far_r["sdtw"] == 0.0
    assert far_r["ndtw"] == pytest.approx(np.exp(-3.0 / (2 * 3.0)))


def test_objectnav_records_have_no_r2r_fields(tmp_path):
    res = evaluate(cfg(tmp_path / "run", episodes=2), episode_set=fake_episodes())
    for r in res.records:
        assert not {"ndtw", "sdtw", "reference_path"} & set(r)
    assert "ndtw" not in res.summary["metrics"]
