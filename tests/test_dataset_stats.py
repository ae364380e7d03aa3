"""`vista-mani datasets stats` on the mini splits: Markdown counts, valid PNGs, vocabulary."""

from __future__ import annotations

import struct
from collections import Counter

from vista_mani.envs.episodes.io import load_split
from vista_mani.eval.pages.datasets.markdown import count_table, overview_table
from vista_mani.eval.pages.datasets.stats import describe, split_stats, tokenize, vocabulary_size

PNG_SIG = b"\x89PNG\r\n\x1a\n"


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIG, path
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_tokenize_and_vocabulary_hand_count():
    texts = ["Turn left.", "turn LEFT, then stop", "Pass the open-shelf TV stand; stop."]
    assert tokenize(texts[2]) == ["pass", "the", "open", "shelf", "tv", "stand", "stop"]
    # turn left then stop pass the open shelf tv stand
    assert vocabulary_size(texts) == 10
    assert vocabulary_size([]) == 0


def test_stats_on_mini_splits(tmp_path, capsys):
    from vista_mani.cli import main

    argv = ["datasets", "stats", "--task", "all", "--splits", "mini", "--examples", "2"]
    rc = main([*argv, "--out", str(tmp_path)])
    assert rc == 0
    md = (tmp_path / "STATS.md").read_text()
    assert md in capsys.readouterr().out
    on = load_split("mini", task="objectnav")
    r2r = load_split("mini", task="r2r")
    assert f"| mini | {len(on)} | {len({e['scene'] for e in on.episodes})} |" in md
    assert (
        f"| mini | {len(r2r)} | {len({e['scene'] for e in r2r.episodes})} | {3 * len(r2r)} |" in md
    )
    texts = [t for e in r2r.episodes for t in e["instructions"]]
    assert f"| {vocabulary_size(texts)} |" in md
    for cat in {e["object_type"] for e in on.episodes}:
        n = sum(e["object_type"] == cat for e in on.episodes)
        assert f"| {cat} | {n} |" in md
    pngs = ["objectnav_path_length.png", "r2r_path_length.png", "r2r_instruction_length.png"]
    pngs += ["r2r_example_01.png", "r2r_example_02.png"]
    for name in pngs:
        assert f"]({name})" in md
        w, h = _png_size(tmp_path / name)
        assert w >= 300 and h >= 200
    assert r2r.episodes[0]["instructions"][0] in md
    assert not (tmp_path / "r2r_example_03.png").exists()
    lang = load_split("mini", task="langobjectnav")
    descs = [t for e in lang.episodes for t in e["descriptions"]]
    words = [len(tokenize(t)) for t in descs]
    assert f"| mini | {len(descs)} | {sum(words) / len(words):.1f} |" in md
    assert f"| {vocabulary_size(descs)} |" in md
    assert "](langobjectnav_description_length.png)" in md


def test_unknown_split_is_a_usage_error(tmp_path, capsys):
    from vista_mani.cli import main

    assert (
        main(["datasets", "stats", "--task", "r2r", "--splits", "nope", "--out", str(tmp_path)])
        == 2
    )
    assert "nope" in capsys.readouterr().err


def test_split_stats_model_and_tables():
    """The statistics model of a split, and the tables rendered from it alone."""
    r2r = split_stats(load_split("mini", task="r2r"))
    eps = load_split("mini", task="r2r").episodes
    assert r2r.episodes == len(eps) and r2r.categories is None and r2r.targets is None
    assert r2r.language.texts == 3 * len(eps) == len(r2r.language.words)
    assert r2r.path_length.count == len(eps)
    assert r2r.path_length.max == max(e["shortest_path_length"] for e in eps)
    assert r2r.routes.rooms_crossed.mean == sum(len(e["rooms"]) for e in eps) / len(eps)
    on = split_stats(load_split("mini", task="objectnav"))
    assert on.language is None and on.routes is None
    assert on.categories == Counter(
        e["object_type"] for e in load_split("mini", "objectnav").episodes
    )
    header, rule, row = overview_table([on])
    assert header.startswith("| split | episodes | scenes | categories | path m: mean |")
    assert rule == "|---|" * 1 + "---|" * 9 and row.startswith(f"| mini | {on.episodes} |")
    empty = describe([])
    assert empty.count == 0 and empty.mean != empty.mean  # NaN
    assert count_table([("a", {"x": 2}), ("b", {"y": 1})], "k") == [
        "| k | a | b |",
        "|---|---|---|",
        "| x | 2 | 0 |",
        "| y | 0 | 1 |",
    ]
