"""Scene splits: which scene ids exist, their seeds, and which styles each split may use.

Mirrors RoboTHOR's 60 train / 15 val / 10 test apartments. Seeds live in disjoint ranges per split so no
val/test apartment can coincide with a train one, and val/test draw only held-out styles (palettes and
furniture variants never used in train, see :mod:`vista_mani.envs.scenes.styles`). ``mini`` is the first two val
scenes, for smoke tests; it is not a separate set of apartments.
"""

from __future__ import annotations

from vista_mani.envs.scenes.styles import STYLE_SETS

SPLITS: dict[str, int] = {"train": 60, "val": 15, "test": 10}
MINI_SCENES = 2
ALL_SPLITS: tuple[str, ...] = ("train", "val", "test", "mini")
#: The Pasture-style described-object splits of ``VistaLangObjectNav-v1`` (val scenes; ``train_<name>``
#: on train scenes), see :mod:`vista_mani.envs.episodes.gen.langobjectnav`.
LANG_SPLITS: tuple[str, ...] = (
    "uncommon",
    "appearance",
    "spatial",
    "appearance_distractors",
    "spatial_distractors",
    "hidden",
    "hidden_control",
)
_SEED_BASE = {"train": 100_000, "val": 200_000, "test": 300_000}
_SEED_RANGE = 100_000


def _check(split: str) -> None:
    if split not in ALL_SPLITS:
        raise ValueError(f"unknown split {split!r} (known: {ALL_SPLITS})")


def scene_ids(split: str) -> list[str]:
    """Scene ids of ``split`` in order, e.g. ``["val_000", ..., "val_014"]``."""
    _check(split)
    if split == "mini":
        return scene_ids("val")[:MINI_SCENES]
    return [f"{split}_{i:03d}" for i in range(SPLITS[split])]


def parse_scene_id(scene_id: str) -> tuple[str, int]:
    """``"val_003" -> ("val", 3)``; raises ValueError for ids outside the splits."""
    split, _, num = scene_id.rpartition("_")
    if split not in SPLITS or not num.isdigit() or not 0 <= int(num) < SPLITS[split]:
        raise ValueError(
            f"scene id {scene_id!r} is not '<train|val|test>_<index>' within the split sizes"
        )
    return split, int(num)


def scene_seed(scene_id: str) -> int:
    """The generator seed of a scene; the ranges of different splits never overlap."""
    split, idx = parse_scene_id(scene_id)
    assert idx < _SEED_RANGE
    return _SEED_BASE[split] + idx


def split_styles(split: str) -> tuple[str, ...]:
    """Style names a split draws from (train: the train set; val/mini and test: their held-out sets)."""
    _check(split)
    return STYLE_SETS["val" if split == "mini" else split]
