"""The localizer interface, its registry, and the privileged ground-truth localizer ``gt``."""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vista_mani.agents.api import TaskSpec, coerce_options


class LocalizerError(ValueError):
    """Unknown localizer, bad option, or a model path that cannot be loaded (the message says which)."""


class Localizer:
    """Base class. Subclasses implement :meth:`relevance`; :meth:`reset` receives the goal text.

    - ``privileged``: True if :meth:`relevance` reads privileged observation keys (only ``gt``); the
      agent then declares itself privileged, so the results say so.
    - ``threshold``: the default confidence above which a pixel counts as the target (tuned per
      localizer on a train split; the agent's ``threshold`` option overrides it).
    """

    name: str = "base"
    privileged: bool = False
    threshold: float = 0.5

    def reset(self, goal: str, task: TaskSpec | None = None) -> None:
        self.goal = goal
        self.task = task

    def relevance(self, observation: dict) -> np.ndarray:
        """(H, W) float32 in [0, 1] over ``observation["rgb"]``: how much each pixel is the goal."""
        raise NotImplementedError

    @classmethod
    def prefetch(cls, localizers: Sequence[Localizer], observations: Sequence[dict]) -> None:
        """Batched policies call this with one frame per localizer before each one's own
        :meth:`relevance` calls, so that a model-based localizer can run one forward pass over all
        of them (``localizers`` share this class). The default does nothing."""


_REGISTRY: dict[str, str | type[Localizer]] = {
    "gt": "vista_mani.agents.localizers.base:GroundTruthLocalizer",
    "clip_ref": "vista_mani.agents.localizers.clip:ClipRefLocalizer",
    "clip_patch": "vista_mani.agents.localizers.clip:ClipPatchLocalizer",
    "clip_grad": "vista_mani.agents.localizers.clip:ClipGradLocalizer",
    "owl": "vista_mani.agents.localizers.owl:OwlLocalizer",
    "learned": "vista_mani.agents.localizers.semantic:SemanticLocalizer",
    "learned_zoom": "vista_mani.agents.localizers.semantic:ZoomedSemanticLocalizer",
    "learned_text": "vista_mani.agents.localizers.learned:LearnedLocalizer",
}


def register_localizer(name: str) -> Callable[[type[Localizer]], type[Localizer]]:
    """Class decorator: make a localizer available as ``localizer=name``."""

    def deco(cls: type[Localizer]) -> type[Localizer]:
        _REGISTRY[name] = cls
        cls.name = name
        return cls

    return deco


def _resolve(name: str) -> type[Localizer]:
    if name not in _REGISTRY:
        raise LocalizerError(f"localizer: unknown {name!r} (known: {', '.join(list_localizers())})")
    target = _REGISTRY[name]
    if isinstance(target, str):
        mod, _, attr = target.partition(":")
        target = getattr(importlib.import_module(mod), attr)
        _REGISTRY[name] = target
    return target


def localizer_class(name: str) -> type[Localizer]:
    return _resolve(name)


def make_localizer(name: str, options: dict[str, Any] | None = None) -> Localizer:
    """Build localizer ``name``; string options are converted to the constructor's parameter types."""
    cls = _resolve(name)
    try:
        kwargs = coerce_options(cls, options or {})
    except ValueError as e:
        raise LocalizerError(f"localizer {name!r}: {e}") from e
    loc = cls(**kwargs)
    loc.name = name
    return loc


def list_localizers() -> list[str]:
    return sorted(_REGISTRY)


def goal_text(task: TaskSpec) -> str:
    """The text a localizer looks for: the route's goal landmark (R2R: see
    :mod:`vista_mani.agents.nav.goal_grounding`), the description (language tasks) or the category as
    words ("AlarmClock" -> "alarm clock", "BasketBall" -> "basketball", "Television" -> "television")."""
    if task.task == "r2r" and task.instruction:
        from vista_mani.agents.nav.goal_grounding import ground_instruction

        return ground_instruction(task.instruction).landmark
    if task.instruction:
        return task.instruction
    return category_words(task.target_category)


def category_words(category: str) -> str:
    """A category id as words ("AlarmClock" -> "alarm clock", "BasketBall" -> "basketball")."""
    special = {"BasketBall": "basketball", "GarbageCan": "garbage can", "HousePlant": "house plant"}
    return special.get(category) or re.sub(r"(?<!^)(?=[A-Z])", " ", category).lower()


class GroundTruthLocalizer(Localizer):
    """The upper bound: the privileged mask of the goal instance (``observation["target_mask"]``)."""

    privileged = True
    threshold = 0.5

    def relevance(self, observation: dict) -> np.ndarray:
        if "target_mask" not in observation:
            raise LocalizerError(
                "localizer 'gt' needs observation['target_mask'] (a privileged key); the agent must "
                "declare privileged=True"
            )
        return np.asarray(observation["target_mask"], dtype=np.float32)


GroundTruthLocalizer.name = "gt"
