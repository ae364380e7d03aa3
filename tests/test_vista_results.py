"""``vista-mani results vista`` page building from run folders (no simulation: synthetic records)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vista_mani.envs.scenes.splits import LANG_SPLITS
from vista_mani.eval.pages.runs import read_records
from vista_mani.eval.pages.tables import format_ci, markdown_table, not_run_row
from vista_mani.eval.pages.vista.command import build_page
from vista_mani.eval.pages.vista.model import (
    BUCKET_NAMES,
    PairedDiff,
    bucket_of,
    build_results,
    by_bucket,
    differ,
    paired,
    paired_diff,
    showcase_ids,
)
from vista_mani.eval.pages.vista.plan import (
    ABLATIONS,
    BASELINES,
    COW_LEARNED,
    ORACLE,
    VISTA,
    VISTA_HF,
    Plan,
    val_variants,
)
from vista_mani.eval.pages.vista.render import render_markdown, verdict


def _records(n: int, split: str, success_rate: float, seed: int, r2r: bool = False) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        s = bool(rng.random() < success_rate)
        rec = {
            "episode_id": f"{split}_{i:03d}",
            "episode_index": i,
            "scene": f"val_{i % 5:03d}",
            "split": split,
            "target_category": ["Apple", "Mug", "Vase"][i % 3],
            "instruction": "Stop beside the sofa." if r2r else None,
            "shortest_path_length": float(1 + (i % 8)),
            "success": s,
            "spl": 0.7 if s else 0.0,
            "distance_to_goal": 0.5 if s else 3.0,
            "trajectory_length": 5.0,
            "failure_mode": "success" if s else "vision",
            "steps": 20,
            "wall_time_s": 2.0,
            "video": None,
        }
        if r2r:
            rec.update(ndtw=0.5, sdtw=0.5 if s else 0.0)
        out.append(rec)
    return out


def _trace_row(t: int) -> dict:
    decision = t == 1  # one frontier decision per episode
    return {
        "t": t,
        "mode": "static" if t % 2 else "dynamic",
        "u": 0.3,
        "s": 0.6,
        "caption": "a kitchen with an apple",
        "attention": "the mask highlights nothing",
        "agent_mode": "explore",
        "reasoning": "goal grounding: x\nanswer: A" if decision else None,
        "choice": "A" if decision else None,
        "probs": {"A": 0.7, "B": 0.3} if decision else None,
        "reasoning_input": {"candidates": [{"key": "A", "description": "left"}]}
        if decision
        else None,
        "action": "MoveAhead",
        "latency_ms": {"localizer": 5.0, "filter": 10.0, "total": 40.0},
    }


def _write(root: Path, slug: str, split: str, recs: list[dict], trace: bool = False) -> None:
    d = root / slug / split
    d.mkdir(parents=True, exist_ok=True)
    (d / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    if trace:
        (d / "traces").mkdir(exist_ok=True)
        for r in recs:
            rows = [_trace_row(t) for t in range(r["steps"])]
            (d / "traces" / f"{r['episode_id']}.jsonl").write_text(
                "".join(json.dumps(x) + "\n" for x in rows)
            )


@pytest.fixture
def runs(tmp_path: Path) -> Path:
    root = tmp_path / "runs"
    _write(root, "vista", "val", _records(12, "val", 0.8, 1), trace=True)
    for k, a in enumerate(ABLATIONS):
        _write(root, a.slug, "val", _records(8, "val", 0.4, 10 + k))
    # baselines hold MORE episodes than VISTA ran: the page must pair them to VISTA's 12
    _write(root, "cow_learned", "val", _records(30, "val", 0.1, 3))
    _write(root, "cow_gt", "val", _records(30, "val", 1.0, 4))
    _write(root, "vista", "val_unseen", _records(6, "val_unseen", 0.5, 5, r2r=True))
    _write(root, "oracle", "val_unseen", _records(6, "val_unseen", 1.0, 6, r2r=True))
    show = _records(2, "val", 1.0, 7)
    _write(root, "vista_showcase", "val", show, trace=True)
    return root


def test_page_pairs_baselines_and_reports_verdicts(runs: Path, tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    md = build_page(runs, Plan(objectnav=12, ablation=8, lang=0, r2r=6, r2r_ablation=0), docs)
    # paired: the baseline rows count VISTA's 12 episodes, not their own 30
    row = next(ln for ln in md.splitlines() if ln.startswith("| CoW + learned localizer |"))
    assert row.split("|")[2].strip() == "12"
    assert "VISTA - CoW + learned localizer, SR" in md and "better" in md
    assert "### Ablations (first 8 val episodes, paired)" in md
    same, moved = {"trajectory": [[0, 0]]}, {"trajectory": []}
    assert differ([same] * 2, [same, moved]) == 1
    # the seven Pasture splits, and the hf-reasoner row when a fine-tuned reasoner is shipped
    assert md.count("not run yet") == 7 + (VISTA_HF in val_variants())
    assert "| oracle [privileged] | 6 |" in md
    assert "decisions/s" in md and "| localizer | 5.0 |" in md
    assert (docs / "figures" / "vista_ablations.png").stat().st_size > 1000
    assert (docs / "figures" / "vista_success_vs_path_length.png").stat().st_size > 1000
    page = (docs / "episodes" / "val_000.md").read_text()
    assert "## Reasoning at each frontier decision" in page and "answer: A" in page
    assert "[episodes/val_000.md]" not in md and "(episodes/val_000.md)" in md
    assert "VISTA | 13.26 | 2.92 | 77.8 | 68.3" in md  # the seed's numbers, in their own block


def test_paired_diff_and_verdict() -> None:
    a = [{"success": 1.0}] * 10
    b = [{"success": 0.0}] * 5 + [{"success": 1.0}] * 5
    diff = paired_diff(a, b, "success")
    assert diff.mean == pytest.approx(50.0) and diff.lo > 0
    assert verdict(diff, "x").startswith("x: **+50.0 points** [+") and "better" in verdict(
        diff, "x"
    )
    assert verdict(PairedDiff(1.0, -2.0, 3.0), "x") == (
        "x: +1.0 points [-2.0, +3.0], not distinguishable"
    )
    assert paired([{"episode_id": "a"}], ["a", "b"]) is None
    assert [bucket_of(x) for x in (0.5, 3, 5, 9)] == BUCKET_NAMES


def test_results_model_from_fake_runs(runs: Path, tmp_path: Path) -> None:
    """The model alone (no Markdown): paired rows, ablation counts, missing sections."""
    plan = Plan(objectnav=12, ablation=8, lang=0, r2r=6, r2r_ablation=4)
    res = build_results(runs, plan, tmp_path / "docs")
    on = res.objectnav
    assert on is not None and on.vista.n == 12
    # only the baselines with every VISTA episode are rows, each cut to VISTA's 12 episodes
    assert [r.label for r in on.baselines] == [COW_LEARNED.label, BASELINES[2].label]
    assert all(r.n == 12 for r in on.baselines)
    assert [c.what for c in on.verdicts] == [f"VISTA - {COW_LEARNED.label}, SR"]
    assert on.vista.metrics["success"]["mean"] == pytest.approx(
        np.mean([r["success"] for r in on.vista.records])
    )
    assert sum(on.vista.failure_pct.values()) == pytest.approx(
        100 * np.mean([not r["success"] for r in on.vista.records])
    )
    # ablations: paired to the first 8 VISTA episodes; a variant that never ran is kept as such
    assert on.ablation_episodes == 8 and on.ablation_vista.n == 8
    ran = [a for a in on.ablations if a.row is not None]
    assert [a.label for a in ran] == [a.label for a in ABLATIONS]
    for a in ran:
        assert a.row.n == 8 and 0 <= a.differing <= 8
        assert a.vs_vista == paired_diff(a.row.records, on.ablation_vista.records, "success")
    short = ["imagination=false", "filter=false", "ais=false (always dynamic)", "cot=false"]
    assert [name for name, _ in on.chart.bars] == ["VISTA", *short, "CoW learned"]
    assert sum(cell.n for row in on.categories for cell in row.cells[:1]) == 12
    assert [c.n if c else 0 for c in on.by_length[0].cells] == [
        len(v) for v in by_bucket(on.vista.records).values()
    ]
    # no Pasture runs; R2R has VISTA and the oracle, no ablation runs
    assert all(s.vista is None for s in res.pasture.splits) and res.pasture.pooled is None
    assert [r.label for r in res.r2r.rows] == [VISTA.label, ORACLE.label]
    assert res.r2r.ablation_routes == 4 and [r.n for r in res.r2r.ablations] == [4]
    # 12 episodes x 20 steps of 40 ms, 5 of them localizer and 10 filter
    assert res.speed.decisions == 240 and res.speed.policy_ms == pytest.approx(40.0)
    assert res.speed.stage_ms == [("filter", 10.0), ("localizer", 5.0)]
    assert res.speed.cow_stack_ms == pytest.approx(25.0)
    assert [s.record["episode_id"] for s in res.showcase] == ["val_000", "val_001"]
    # the Markdown is a function of the model alone
    assert render_markdown(res) == render_markdown(build_results(runs, plan, tmp_path / "docs"))


def test_empty_runs_give_a_page_without_sections(tmp_path: Path) -> None:
    res = build_results(tmp_path / "none", Plan(), tmp_path / "docs")
    assert res.objectnav is None and res.r2r is None and res.speed is None and not res.showcase
    md = render_markdown(res)
    assert "VISTA has not been run on val yet." in md and "## Ablation chart" not in md
    assert md.count("not run yet") == len(LANG_SPLITS)


def test_showcase_ids_alternate_success_and_failure(runs: Path) -> None:
    ids = showcase_ids(runs, 3)
    recs = {r["episode_id"]: r for r in read_records(runs, VISTA, "val")}
    assert [recs[i]["success"] for i in ids] == [True, False, True]


def test_table_cells() -> None:
    assert format_ci({"mean": 0.5, "ci95": [0.25, 0.75]}) == "50.0 [25.0, 75.0]"
    assert format_ci({"mean": 2.0, "ci95": None}, 1.0, 2) == "2.00"
    assert format_ci(None) == "-" and format_ci({"mean": None}) == "-"
    assert markdown_table(["a", "b"], [[1, "x"]]) == ["| a | b |", "|---|---|", "| 1 | x |"]
    assert not_run_row("s", 2) == "| s | - | not run yet | | |"


def test_component_findings_say_plainly_whether_a_component_helps() -> None:
    from vista_mani.eval.pages.vista.model import AblationRow, Row
    from vista_mani.eval.pages.vista.render import component_finding

    row = Row("VISTA filter=false", [{}] * 36, {})

    def finding(lo: float, mean: float, hi: float) -> str:
        return component_finding(AblationRow(row.label, row, PairedDiff(mean, lo, hi), 9))

    assert "filter (`filter=false`): the component **helps**" in finding(-9.0, -5.0, -1.0)
    assert "**hurts** here" in finding(1.0, 5.0, 9.0)
    plain = finding(0.0, 5.6, 13.9)
    assert "**no measurable help** on 36 episodes" in plain and "succeeds in more" in plain
    assert "it changed 9 of 36 trajectories" in plain
