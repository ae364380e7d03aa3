"""ESC-style commonsense frontier scoring: explore first where the goal is likely to be, given what was seen.

ESC (Zhou et al., 2023) scores frontiers by commonsense relations between the goal and the objects and
rooms seen near them. Here:

* **Priors** come from the TRAIN scenes' co-occurrence statistics (``cooccurrence.json``, built by
  ``vista-mani data cooccurrence``): ``lift[c][f]`` = P(furniture f within 2 m | object c) / P(f within
  2 m | any object). The prior weight of f for the goal is ``log(lift)`` (clipped to [-1, 2]); furniture
  that the goal text itself names ("the mug *on the desk*", "*under the table*") gets +2 on top.
  Room types are not scored separately: the furniture types stand for them (beds, counters, sofas).
* **Evidence** comes from the agent's own camera: every ``every``-th step the landmark localizer (the
  project's ``learned`` text-conditioned segmenter, queried once per furniture type with its first noun)
  marks pixels above its threshold; with depth and the dead-reckoned pose they become map cells of a
  per-type evidence grid. Nothing privileged is used.
* **Score** of a frontier = ``weight * sum_f prior[f] * [f seen within radius of the frontier]`` minus
  its travel distance in metres / ``distance_scale``: a frontier next to a seen counter beats a nearer
  one by a bedroom door when looking for a mug. Without any evidence the score is the distance
  term alone, i.e. the default nearest-first order.

The goal category is read from the goal text with the noun tables stored in the JSON (longest noun
first); an unrecognised goal (free text naming no known object) gets no priors.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vista_mani.agents.nav.frontier import Frontier, FrontierContext
from vista_mani.agents.nav.mapping import backproject, body_to_map
from vista_mani.paths import model_file


def default_stats_path() -> Path:
    return model_file("cooccurrence.json")


class CommonsenseError(ValueError):
    """Missing or malformed co-occurrence file (named), or a landmark localizer that cannot query."""


def load_stats(path: str | Path | None = None) -> dict:
    p = Path(path) if path else default_stats_path()
    try:
        stats = json.loads(p.read_text())
    except FileNotFoundError as e:
        raise CommonsenseError(
            f"{p}: no co-occurrence statistics; build them with `vista-mani data cooccurrence`"
        ) from e
    except json.JSONDecodeError as e:
        raise CommonsenseError(f"{p}: not valid JSON ({e})") from e
    for key in ("lift", "category_nouns", "furniture_nouns"):
        if key not in stats:
            raise CommonsenseError(f"{p}: field {key!r} is missing")
    return stats


def _find(text: str, nouns: Sequence[str]) -> list[tuple[int, str]]:
    """(position, noun) of whole-word noun mentions, longest nouns claiming their span first."""
    low = text.lower()
    taken = np.zeros(len(low) + 1, dtype=bool)
    out = []
    for n in sorted(nouns, key=lambda s: (-len(s), s)):
        for m in re.finditer(r"(?<![a-z])" + re.escape(n.lower()) + r"(?![a-z])", low):
            if not taken[m.start() : m.end()].any():
                taken[m.start() : m.end()] = True
                out.append((m.start(), n))
    return sorted(out)


class CommonsenseScorer:
    """The frontier scorer (see the module docstring). Call :meth:`reset` per episode and
    :meth:`observe` per step; the frontier explorer calls the object itself."""

    def __init__(
        self,
        stats_path: str | None = None,
        landmarks: Any = None,
        radius: float = 2.0,
        weight: float = 1.0,
        distance_scale: float = 4.0,
        every: int = 2,
    ):
        self.stats = load_stats(stats_path)
        self.radius = float(radius)
        self.weight = float(weight)
        self.distance_scale = float(distance_scale)
        self.every = max(1, int(every))
        self.furniture = sorted(self.stats["furniture_nouns"])
        self.queries = [self.stats["furniture_nouns"][f][0] for f in self.furniture]
        self._landmarks = landmarks
        self.reset("")

    # ------------------------------------------------------------------ episode
    def _landmark_model(self):
        if self._landmarks is None:
            from vista_mani.agents.localizers import make_localizer

            self._landmarks = make_localizer("learned")
        if not callable(getattr(self._landmarks, "relevance_many", None)):
            raise CommonsenseError(
                f"landmark localizer {type(self._landmarks).__name__} has no relevance_many()"
            )
        return self._landmarks

    def goal_category(self, goal: str) -> str | None:
        """The first object noun of the goal; furniture nouns claim their words first ("TV stand")."""
        cats = self.stats["category_nouns"]
        furn = [n for ns in self.stats["furniture_nouns"].values() for n in ns]
        for _, noun in _find(goal, list(cats) + furn):
            if noun in cats:
                return cats[noun]
        return None

    def reset(self, goal: str, task: Any = None) -> None:
        self.goal = goal
        self.category = self.goal_category(goal) if goal else None
        prior = np.zeros(len(self.furniture))
        if self.category is not None and self.category in self.stats["lift"]:
            lift = self.stats["lift"][self.category]
            prior = np.array(
                [np.clip(math.log(max(lift[f], 1e-6)), -1.0, 2.0) for f in self.furniture]
            )
        named = (
            {f for f, ns in self.stats["furniture_nouns"].items() for _ in _find(goal, ns)}
            if goal
            else set()
        )
        for i, f in enumerate(self.furniture):
            if f in named:
                prior[i] += 2.0
        self.prior = prior
        self.evidence: list[np.ndarray] = []  # per furniture type: (N, 2) map points seen
        self._step = 0

    def observe(self, observation: dict, pose: Any, occupancy: Any) -> None:
        """Add this frame's landmark evidence (every ``every``-th call, and only if a prior is set)."""
        self._step += 1
        if not np.any(self.prior != 0) or (self._step - 1) % self.every:
            return
        model = self._landmark_model()
        rel = np.asarray(model.relevance_many(observation, self.queries))
        if not self.evidence:
            self.evidence = [np.zeros((0, 2)) for _ in self.furniture]
        thr = float(getattr(model, "threshold", 0.5))
        for i in range(len(self.furniture)):
            if self.prior[i] == 0:
                continue
            mask = rel[i] >= thr
            if mask.sum() < 20:  # a few stray pixels are not a sofa
                continue
            body, _ = backproject(
                observation["depth"],
                observation["intrinsics"],
                observation["camera_pose"],
                stride=4,
                mask=mask,
            )
            if len(body) == 0:
                continue
            pts = body_to_map(body, pose)[:, :2]
            # keep the evidence small: one point per 0.25 m cell
            keys = np.unique(np.round(pts / 0.25).astype(np.int64), axis=0) * 0.25
            self.evidence[i] = np.unique(np.vstack([self.evidence[i], keys]), axis=0)

    # ------------------------------------------------------------------ scoring
    def semantic_score(self, xy: Sequence[float]) -> float:
        if not self.evidence:
            return 0.0
        p = np.asarray(xy, dtype=float)
        s = 0.0
        for i, pts in enumerate(self.evidence):
            if len(pts) and np.min(np.hypot(*(pts - p).T)) < self.radius:
                s += self.prior[i]
        return s

    def __call__(self, frontiers: Sequence[Frontier], context: FrontierContext) -> list[float]:
        return [
            self.weight * self.semantic_score(f.centroid_xy) - f.distance / self.distance_scale
            for f in frontiers
        ]


def make_frontier_scorer(**options: Any) -> CommonsenseScorer:
    """The scorer the ``cow`` agent uses with ``commonsense=true``."""
    return CommonsenseScorer(**options)
