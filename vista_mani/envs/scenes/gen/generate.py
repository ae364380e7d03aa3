"""Procedural apartments: ``generate_scene(scene_id) -> SceneSpec``, deterministic from the scene's seed.

Pipeline (each step checks what later steps rely on, so a scene is valid by construction):

1. layout (:mod:`.layout`): 1-4 axis-aligned rooms packed into a rectangle by guillotine cuts (rooms
   ~3-5.5 m a side), room types by area (living room largest, bathroom smallest, distinct types);
2. doors (:mod:`.doors`): a random spanning tree over adjacent rooms (+ maybe one extra door), 0.9-1.1 m
   wide;
3. walls and floors (:mod:`.structure`): one instance per room side, 0.05 m half-walls inside, 0.1 m
   outside, gaps at doors;
4. furniture per room type (:mod:`.furniture_plan`, :mod:`.furnish`), backed against walls or placed
   relative to other pieces, never in a door's 0.9 m clear zone, footprints disjoint, and a navigation
   check (:mod:`.navigation`: free space eroded by 0.3 m, i.e. 0.6 m corridors, stays one connected
   piece reaching every door and the front of every support);
5. the 12 targets (:mod:`.targets`), each exactly once, placed by :data:`.priors.PLACEMENT_PRIORS` (room,
   support) with fallbacks;
6. every target findable from the main navigable area (:mod:`.findability`).

If a scene cannot be completed the generator retries with the next sub-seed, so every id always yields a
scene. All random draws of one try come from one generator, in the order of the steps above. Coordinates:
z up, floor z = 0, metres, yaw radians (see :mod:`vista_mani.envs.scenes.spec`).
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from functools import lru_cache

import numpy as np

from vista_mani.envs.scenes.assets import furniture as fur
from vista_mani.envs.scenes.gen.doors import place_doors
from vista_mani.envs.scenes.gen.errors import SceneGenerationError, TargetNotFindable
from vista_mani.envs.scenes.gen.findability import check_targets_findable
from vista_mani.envs.scenes.gen.furnish import Placed, place_furniture
from vista_mani.envs.scenes.gen.layout import (
    apartment_size,
    assign_room_types,
    partition_cells,
    room_bounds,
)
from vista_mani.envs.scenes.gen.navigation import RoomNav, door_zones
from vista_mani.envs.scenes.gen.priors import TARGET_ORDER
from vista_mani.envs.scenes.gen.rects import rounded
from vista_mani.envs.scenes.gen.structure import WALL_HEIGHT, room_structure
from vista_mani.envs.scenes.gen.targets import ExtrasFn, PlacementContext, place_target
from vista_mani.envs.scenes.spec import Instance, Room, SceneSpec, rgba
from vista_mani.envs.scenes.splits import parse_scene_id, scene_seed, split_styles
from vista_mani.envs.scenes.styles import get_style

MAX_ATTEMPTS = 20
ROOM_COUNT_P = {1: 0.12, 2: 0.28, 3: 0.3, 4: 0.3}  # how many rooms an apartment has
_KIND_ORDER = {"structure": 0, "furniture": 1, "target": 2}


def build_scene(
    scene_id: str,
    split: str,
    seed: int,
    attempt: int,
    extras: ExtrasFn | None = None,
    variant_pool: dict[str, tuple[str, ...]] | None = None,
) -> SceneSpec:
    """One layout try (sub-seed ``attempt``), not yet checked for findability.

    ``extras(ctx, targets)`` (language-task variants, :mod:`vista_mani.envs.scenes.variants`) may add,
    move or replace target instances after the 12 base targets are placed; it runs on the same placement
    context, so what it adds obeys the same navigability and overlap rules. ``variant_pool``
    replaces the style's furniture variants (the ``reshape`` variant,
    :mod:`vista_mani.envs.scenes.reshape`).
    """
    rng = np.random.default_rng([seed, attempt])
    styles = split_styles(split)
    style = get_style(styles[int(rng.integers(len(styles)))])
    n_rooms = int(rng.choice(list(ROOM_COUNT_P), p=list(ROOM_COUNT_P.values())))
    cells = partition_cells(rng, n_rooms)
    width, height = apartment_size(cells)
    types = assign_room_types(rng, cells)
    room_ids = [f"room_{i:02d}" for i in range(len(cells))]
    rooms = []
    for rid, cell, rtype in zip(room_ids, cells, types, strict=True):
        ftex, fcol = style.floors[rtype]
        wtex, wcol = style.walls[rtype]
        bounds = rounded(room_bounds(cell, width, height))
        rooms.append(Room(rid, rtype, bounds, rgba(fcol), ftex, rgba(wcol), wtex))
    doors = place_doors(rng, cells, room_ids)
    instances: list[Instance] = []
    k = 0
    for room, cell in zip(rooms, cells, strict=True):
        insts, k = room_structure(room, cell, width, height, doors, WALL_HEIGHT, k)
        instances += insts
    if variant_pool is not None:  # the style's colours, other shapes (chairs read the pool too)
        style = replace(style, variants=variant_pool)
    variants = {t: str(v[int(rng.integers(len(v)))]) for t, v in style.variants.items()}
    navs = {r.id: RoomNav(r.bounds, [d for d in doors if r.id in d.rooms]) for r in rooms}
    for r in rooms:
        if not navs[r.id].ok():
            raise SceneGenerationError(f"{scene_id}: empty room {r.id} is not navigable")
    counters: dict[str, int] = {}
    placed: list[Placed] = []
    for r in rooms:
        placed += place_furniture(
            rng, r, doors, navs[r.id], style, variants, counters, studio=len(rooms) == 1
        )
    ctx = PlacementContext(
        rng=rng,
        rooms=rooms,
        furniture=placed,
        navs=navs,
        zones={r.id: door_zones(r, doors) for r in rooms},
        surfaces={p.inst.id: fur.support_surfaces(p.inst) for p in placed},
    )
    targets = []
    for cat in TARGET_ORDER:
        inst = place_target(ctx, cat)
        if inst is None:
            raise SceneGenerationError(f"{scene_id}: could not place {cat}")
        targets.append(inst)
    if extras is not None:
        targets = extras(ctx, targets)
    instances += [p.inst for p in placed] + targets
    instances.sort(key=lambda i: (_KIND_ORDER[i.kind], i.id))
    return SceneSpec(
        scene_id, seed, split, style.name, tuple(rooms), tuple(doors), tuple(instances), WALL_HEIGHT
    )


@lru_cache(maxsize=256)
def base_attempt(scene_id: str) -> int:
    """The layout sub-seed that produced ``scene_id`` (variants rebuild the same layout from it)."""
    split, _ = parse_scene_id(scene_id)
    seed = scene_seed(scene_id)
    last: Exception | None = None
    for attempt in range(MAX_ATTEMPTS):
        try:
            check_targets_findable(build_scene(scene_id, split, seed, attempt))
            return attempt
        except SceneGenerationError as e:
            last = e
    raise SceneGenerationError(f"{scene_id}: no valid scene after {MAX_ATTEMPTS} attempts ({last})")


@lru_cache(maxsize=256)
def generate_scene(scene_id: str) -> SceneSpec:
    """The apartment of ``scene_id`` (e.g. ``"val_003"``); identical on every call and machine."""
    split, _ = parse_scene_id(scene_id)
    return build_scene(scene_id, split, scene_seed(scene_id), base_attempt(scene_id))


def generate_variant(scene_id: str, variant_id: str, extras: ExtrasFn) -> SceneSpec:
    """The layout of ``scene_id`` with ``extras`` applied, under the id ``variant_id``.

    Rooms, furniture and the base targets are exactly those of :func:`generate_scene` (same sub-seed);
    ``extras`` gets the placement context with its own generator (seeded by the variant id and a retry
    index) and is retried until the variant passes :func:`check_targets_findable`.
    """
    split, _ = parse_scene_id(scene_id)
    seed = scene_seed(scene_id)
    attempt = base_attempt(scene_id)
    tag = int(hashlib.sha256(variant_id.encode()).hexdigest()[:8], 16)
    last: Exception | None = None
    for retry in range(MAX_ATTEMPTS):
        vrng = np.random.default_rng([seed, attempt, tag, retry])

        def run(ctx, targets, _vrng=vrng):
            ctx.rng = _vrng
            return extras(ctx, targets)

        try:
            spec = build_scene(variant_id, split, seed, attempt, extras=run)
            check_targets_findable(spec)
            return spec
        except SceneGenerationError as e:
            last = e
    if isinstance(
        last, TargetNotFindable
    ):  # callers may repair this (e.g. leave the target unhidden)
        raise TargetNotFindable(
            f"{variant_id}: no valid variant after {MAX_ATTEMPTS} tries ({last})", last.target_id
        ) from last
    raise SceneGenerationError(
        f"{variant_id}: no valid variant after {MAX_ATTEMPTS} tries ({last})"
    )
