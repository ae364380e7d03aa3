"""Per-category colour palettes: the judgement, the calibration file, the fit, and the localizer's use
of it (a palette turns a contradicted true colour into one that holds, so detections change)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from vista_mani.agents.api import TaskSpec
from vista_mani.agents.localizers import LocalizerError, make_localizer
from vista_mani.agents.localizers.colors import (
    SCHEMA_VERSION,
    ColorCalibration,
    ColorTable,
    judge_color,
)
from vista_mani.agents.localizers.semantic import ModelConfig, SemSegNet, save_weights
from vista_mani.offline import color_calibration as CC
from vista_mani.offline import semantic_data as sd

pytestmark = pytest.mark.usefixtures("one_torch_thread")

POOLED = {"white": [230.0, 230.0, 230.0], "red": [190.0, 50.0, 50.0], "green": [60.0, 160.0, 60.0]}
LEAVES = (95.0, 140.0, 90.0)  # what a potted plant's pixels look like, whatever its pot's colour


def test_a_category_palette_makes_the_true_colour_hold_where_the_pooled_table_contradicts():
    pooled = ColorTable.from_rgb(POOLED)
    plant = ColorTable.from_rgb({"white": [100.0, 142.0, 92.0], "red": [120.0, 110.0, 80.0]})
    status, detail = judge_color("white", np.array(LEAVES), pooled, None, 0.0)
    assert status == "contradicted" and "pooled: nearest green" in detail
    status, detail = judge_color("white", np.array(LEAVES), pooled, plant, 0.0)
    assert status == "holds" and detail.startswith("category palette")
    assert judge_color("red", np.array(LEAVES), pooled, plant, 0.0)[0] == "contradicted"
    # a colour the palette lacks falls back to the pooled table; one nobody has is unknown
    assert judge_color("green", np.array(LEAVES), pooled, plant, 0.0)[0] == "holds"
    assert judge_color("blue", np.array(LEAVES), pooled, plant, 0.0)[0] == "unknown"


def _cal(**over) -> dict:
    d = {"schema_version": SCHEMA_VERSION, "margin": 0.0, "palettes": {"Mug": {"red": [1, 2, 3]}}}
    return {**d, **over}


@pytest.mark.parametrize(
    "bad,needle",
    [
        ({"schema_version": 9}, "schema_version 9"),
        ({"margin": -1}, "margin -1"),
        ({"margin": "x"}, "margin 'x'"),
        ({"palettes": {"Mug": {"red": [1, 2]}}}, "palettes['Mug']['red']"),
        ({"palettes": {"Mug": {"red": [1, 2, 300]}}}, "not an RGB triple"),
    ],
)
def test_calibration_errors_name_the_file_and_field(tmp_path, bad, needle):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(_cal(**bad)))
    with pytest.raises(ValueError, match="c.json") as e:
        ColorCalibration.load(path)
    assert needle in str(e.value)
    path.write_text("{")
    with pytest.raises(ValueError, match="c.json"):
        ColorCalibration.load(path)


def test_fit_takes_medians_per_category_and_leaves_thin_groups_to_the_pooled_table():
    s = [CC.Sample("Mug", "red", f"train_{i:03d}", (100.0 + i, 20.0, 20.0)) for i in range(5)]
    s += [CC.Sample("Mug", "white", "train_001", (200.0, 200.0, 200.0))]
    pal = CC.fit_palettes(s, min_samples=3)
    assert pal == {"Mug": {"red": [102.0, 20.0, 20.0]}}
    assert CC.held_apartments(s, every=2) == {"train_000", "train_002", "train_004"}


def test_score_counts_recall_and_false_accepts_over_the_palette():
    pooled = ColorTable.from_rgb(POOLED)
    palettes = {"HousePlant": {"white": [100.0, 142.0, 92.0], "red": [150.0, 60.0, 50.0]}}
    test = [CC.Sample("HousePlant", "white", "a", LEAVES)] * 3
    test += [CC.Sample("HousePlant", "red", "a", (150.0, 60.0, 50.0))]
    with_pal = CC.score(test, pooled, palettes, True, 0.0)
    assert (with_pal["recall"], with_pal["false_accept"], with_pal["judgements"]) == (1.0, 0.0, 8)
    pooled_only = CC.score(test, pooled, palettes, False, 0.0)
    assert pooled_only["recall"] == 0.25  # only the red plant's red holds: leaves are "green"


# ----------------------------------------------------------------------------- the localizer
CLASSES = sd.classes()
VOCAB = sd.vocabulary({"colors": POOLED, "extents": {"HousePlant": 0.6}})


def _plant_everywhere(tmp_path):
    """A tiny segmenter that calls every pixel a house plant, whatever it sees."""
    cfg = ModelConfig(len(CLASSES), 32, (4, 8, 8, 8), (8, 8, 8, 8))
    net = SemSegNet(cfg).eval()
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.bias.zero_()
        net.head.bias[CLASSES.index("HousePlant")] = 12.0
    path = tmp_path / "w.pt"
    save_weights(path, net, {"HousePlant": 0.5}, VOCAB)
    return path


def _obs() -> dict:
    K = np.array([[12.0, 0, 12.0], [0, 12.0, 12.0], [0, 0, 1]], np.float32)
    T = np.eye(4, dtype=np.float32)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # camera looks along +x, level
    T[2, 3] = 0.88
    rgb = np.broadcast_to(np.array(LEAVES, np.uint8), (24, 24, 3)).copy()
    return {
        "rgb": rgb,
        "depth": np.full((24, 24), 2.0, np.float32),
        "intrinsics": K,
        "camera_pose": T,
    }


def test_the_palette_changes_what_the_localizer_detects(tmp_path):
    w = _plant_everywhere(tmp_path)
    cal = tmp_path / "colors.json"
    cal.write_text(
        json.dumps(_cal(palettes={"HousePlant": {"white": [100, 142, 92], "red": [150, 60, 50]}}))
    )
    task = TaskSpec("langobjectnav", "HousePlant", "the white plant", {}, "t")
    out = {}
    for name, colors in (("pooled", "none"), ("palette", str(cal))):
        loc = make_localizer("learned", {"weights": str(w), "colors": colors})
        loc.reset("the white plant", task)
        out[name] = loc.relevance(_obs())
        assert [c.status for c in loc.last_components[0].checks] == (
            ["contradicted"] if name == "pooled" else ["holds"]
        )
    assert (out["palette"] >= 0.5).all() and not (out["pooled"] >= 0.5).any()
    task_red = TaskSpec("langobjectnav", "HousePlant", "the red plant", {}, "t")
    loc.reset("the red plant", task_red)
    assert not (loc.relevance(_obs()) >= 0.5).any()  # the palette still tells plants apart


def test_a_bad_calibration_file_is_named_by_the_localizer(tmp_path):
    w = _plant_everywhere(tmp_path)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_cal(margin=-3)))
    with pytest.raises(LocalizerError, match="bad.json.*margin -3"):
        make_localizer("learned", {"weights": str(w), "colors": str(bad)})


def test_the_shipped_calibration_loads_and_was_chosen_on_heldout_train():
    cal = ColorCalibration.load(CC.ColorFitConfig().out)
    assert cal.palettes and all(cal.palettes.values())
    assert all(a.startswith("train_") for a in cal.meta["heldout_apartments"])
    rows = [r for r in cal.meta["heldout"] if r["prototypes"] == "palette"]
    assert cal.margin == max(rows, key=lambda r: r["balanced_accuracy"])["margin"]
