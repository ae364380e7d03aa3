"""Dynamic mode's *immediate goal*: the furniture the goal is likely near, and where it was seen.

The ranking comes from the commonsense priors (:meth:`TemplateCaptioner.immediate`); the
landmark evidence from the ESC-style cue's per-furniture map points
(:class:`~vista_mani.agents.nav.commonsense.CommonsenseScorer`, the agent's own detections). A
furniture type the agent has passed within :data:`SEARCHED_RADIUS` counts as searched, so the
immediate goal moves on to the next likely one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

SEARCHED_RADIUS = 1.2
"""Furniture the agent has passed within this many metres of counts as searched."""


def searched_furniture(cue: Any, path: Sequence[tuple[float, float]]) -> list[str]:
    """Caption nouns of the furniture types seen and passed within :data:`SEARCHED_RADIUS` of the
    ``path`` (the agent's positions so far)."""
    if cue is None or not cue.evidence or not len(path):
        return []
    p = np.asarray(path, dtype=float)
    out: list[str] = []
    for key, pts in zip(cue.furniture, cue.evidence, strict=True):
        if not len(pts):
            continue
        d = np.hypot(*(pts[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
        if float(d.min()) < SEARCHED_RADIUS:
            out += list(cue.stats["furniture_nouns"][key])
    return out


def furniture_points(cue: Any, noun: str) -> np.ndarray:
    """Map points (N, 2) where furniture named ``noun`` (a caption noun) was seen; empty if none."""
    noun = noun.lower()
    if cue is None or not noun or not cue.evidence:
        return np.zeros((0, 2))
    for key, pts in zip(cue.furniture, cue.evidence, strict=True):
        if noun in (n.lower() for n in cue.stats["furniture_nouns"][key]):
            return pts
    return np.zeros((0, 2))
