"""The statistics of one episode split: counts, path lengths, categories, rooms and language."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from vista_mani.envs.episodes.io import EpisodeSet
from vista_mani.envs.episodes.language.instructions import room_name
from vista_mani.envs.episodes.schema import R2R_SPLITS
from vista_mani.envs.scenes.splits import LANG_SPLITS

TASK_SPLITS: dict[str, tuple[str, ...]] = {
    "objectnav": ("train", "val", "test", "mini"),
    "langobjectnav": LANG_SPLITS + tuple(f"train_{s}" for s in LANG_SPLITS) + ("mini",),
    "r2r": R2R_SPLITS,
}
_WORD = re.compile(r"[a-z0-9]+(?:'[a-z0-9]+)?")


def tokenize(text: str) -> list[str]:
    """Lower-cased word tokens of ``text`` (punctuation and hyphens separate words)."""
    return _WORD.findall(text.lower())


def vocabulary(texts: Iterable[str]) -> set[str]:
    vocab: set[str] = set()
    for t in texts:
        vocab.update(tokenize(t))
    return vocab


def vocabulary_size(texts: Iterable[str]) -> int:
    return len(vocabulary(texts))


@dataclass(frozen=True)
class Distribution:
    """count, mean, std, min, median, p90, max of some values (NaN when there are none)."""

    count: int
    mean: float
    std: float
    min: float
    median: float
    p90: float
    max: float


def describe(values: Sequence[float]) -> Distribution:
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        nan = float("nan")
        return Distribution(0, nan, nan, nan, nan, nan, nan)
    return Distribution(
        count=int(a.size),
        mean=float(a.mean()),
        std=float(a.std()),
        min=float(a.min()),
        median=float(np.median(a)),
        p90=float(np.percentile(a, 90)),
        max=float(a.max()),
    )


def episode_instructions(ep: dict) -> list[str]:
    """All language of an episode: R2R's three instructions or the described-object descriptions."""
    for many, one in (("instructions", "instruction"), ("descriptions", "description")):
        if ep.get(many):
            return [str(s) for s in ep[many]]
        if ep.get(one):
            return [str(ep[one])]
    return []


def route_rooms(ep: dict) -> str:
    """The rooms an R2R reference path visits, in order, by their display names."""
    return " -> ".join(room_name(r) for r in ep.get("rooms") or [])


@dataclass(frozen=True)
class LanguageStats:
    """The instructions (R2R) or target descriptions (described objects) of a split."""

    texts: int
    words: list[int]  # words per text
    length: Distribution
    vocabulary: set[str]

    @property
    def vocabulary_size(self) -> int:
        return len(self.vocabulary)

    @classmethod
    def of(cls, episodes: list[dict]) -> LanguageStats:
        texts = [t for e in episodes for t in episode_instructions(e)]
        words = [len(tokenize(t)) for t in texts]
        return cls(len(texts), words, describe(words), vocabulary(texts))


@dataclass(frozen=True)
class RouteStats:
    """What R2R reference paths cross."""

    rooms_crossed: Distribution
    doors_crossed: Distribution
    room_types: Counter  # episodes whose path enters each room type


@dataclass(frozen=True)
class SplitStats:
    task: str
    split: str
    episodes: int
    scenes: int
    path_lengths: list[float]
    path_length: Distribution
    categories: Counter | None = None  # target categories (object goals)
    language: LanguageStats | None = None
    routes: RouteStats | None = None  # r2r
    targets: int | None = None  # langobjectnav: distinct (scene, instance) targets


def split_stats(es: EpisodeSet) -> SplitStats:
    """The statistics of one loaded split."""
    eps = es.episodes
    path_lengths = [float(e["shortest_path_length"]) for e in eps]
    routes = categories = language = targets = None
    if es.task == "r2r":
        language = LanguageStats.of(eps)
        routes = RouteStats(
            rooms_crossed=describe([len(e.get("rooms") or []) for e in eps]),
            doors_crossed=describe([len(e.get("doors") or []) for e in eps]),
            room_types=Counter(r for e in eps for r in set(e.get("rooms") or [])),
        )
    else:
        categories = Counter(e["object_type"] for e in eps)
    if es.task == "langobjectnav":
        language = LanguageStats.of(eps)
        targets = len({(e["scene"], e["target_instance_id"]) for e in eps})
    return SplitStats(
        task=es.task,
        split=es.split,
        episodes=len(eps),
        scenes=len({e["scene"] for e in eps}),
        path_lengths=path_lengths,
        path_length=describe(path_lengths),
        categories=categories,
        language=language,
        routes=routes,
        targets=targets,
    )
