"""The committed episode data sets: counts, hashes, determinism, validity, order, and load errors."""

import gzip
import json

import numpy as np
import pytest

from vista_mani.envs.episodes.gen.objectnav import EPISODES_PER_CATEGORY, scene_episodes, verify
from vista_mani.envs.episodes.io import load_manifest, load_split, write_split
from vista_mani.envs.episodes.schema import EpisodeError
from vista_mani.envs.geometry import goal_field, scene_geometry
from vista_mani.envs.scenes import splits
from vista_mani.envs.scenes.gen.generate import generate_scene
from vista_mani.envs.scenes.spec import TARGET_CATEGORIES


def test_manifest_hashes_match_files():
    assert verify(["train", "val", "test", "mini"]) == []


def test_split_sizes_and_disjoint_scenes():
    man = load_manifest()
    per_scene = len(TARGET_CATEGORIES) * EPISODES_PER_CATEGORY
    scenes = {}
    for split in ("train", "val", "test"):
        es = load_split(split)
        scenes[split] = {e["scene"] for e in es.episodes}
        assert len(scenes[split]) == splits.SPLITS[split]
        missing = man["splits"][split]["rejected"]["too_few_starts"]
        assert len(es) == per_scene * splits.SPLITS[split] - missing
        assert missing <= 0.01 * len(es)
    assert len(load_split("val")) >= 1782  # RoboTHOR's 1,800 up to 1 %
    assert not (scenes["train"] & scenes["val"]) and not (scenes["val"] & scenes["test"])
    assert len(load_split("mini")) == 12


def test_generation_is_deterministic_for_a_scene():
    eps, _ = scene_episodes("val_001", "val")
    for e in eps:
        e.pop("_order")
    committed = [e for e in load_split("val").episodes if e["scene"] == "val_001"]
    assert sorted(eps, key=lambda e: e["id"]) == sorted(committed, key=lambda e: e["id"])


def test_val_episodes_are_valid_and_reachable():
    es = load_split("val")
    for e in es.episodes[::37]:
        scene = generate_scene(e["scene"])
        inst = scene.instance(e["target_instance_id"])
        assert inst.category == e["object_type"]
        geom = scene_geometry(scene.to_json())
        x, y = e["initial_position"]["x"], e["initial_position"]["y"]
        assert geom.is_navigable(x, y)
        d = geom.lookup(goal_field(geom, scene.instance_index(inst.id), 1.0), x, y)
        assert np.isfinite(d) and d == pytest.approx(e["shortest_path_length"], abs=1e-3)
        assert e["initial_orientation"] % 30 == 0


def test_prefix_is_representative():
    head = load_split("val").episodes[:24]
    assert len({e["scene"] for e in head}) == 15
    assert len({e["object_type"] for e in head}) == 12


def test_bad_file_errors_name_file_line_and_field(tmp_path):
    good = load_split("mini").episodes[:2]
    bad = dict(good[1])
    del bad["object_type"]
    path = tmp_path / "objectnav" / "broken.jsonl.gz"
    path.parent.mkdir(parents=True)
    path.write_bytes(gzip.compress((json.dumps(good[0]) + "\n" + json.dumps(bad) + "\n").encode()))
    with pytest.raises(EpisodeError, match=r"broken.jsonl.gz:2.*'object_type'"):
        load_split("broken", root=tmp_path)
    inf = dict(good[0], shortest_path_length=float("inf"))
    write_split(tmp_path / "objectnav" / "inf.jsonl.gz", [inf])
    with pytest.raises(EpisodeError, match="unreachable"):
        load_split("inf", root=tmp_path)
    with pytest.raises(EpisodeError, match="available splits"):
        load_split("nope", root=tmp_path)
