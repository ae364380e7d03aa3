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
