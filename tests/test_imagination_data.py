"""``vista-mani data imagine``: captions from ground truth, exact goal masks, determinism."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from vista_mani.offline import imagination_data as ID

CAPTION = re.compile(r"^an? [a-z ]+( with an? [A-Za-z ]+( and an? [A-Za-z ]+)?)?$")


def test_caption_grammar():
    assert ID.caption_for("living_room", []) == "a living room"
    assert ID.caption_for("office", ["a red mug"]) == "an office with a red mug"
    assert (
        ID.caption_for("kitchen", ["an oak counter", "a red mug"])
        == "a kitchen with an oak counter and a red mug"
    )


def test_object_captions_of_a_real_scene():
    from vista_mani.envs.scenes.catalog import get_scene

    scene = get_scene("train_003")
    seg = np.zeros((4, 4), np.int32)
    for i, inst in enumerate(scene.instances):
        if inst.kind != "target":
            continue
        cap = ID.object_caption(scene, i, seg)
        assert CAPTION.match(cap), cap
        assert inst.attributes["color"] in cap
        if inst.support:  # the furniture it stands on names the context
            furn = scene.instances[scene.instance_index(inst.support)]
            assert furn.attributes["color"] in cap


@pytest.mark.render
def test_render_one_scene_per_split(tmp_path):
    cfg = ID.ImagineDataConfig(out=str(tmp_path / "a"), train_scenes=1, val_scenes=1, image_size=64)
    m = ID.generate(cfg, progress=False)
    for split in ("train", "val"):
        d = ID.load(tmp_path / "a" / f"{split}.npz")
        s = m["splits"][split]
        assert s["object_goals"] >= 6 and s["room_goals"] >= 1
        assert d["goal_rgb"].shape[1:] == (64, 64, 3) and d["obs_mask"].shape[1:] == (64, 64)
        assert all(CAPTION.match(c) for c in d["goal_caption"]), d["goal_caption"]
        assert (d["obs_goal"] >= 0).all() and (d["obs_goal"] < len(d["goal_rgb"])).all()
        assert (d["goal_kind"][d["obs_goal"]] == "object").all()
        has = d["obs_mask"].reshape(len(d["obs_mask"]), -1).any(1)
        assert 0.3 < has.mean() < 1.0  # goal in view in most, not all (the turned-away views)
        assert (d["obs_depth"] > 0).mean() > 0.5
        assert {x.split("_")[0] for x in d["goal_scene"]} == {split}
    # deterministic: the same config renders the same bytes
    cfg_b = ID.ImagineDataConfig(
        out=str(tmp_path / "b"), train_scenes=1, val_scenes=1, image_size=64
    )
    mb = ID.generate(cfg_b, splits=("val",), progress=False)
    assert mb["splits"]["val"]["sha256"] == m["splits"]["val"]["sha256"]
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["hash"] == m["hash"]


def test_missing_data_names_the_command(tmp_path):
    with pytest.raises(FileNotFoundError, match="vista-mani data imagine"):
        ID.load(tmp_path / "train.npz")
