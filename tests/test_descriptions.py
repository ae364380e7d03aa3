"""The description grammar: every phrasing parses back to its clauses; the predicates are true to geometry."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from tests.handmade import handmade_scene
from vista_mani.envs.episodes.language import descriptions as d
from vista_mani.envs.episodes.language.descriptions import (
    DescriptionError,
    check_description,
    parse_description,
)
from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_DESCRIPTIONS, UNCOMMON_PALETTES
from vista_mani.envs.scenes.spec import Part, SceneSpec


def _norm(c):
    return d.normalize_clauses(c)


def test_golden_parses():
    cases = {
        "the little red apple sitting on the desk next to the laptop": (
            "Apple",
            "red",
            "small",
            [["on", "desk"], ["near", "Laptop"]],
        ),
        "the mug near the TV stand": ("Mug", None, None, [["near", "tv_stand"]]),
        "the TV next to the sofa": ("Television", None, None, [["near", "sofa"]]),
        "the trash can tucked inside the shelving unit": (
            "GarbageCan",
            None,
            None,
            [["inside", "shelf"]],
        ),
        "the big dark red-coloured apple down on the floor somewhere in the kitchen": (
            "Apple",
            "dark red",
            "large",
            [["on", "floor"], ["in", "kitchen"]],
        ),
        "the vase that is turquoise hidden under the table": (
            "Vase",
            "turquoise",
            None,
            [["under", "table"]],
        ),
        "a yellow rubber duck": ("RubberDuck", None, None, []),
        "a snowman with a green scarf": ("Snowman", "green", None, []),
        "the bat beside the teapot": ("BaseballBat", None, None, [["near", "Teapot"]]),
    }
    for text, (cat, color, size, rels) in cases.items():
        got = _norm(parse_description(text))
        assert got == {"category": cat, "color": color, "size": size, "relations": rels}, text


@pytest.mark.parametrize(
    "text",
    [
        "the purple elephant",
        "the apple on the moon",
        "apple on the desk",
        "the apple that is",
        "the mug next to the",
        "the red mug on the desk and more",
    ],
)
def test_parser_rejects_what_it_cannot_account_for(text):
    with pytest.raises(DescriptionError):
        parse_description(text)


def test_every_phrasing_round_trips():
    """Each noun, colour form, size word and relation phrase, rendered and parsed back."""
    checked = 0
    for cat, nouns in d.CATEGORY_NOUNS.items():
        for k, (form, (size, words)) in enumerate(
            itertools.product(d.COLOR_FORMS, d.SIZE_WORDS.items())
        ):
            noun = nouns[k % len(nouns)]
            text = f"the {words[k % 3]} {form.format(c='blue', n=noun)}"
            got = _norm(parse_description(text))
            assert got == _norm({"category": cat, "color": "blue", "size": size}), text
            checked += 1
    lex = {
        "on": d.FURNITURE_NOUNS,
        "near": {**d.FURNITURE_NOUNS, **d.CATEGORY_NOUNS},
        "in": d.ROOM_NOUNS,
        "under": d.FURNITURE_NOUNS,
        "inside": d.FURNITURE_NOUNS,
    }
    for rel, phrases in d.RELATION_PHRASES.items():
        if rel == "on_floor":
            for p in phrases:
                got = _norm(parse_description(f"the mug {p}"))
                assert got["relations"] == [["on", "floor"]]
            continue
        for p in phrases:
            for arg, nouns in lex[rel].items():
                for n in nouns:
                    got = _norm(parse_description(f"the bowl {p.format(x=n)}"))
                    assert got["relations"] == [[rel, arg]], (p, n)
                    checked += 1
    assert checked > 300


def test_render_parse_random_clauses():
    rng = np.random.default_rng(0)
    cats = list(d.CATEGORY_NOUNS)
    rels = [
        ["on", "desk"],
        ["on", "floor"],
        ["near", "Laptop"],
        ["near", "tv_stand"],
        ["in", "living_room"],
        ["under", "table"],
        ["inside", "shelf"],
    ]
    for _ in range(500):
        cl = {
            "category": cats[int(rng.integers(len(cats)))],
            "color": [None, "red", "dark grey", "natural wood"][int(rng.integers(4))],
            "size": [None, "small", "medium", "large"][int(rng.integers(4))],
            "relations": [rels[i] for i in rng.permutation(len(rels))[: int(rng.integers(3))]],
        }
        text = d.render(cl, rng)
        assert _norm(parse_description(text)) == _norm(cl), text


def test_three_phrasings_per_attribute_and_relation():
    assert all(len(v) >= 3 for v in d.SIZE_WORDS.values())
    assert len(d.COLOR_FORMS) >= 3
    assert all(len(v) >= 3 for v in d.RELATION_PHRASES.values())
    assert all(len(v) == 3 for v in UNCOMMON_DESCRIPTIONS.values())


def test_uncommon_templates_parse():
    for cat, tpls in UNCOMMON_DESCRIPTIONS.items():
        color = sorted(UNCOMMON_PALETTES[cat])[0]
        for tpl in tpls:
            text = tpl.format(color=color)
            want = color if "{color}" in tpl else None
            got = _norm(parse_description(text))
            assert got == _norm({"category": cat, "color": want}), text


# ------------------------------------------------------------------ semantics on a hand-made scene
def _scene() -> SceneSpec:
    base = handmade_scene("hand_desc")
    insts = []
    for inst in base.instances:
        if inst.id == "Mug_00":
            inst = replace(inst, attributes={"color": "red", "size": "small"})
        elif inst.id == "Mug_01":
            inst = replace(inst, attributes={"color": "blue", "size": "small"})
        insts.append(inst)
    mug = (Part("cylinder", (0.045, 0.1), (0, 0, 0.05), color=(0.9, 0.1, 0.1, 1)),)
    under = base.instance("Mug_01")
    insts.append(
        replace(
            under,
            id="Mug_02",
            position=(4.3, 3.1, 0.0),
            parts=mug,
            attributes={"color": "red", "size": "large"},
        )
    )
    return replace(base, instances=tuple(insts))


def test_relations_follow_geometry():
    s = _scene()
    ref = lambda text: sorted(d.referents(parse_description(text), s))  # noqa: E731
    assert ref("the mug") == ["Mug_00", "Mug_01", "Mug_02"]
    assert ref("the mug on the table") == ["Mug_00"]
    assert ref("the mug on the floor") == ["Mug_01", "Mug_02"]
    assert ref("the mug under the table") == ["Mug_02"]
    assert ref("the mug near the table") == ["Mug_00", "Mug_02"]
    assert ref("the red mug") == ["Mug_00", "Mug_02"]
    assert ref("the small red mug") == ["Mug_00"]
    assert ref("the blue mug in the kitchen") == ["Mug_01"]
    assert ref("the mug in the bedroom") == []
    assert ref("the mug inside the table") == []  # the table has no inner level


def test_check_description_demands_exactly_the_target():
    s = _scene()
    check_description(
        "the mug under the table",
        {"category": "Mug", "relations": [["under", "table"]]},
        s,
        "Mug_02",
    )
    with pytest.raises(DescriptionError, match="picks out"):
        check_description("the red mug", {"category": "Mug", "color": "red"}, s, "Mug_00")
    with pytest.raises(DescriptionError, match="parses to"):
        check_description("the red mug", {"category": "Mug", "color": "blue"}, s, "Mug_00")
    # the hidden-control reading: "under X" counts as "near X"
    cl = {"category": "Mug", "color": "red", "size": "small", "relations": [["under", "table"]]}
    with pytest.raises(DescriptionError):
        check_description("the small red mug under the table", cl, s, "Mug_00")
    check_description("the small red mug under the table", cl, s, "Mug_00", relax_hidden=True)
