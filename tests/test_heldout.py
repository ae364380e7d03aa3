"""The held-out TRAIN episodes that agent choices are tuned on (:mod:`vista_mani.offline.heldout`)."""

from __future__ import annotations

import pytest


def test_heldout_ids_are_distinct_and_refuse_more_than_one_per_category():
    from vista_mani.offline.heldout import heldout_objectnav_ids

    ids = heldout_objectnav_ids(12)
    assert len(ids) == len(set(ids)) == 72
    with pytest.raises(ValueError, match="per_apartment=13"):
        heldout_objectnav_ids(13)


def test_a_later_episode_index_gives_a_fresh_set_of_the_same_pairs():
    from vista_mani.offline.heldout import heldout_objectnav_ids, main

    first, second = heldout_objectnav_ids(12), heldout_objectnav_ids(12, episode=1)
    assert not set(first) & set(second)
    assert [i.rsplit("_", 1)[0] for i in first] == [i.rsplit("_", 1)[0] for i in second]
    assert all(i.endswith("_01") for i in second)
    with pytest.raises(ValueError, match="episode=10"):
        heldout_objectnav_ids(12, episode=10)
    with pytest.raises(SystemExit):
        main(["--episode", "10"])


def test_heldout_pasture_ids_are_the_first_per_heldout_apartment():
    from vista_mani.envs.episodes.io import load_split
    from vista_mani.offline.heldout import heldout_pasture_ids

    ids = heldout_pasture_ids("appearance", 4)
    assert len(ids) == len(set(ids)) == 24
    scenes = {
        e["id"]: e["scene"].split("~")[0]
        for e in load_split("train_appearance", task="langobjectnav").episodes
    }
    assert {scenes[i] for i in ids} == {f"train_{i:03d}" for i in range(0, 60, 10)}
    assert ids[0] == "train_000_appearance_AlarmClock_00_00"  # the split's first episode


def test_repainted_episodes_play_the_same_targets_in_new_colours(tmp_path):
    import json

    from vista_mani.envs.scenes.catalog import get_scene
    from vista_mani.envs.scenes.repaint import colour_map
    from vista_mani.eval.run.episode_file import load_episodes_file
    from vista_mani.offline.heldout import heldout_objectnav_ids, main

    out = tmp_path / "rp.jsonl"
    assert main(["--per-apartment", "1", "--episode", "2", "--repaint", str(out)]) == 0
    eps = [json.loads(line) for line in out.read_text().splitlines()]
    assert [e["id"] for e in eps] == [f"{i}~repaint" for i in heldout_objectnav_ids(1, episode=2)]
    assert len(load_episodes_file(out, "VistaObjectNav-v1").episodes) == len(eps)
    base, new = get_scene("train_010"), get_scene("train_010~repaint")
    assert new.scene_id == "train_010~repaint" and base.targets() == new.targets()
    assert [i.id for i in base.instances] == [i.id for i in new.instances]
    others = [
        (a, b) for a, b in zip(base.instances, new.instances, strict=True) if a.kind != "target"
    ]
    assert all(p.color != q.color for a, b in others for p, q in zip(a.parts, b.parts, strict=True))
    assert all(p.pos == q.pos for a, b in others for p, q in zip(a.parts, b.parts, strict=True))
    assert all(r.floor_color != s.floor_color for r, s in zip(base.rooms, new.rooms, strict=True))
    cmap = colour_map("train_010~repaint")  # the same colour always gets the same new one
    assert cmap((0.5, 0.4, 0.3, 1.0)) == cmap((0.5, 0.4, 0.3, 1.0)) != (0.5, 0.4, 0.3, 1.0)
    with pytest.raises(SystemExit):
        main(["--pasture", "appearance", "--repaint", str(out)])
