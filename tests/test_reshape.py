"""The ``reshape`` scene variant: train apartments furnished with shapes no split's style uses
(:mod:`vista_mani.envs.scenes.reshape`), the train-side proxy for val's unseen furniture shapes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vista_mani.envs.scenes import styles
from vista_mani.envs.scenes.assets import furniture as fur
from vista_mani.envs.scenes.assets.furniture_builders import Palette
from vista_mani.envs.scenes.assets.furniture_reshape import RESHAPE_NAMES


def test_the_reshape_variants_are_in_no_style():
    used = {(t, v) for st in styles.STYLES.values() for t, vs in st.variants.items() for v in vs}
    for t, name in RESHAPE_NAMES.items():
        assert fur.VARIANTS[t][fur.RESHAPE_INDEX] == name
        assert (t, name) not in used


@pytest.mark.parametrize("ftype", sorted(RESHAPE_NAMES))
def test_every_reshape_builder_stands_on_the_floor_and_keeps_its_height(ftype):
    rng = np.random.default_rng(0)
    pal = Palette(*[tuple(rng.uniform(0.2, 0.9, 3)) for _ in range(6)])
    name = RESHAPE_NAMES[ftype]
    dims = fur.furniture_dims(ftype, name, np.random.default_rng(1))
    parts = fur.build_furniture(ftype, name, dims, pal)
    boxes = np.array([fur.part_aabb(p) for p in parts])  # (n, 2, 3)
    assert boxes[:, 0, 2].min() == pytest.approx(0.0, abs=1e-6)
    assert boxes[:, 1, 2].max() <= dims[2] + 0.25  # nothing far above the sampled height
    if ftype in fur.SUPPORT_TYPES:
        tops = fur.local_support_surfaces(parts)
        assert tops and max(s[4] for s in tops) == pytest.approx(dims[2], abs=1e-6)


def test_a_reshaped_apartment_keeps_style_and_targets_but_only_reshape_furniture():
    from vista_mani.envs.scenes.gen.generate import generate_scene
    from vista_mani.envs.scenes.reshape import reshape
    from vista_mani.envs.scenes.variants import variant_scene

    base, spec = generate_scene("train_010"), variant_scene("train_010~reshape")
    assert spec.scene_id == "train_010~reshape" and spec.style == base.style
    furniture = [i for i in spec.instances if i.kind == "furniture"]
    assert furniture and all(
        i.attributes["variant"] == RESHAPE_NAMES[i.category] for i in furniture
    )
    assert {i.category for i in spec.instances if i.kind == "target"} == {
        i.category for i in base.instances if i.kind == "target"
    }
    assert reshape("train_010", "train_010~reshape") == spec  # the same on every call


def test_reshaped_episodes_are_drawn_in_the_new_geometry(tmp_path):
    from vista_mani.envs.episodes.io import load_split
    from vista_mani.offline.heldout import main, reshaped_episodes

    ids = ["train_010_Mug_03", "train_010_Vase_01"]
    eps = reshaped_episodes(ids)
    assert [e["id"] for e in eps] == [f"{i}~reshape" for i in ids]
    assert {e["scene"] for e in eps} == {"train_010~reshape"}
    base = {e["id"]: e for e in load_split("train").episodes}
    moved = [
        e["initial_position"] != base[i]["initial_position"] for e, i in zip(eps, ids, strict=True)
    ]
    assert any(moved)
    assert reshaped_episodes(ids) == eps
    with pytest.raises(ValueError, match="not train ObjectNav"):
        reshaped_episodes(["val_000_Mug_00"])
    out = tmp_path / "rs.jsonl"
    assert main(["--per-apartment", "1", "--reshape", str(out)]) == 0
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(rows) == 6 and all(r["id"].endswith("~reshape") for r in rows)
    with pytest.raises(SystemExit):
        main(["--repaint", str(out), "--reshape", str(out)])
