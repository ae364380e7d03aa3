"""Models of the 12 target categories, built from primitives and procedural lathe meshes.

Each builder returns parts in the object frame (base on z = 0, centred in x/y, "front" = +x), shaped so the
category reads at 1-3 m at 224x224: the silhouette carries the identity (handle, stem + leaf, tilted screen,
bells, trigger head), colours the attribute. :func:`build_target` samples the attributes
(``color`` from a per-category palette, ``size`` small/medium/large = real geometric scale, ``material``)
that language tasks ("a small red apple") refer to. The builders are in :mod:`.object_builders`.
"""

from __future__ import annotations

import numpy as np

from vista_mani.envs.scenes.assets.object_builders import BUILDERS
from vista_mani.envs.scenes.spec import Part

SIZE_SCALES: dict[str, float] = {"small": 0.8, "medium": 1.0, "large": 1.22}

#: Category -> colour name -> sRGB.
COLOR_PALETTES: dict[str, dict[str, tuple[float, float, float]]] = {
    "AlarmClock": {
        "red": (0.78, 0.1, 0.1),
        "black": (0.1, 0.1, 0.1),
        "white": (0.92, 0.92, 0.9),
        "blue": (0.15, 0.3, 0.7),
        "silver": (0.75, 0.75, 0.78),
        "green": (0.2, 0.55, 0.3),
    },
    "Apple": {
        "red": (0.72, 0.06, 0.07),
        "green": (0.48, 0.74, 0.2),
        "yellow": (0.9, 0.78, 0.22),
        "dark red": (0.45, 0.04, 0.08),
    },
    "BaseballBat": {
        "natural wood": (0.84, 0.68, 0.44),
        "dark brown": (0.35, 0.2, 0.1),
        "black": (0.08, 0.08, 0.08),
        "silver": (0.78, 0.78, 0.8),
        "red": (0.7, 0.1, 0.1),
    },
    "BasketBall": {
        "orange": (0.88, 0.42, 0.1),
        "brown": (0.55, 0.28, 0.12),
        "blue": (0.15, 0.3, 0.75),
    },
    "Bowl": {
        "white": (0.93, 0.93, 0.91),
        "blue": (0.15, 0.3, 0.7),
        "red": (0.75, 0.12, 0.1),
        "green": (0.25, 0.55, 0.3),
        "yellow": (0.92, 0.78, 0.2),
        "black": (0.1, 0.1, 0.1),
    },
    "GarbageCan": {
        "grey": (0.5, 0.5, 0.52),
        "black": (0.1, 0.1, 0.1),
        "white": (0.92, 0.92, 0.9),
        "blue": (0.12, 0.3, 0.65),
        "green": (0.15, 0.45, 0.2),
        "silver": (0.78, 0.78, 0.8),
    },
    "HousePlant": {
        "terracotta": (0.72, 0.38, 0.22),
        "white": (0.93, 0.93, 0.91),
        "black": (0.1, 0.1, 0.1),
        "blue": (0.15, 0.3, 0.65),
        "grey": (0.55, 0.55, 0.55),
    },
    "Laptop": {
        "silver": (0.78, 0.78, 0.8),
        "black": (0.1, 0.1, 0.11),
        "white": (0.93, 0.93, 0.93),
        "dark grey": (0.3, 0.3, 0.32),
        "rose gold": (0.85, 0.62, 0.55),
    },
    "Mug": {
        "white": (0.94, 0.94, 0.92),
        "red": (0.78, 0.1, 0.1),
        "blue": (0.15, 0.3, 0.72),
        "black": (0.08, 0.08, 0.08),
        "yellow": (0.94, 0.8, 0.2),
        "green": (0.2, 0.58, 0.3),
    },
    "SprayBottle": {
        "white": (0.94, 0.94, 0.94),
        "blue": (0.2, 0.45, 0.85),
        "green": (0.3, 0.75, 0.35),
        "yellow": (0.95, 0.85, 0.2),
        "pink": (0.92, 0.5, 0.65),
        "purple": (0.5, 0.3, 0.7),
    },
    "Television": {
        "black": (0.06, 0.06, 0.06),
        "silver": (0.72, 0.72, 0.75),
        "white": (0.9, 0.9, 0.9),
        "dark grey": (0.25, 0.25, 0.27),
    },
    "Vase": {
        "white": (0.93, 0.93, 0.9),
        "blue": (0.12, 0.28, 0.68),
        "red": (0.7, 0.12, 0.12),
        "green": (0.2, 0.5, 0.3),
        "gold": (0.82, 0.66, 0.25),
        "black": (0.1, 0.1, 0.1),
        "turquoise": (0.2, 0.7, 0.68),
    },
}

MATERIAL_CHOICES: dict[str, tuple[str, ...]] = {
    "AlarmClock": ("plastic", "metal"),
    "Apple": ("matte",),
    "BaseballBat": ("wood", "metal"),
    "BasketBall": ("matte",),
    "Bowl": ("ceramic", "plastic", "glass"),
    "GarbageCan": ("metal", "plastic"),
    "HousePlant": ("ceramic", "plastic"),
    "Laptop": ("metal", "plastic"),
    "Mug": ("ceramic", "plastic"),
    "SprayBottle": ("plastic",),
    "Television": ("plastic", "metal"),
    "Vase": ("ceramic", "glass"),
}


def normalize_parts(parts) -> tuple[Part, ...]:
    """Shift parts so the geometry's x/y bounding box is centred on the origin and its base is at z = 0."""
    from vista_mani.envs.scenes.assets.meshes import (
        instance_local_bounds,  # local import: meshes imports scene_spec only
    )
    from vista_mani.envs.scenes.spec import Instance

    lo, hi = instance_local_bounds(Instance("tmp", "target", "tmp", (0, 0, 0), 0.0, tuple(parts)))
    off = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    out = []
    for p in parts:
        pos = tuple(round(float(a + b), 6) for a, b in zip(p.pos, off, strict=True))
        out.append(Part(p.shape, p.size, pos, p.quat, p.color, p.material, p.texture, p.mesh))
    return tuple(out)


def build_target(
    category: str, rng: np.random.Generator, size: str | None = None, color: str | None = None
):
    """Sample one target model: ``(parts, attributes)`` with attributes color/size/material.

    ``size`` / ``color`` fix those attributes (distractors of a given appearance); the generator is
    advanced the same way either way, so fixing them does not shift later draws.
    """
    palette = COLOR_PALETTES[category]
    names = sorted(palette)
    drawn = names[int(rng.integers(len(names)))]
    if color is not None and color not in palette:
        raise ValueError(f"color: {color!r} is not one of {category}'s colours {names}")
    color = color or drawn
    if size is None:
        size = ("small", "medium", "large")[int(rng.integers(3))]
    mats = MATERIAL_CHOICES[category]
    material = mats[int(rng.integers(len(mats)))]
    if category == "BaseballBat" and color == "silver":
        material = "metal"
    s = SIZE_SCALES[size] * float(rng.uniform(0.95, 1.05))
    parts = normalize_parts(BUILDERS[category](palette[color], s, material, rng))
    return parts, {"color": color, "size": size, "material": material}
