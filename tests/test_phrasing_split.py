"""The ``val_unseen_phrasing`` R2R split and the gold ``sub_instructions`` of every R2R episode.

Fast file and text checks (no rendering): the held-out phrasings share no wording with the shipped
train instructions, the split is val_unseen's routes re-worded, every label agrees with its text,
the generator reproduces the shipped files for one scene, and validation names a bad label's field.
"""

from __future__ import annotations

import copy
import dataclasses
import re

import pytest

from vista_mani.agents.api import TaskSpec
from vista_mani.agents.nav.sub_instructions import KINDS, SubInstruction
from vista_mani.envs.episodes.gen import r2r as r2r_gen
from vista_mani.envs.episodes.io import load_split, write_manifest, write_split
from vista_mani.envs.episodes.language.heldout_phrasings import HELDOUT_PHRASINGS
from vista_mani.envs.episodes.language.instructions import (
    MAX_WORDS,
    MIN_WORDS,
    PHRASINGS,
    SUB_KINDS,
    word_count,
)
from vista_mani.envs.episodes.language.routes import PHRASING_SPLITS
from vista_mani.envs.episodes.schema import (
    R2R_LABEL_KEYS,
    R2R_LABEL_KINDS,
    R2R_SPLITS,
    EpisodeError,
    validate_r2r_episode,
)
from vista_mani.eval.run.tasks import scorer_for

_WORD = re.compile(r"[a-z0-9]+(?:'[a-z0-9]+)?")
_SLOT = re.compile(r"\{[^}]*\}")
SPLIT = "val_unseen_phrasing"


def _words(text: str) -> list[str]:
    return _WORD.findall(text.lower())


def _trigrams(words: list[str]) -> set[tuple[str, ...]]:
    return {tuple(words[i : i + 3]) for i in range(len(words) - 2)}


def _templates(entry) -> list[str]:
    if isinstance(entry, dict):
        return [t for v in entry.values() for t in _templates(v)]
    return list(entry)


@pytest.fixture(scope="module")
def train_texts() -> list[str]:
    return [t for e in load_split("train", task="r2r").episodes for t in e["instructions"]]


@pytest.fixture(scope="module")
def val_unseen() -> list[dict]:
    return load_split("val_unseen", task="r2r").episodes


@pytest.fixture(scope="module")
def phrasing() -> list[dict]:
    return load_split(SPLIT, task="r2r").episodes


def test_heldout_table_has_the_train_tables_structure():
    assert set(HELDOUT_PHRASINGS) == set(PHRASINGS) | {"padding"}
    for key, entry in PHRASINGS.items():
        held = HELDOUT_PHRASINGS[key]
        if isinstance(entry, dict):
            assert set(held) == set(entry), key
            assert all(len(v) >= 3 for v in held.values()), key
        else:
            assert len(held) >= 3, key
        # the same slots, so compose_labeled fills them the same way
        slots = {frozenset(_SLOT.findall(t)) for t in _templates(entry)}
        assert {frozenset(_SLOT.findall(t)) for t in _templates(held)} <= slots, key
    assert len(HELDOUT_PHRASINGS["padding"]) == 2


def _fixed_trigrams(template: str) -> set[tuple[str, ...]]:
    """Word 3-grams of a template's fixed text (within the text between its slots)."""
    return set().union(*(_trigrams(_words(seg)) for seg in _SLOT.split(template)))


def test_heldout_wording_is_disjoint_from_train(train_texts, phrasing):
    vocab = {w for t in train_texts for w in _words(t)}
    grams = set().union(*(_trigrams(_words(t)) for t in train_texts))
    for key, entry in HELDOUT_PHRASINGS.items():
        for template in _templates(entry):
            shared = _fixed_trigrams(template) & grams
            assert not shared, (key, template, shared)
            unseen = set(_words(_SLOT.sub(" ", template))) - vocab
            assert unseen, (key, template, "every word occurs in a train instruction")
    # and the other way round: no train template's fixed 3-gram made it into a held-out text
    train_grams = set().union(
        *(_fixed_trigrams(t) for e in PHRASINGS.values() for t in _templates(e))
    )
    assert len(train_grams) > 30
    for ep in phrasing:
        for text in ep["instructions"]:
            assert not _trigrams(_words(text)) & train_grams, (ep["id"], text)


