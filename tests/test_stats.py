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
    is_rate,
    newcombe_paired_ci,
    paired_difference,
    per_group_summary,
    summarize,
    wilson_ci,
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


@pytest.mark.parametrize(
    "k,n,lo,hi",
    [  # Wilson score interval, z = 1.95996 (e.g. Newcombe 1998, Agresti & Coull 1998)
        (0, 6, 0.0, 0.390334),
        (6, 6, 0.609666, 1.0),
        (3, 6, 0.187616, 0.812384),
        (1, 10, 0.017876, 0.404150),
    ],
)
def test_wilson_known_values(k, n, lo, hi):
    assert wilson_ci(k, n) == pytest.approx((lo, hi), abs=1e-6)


def test_wilson_rejects_bad_counts():
    for k, n in ((0, 0), (7, 6), (-1, 6)):
        with pytest.raises(ValueError, match="wilson_ci"):
            wilson_ci(k, n)


def test_rates_get_wilson_and_continuous_metrics_the_bootstrap():
    recs = [{"success": False, "spl": 0.0, "steps": 1, "hit": np.bool_(False)} for _ in range(6)]
    s = summarize(recs, ["success", "spl", "steps", "hit"])["metrics"]
    # the bug: the percentile bootstrap said 0.0 [0.0, 0.0] at 0 / n
    assert s["success"]["ci95"] == pytest.approx([0.0, 0.390334], abs=1e-6)
    assert s["success"]["ci95"][1] > 0 and s["success"]["ci_method"] == "wilson"
    assert s["hit"]["ci_method"] == "wilson"  # booleans are a rate whatever the name
    assert s["spl"] == {"mean": 0.0, "ci95": [0.0, 0.0], "n": 6, "ci_method": "bootstrap"}
    assert s["steps"]["ci_method"] == "bootstrap"  # ints, not a rate name
    ints = summarize([{"success": v} for v in (1, 1, 1, 1, 1, 1)], ["success"])["metrics"]
    assert ints["success"]["ci95"] == pytest.approx([0.609666, 1.0], abs=1e-6)
    assert not is_rate([0.0, 0.5], "success") and not is_rate([], "success")


def test_paired_difference_of_a_continuous_metric():
    a = {f"e{i}": 0.1 * i for i in range(40)}
    b = {k: v + 0.2 + (0.05 if i % 2 else -0.05) for i, (k, v) in enumerate(a.items())}
    b["only_b"], a["only_a"], a["e3"] = 1.0, 1.0, math.nan  # unshared and invalid are dropped
    d = paired_difference(a, b, "spl")
    assert d["n"] == 39 and d["ci_method"] == "bootstrap"
    assert d["mean"] == pytest.approx(0.2 - 0.05 / 39, abs=1e-9)  # e3 (+0.05) dropped
    # pairing removes the spread between episodes: the interval is about +-0.05 / sqrt(n) wide
    assert 0.18 < d["ci95"][0] < d["mean"] < d["ci95"][1] < 0.22
    assert d == paired_difference(a, b, "spl")  # deterministic
    assert paired_difference({"x": 1.0}, {"y": 1.0}) == {
        "mean": None,
        "ci95": None,
        "n": 0,
        "ci_method": None,
    }


def test_paired_difference_of_a_rate_is_newcombe():
    # Fagerland, Lydersen & Laake (2017), ch. 8 (R package contingencytables, test-ch8.R):
    # the 2x2 table [[59, 6], [16, 80]] gives -0.0621 (95 % CI -0.1186 to -0.0046)
    row = [1] * 59 + [1] * 6 + [0] * 16 + [0] * 80
    col = [1] * 59 + [0] * 6 + [1] * 16 + [0] * 80
    assert newcombe_paired_ci(col, row) == pytest.approx((-0.1186, -0.0046), abs=1e-4)
    a = {str(i): bool(v) for i, v in enumerate(col)}
    b = {str(i): bool(v) for i, v in enumerate(row)}
    d = paired_difference(a, b, "success")
    assert d["ci_method"] == "newcombe" and d["n"] == 161
    assert d["mean"] == pytest.approx(-10 / 161) and d["ci95"] == pytest.approx(
        [-0.1186, -0.0046], abs=1e-4
    )
    # two runs failing the same 6 episodes: no difference seen, but not a zero-width interval
    same = paired_difference({str(i): False for i in range(6)}, {str(i): False for i in range(6)})
    assert same["mean"] == 0.0 and same["ci95"] == pytest.approx([-0.390334, 0.390334], abs=1e-6)


def _run(run_dir, successes, dataset="a" * 64, extra_ids=()):
    """A finished run folder: episodes.jsonl and summary.json of episodes e0.. with these outcomes."""
    from vista_mani.eval import results as R

    recs = [
        {
            "episode_id": f"e{i}",
            "target_category": "Mug",
            "success": bool(s),
            "spl": 0.8 * s,
            "soft_spl": 0.5 + 0.1 * s,
            "distance_to_goal": 2.0 - s,
            "termination": "stop",
        }
        for i, s in enumerate(successes)
    ] + [{"episode_id": x, "success": True, "spl": 1.0} for x in extra_ids]
    w = R.JsonlWriter(run_dir / R.EPISODES_FILE)
    for r in recs:
        w.write(r)
    w.close()
    prov = {"env_id": "VistaObjectNav-v1", "dataset_sha256": dataset, "preset": {"name": "cow"}}
    R.write_summary(run_dir, recs, prov)
    return run_dir


def test_report_pairs_runs_over_shared_episodes(tmp_path):
    from vista_mani.eval.pages.report import build_report

    a = _run(tmp_path / "a", [0, 0, 0, 0, 0, 0])
    b = _run(tmp_path / "b", [1, 1, 1, 0, 0, 0, 1, 1], extra_ids=["x"])  # e6, e7, x: only in b
    c = _run(tmp_path / "c", [1] * 6, dataset="b" * 64)
    text = build_report([a, b, c])
    assert "## Paired differences (run - a, over shared episodes)" in text
    # SR: 3 / 6 more, Newcombe's interval; SPL +0.4 by bootstrap; DTG -0.5
    row = next(line for line in text.splitlines() if line.startswith("| b - a |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "6"
    sr = stats_newcombe([0] * 6, [1, 1, 1, 0, 0, 0])
    assert cells[2] == f"+0.500 [{sr[0]:+.2f}, {sr[1]:+.2f}]" and sr[0] > 0
    assert cells[3].startswith("+0.400 [") and cells[5].startswith("-0.500 [")
    assert "c: not paired (different dataset sha256)." in text
    # the overview's SR interval at 0 / 6 is Wilson's, not [0.00, 0.00]
    assert "| a | ? | cow |  | 6 | 0.000 [0.00, 0.39] |" in text
    assert "Paired differences" not in build_report([a])


def stats_newcombe(a, b):
    return newcombe_paired_ci(a, b)
