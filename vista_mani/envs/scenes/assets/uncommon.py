"""Models of 12 "uncommon" (long-tail) object categories for a CoWs-Pasture-style split.

The RoboTHOR targets (:data:`~vista_mani.envs.scenes.spec.TARGET_CATEGORIES`) are everyday objects a detector
has seen many times. Pasture's "uncommon objects" split asks the agent for things that are rare in
navigation training data, so success measures open-vocabulary grounding rather than memorised categories.
These 12 categories are disjoint from the RoboTHOR ones and are built the same way as
:mod:`vista_mani.envs.scenes.assets.objects`: from ``Part`` primitives and existing procedural meshes, in the object
frame (base on z = 0, centred in x/y, "front" = +x), at real-world scale, with the characteristic features
(spout + handle, tilted axis, white bands, ...) that make the silhouette readable at 1-3 m.

:func:`build_uncommon` samples ``color`` (from :data:`UNCOMMON_PALETTES`), ``size`` (small/medium/large =
:data:`~vista_mani.envs.scenes.assets.objects.SIZE_SCALES`) and ``material``; :data:`UNCOMMON_DESCRIPTIONS` holds
three noun-phrase templates per category that hold for every model the builder can produce, and
:data:`UNCOMMON_PLACEMENT` says where each category goes (same format as
:data:`vista_mani.envs.scenes.gen.priors.PLACEMENT_PRIORS`). The part builders are in
:mod:`.uncommon_builders`.
"""

from __future__ import annotations

import numpy as np

from vista_mani.envs.scenes.assets.objects import SIZE_SCALES, normalize_parts
from vista_mani.envs.scenes.assets.uncommon_builders import BUILDERS
from vista_mani.envs.scenes.spec import Part

UNCOMMON_CATEGORIES: tuple[str, ...] = (
    "Teapot",
    "Globe",
    "TrafficCone",
    "RubberDuck",
    "Toaster",
    "Kettlebell",
    "Hourglass",
    "Snowman",
    "Trophy",
    "Dumbbell",
    "FireExtinguisher",
    "Guitar",
)

#: Category -> colour name -> sRGB. The colour is that of the main body unless a comment says otherwise.
UNCOMMON_PALETTES: dict[str, dict[str, tuple[float, float, float]]] = {
    "Teapot": {
        "white": (0.93, 0.93, 0.9),
        "blue": (0.15, 0.3, 0.7),
        "red": (0.72, 0.12, 0.1),
        "green": (0.25, 0.5, 0.3),
    },
    # ocean colour of the sphere
    "Globe": {
        "blue": (0.12, 0.32, 0.72),
        "light blue": (0.45, 0.7, 0.9),
        "beige": (0.86, 0.78, 0.6),
    },
    "TrafficCone": {"orange": (0.98, 0.4, 0.05)},
    "RubberDuck": {"yellow": (0.98, 0.85, 0.1)},
    "Toaster": {
        "silver": (0.78, 0.78, 0.8),
        "black": (0.1, 0.1, 0.1),
        "red": (0.75, 0.1, 0.1),
        "white": (0.93, 0.93, 0.9),
    },
    "Kettlebell": {
        "black": (0.1, 0.1, 0.1),
        "grey": (0.45, 0.45, 0.47),
        "blue": (0.15, 0.3, 0.7),
        "pink": (0.92, 0.5, 0.65),
    },
    # frame colour
    "Hourglass": {
        "brown": (0.45, 0.28, 0.13),
        "gold": (0.82, 0.66, 0.25),
        "black": (0.1, 0.1, 0.1),
        "silver": (0.78, 0.78, 0.8),
    },
    # scarf colour
    "Snowman": {"red": (0.8, 0.1, 0.1), "green": (0.15, 0.55, 0.25), "blue": (0.15, 0.3, 0.75)},
    "Trophy": {"gold": (0.85, 0.68, 0.2), "silver": (0.8, 0.8, 0.83), "bronze": (0.7, 0.45, 0.22)},
    "Dumbbell": {
        "black": (0.1, 0.1, 0.1),
        "silver": (0.75, 0.75, 0.78),
        "blue": (0.15, 0.3, 0.7),
        "red": (0.75, 0.1, 0.1),
    },
    "FireExtinguisher": {"red": (0.8, 0.06, 0.05)},
    # body colour
    "Guitar": {
        "natural wood": (0.86, 0.64, 0.36),
        "black": (0.08, 0.08, 0.08),
        "red": (0.7, 0.1, 0.1),
        "dark brown": (0.38, 0.2, 0.1),
    },
}

UNCOMMON_MATERIALS: dict[str, tuple[str, ...]] = {
    "Teapot": ("ceramic",),
    "Globe": ("plastic",),
    "TrafficCone": ("plastic",),
    "RubberDuck": ("plastic",),
    "Toaster": ("metal", "plastic"),
    "Kettlebell": ("metal",),
    "Hourglass": ("wood", "metal"),
    "Snowman": ("matte",),
    "Trophy": ("metal",),
    "Dumbbell": ("metal",),
    "FireExtinguisher": ("metal",),
    "Guitar": ("wood",),
}

