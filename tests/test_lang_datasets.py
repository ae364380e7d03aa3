"""Pasture-style data sets: variants, the uniqueness checker on every committed episode, determinism."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from vista_mani.envs.episodes.gen import langobjectnav as lang_gen
from vista_mani.envs.episodes.io import load_manifest, load_split
from vista_mani.envs.episodes.language import descriptions as d
from vista_mani.envs.episodes.schema import LANGOBJECTNAV, parse_lang_split
from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_CATEGORIES
from vista_mani.envs.scenes.catalog import get_scene
from vista_mani.envs.scenes.gen.generate import generate_scene
from vista_mani.envs.scenes.spec import TARGET_CATEGORIES
from vista_mani.envs.scenes.splits import LANG_SPLITS
from vista_mani.envs.scenes.variants import VariantError, split_variant_id, variant_scene

VAL_SPLITS = LANG_SPLITS
TRAIN_SPLITS = tuple(f"train_{s}" for s in LANG_SPLITS)


def _split(name):
    return load_split(name, LANGOBJECTNAV).episodes


# ------------------------------------------------------------------ variants
def test_variant_keeps_the_base_layout():
    base = generate_scene("val_001")
    for v in ("uncommon", "appearance_distractors", "spatial_distractors", "hidden"):
        s = variant_scene(f"val_001~{v}")
        assert s.rooms == base.rooms and s.doors == base.doors
        furn = [i for i in s.instances if i.kind != "target"]
        assert furn == [i for i in base.instances if i.kind != "target"]


def test_variant_contents():
    s = variant_scene("val_002~uncommon")
    assert sorted(t.category for t in s.targets() if t.category not in TARGET_CATEGORIES) == sorted(
        UNCOMMON_CATEGORIES
    )
    a = variant_scene("val_002~appearance_distractors")
    sp = variant_scene("val_002~spatial_distractors")
    for cat in TARGET_CATEGORIES:
        t0, t1 = a.targets(cat)
        assert t0.attributes["color"] != t1.attributes["color"]
        u0, u1 = sp.targets(cat)
        assert u0.attributes == u1.attributes and u0.parts == u1.parts
        assert (u0.support, u0.position) != (u1.support, u1.position)


def test_hidden_placements_are_true_of_the_geometry():
    h = variant_scene("val_002~hidden")
    c = variant_scene("val_002~hidden_control")
    shapes_h, shapes_c = d.scene_shapes(h), d.scene_shapes(c)
    n = 0
    for t in h.targets():
        if "placement" not in t.attributes:
            continue
        rel, fid = t.attributes["placement"].split(" ")
        cat = h.instance(fid).category
        assert d.holds(rel, cat, shapes_h[t.id], h, shapes_h)
        ct = c.instance(t.id)
        if "placement" in ct.attributes:  # in plain view: not hidden there, but near
            assert not d.holds(rel, cat, shapes_c[t.id], c, shapes_c)
            assert d.holds("near", cat, shapes_c[t.id], c, shapes_c)
        n += 1
    assert n >= 8


def test_variant_ids():
    assert split_variant_id("val_003~hidden") == ("val_003", "hidden")
    assert split_variant_id("val_003") == ("val_003", None)
    with pytest.raises(VariantError, match="bogus"):
        split_variant_id("val_003~bogus")
    with pytest.raises(ValueError, match="not a langobjectnav split"):
        parse_lang_split("val")


# ------------------------------------------------------------------ committed data sets
def test_split_sizes_and_manifest():
    man = load_manifest(LANGOBJECTNAV)
    for name in VAL_SPLITS:
        eps = _split(name)
        assert len(eps) == 360, name
        assert len({e["scene"].split("~")[0] for e in eps}) == 15
        assert man["splits"][name]["episodes"] == 360
        assert all(e["lang_split"] == name and e["split"] == name for e in eps)
    for name in TRAIN_SPLITS:
        assert len(_split(name)) >= 1400, name
    assert len(_split("mini")) == 2 * len(VAL_SPLITS)


def test_targets_per_split():
    for name in ("appearance", "spatial", "appearance_distractors", "spatial_distractors"):
        per_scene = Counter(e["scene"] for e in _split(name))
        assert set(per_scene.values()) == {24}
        cats = Counter(e["object_type"] for e in _split(name))
        # 2 per target; a target left out (no distractor fitted, no unique description) gives its
        # episodes to the other targets of its scene
        assert set(cats) == set(TARGET_CATEGORIES) and min(cats.values()) >= 24, cats
        if not name.endswith("_distractors"):
            assert set(cats.values()) == {30}
    assert {e["object_type"] for e in _split("uncommon")} == set(UNCOMMON_CATEGORIES)
    hid, ctl = _split("hidden"), _split("hidden_control")
    assert {(e["scene"].split("~")[0], e["target_instance_id"]) for e in hid} == {
        (e["scene"].split("~")[0], e["target_instance_id"]) for e in ctl
    }
    assert {e["description"] for e in hid} == {e["description"] for e in ctl}


@pytest.mark.parametrize(
    "name",
    VAL_SPLITS + ("mini",) + tuple(pytest.param(s, marks=pytest.mark.slow) for s in TRAIN_SPLITS),
)
def test_checker_passes_on_every_episode(name):
    """Each of the three descriptions parses to its clauses and picks out exactly the target.

    The train splits are marked slow (about a minute each: their 60 variant scenes are regenerated)."""
    for ep in _split(name):
        lang_gen.check_episode(ep)
        assert len(set(ep["descriptions"])) >= 2 or ep["lang_split"] == "uncommon"
        assert math.isfinite(ep["shortest_path_length"]) and ep["shortest_path_length"] >= 0.5


def test_distractor_splits_need_their_clauses():
    """With distractors, dropping the distinguishing clauses makes a description ambiguous."""
    ambiguous = 0
    for ep in _split("appearance_distractors")[:60]:
        cl = dict(ep["description_clauses"][0], color=None, size=None)
        ambiguous += len(d.referents(cl, get_scene(ep["scene"]))) > 1
    assert ambiguous == 60
    ambiguous = 0
    for ep in _split("spatial_distractors")[:60]:
        cl = dict(ep["description_clauses"][0], relations=[])
        ambiguous += len(d.referents(cl, get_scene(ep["scene"]))) > 1
    assert ambiguous == 60


def test_phrasings_in_use():
    """At least three phrasings of each attribute and relation occur in the val splits."""
    texts = [t for n in VAL_SPLITS for e in _split(n) for t in e["descriptions"]]
    joined = "\n".join(texts)
    for rel, phrases in d.RELATION_PHRASES.items():
        used = [p for p in phrases if p.split("{x}")[0].strip() in joined]
        assert len(used) >= 3, (rel, used)
    for size, words in d.SIZE_WORDS.items():
        assert sum(f"the {w} " in joined for w in words) >= 3, size
    assert "-coloured " in joined and " that is " in joined


def test_generation_is_deterministic():
    eps, _ = lang_gen.scene_episodes("val_000", "spatial_distractors")
    for e in eps:
        e.pop("_order")
    committed = [e for e in _split("spatial_distractors") if e["scene"].startswith("val_000")]
    key = lambda e: e["id"]  # noqa: E731
    assert sorted(eps, key=key) == sorted(committed, key=key)
