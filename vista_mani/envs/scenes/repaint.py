"""The ``repaint`` scene variant: an apartment with every surrounding colour changed, targets untouched.

Why: val and test apartments keep the target categories' palettes but paint floors, walls and
furniture in colours no train style uses (:mod:`vista_mani.envs.scenes.styles`), and agents tuned on
held-out *train* apartments meet that shift only on val. ``"train_010~repaint"`` is train_010 with
the same layout, furniture and targets, whose rooms and non-target parts get one random colour map
per scene (a hue rotation, more saturation, a brightness scale; the same source colour always gets
the same new one, so a style stays coherent). It is a development proxy for unseen palettes on
train apartments, not a copy of any val or test palette; furniture *shapes* stay train variants.
"""

from __future__ import annotations

import colorsys
import hashlib
from dataclasses import replace

import numpy as np

from vista_mani.envs.scenes.spec import SceneSpec

RGBA = tuple[float, float, float, float]


class ColourMap:
    """One scene's colour map: rotate the hue by ``hue`` (turns), scale saturation by
    ``sat_scale`` and lift it by ``sat_add`` of what is left (so greys take a tint), scale
    brightness by ``value``."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.hue = float(rng.uniform(1 / 6, 5 / 6))
        self.sat_scale = float(rng.uniform(0.7, 1.2))
        self.sat_add = float(rng.uniform(0.05, 0.2))
        self.value = float(rng.uniform(0.8, 1.1))
        self.tint = float(rng.uniform(0.0, 1.0))  # hue given to colours without one

    def __call__(self, c: RGBA) -> RGBA:
        h, s, v = colorsys.rgb_to_hsv(*(min(1.0, max(0.0, float(x))) for x in c[:3]))
        if s < 0.05:
            h = self.tint
        h = (h + self.hue) % 1.0
        s = min(1.0, s * self.sat_scale + self.sat_add * (1.0 - s))
        v = min(1.0, v * self.value)
        r, g, b = colorsys.hsv_to_rgb(h, s, v)
        return (round(r, 4), round(g, 4), round(b, 4), float(c[3]))


def colour_map(scene_id: str) -> ColourMap:
    """The colour map of a repainted scene id, the same on every machine."""
    tag = int(hashlib.sha256(f"{scene_id}:repaint".encode()).hexdigest()[:8], 16)
    return ColourMap(np.random.default_rng(tag))


def repaint(base: SceneSpec, scene_id: str) -> SceneSpec:
    """``base`` under ``scene_id`` with rooms, walls, floors and furniture recoloured (targets kept)."""
    cmap = colour_map(scene_id)
    rooms = tuple(
        replace(r, floor_color=cmap(r.floor_color), wall_color=cmap(r.wall_color))
        for r in base.rooms
    )
    instances = tuple(
        inst
        if inst.kind == "target"
        else replace(inst, parts=tuple(replace(p, color=cmap(p.color)) for p in inst.parts))
        for inst in base.instances
    )
    return replace(base, scene_id=scene_id, rooms=rooms, instances=instances)
