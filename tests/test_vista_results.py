"""``vista-mani results vista`` page building from run folders (no simulation: synthetic records)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vista_mani.eval.pages import vista as V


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


def _write(root: Path, slug: str, split: str, recs: list[dict], trace: bool = False) -> None:
    d = root / slug / split
    d.mkdir(parents=True, exist_ok=True)
    (d / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    if trace:
        (d / "traces").mkdir(exist_ok=True)
        for r in recs:
            rows = [
                {"t": t, "mode": "static" if t % 2 else "dynamic", "u": 0.3, "s": 0.6,
                 "caption": "a kitchen with an apple", "attention": "the mask highlights nothing",
                 "agent_mode": "explore", "reasoning": "goal grounding: x\nanswer: A" if t == 1 else None,
                 "choice": "A" if t == 1 else None, "probs": {"A": 0.7, "B": 0.3} if t == 1 else None,
                 "reasoning_input": {"candidates": [{"key": "A", "description": "left"}]} if t == 1 else None,
                 "action": "MoveAhead",
                 "latency_ms": {"localizer": 5.0, "filter": 10.0, "total": 40.0}}
                for t in range(r["steps"])
            ]  # fmt: skip
            (d / "traces" / f"{r['episode_id']}.jsonl").write_text(
                "".join(json.dumps(x) + "\n" for x in rows)
            )


@pytest.fixture
def runs(tmp_path: Path) -> Path:
    root = tmp_path / "runs"
    _write(root, "vista", "val", _records(12, "val", 0.8, 1), trace=True)
    for k, a in enumerate(V.ABLATIONS):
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
    md = V.build_markdown(
        runs, V.Plan(objectnav=12, ablation=8, lang=0, r2r=6, r2r_ablation=0), docs
    )
    # paired: the baseline rows count VISTA's 12 episodes, not their own 30
    row = next(ln for ln in md.splitlines() if ln.startswith("| CoW + learned localizer |"))
    assert row.split("|")[2].strip() == "12"
    assert "VISTA - CoW + learned localizer, SR" in md and "better" in md
    assert "### Ablations (first 8 val episodes, paired)" in md
    assert (
        V.differ([{"trajectory": [[0, 0]]}] * 2, [{"trajectory": [[0, 0]]}, {"trajectory": []}])
        == 1
    )
    # the seven Pasture splits, and the hf-reasoner row when a fine-tuned reasoner is shipped
    assert md.count("not run yet") == 7 + (V.VISTA_HF in V.val_variants())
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
    m, lo, hi = V.paired_diff(a, b, "success")
    assert m == pytest.approx(50.0) and lo > 0
    assert "better" in V.verdict((m, lo, hi), "x")
    assert "not distinguishable" in V.verdict((1.0, -2.0, 3.0), "x")
    assert V.paired([{"episode_id": "a"}], ["a", "b"]) is None
    assert [V.bucket_of(x) for x in (0.5, 3, 5, 9)] == V.BUCKET_NAMES
