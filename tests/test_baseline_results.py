"""docs/results.md is built from the run directories' summaries alone and names what was not run."""

from __future__ import annotations

import json

from vista_mani.eval.pages import baselines as BR


def _summary(sr, spl, n, cats=None):
    def m(v):
        return {"mean": v, "ci95": [v - 0.05, min(1.0, v + 0.05)], "n": n}

    return {
        "episodes": n,
        "metrics": {"success": m(sr), "spl": m(spl)},
        "failure_taxonomy": {
            "exploration": {"count": 3, "fraction": 0.25},
            "planning": {"count": 1, "fraction": 1 / n},
        },
        "per_category": {
            c: {"episodes": 2, "metrics": {"success": m(v)}} for c, v in (cats or {}).items()
        },
    }


def test_markdown_matches_the_summaries(tmp_path):
    bls = BR.baselines(None, None)
    gt = next(b for b in bls if b.slug == "cow_gt")
    (tmp_path / gt.slug / "val").mkdir(parents=True)
    (tmp_path / gt.slug / "val" / "summary.json").write_text(
        json.dumps(_summary(0.75, 0.5, 12, {"Mug": 0.5}))
    )
    (tmp_path / gt.slug / "hidden").mkdir(parents=True)
    (tmp_path / gt.slug / "hidden" / "summary.json").write_text(
        json.dumps(_summary(0.25, 0.125, 8))
    )
    md = BR.build_markdown(tmp_path, bls, 12, 8)
    assert f"| {gt.label} | 12 | 75.0 [70.0, 80.0] | 50.0 [45.0, 55.0] | 25.0 | 8.3 | 0.0 |" in md
    assert "25.0 / 12.5 (n=8)" in md
    assert "| Mug | 50 (n=2) |" in md
    # the CLIP / OWL rows say why they were not run; the published block is labelled and separate
    assert "CoW + OWL-ViT: needs a local checkpoint (`--owl-path DIR`" in md
    assert "| VISTA | 28.8 | 43.1 |" in md and "not comparable" in md
    assert "not run yet" in md  # agents without runs are listed as such, not dropped


def test_paths_enable_the_clip_rows():
    bls = {b.slug: b for b in BR.baselines("/m/clip", None)}
    assert bls["cow_clip_grad"].needs is None
    assert bls["cow_clip_grad"].options == {"localizer": "clip_grad", "localizer_path": "/m/clip"}
    assert bls["cow_owl"].needs == "--owl-path"


def test_provenance_names_each_runs_commit_and_warns_when_they_differ(tmp_path):
    from vista_mani.eval.pages.runs import PageAgent, provenance_lines

    a, b = PageAgent("cow_a", "A", "cow"), PageAgent("cow_b", "B", "cow")

    def run(agent, commit):
        d = tmp_path / agent.slug / "val"
        d.mkdir(parents=True)
        (d / "run.json").write_text(json.dumps({"identity": {"git_commit": commit}}))
        (d / "episodes.jsonl").write_text(
            json.dumps({"episode_id": "e0", "episode_index": 0}) + "\n"
        )

    run(a, "1" * 40)
    one = provenance_lines(tmp_path, [(a, "val")])
    assert "| `1111111111` | `cow_a/val` |" in one
    assert not any("different commits" in ln for ln in one)
    run(b, "2" * 40)
    two = "\n".join(provenance_lines(tmp_path, [(a, "val"), (b, "val"), (a, "hidden")]))
    assert "measured at 2 different commits" in two and "`cow_b/val`" in two
    assert "cow_a/hidden" not in two  # a run that does not exist is not listed
