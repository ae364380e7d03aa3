"""The project's captioner: static captions from the goal text, dynamic ones from what the agent sees.

Both produce the imagination data's grammar ("a kitchen with a counter and a red mug"), so the
diffusion model gets the kind of text it was trained on.

* ``static(goal)``: the most likely room and furniture for the goal, from caption statistics of the
  TRAIN goal views (:func:`build_priors`, written by ``vista-mani train imagination`` to
  ``data/models/caption_priors.json``), e.g. "a mug" -> "a kitchen with a counter and a mug".
* ``dynamic(goal, image)``: the furniture the learned localizer finds in the current view (its
  relevance for every furniture noun, pixels above its threshold) names the context, and the room
  is the train captions' most likely room for that furniture, e.g. "a bedroom with a bed and a mug".
  When no furniture is found, the caption falls back to the static one (counted in ``fallbacks``).
* ``immediate(goal, category, exclude)``: the *immediate* goal of dynamic imagination, the furniture
  the goal is most likely near and its room, e.g. "a bedroom with a dresser". Furniture the goal
  text names ("the mug *on the desk*") comes first, in the order named; then, for a known category,
  the commonsense priors (``lift`` of ``data/models/cooccurrence.json``, built from the TRAIN scenes:
  P(furniture within 2 m | category) / P(furniture within 2 m | any object)), largest first; for an
  unknown category, the static caption's furniture, then the furniture most often near any object
  (``p_near_any``). Furniture already searched (``exclude``) is skipped. The room is the train
  captions' ``room_of_furniture``.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vista_mani.agents.nav.commonsense import CommonsenseScorer, _find
from vista_mani.agents.vista.captions.base import Captioner
from vista_mani.paths import model_file

DEFAULT_PRIORS = model_file("caption_priors.json")
_FURNITURE = ("TV stand", "counter", "table", "desk", "sofa", "bed", "shelf", "chair", "dresser")
_PHRASE = re.compile(r"^an? (?P<room>[a-z ]+?) with (?P<rest>.+)$")


def article(words: str) -> str:
    return f"{'an' if words[:1].lower() in 'aeiou' else 'a'} {words}"


def with_article(goal: str) -> str:
    g = " ".join(goal.split())
    return g if re.match(r"^(a|an|the)\s", g, re.I) else article(g)


def _noun_of(phrase: str) -> str | None:
    for f in _FURNITURE:
        if phrase.endswith(" " + f):
            return f
    return None


def build_priors(captions: list[str], labels: list[str], kinds: list[str]) -> dict:
    """Room and furniture statistics of train captions: per goal label the most frequent room and
    context furniture; per furniture noun the most frequent room."""
    room_of: dict[str, Counter] = {}
    furn_of: dict[str, Counter] = {}
    room_of_furn: dict[str, Counter] = {}
    for cap, label, kind in zip(captions, labels, kinds, strict=True):
        m = _PHRASE.match(cap)
        if not m:
            continue
        room, phrases = m["room"], m["rest"].split(" and ")
        for p in phrases:
            n = _noun_of(p)
            if n:
                room_of_furn.setdefault(n, Counter())[room] += 1
        if kind != "object":
            continue
        room_of.setdefault(label, Counter())[room] += 1
        if len(phrases) > 1 and (n := _noun_of(phrases[0])):
            furn_of.setdefault(label, Counter())[n] += 1
    top = lambda c: c.most_common(1)[0][0]  # noqa: E731
    return {
        "schema_version": 1,
        "room_of_goal": {k: top(v) for k, v in sorted(room_of.items())},
        "furniture_of_goal": {k: top(v) for k, v in sorted(furn_of.items())},
        "room_of_furniture": {k: top(v) for k, v in sorted(room_of_furn.items())},
    }


class TemplateCaptioner(Captioner):
    """``captioner=template`` (the default): see the module docstring."""

    name = "template"

    def __init__(
        self,
        priors: str | None = None,
        localizer=None,
        min_pixels: int = 150,
        cooccurrence: str | None = None,
    ):
        p = Path(priors or DEFAULT_PRIORS)
        if not p.is_file():
            raise FileNotFoundError(
                f"caption priors: {p} does not exist (written by `vista-mani train imagination`)"
            )
        self.priors = json.loads(p.read_text())
        self.localizer = localizer
        self.min_pixels = int(min_pixels)
        self.fallbacks = 0
        self._cooccurrence = cooccurrence
        self._commonsense: CommonsenseScorer | None = None  # loaded on the first immediate()

    def _label(self, goal: str, category: str | None) -> str | None:
        if category and category in self.priors["room_of_goal"]:
            return category
        g = goal.lower()
        for label in self.priors["room_of_goal"]:  # "alarm clock" in "the blue alarm clock ..."
            words = re.sub(r"(?<!^)([A-Z])", r" \1", label).lower()
            if words in g or label.lower() in g:
                return label
        return None

    def static(self, goal: str, category: str | None = None) -> str:
        label = self._label(goal, category)
        room = self.priors["room_of_goal"].get(label, "room") if label else "room"
        furn = self.priors["furniture_of_goal"].get(label) if label else None
        parts = ([article(furn)] if furn else []) + [with_article(goal)]
        return f"{article(room)} with " + " and ".join(parts)

    def furniture_in_view(self, image: np.ndarray) -> list[str]:
        """Furniture nouns whose relevance marks >= ``min_pixels`` pixels, most pixels first."""
        if self.localizer is None:
            return []
        maps = self.localizer.relevance_many({"rgb": image}, list(_FURNITURE))
        thr = self.localizer.threshold
        px = [(int((m >= thr).sum()), f) for m, f in zip(maps, _FURNITURE, strict=True)]
        return [f for n, f in sorted(px, reverse=True) if n >= self.min_pixels]

    def dynamic(self, goal: str, image: np.ndarray, category: str | None = None) -> str:
        seen = self.furniture_in_view(image)[:2]
        if not seen:
            self.fallbacks += 1
            return self.static(goal, category)
        room = self.priors["room_of_furniture"].get(seen[0], "room")
        parts = [article(f) for f in seen] + [with_article(goal)]
        return f"{article(room)} with " + " and ".join(parts)

    # ------------------------------------------------------------ immediate goal
    def _priors_cs(self) -> CommonsenseScorer:
        """The commonsense tables (its ``stats``) and goal-category lookup; no model is loaded."""
        if self._commonsense is None:
            self._commonsense = CommonsenseScorer(self._cooccurrence)
        return self._commonsense

    def immediate_ranking(self, goal: str, category: str | None = None) -> list[str]:
        """Every furniture noun ("TV stand", "dresser", ...), the one the goal is most likely near
        first (the rule is in the module docstring)."""
        cs = self._priors_cs()
        stats = cs.stats
        noun = {k: v[0] for k, v in stats["furniture_nouns"].items()}  # "tv_stand" -> "TV stand"
        key_of = {mention: k for k, ns in stats["furniture_nouns"].items() for mention in ns}
        order: list[str] = []
        for _, mention in _find(goal, list(key_of)):
            if key_of[mention] not in order:
                order.append(key_of[mention])
        cat = category if category in stats["lift"] else None
        if cat is None:
            label = self._label(goal, category)
            cat = label if label in stats["lift"] else cs.goal_category(goal)
        if cat is not None and cat in stats["lift"]:
            lift = stats["lift"][cat]
            ranked = sorted(noun, key=lambda k: (-float(lift.get(k, 0.0)), k))
        else:
            furn = self.priors["furniture_of_goal"].get(self._label(goal, category) or "")
            near = stats.get("p_near_any", {})
            ranked = [k for k, n in noun.items() if n == furn]
            ranked += sorted(noun, key=lambda k: (-float(near.get(k, 0.0)), k))
        for k in ranked:
            if k not in order:
                order.append(k)
        return [noun[k] for k in order]

    def immediate(
        self, goal: str, category: str | None = None, exclude: Sequence[str] = ()
    ) -> tuple[str, str]:
        """(furniture noun, caption) of the immediate goal, e.g. ("dresser", "a bedroom with a
        dresser"): the first of :meth:`immediate_ranking` not in ``exclude`` (caption nouns or
        co-occurrence keys, any case); the first overall when everything is excluded."""
        ranking = self.immediate_ranking(goal, category)
        skip = {e.lower().replace("_", " ") for e in exclude}
        left = [f for f in ranking if f.lower() not in skip]
        furn = (left or ranking)[0]
        room = self.priors["room_of_furniture"].get(furn, "room")
        return furn, f"{article(room)} with {article(furn)}"
