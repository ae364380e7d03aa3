"""Tests for vista_mani.eval.stats."""

import math

import numpy as np
import pytest

from vista_mani.eval.stats import (
    bootstrap_ci,
    failure_taxonomy,
    format_estimate,
    format_table,
    group_by,
    per_group_summary,
    summarize,
)


def test_bootstrap_ci_contains_mean_and_is_deterministic():
    x = np.random.default_rng(1).random(300)
    a = bootstrap_ci(x, seed=7)
    assert a == bootstrap_ci(x, seed=7)
    assert a != bootstrap_ci(x, seed=8)
    lo, hi = a
    assert lo < x.mean() < hi
    assert hi - lo < 0.2


def test_bootstrap_ci_edge_cases():
    assert bootstrap_ci([0.4]) == (0.4, 0.4)
    assert bootstrap_ci([1.0, 1.0, 1.0]) == (1.0, 1.0)
    with pytest.raises(ValueError, match="empty"):
        bootstrap_ci([])
    with pytest.raises(ValueError, match="NaN"):
        bootstrap_ci([1.0, math.nan])


def test_summarize_excludes_and_counts_invalid():
    recs = [
        {"spl": 0.5, "success": True},
        {"spl": math.nan, "success": False},
        {"spl": 1.0, "success": True},
        {"spl": math.inf, "success": np.bool_(True)},
        {"success": False},  # spl missing
        {"spl": None, "success": "yes"},  # None and non-numeric
    ]
    s = summarize(recs, ["spl", "success", "ndtw"])
    assert s["episodes"] == 6
    assert s["invalid"] == {"spl": 4, "success": 1, "ndtw": 6}
    assert s["metrics"]["spl"]["mean"] == pytest.approx(0.75)
    assert s["metrics"]["spl"]["n"] == 2
    assert s["metrics"]["success"]["mean"] == pytest.approx(3 / 5)  # booleans count as 0/1
    assert s["metrics"]["ndtw"] == {"mean": None, "ci95": None, "n": 0}
    for name in ("spl", "success"):
        m = s["metrics"][name]
        assert not math.isnan(m["mean"])
        assert m["ci95"][0] <= m["mean"] <= m["ci95"][1]


def test_group_by_and_per_group_summary():
    recs = [
        {"object_type": "Mug", "success": 1},
        {"object_type": "Apple", "success": 0},
        {"object_type": "Mug", "success": 0},
    ]
    g = group_by(recs, "object_type")
    assert list(g) == ["Apple", "Mug"]
    assert len(g["Mug"]) == 2
    pg = per_group_summary(recs, "object_type", ["success"])
    assert pg["Mug"]["metrics"]["success"]["mean"] == pytest.approx(0.5)
    assert pg["Apple"]["episodes"] == 1


def test_failure_taxonomy():
    modes = ["success", "success", "exploration", "planning", "vision", "vision", "vision", "error"]
    recs = [{"failure_mode": m} for m in modes] + [{}]
    t = failure_taxonomy(recs)
    assert t["vision"] == {"count": 3, "fraction": pytest.approx(3 / 9)}
    assert t["success"]["count"] == 2
    assert t["unknown"]["count"] == 1
    assert sum(v["count"] for v in t.values()) == 9
    assert sum(v["fraction"] for v in t.values()) == pytest.approx(1.0)
    empty = failure_taxonomy([])
    assert set(empty) == {"success", "exploration", "planning", "vision", "error"}
    assert all(v == {"count": 0, "fraction": 0.0} for v in empty.values())


def test_format_table():
    entry = {"mean": 0.5321, "ci95": [0.4912, 0.5688], "n": 100}
    assert format_estimate(entry) == "0.532 [0.49, 0.57]"
    assert format_estimate({"mean": None, "ci95": None, "n": 0}) == "n/a"
    rows = [{"category": "Mug", "episodes": 100, "spl": entry, "sr": 0.25}, {"category": "A|B"}]
    out = format_table(rows, ["category", "episodes", "spl", "sr"])
    lines = out.strip().split("\n")
    assert lines[0] == "| category | episodes | spl | sr |"
    assert lines[1] == "|---|---|---|---|"
    assert lines[2] == "| Mug | 100 | 0.532 [0.49, 0.57] | 0.250 |"
    assert lines[3] == "| A\\|B |  |  |  |"
