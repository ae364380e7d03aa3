"""Result files: JSONL writing / resume parsing, atomic writes, summaries, provenance, report, video."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from vista_mani.eval import results as R
from vista_mani.eval.pages.report import build_report, write_report


def rec(i, success=True, cat="Mug", dtg=0.5, term=None, mode=None):
    term = term or ("stop" if success else "timeout")
    return {
        "episode_id": f"e{i}",
        "target_category": cat,
        "success": success,
        "spl": 0.8 if success else 0.0,
        "soft_spl": 0.7,
        "distance_to_goal": dtg,
        "oracle_success": success,
        "trajectory_length": 3.0,
        "steps": 40,
        "termination": term,
        "invalid_actions": 1,
        "failure_mode": mode or ("success" if success else "exploration"),
    }


def prov(**kw):
    base = dict(
        env_id="VistaObjectNav-v1",
        split="val",
        preset={"name": "cow", "width": 224, "height": 224, "vfov_deg": 90.0, "max_steps": 250},
        dataset_sha256="a" * 64,
        base_seed=0,
        agent="random",
        agent_options={},
        privileged=False,
        workers=2,
        episodes_requested=10,
        command_line=["vista-mani", "eval"],
    )
    base.update(kw)
    return R.Provenance.collect(**base)


# --------------------------------------------------------------------------- JSONL


def test_jsonl_roundtrip_and_strict_json(tmp_path):
    path = tmp_path / "run" / "episodes.jsonl"
    w = R.JsonlWriter(path)
    assert not path.exists()  # lazily opened
    w.write(
        {
            "episode_id": "a",
            "x": np.float32(0.5),
            "d": float("inf"),
            "n": float("nan"),
            "v": np.arange(3),
        }
    )
    w.write({"episode_id": "b"})
    w.close()
    text = path.read_text()
    assert "Infinity" not in text and "NaN" not in text
    c = R.read_jsonl(path)
    assert [r["episode_id"] for r in c.records] == ["a", "b"] and not c.dropped_partial
    assert c.records[0] == {"episode_id": "a", "x": 0.5, "d": None, "n": None, "v": [0, 1, 2]}


def test_read_jsonl_drops_half_written_last_line(tmp_path):
    path = tmp_path / "episodes.jsonl"
    lines = [json.dumps({"episode_id": f"e{i}"}) + "\n" for i in range(3)]
    path.write_text("".join(lines) + '{"episode_id": "e3", "succ')
    c = R.read_jsonl(path)
    assert [r["episode_id"] for r in c.records] == ["e0", "e1", "e2"]
    assert c.dropped_partial and c.good_bytes == len("".join(lines))
    R.repair_jsonl(path)
    assert path.read_text() == "".join(lines)
    # a complete JSON object without its newline was also cut mid-write: dropped too
    path.write_text("".join(lines) + json.dumps({"episode_id": "e3"}))
    assert len(R.read_jsonl(path).records) == 3


def test_read_jsonl_corrupt_middle_line_names_file_and_line(tmp_path):
    path = tmp_path / "episodes.jsonl"
    path.write_text('{"episode_id": "a"}\nnot json\n{"episode_id": "b"}\n')
    with pytest.raises(R.ResultsError, match=r"episodes.jsonl: line 2"):
        R.read_jsonl(path)


def test_missing_jsonl_is_empty(tmp_path):
    c = R.read_jsonl(tmp_path / "nope.jsonl")
    assert c.records == [] and not c.dropped_partial


def test_sort_records_by_split_order():
    recs = [rec(2), rec(0), rec(1), rec(0, success=False), {"episode_id": "zz"}]
    out = R.sort_records(recs, ["e0", "e1", "e2"])
    assert [r["episode_id"] for r in out] == ["e0", "e1", "e2", "zz"]
    assert out[0]["success"] is True  # first duplicate kept


# --------------------------------------------------------------------------- atomic writes


def test_atomic_write_keeps_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    R.atomic_write_json(path, {"v": 1})

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        R.atomic_write_json(path, {"v": 2})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"v": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]  # no temp file left


# --------------------------------------------------------------------------- provenance and summary


def test_provenance_fields():
    p = prov().to_dict()
    for key in (
        "package_version",
        "git_commit",
        "git_dirty",
        "python_version",
        "versions",
        "env_id",
        "split",
        "preset",
        "dataset_sha256",
        "base_seed",
        "agent",
        "agent_options",
        "privileged",
        "command_line",
        "timestamp",
    ):
        assert key in p
    assert p["package_version"]
    assert set(p["versions"]) >= {"torch", "sapien", "mani-skill"}
    assert p["timestamp"].endswith("+00:00")
    json.dumps(p, allow_nan=False)


def test_summary_schema_and_nan_free(tmp_path):
    recs = [
        rec(0),
        rec(1, success=False, cat="Apple", dtg=None),
        rec(2, cat="Apple"),
        rec(3, term="error", success=False, mode="error"),
    ]
    s = R.write_summary(tmp_path, recs, prov(), order=["e3", "e2", "e1", "e0"], seed=0)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == s
    assert s["schema_version"] == R.RESULTS_SCHEMA_VERSION and s["episodes"] == 4
    assert set(s["metrics"]) == set(R.SUMMARY_METRICS)
    for m in s["metrics"].values():
        assert set(m) >= {"mean", "ci95"} and len(m["ci95"]) == 2
        assert all(math.isfinite(v) for v in [m["mean"], *m["ci95"]])
    assert s["metrics"]["success"]["mean"] == 0.5
    assert s["metrics"]["distance_to_goal"]["n"] == 3 and s["invalid"]["distance_to_goal"] == 1
    assert s["terminations"] == {"stop": 2, "timeout": 1, "error": 1}
    assert set(s["per_category"]) == {"Apple", "Mug"}
    assert s["failure_taxonomy"]["error"]["count"] == 1
    assert s["provenance"]["preset"]["name"] == "cow"
    md = (tmp_path / "summary.md").read_text()
    assert "preset: **cow**" in md and "max_steps=250" in md and "| Mug |" in md
    assert "Failure taxonomy" in md


def test_summary_independent_of_record_order(tmp_path):
    recs = [rec(i, success=i % 3 == 0, cat=["Mug", "Vase"][i % 2]) for i in range(20)]
    order = [f"e{i}" for i in range(20)]
    a = R.build_summary(recs, prov(), order)
    b = R.build_summary(list(reversed(recs)), prov(), order)
    a.pop("provenance"), b.pop("provenance")
    assert a == b


def test_load_summary_errors(tmp_path):
    with pytest.raises(R.ResultsError, match="summary.json: no such file"):
        R.load_summary(tmp_path)
    (tmp_path / "summary.json").write_text("{bad")
    with pytest.raises(R.ResultsError, match="not valid JSON"):
        R.load_summary(tmp_path)
    (tmp_path / "summary.json").write_text(json.dumps({"schema_version": 99, "metrics": {}}))
    with pytest.raises(R.ResultsError, match="schema_version 99"):
        R.load_summary(tmp_path)


# --------------------------------------------------------------------------- report


def test_report_compares_runs(tmp_path):
    a, b = tmp_path / "oracle", tmp_path / "random"
    R.write_summary(a, [rec(i) for i in range(4)], prov(agent="oracle", privileged=True))
    R.write_summary(
        b,
        [rec(i, success=i == 0, cat="Vase") for i in range(4)],
        prov(preset={"name": "challenge"}),
    )
    out = write_report([a, b], tmp_path / "docs" / "report.md")
    text = out.read_text()
    assert text == build_report([a, b])
    assert "| oracle | oracle [privileged] | cow | val | 4 |" in text
    assert "| random | random | challenge | val | 4 |" in text
    assert "different presets" in text
    assert "## Per category" in text and "| Vase |" in text
    assert "## Failure taxonomy" in text and "exploration" in text
    with pytest.raises(R.ResultsError, match="no such file"):
        build_report([a, tmp_path / "missing"])


def test_report_shows_ndtw_and_sdtw_for_route_runs(tmp_path):
    a, b = tmp_path / "r2r", tmp_path / "objectnav"
    R.write_summary(a, [rec(i, cat="route") for i in range(4)], prov(split="val_unseen"))
    s = json.loads((a / "summary.json").read_text())  # the runner adds the task's metrics
    for k in ("ndtw", "sdtw"):
        s["metrics"][k] = {"mean": 0.6, "ci95": [0.5, 0.7], "n": 4}
    (a / "summary.json").write_text(json.dumps(s))
    R.write_summary(b, [rec(i) for i in range(4)], prov())
    text = build_report([a, b])
    assert "| nDTW | sDTW |" in text and "0.600" in text
    assert "nDTW" not in build_report([b])  # ObjectNav alone: no route columns


# --------------------------------------------------------------------------- video


class FakeTopDown:
    def __init__(self):
        self.image = np.full((50, 80, 3), 220, np.uint8)

    def world_to_pixel(self, xy):
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.stack([xy[:, 0] * 10 + 5, 45 - xy[:, 1] * 10], axis=1)


def test_video_writes_mp4(tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    from vista_mani.eval.video import EpisodeVideo, compose_frame

    ep = {
        "id": "e0",
        "shortest_path": [{"x": 0, "y": 0, "z": 0}, {"x": 2, "y": 1, "z": 0}],
        "target_position": [3.0, 1.0, 0.5],
    }
    v = EpisodeVideo(tmp_path / "videos" / "e0.mp4", ep, FakeTopDown(), fps=4)
    for t in range(6):
        v.add(
            np.full((60, 60, 3), 30 * t, np.uint8), [0.25 * t, 0.1 * t, 0, 30 * t, 0], f"step {t}"
        )
    path = v.close()
    assert path.exists() and path.stat().st_size > 0
    assert not list((tmp_path / "videos").glob(".*"))  # temp file renamed
    frames = list(imageio.mimread(path))
    assert len(frames) == 6 and frames[0].shape[0] % 16 == 0 and frames[0].shape[1] % 16 == 0
    f = compose_frame(np.zeros((60, 60, 3), np.uint8), np.zeros((30, 40, 3), np.uint8))
    assert f.shape[0] >= 60 and f.shape[1] >= 60 + 4 + 80  # map scaled to the view's height


def test_video_without_map(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    from vista_mani.eval.video import EpisodeVideo

    v = EpisodeVideo(tmp_path / "e.mp4", {"id": "e"}, None)
    assert v.close() is None  # nothing added, nothing written
    v.add(np.zeros((32, 32, 3), np.uint8), None)
    assert v.close().exists()
