"""The held-out TRAIN episodes that agent choices are tuned on (:mod:`vista_mani.offline.heldout`)."""

from __future__ import annotations

import pytest


def test_heldout_ids_are_distinct_and_refuse_more_than_one_per_category():
    from vista_mani.offline.heldout import heldout_objectnav_ids

    ids = heldout_objectnav_ids(12)
    assert len(ids) == len(set(ids)) == 72
    with pytest.raises(ValueError, match="per_apartment=13"):
        heldout_objectnav_ids(13)