#: Three noun-phrase templates per category, each true of every model the builder makes. ``{color}``
#: is the sampled colour name (only used where the palette has more than one colour).
UNCOMMON_DESCRIPTIONS: dict[str, tuple[str, ...]] = {
    "Teapot": ("a {color} teapot", "a teapot with a spout and lid", "a {color} ceramic teapot"),
    "Globe": ("a {color} world globe", "a globe on a tilted stand", "a desk globe of the Earth"),
    "TrafficCone": (
        "an orange traffic cone",
        "a striped road cone",
        "a plastic cone with white stripes",
    ),
    "RubberDuck": ("a yellow rubber duck", "a rubber duck with an orange beak", "a toy bath duck"),
    "Toaster": ("a {color} toaster", "a two-slot toaster", "a kitchen toaster with a lever"),
    "Kettlebell": (
        "a {color} kettlebell",
        "a kettlebell with a loop handle",
        "a round kettlebell weight",
    ),
    "Hourglass": (
        "an hourglass with a {color} frame",
        "a sand timer hourglass",
        "an hourglass with two glass bulbs",
    ),
    "Snowman": (
        "a snowman with a {color} scarf",
        "a snowman figure with a top hat",
        "a snowman with a carrot nose",
    ),
    "Trophy": ("a {color} trophy cup", "a trophy with two handles", "a {color} trophy on a base"),
    "Dumbbell": ("a {color} dumbbell", "a dumbbell with weight plates", "a hand weight dumbbell"),
    "FireExtinguisher": (
        "a red fire extinguisher",
        "a fire extinguisher with a black hose",
        "a red extinguisher with a hose",
    ),
    "Guitar": (
        "a {color} acoustic guitar",
        "a guitar on a stand",
        "an acoustic guitar with a long neck",
    ),
}

#: category -> [(room_type, support_type, weight)], like :data:`~vista_mani.envs.scenes.gen.priors.PLACEMENT_PRIORS`.
UNCOMMON_PLACEMENT: dict[str, list[tuple[str, str, float]]] = {
    "Teapot": [
        ("kitchen", "counter", 3.0),
        ("kitchen", "table", 3.0),
        ("kitchen", "shelf", 1.0),
        ("living_room", "table", 1.0),
    ],
    "Globe": [
        ("office", "desk", 3.0),
        ("office", "shelf", 2.0),
        ("living_room", "shelf", 2.0),
        ("bedroom", "desk", 2.0),
    ],
    "TrafficCone": [
        ("office", "floor", 1.0),
        ("living_room", "floor", 1.0),
        ("bedroom", "floor", 1.0),
    ],
    "RubberDuck": [
        ("bathroom", "counter", 3.0),
        ("bathroom", "shelf", 3.0),
        ("bedroom", "shelf", 1.0),
        ("bedroom", "dresser", 1.0),
    ],
    "Toaster": [("kitchen", "counter", 5.0), ("kitchen", "table", 1.0)],
    "Kettlebell": [
        ("bedroom", "floor", 3.0),
        ("living_room", "floor", 2.0),
        ("office", "floor", 1.0),
    ],
    "Hourglass": [
        ("office", "desk", 3.0),
        ("office", "shelf", 2.0),
        ("living_room", "shelf", 2.0),
        ("living_room", "table", 1.0),
        ("bedroom", "dresser", 1.0),
    ],
    "Snowman": [
        ("living_room", "shelf", 2.0),
        ("living_room", "tv_stand", 2.0),
        ("living_room", "table", 1.0),
        ("bedroom", "dresser", 1.0),
    ],
    "Trophy": [
        ("living_room", "shelf", 3.0),
        ("living_room", "tv_stand", 1.0),
        ("bedroom", "shelf", 2.0),
        ("bedroom", "dresser", 2.0),
        ("office", "shelf", 2.0),
    ],
    "Dumbbell": [
        ("bedroom", "floor", 3.0),
        ("living_room", "floor", 2.0),
        ("office", "floor", 1.0),
    ],
    "FireExtinguisher": [
        ("kitchen", "floor", 4.0),
        ("office", "floor", 2.0),
        ("living_room", "floor", 1.0),
    ],
    "Guitar": [("living_room", "floor", 3.0), ("bedroom", "floor", 3.0), ("office", "floor", 1.0)],
}

assert set(BUILDERS) == set(UNCOMMON_CATEGORIES) == set(UNCOMMON_PALETTES)
assert set(UNCOMMON_DESCRIPTIONS) == set(UNCOMMON_PLACEMENT) == set(UNCOMMON_CATEGORIES)


def build_uncommon(
    category: str, rng: np.random.Generator, size: str | None = None
) -> tuple[tuple[Part, ...], dict[str, str]]:
    """Sample one uncommon-object model: ``(parts, attributes)`` with attributes color/size/material.

    Mirrors :func:`vista_mani.envs.scenes.assets.objects.build_target`: parts are normalized (base at z = 0, x/y centred).
    """
    if category not in BUILDERS:
        raise ValueError(
            f"unknown uncommon category {category!r} (known: {', '.join(UNCOMMON_CATEGORIES)})"
        )
    palette = UNCOMMON_PALETTES[category]
    names = sorted(palette)
    color = names[int(rng.integers(len(names)))]
    if size is None:
        size = ("small", "medium", "large")[int(rng.integers(3))]
    if size not in SIZE_SCALES:
        raise ValueError(f"unknown size {size!r} (known: {', '.join(SIZE_SCALES)})")
    mats = UNCOMMON_MATERIALS[category]
    material = mats[int(rng.integers(len(mats)))]
    s = SIZE_SCALES[size] * float(rng.uniform(0.95, 1.05))
    parts = normalize_parts(BUILDERS[category](palette[color], s, material, rng))
    return parts, {"color": color, "size": size, "material": material}
