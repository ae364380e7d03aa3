"""Hard negatives for the alignment filter (the localizer's false alarms) and the verification
measurement, on synthetic tables: no rendering, no shipped model."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from vista_mani.offline import paf_goal_data as G
from vista_mani.offline import paf_hard_negatives as H
from vista_mani.offline.paf_verification import auc, summarize
from vista_mani.paths import model_file

CLASSES = ["background", "Mug", "Apple", "Vase"]


def _pixels(n: int = 40, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pix = np.zeros((n, len(CLASSES)), np.int64)
    pix[:, 1:] = rng.integers(0, 2, (n, 3)) * rng.integers(50, 200, (n, 3))
    pix[np.arange(n), 1 + np.arange(n) % 3] = 0  # every frame misses a class (as the 24 do)
    pix[:, 0] = 1000
    return pix


def test_without_hard_negatives_the_plan_and_key_are_unchanged():
    pix, pool = _pixels(), np.arange(40)
    cfg = G.GoalDataConfig(train_samples=60)
    alarms = np.array([[3, 0], [5, 2]])
    with_alarms = G.plan("train", cfg, pix, pool, CLASSES, alarms)
    assert with_alarms == G.plan("train", cfg, pix, pool, CLASSES)
    assert not any(r["hard"] for r in with_alarms)
    d = G.data_key(cfg, {"backend": "x"}, "h")
    assert d == G.data_key(replace(cfg, hard_candidates=9), {"backend": "x"}, "h")
    # the shipped filter's goal data keeps its key: its replay reuses the same cache
    card = json.loads(model_file("paf.json").read_text())
    key = G.data_key(G.GoalDataConfig(), card["imagination"], card["data"]["manifest_hash"])
    assert key == card["data"]["goal_data_key"]


def test_hard_negatives_come_from_the_false_alarms(monkeypatch):
    pix, pool = _pixels(), np.arange(10, 40)
    alarms = np.array([[3, 0], [5, 2]])  # (k into pool, j into the object classes)
    cfg = G.GoalDataConfig(train_samples=200, hard_negative_prob=1.0)
    rows = G.plan("train", cfg, pix, pool, CLASSES, alarms)
    neg = [r for r in rows if not r["positive"]]
    assert neg and all(r["hard"] for r in neg)
    assert {(r["frame"], r["cls"]) for r in neg} == {(13, 1), (15, 3)}
    assert all(r["hard"] is False for r in rows if r["positive"])
    half = G.plan(
        "train",
        G.GoalDataConfig(train_samples=400, hard_negative_prob=0.5),
        pix,
        pool,
        CLASSES,
        alarms,
    )
    share = np.mean([r["hard"] for r in half if not r["positive"]])
    assert 0.35 < share < 0.65


def test_mining_keeps_detections_of_absent_classes_only(monkeypatch):
    pix = np.zeros((6, 4), np.int64)
    pix[:, 1] = [0, 90, 0, 0, 90, 0]  # Mug present in frames 1 and 4

    def fake(rgb, classes, weights=None):  # the localizer "fires" on Mug in every frame
        out = np.zeros((len(rgb), len(classes)), np.int64)
        out[:, list(classes).index(1)] = 30
        return out

    monkeypatch.setattr(H, "detections", fake)
    rgb = np.zeros((6, 8, 8, 3), np.uint8)
    pool = np.arange(6)
    rows = H.mine_false_alarms(rgb, pix, pool, np.arange(1, 4), 6, np.random.default_rng(0))
    assert sorted(map(tuple, rows.tolist())) == [(0, 0), (2, 0), (3, 0), (5, 0)]
    few = H.mine_false_alarms(rgb, pix, pool, np.arange(1, 4), 6, np.random.default_rng(0), 31)
    assert len(few) == 0  # 30 detected pixels < min_detect 31


def test_auc_and_summary():
    assert auc([1, 2, 3], [0, 0]) == 1.0 and auc([0], [0]) == 0.5
    assert np.isnan(auc([], [1]))
    ev = [
        {"kind": "true", "agreement": 0.9, "peak": 0.9},
        {"kind": "false", "agreement": 0.1, "peak": 0.95},
    ]
    s = summarize(ev)
    assert s["events"] == {"true": 1, "false": 1}
    assert s["agreement"]["auc"] == 1.0 and s["peak"]["auc"] == 0.0
    assert s["agreement"]["pass"]["0.35"] == {"true": 1.0, "false": 0.0}


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_the_cli_refuses_a_share_outside_0_1(bad):
    import argparse

    from vista_mani.offline import paf_train

    args = paf_train.add_arguments(argparse.ArgumentParser()).parse_args(
        ["--hard-negative-prob", str(bad)]
    )
    with pytest.raises(SystemExit, match="--hard-negative-prob: must be in"):
        paf_train.cli(args)
