"""`vista-mani report --out report.html`: one self-contained page with the report's tables and a
top-down map per episode, rendered in headless Chromium (Debian's `chromium` package)."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vista_mani.cli import main
from vista_mani.eval.pages.html_gallery import episode_card, select_episodes

DATA = Path(__file__).parent / "data" / "html_report"
RUNS = ("objectnav_oracle", "objectnav_random", "r2r_cow", "r2r_bw")
VIDEO = "objectnav_oracle/videos/val_000_AlarmClock_00.mp4"
SHOT = (1200, 2600)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """The checked-in run directories, copied; the oracle run's first video exists (a placeholder
    file: the report only links it), its second is missing."""
    root = tmp_path_factory.mktemp("runs")
    for name in RUNS:
        shutil.copytree(DATA / name, root / name)
    (root / VIDEO).parent.mkdir()
    (root / VIDEO).write_bytes(b"placeholder, linked only")
    return root


@pytest.fixture(scope="module")
def report(runs) -> Path:
    out = runs / "report.html"
    assert main(["report", *(str(runs / n) for n in RUNS), "--out", str(out)]) == 0
    return out


def _imgs(text: str) -> list[bytes]:
    return [
        base64.b64decode(m) for m in re.findall(r'<img src="data:image/png;base64,([^"]+)"', text)
    ]


def test_html_report_has_tables_and_a_map_per_episode(report):
    text = report.read_text(encoding="utf-8")
    # self-contained: no scripts, style sheets, fonts or images from elsewhere
    assert "<script" not in text and "<link" not in text and "url(" not in text
    assert all(s.startswith("data:image/png;base64,") for s in re.findall(r'src="([^"]*)"', text))
    for sid in (
        "overview",
        "per-category",
        "per-split",
        "failure-taxonomy",
        "provenance",
        "gallery",
    ):
        assert f'<section id="{sid}' in text
    assert "<th>nDTW</th><th>sDTW</th>" in text  # route runs in the overview
    assert "<td>objectnav_oracle</td><td>oracle [privileged]</td>" in text
    assert '<td class="num">1.000 <span class="ci">[0.34, 1.00]</span></td>' in text  # SR 2/2
    assert "<td>val</td>" in text and "<td>train</td>" in text  # per split
    assert "r2r_cow: not paired (different env id)." in text
    # one map per episode (10 < the default cap of 60), each a real picture of an apartment
    maps = _imgs(text)
    assert len(maps) == 10 and text.count('<figure class="card') == 10
    for png in maps:
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
        assert img.shape[1] >= 250 and len(np.unique(img.reshape(-1, 3), axis=0)) >= 8
    # outcome per card, failures first in each run, the video link relative to the page
    assert text.count('<span class="badge ok">success</span>') == 2 + 2 + 2  # oracle + 2 per R2R
    cow = text.split("<h3>r2r_cow</h3>")[1].split("<h3>")[0]
    assert cow.index("train_001_r2r_train_000") < cow.index("train_000_r2r_train_000")
    assert "nDTW 0.648" in cow and "<summary>instruction</summary>" in cow
    assert f'<a href="{VIDEO}">video</a>' in text
    assert "video missing: videos/val_001_Apple_00.mp4" in text
    assert report.stat().st_size < 10 * 60_000  # ~10 maps of < 60 kB each


def test_html_report_pairs_route_runs_and_caps_the_gallery(runs):
    out = runs / "r2r.html"
    args = [str(runs / "r2r_cow"), str(runs / "r2r_bw"), "--out", str(out), "--gallery", "2"]
    assert main(["report", *args]) == 0
    text = out.read_text(encoding="utf-8")
    paired = text.split('<section id="paired-differences')[1].split("</section>")[0]
    assert "<th>nDTW</th><th>sDTW</th>" in paired and "<td>r2r_bw - r2r_cow</td>" in paired
    # 2 maps shared by 2 runs: one each, the failure first
    assert len(_imgs(text)) == 2 and text.count("1 of 3 episodes: all 1 failures") == 2


def test_report_format_follows_the_out_suffix(runs, capsys, tmp_path):
    run = str(runs / "objectnav_oracle")
    assert main(["report", run, "--out", str(tmp_path / "r.txt")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--out" in err and "r.txt" in err and ".html" in err and len(err.splitlines()) == 1
    assert main(["report", run, "--out", str(tmp_path / "r.md"), "--gallery", "3"]) == 2
    assert "--gallery 3" in capsys.readouterr().err
    assert main(["report", run, "--out", str(tmp_path / "r.html"), "--gallery", "-1"]) == 2
    assert main(["report", run, "--out", str(tmp_path / "r.md")]) == 0
    md = (tmp_path / "r.md").read_text()
    assert md.startswith("# vista-mani results") and "## Per split" in md and "<" not in md


def test_gallery_selection_is_deterministic_failures_first():
    recs = [{"episode_id": f"e{i}", "success": i % 2 == 0} for i in range(10)]
    ids = lambda sel: [r["episode_id"] for r in sel.records]  # noqa: E731
    assert ids(select_episodes(recs, 4)) == ["e1", "e3", "e5", "e7"]
    sel = select_episodes(recs, 7)
    assert ids(sel) == ["e1", "e3", "e5", "e7", "e9", "e0", "e4"]
    assert sel.note == "7 of 10 episodes: all 5 failures, then 2 of 5 successes evenly spaced"
    assert ids(select_episodes(recs, 7)) == ids(sel)
    assert len(select_episodes(recs, 10).records) == 10 and not select_episodes(recs, 0).records


def test_card_of_an_unknown_scene_says_why_it_has_no_map(tmp_path):
    rec = {"episode_id": "x<1>", "scene": "nonsense_9", "termination": "error", "error": "boom"}
    card = episode_card(rec, tmp_path, tmp_path)
    assert "<img" not in card and "no map: scene id &#x27;nonsense_9&#x27;" in card
    assert "x&lt;1&gt;" in card and '<span class="badge err">error</span>' in card


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.fail(
            "headless Chromium not found: install Debian's package (`apt-get install -y chromium`, "
            "as root; scripts/setup.sh does it)"
        )
    return exe


def test_html_report_renders_in_headless_chromium(report, tmp_path):
    shot = tmp_path / "report.png"
    cmd = [
        _chromium(),
        "--headless",
        "--disable-gpu",
        "--no-sandbox",
        "--hide-scrollbars",
        f"--user-data-dir={tmp_path / 'profile'}",
        f"--screenshot={shot}",
        f"--window-size={SHOT[0]},{SHOT[1]}",
        report.resolve().as_uri(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[:2] == (SHOT[1], SHOT[0])
    non_white = np.any(img < 245, axis=-1).mean()
    colours = len(np.unique(img.reshape(-1, 3), axis=0))
    assert non_white > 0.08 and colours > 300, (non_white, colours)
    # the gallery's maps are on screen: their obstacle grey (90, 90, 90) fills a visible area
    assert np.all(img == 90, axis=-1).mean() > 0.01


@pytest.mark.render
@pytest.mark.slow
def test_html_report_of_a_real_eval_links_its_video(tmp_path):
    run = tmp_path / "oracle"
    args = ["--env", "VistaObjectNav-v1", "--split", "val", "--agent", "oracle", "--episodes", "1"]
    assert main(["eval", *args, "--workers", "1", "--video", "--out", str(run)]) == 0
    out = tmp_path / "pages" / "report.html"
    out.parent.mkdir()
    assert main(["report", str(run), "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert len(_imgs(text)) == 1 and '<span class="badge ok">success</span>' in text
    href = re.search(r'<a href="([^"]+\.mp4)">video</a>', text).group(1)
    assert href.startswith("../oracle/videos/") and (out.parent / href).stat().st_size > 1000
