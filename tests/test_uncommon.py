"""The uncommon-object models: valid parts, real-world sizes, descriptions and placement data (no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from vista_mani.envs.scenes.assets.meshes import instance_local_bounds
from vista_mani.envs.scenes.assets.uncommon import (
    UNCOMMON_CATEGORIES,
    UNCOMMON_DESCRIPTIONS,
    UNCOMMON_PALETTES,
    UNCOMMON_PLACEMENT,
    build_uncommon,
)
from vista_mani.envs.scenes.spec import FURNITURE_TYPES, ROOM_TYPES, TARGET_CATEGORIES, Instance

SIZES = ("small", "medium", "large")
SEEDS = (0, 1, 2, 7, 42)


def _bounds(parts):
    return instance_local_bounds(Instance("u", "target", "u", (0.0, 0.0, 0.0), 0.0, parts))


def _is_floor(cat: str) -> bool:
    return all(sup == "floor" for _, sup, _ in UNCOMMON_PLACEMENT[cat])


def test_category_set():
    assert len(UNCOMMON_CATEGORIES) == 12 == len(set(UNCOMMON_CATEGORIES))
    assert not set(UNCOMMON_CATEGORIES) & set(TARGET_CATEGORIES)
    for table in (UNCOMMON_PALETTES, UNCOMMON_DESCRIPTIONS, UNCOMMON_PLACEMENT):
        assert set(table) == set(UNCOMMON_CATEGORIES)


@pytest.mark.parametrize("cat", UNCOMMON_CATEGORIES)
def test_builds_valid_and_sized(cat):
    floor = _is_floor(cat)
    heights = {}
    for size in SIZES:
        for seed in SEEDS:
            parts, attrs = build_uncommon(cat, np.random.default_rng(seed), size)
            assert 1 <= len(parts) <= 20
            assert attrs["size"] == size
            assert attrs["color"] in UNCOMMON_PALETTES[cat]
            assert attrs["material"]
            lo, hi = _bounds(parts)
            assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
            assert abs(lo[2]) < 1e-4, f"{cat}: base at z={lo[2]}"
            assert abs(lo[0] + hi[0]) < 1e-4 and abs(lo[1] + hi[1]) < 1e-4, f"{cat}: not centred"
            ext = hi - lo
            assert np.all(ext > 0.02)
            if floor:
                assert ext[2] <= 1.05, f"{cat} {size}: {ext[2]:.3f} m tall"
            else:
                assert ext[2] <= 0.40, f"{cat} {size}: {ext[2]:.3f} m tall"
                assert max(ext[0], ext[1]) <= 0.45, f"{cat} {size}: footprint {ext[:2]}"
            heights.setdefault(size, []).append(ext[2])
    assert min(heights["large"]) > max(heights["small"])


@pytest.mark.parametrize("cat", UNCOMMON_CATEGORIES)
def test_deterministic(cat):
    a = build_uncommon(cat, np.random.default_rng(3))
    b = build_uncommon(cat, np.random.default_rng(3))
    assert a == b


def test_random_size_and_attributes():
    seen = {build_uncommon("Trophy", np.random.default_rng(s))[1]["size"] for s in range(30)}
    assert seen == set(SIZES)


@pytest.mark.parametrize("cat", UNCOMMON_CATEGORIES)
def test_descriptions(cat):
    descs = UNCOMMON_DESCRIPTIONS[cat]
    assert len(descs) == 3 and len(set(descs)) == 3
    multi = len(UNCOMMON_PALETTES[cat]) > 1
    for d in descs:
        if "{color}" in d:
            assert multi, f"{cat}: only one colour, write it out instead of {{color}}"
        for color in UNCOMMON_PALETTES[cat]:
            text = d.format(color=color)
            assert "{" not in text and "}" not in text
            assert 3 <= len(text.split()) <= 8, text
            assert text == text.strip() and "  " not in text


def test_descriptions_distinct_across_categories():
    owner: dict[str, str] = {}
    for cat in UNCOMMON_CATEGORIES:
        for d in UNCOMMON_DESCRIPTIONS[cat]:
            for c in UNCOMMON_PALETTES[cat]:
                text = d.format(color=c)
                assert owner.setdefault(text, cat) == cat, f"{text!r}: {cat} and {owner[text]}"


def test_placement_names():
    for cat, pri in UNCOMMON_PLACEMENT.items():
        assert pri, cat
        for room, sup, w in pri:
            assert room in ROOM_TYPES, (cat, room)
            assert sup == "floor" or sup in FURNITURE_TYPES, (cat, sup)
            assert w > 0
        sups = {sup for _, sup, _ in pri}
        assert sups == {"floor"} or "floor" not in sups, f"{cat}: mixes floor and furniture"


def test_unknown_category():
    with pytest.raises(ValueError, match="Spaceship.*Teapot"):
        build_uncommon("Spaceship", np.random.default_rng(0))
    with pytest.raises(ValueError):
        build_uncommon("Apple", np.random.default_rng(0))