def test_split_is_val_unseen_routes_reworded(val_unseen, phrasing):
    assert SPLIT in R2R_SPLITS and PHRASING_SPLITS[SPLIT] == "val_unseen"
    assert len(phrasing) == len(val_unseen) > 0
    route_keys = ("scene", "initial_position", "initial_orientation", "goal_position")
    route_keys += ("reference_path", "shortest_path", "shortest_path_length", "goal_landmark")
    for a, b in zip(val_unseen, phrasing, strict=True):
        assert {k: a[k] for k in route_keys} == {k: b[k] for k in route_keys}, b["id"]
        assert b["id"] == a["id"].replace("_r2r_val_unseen_", f"_r2r_{SPLIT}_")
        assert b["split"] == SPLIT and a["split"] == "val_unseen"
        assert not set(a["instructions"]) & set(b["instructions"]), b["id"]
        assert len(set(b["instructions"])) == 3 and b["instruction"] == b["instructions"][0]
    # R2R's length bounds hold as they do for the train wording
    for eps in (val_unseen, phrasing):
        n = [word_count(t) for e in eps for t in e["instructions"]]
        assert MIN_WORDS <= min(n) and max(n) <= MAX_WORDS


def _expected_strings(label: dict, direction_words: bool) -> list[str]:
    """The words of a label that its text must say, in the order it says them. Train's wording may
    leave a turn's direction word out ("face the other way"); the held-out wording always says it."""
    kind = label["kind"]
    if kind == "turn":
        return [label["direction"].split()[-1]] if direction_words else []
    if kind in ("leave", "enter"):
        return [label["room"]]
    if kind == "pass":
        return [label["landmark"]] + ([label["side"]] if label["side"] else [])
    return [label["landmark"]] + ([label["room"]] if label["room"] else [])


@pytest.mark.parametrize("split", R2R_SPLITS)
def test_gold_labels_agree_with_their_texts(split):
    for ep in load_split(split, task="r2r").episodes:
        assert len(ep["sub_instructions"]) == len(ep["instructions"]) == 3, ep["id"]
        for text, labels in zip(ep["instructions"], ep["sub_instructions"], strict=True):
            low, cursor = text.lower(), 0
            for label in labels:
                SubInstruction.from_dict(label)  # the runtime type accepts every gold label
                for s in _expected_strings(label, direction_words=split == SPLIT):
                    at = low.find(s.lower(), cursor)
                    assert at >= 0, (ep["id"], text, label, s)
                    cursor = at + len(s)
            assert labels[-1]["kind"] == "stop" and labels[-1]["landmark"], ep["id"]
            assert [lab["kind"] for lab in labels].count("stop") == 1, ep["id"]
            assert {k for lab in labels for k in lab} == set(R2R_LABEL_KEYS)


def test_label_kinds_agree_across_layers():
    assert R2R_LABEL_KINDS == SUB_KINDS == KINDS


def test_policies_never_get_the_gold_labels(phrasing):
    ep = phrasing[0]
    assert "sub_instructions" not in scorer_for("r2r").episode_fields(ep)
    assert not {"sub_instructions", "episode"} & {f.name for f in dataclasses.fields(TaskSpec)}


def test_generator_reproduces_the_shipped_files_for_one_scene(val_unseen, phrasing):
    scene = val_unseen[0]["scene"]
    kept, _, _ = r2r_gen.scene_episode_sets(scene, ("val_unseen", SPLIT))
    shipped = [e for e in val_unseen if e["scene"] == scene]
    assert [e["instructions"] for e in kept["val_unseen"]] == [e["instructions"] for e in shipped]
    assert kept["val_unseen"] == shipped
    assert kept[SPLIT] == [e for e in phrasing if e["scene"] == scene]


def test_validation_rejects_bad_labels(tmp_path, phrasing):
    ep = copy.deepcopy(phrasing[0])
    validate_r2r_episode(ep)
    bad = copy.deepcopy(ep)
    bad["sub_instructions"][0][0]["kind"] = "jump"
    with pytest.raises(EpisodeError, match=r"field 'sub_instructions'\[0\]\[0\]: kind 'jump'"):
        validate_r2r_episode(bad)
    bad = copy.deepcopy(ep)
    bad["sub_instructions"][1].reverse()  # stop first
    with pytest.raises(EpisodeError, match="sub_instructions.*'stop'"):
        validate_r2r_episode(bad)
    bad = copy.deepcopy(ep)
    del bad["sub_instructions"][2][0]["side"]
    with pytest.raises(EpisodeError, match=r"sub_instructions.*\[2\]\[0\].*keys"):
        validate_r2r_episode(bad)
    with pytest.raises(EpisodeError, match="missing field 'sub_instructions'"):
        validate_r2r_episode({k: v for k, v in ep.items() if k != "sub_instructions"})
    # through `datasets verify`: the message names the file, the episode and the field
    bad = copy.deepcopy(ep)
    bad["sub_instructions"][0][-1]["kind"] = "halt"
    path = tmp_path / "r2r" / f"{SPLIT}.jsonl.gz"
    sha = write_split(path, [bad])
    write_manifest(tmp_path / "r2r" / "manifest.json", {"splits": {SPLIT: {"sha256": sha}}})
    (problem,) = r2r_gen.verify([SPLIT], root=tmp_path)
    assert str(path) in problem and bad["id"] in problem and "sub_instructions" in problem
