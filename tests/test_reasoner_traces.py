"""``vista-mani train reasoner`` on a synthetic run folder over the real procedural scene train_000.

The labeller's point is that the expert is the *geodesically* nearest candidate, so the fixture
picks two navigable points where the Euclidean order and the geodesic order to the goal disagree
(a wall between), and writes them in the agent's start frame, as the agent does.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")
pytest.importorskip("peft")

from vista_mani.agents.vista.reasoning.base import (  # noqa: E402
    STAGES,
    Candidate,
    ReasoningInput,
    build_prompt,
    parse_response,
)
from vista_mani.offline import reasoner_traces as rt  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SCENE, TARGET = "train_000", "AlarmClock_00"
START = (0.5, 1.5, 90.0)  # the start pose (x, y, yaw) of train_000_AlarmClock_00


def world_to_start(xy: np.ndarray) -> list[list[float]]:
    x0, y0, yaw = START
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    d = np.asarray(xy, float) - [x0, y0]
    return [[float(c * a + s * b), float(-s * a + c * b)] for a, b in d]


@pytest.fixture(scope="module")
def disagreeing_points() -> tuple[np.ndarray, np.ndarray]:
    """(p_euclid, p_geo): p_euclid is Euclidean-nearer the goal region, p_geo geodesically nearer."""
    from vista_mani.envs.presets import get_preset

    gd = rt.GoalDistance(SCENE, TARGET, get_preset("cow").to_dict())
    field, frame = gd.field, gd.geom.frame
    goal_xy = frame.to_world(np.argwhere(field == 0.0))
    rows, cols = np.nonzero(np.isfinite(field))
    pick = np.arange(0, len(rows), 37)  # a deterministic, coarse sample of reachable cells
    xy = frame.to_world(np.stack([rows[pick], cols[pick]], 1))
    geo = field[rows[pick], cols[pick]]
    eu = np.min(np.linalg.norm(xy[:, None] - goal_xy[None, ::5], axis=2), axis=1)
    ratio = geo / np.maximum(eu, 1e-6)
    i = int(np.argmax(ratio))  # the most detoured point: behind a wall
    cand = np.flatnonzero((geo < geo[i] - 1.0) & (eu > eu[i] + 0.3))
    assert len(cand), "the scene has no detour to test with"
    j = int(cand[0])
    assert eu[i] < eu[j] and geo[i] > geo[j]
    return xy[i], xy[j]


def make_input(n: int, step: int) -> ReasoningInput:
    cands = tuple(
        Candidate(
            k,
            f"frontier {1.0 + i:.1f} m away, ahead (+0 deg), attention 0.{i}0, text evidence 0.00, "
            "commonsense +0.0",
            (
                ("attention", 0.1 * i),
                ("evidence", 0.0),
                ("commonsense", 0.0),
                ("distance_m", 1.0 + i),
                ("previous", 0.0),
            ),
        )
        for i, k in enumerate("ABCD"[:n])
    )
    return ReasoningInput(
        instruction="alarm clock",
        candidates=cands,
        attention="the mask highlights nothing in view",
        map=f"{n} frontiers; step {step}",
        history=("MoveAhead",),
        mode="dynamic",
        caption="a bedroom with an alarm clock",
    )


def write_run(root: Path, pts, split: str = "train", episodes: int = 1) -> Path:
    """A run folder: ``episodes`` copies of one episode, each with 3 decision rows (2 candidates:
    [p_euclid, p_geo]; 3 candidates: [p_geo, p_euclid, p_geo] to test the tie; 1 candidate) and a
    row without a decision."""
    p_eu, p_geo = pts
    (root / "traces").mkdir(parents=True)
    eps = []
    for e in range(episodes):
        eid = f"{SCENE}_{TARGET}_{e}"
        eps.append(
            {
                "episode_id": eid,
                "episode_index": e,
                "scene": SCENE,
                "split": split,
                "task": "objectnav",
                "preset": "cow",
                "agent": "vista",
                "target_instance_id": TARGET,
                "target_category": "AlarmClock",
                "trajectory": [[START[0], START[1], 0.0, START[2], 0.0]],
            }
        )
        rows = []
        for t, pts_t in enumerate([[p_eu, p_geo], [p_geo, p_eu, p_geo], [p_geo]]):
            inp = make_input(len(pts_t), t)
            rows.append(
                {
                    "t": t,
                    "choice": "A",
                    "probs": {},
                    "reasoning_input": asdict(inp),
                    "candidates_xy": world_to_start(np.array(pts_t)),
                }
            )
        rows.append({"t": 3, "reasoning_input": None, "candidates_xy": None})
        (root / "traces" / f"{eid}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (root / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in eps))
    (root / "summary.json").write_text(json.dumps({"provenance": {"split": split}}))
    return root


def test_expert_is_the_geodesically_nearest_candidate(tmp_path, disagreeing_points):
    run = write_run(tmp_path / "run", disagreeing_points)
    data = rt.collect_pairs([run])
    c = data["counts"]
    assert (c["decisions"], c["skipped_single_candidate"], c["pairs"]) == (3, 1, 2)
    two, three = data["pairs"]
    assert two["expert"] == "B"  # A is Euclidean-nearer the goal, B geodesically
    assert two["geodesic_m"]["A"] > two["geodesic_m"]["B"]
    assert three["expert"] == "A"  # A and C are the same point: the earlier key wins the tie


def test_val_run_is_refused(tmp_path, disagreeing_points):
    run = write_run(tmp_path / "valrun", disagreeing_points, split="val")
    with pytest.raises(rt.TraceError, match=r"valrun.*'val'.*train splits only"):
        rt.collect_pairs([run])


def test_pairs_parse_to_the_expert_key(tmp_path, disagreeing_points):
    run = write_run(tmp_path / "run", disagreeing_points)
    for p in rt.collect_pairs([run])["pairs"]:
        inp = rt.reasoning_input_from_dict(p["reasoning_input"])
        assert p["prompt"] == build_prompt(inp, cot=True)
        trace, choice = parse_response(p["response"], inp.keys)
        assert choice == p["expert"]
        assert set(trace) == set(STAGES) and all(trace.values())


def test_split_by_episode_is_deterministic():
    order = [f"r::e{i}" for i in range(10)]
    pairs = [{"run": "r", "episode_id": f"e{i}", "t": t} for i in range(10) for t in range(2)]
    train, val = rt.split_by_episode(pairs, order, 5)
    assert {p["episode_id"] for p in val} == {"e4", "e9"}
    assert len(train) == 16 and (train, val) == rt.split_by_episode(pairs, order, 5)


def test_train_and_ship_decision_end_to_end(tmp_path, disagreeing_points):
    run = write_run(tmp_path / "run", disagreeing_points, episodes=3)
    p = rt.add_arguments(argparse.ArgumentParser())
    ship, card = tmp_path / "ship", tmp_path / "card.json"
    argv = ["--runs", str(run), "--out", str(tmp_path / "out"), "--ship-dir", str(ship)]
    argv += ["--card", str(card), "--holdout-every", "3", "--full-steps", "2", "--lora-steps", "2"]
    args = p.parse_args(argv)
    assert rt.cli(args) == 0
    c = json.loads(card.read_text())
    m = c["metrics_heldout"]
    assert c["data"]["counts"]["train_pairs"] == 4 and c["data"]["counts"]["heldout_pairs"] == 2
    assert m["hf"]["n"] == m["rules"]["n"] == 2
    assert c["shipped"] == (m["hf"]["accuracy"] > m["rules"]["accuracy"]) == ship.is_dir()
    assert c["command"].startswith("vista-mani train reasoner --runs")
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["files"]["pairs_train.jsonl"]["rows"] == 4
