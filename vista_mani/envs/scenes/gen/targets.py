"""Target stage: objects placed by their priors (:mod:`.priors`) on support surfaces or the floor.

Every spot obeys the same rules as the furniture: inside the room, out of door zones, clear of other
objects, and the room stays navigable with the object reachable. Variants (:mod:`..variants`) place
their extra objects through the same functions on the same :class:`PlacementContext`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vista_mani.envs.scenes.assets import furniture as fur
from vista_mani.envs.scenes.assets.meshes import instance_local_bounds
from vista_mani.envs.scenes.assets.objects import SIZE_SCALES, build_target
from vista_mani.envs.scenes.gen.furnish import Placed
from vista_mani.envs.scenes.gen.navigation import RoomNav
from vista_mani.envs.scenes.gen.priors import PLACEMENT_PRIORS
from vista_mani.envs.scenes.gen.rects import (
    Rect,
    frame_origin_for_center,
    rect_inside,
    rects_overlap,
    rounded,
)
from vista_mani.envs.scenes.spec import Instance, Room

FLOOR_TARGET_GAP = 0.25  # floor targets keep this from walls, furniture and other floor targets
SURFACE_TRIES = 12  # poses drawn on one support surface
FLOOR_TRIES = 40  # spots drawn on the floor of one room
#: How a floor object stands by default: in a corner, along a wall (else free in the room).
_FLOOR_MODES = {"HousePlant": "corner", "GarbageCan": "corner", "BaseballBat": "wall"}


@dataclass(kw_only=True)
class PlacementContext:
    """What target placement reads and reserves: rooms, furniture, navigability, occupied spots."""

    rng: np.random.Generator
    rooms: list[Room]
    furniture: list[Placed]
    navs: dict[str, RoomNav]
    zones: dict[str, list[Rect]]  # room id -> door clear zones
    surfaces: dict[str, list[fur.Surface]]  # furniture id -> its support surfaces
    floor_rects: dict[str, list[Rect]] = field(default_factory=dict)  # room id -> floor objects
    #: (support id, surface z) -> placed target rects (surface frame)
    on_surface: dict[tuple[str, float], list[Rect]] = field(default_factory=dict)


ExtrasFn = Callable[[PlacementContext, list[Instance]], list[Instance]]


def object_bounds(parts) -> tuple[np.ndarray, np.ndarray]:
    """Local bounding box ``(lo, hi)`` of an object made of ``parts``."""
    return instance_local_bounds(Instance("tmp", "target", "tmp", (0, 0, 0), 0.0, tuple(parts)))


def target_instance(
    cat: str, parts, attrs, room_id: str, position, yaw: float, support: str | None = None
) -> Instance:
    """The target instance ``<cat>_00`` at ``position`` (rounded as a spec stores it)."""
    return Instance(
        f"{cat}_00",
        "target",
        cat,
        rounded(position),
        round(yaw, 9),
        tuple(parts),
        room=room_id,
        support=support,
        attributes=attrs,
    )


def place_on_surface(
    ctx: PlacementContext, cat, parts, attrs, srf: fur.Surface, room_id
) -> Instance | None:
    """The object on support surface ``srf`` at a random free spot, or None; reserves the spot."""
    lo, hi = object_bounds(parts)
    height = hi[2] - lo[2]
    if height > srf.clearance - 0.02:
        return None
    fixed = cat in ("Television", "Laptop")
    margin = 0.015
    key = (srf.support_id, round(srf.z, 4))
    others = ctx.on_surface.get(key, [])
    for _ in range(SURFACE_TRIES):
        rel = 0.0 if fixed else float(ctx.rng.uniform(-math.pi, math.pi))
        c, s = abs(math.cos(rel)), abs(math.sin(rel))
        hx, hy = (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2
        ex, ey = c * hx + s * hy, s * hx + c * hy
        fu, fv = srf.half[0] - ex - margin, srf.half[1] - ey - margin
        if fu < 0 or fv < 0:
            return None
        u = float(ctx.rng.uniform(-fu, fu)) if not fixed else float(ctx.rng.uniform(-fu, fu)) * 0.3
        v = (
            float(ctx.rng.uniform(-fv, fv))
            if cat != "Television"
            else float(ctx.rng.uniform(-fv, fv)) * 0.2
        )
        local = Rect(u, v, hx, hy, rel)
        if any(rects_overlap(local, o, 0.03) for o in others):
            continue
        x, y = srf.to_world(u, v)
        nav = ctx.navs[room_id]
        if not nav.ok(access=[(x, y, 0.9)]):
            continue
        yaw = math.atan2(math.sin(srf.yaw + rel), math.cos(srf.yaw + rel))
        inst = target_instance(cat, parts, attrs, room_id, (x, y, srf.z), yaw, srf.support_id)
        ctx.on_surface.setdefault(key, []).append(local)
        return inst
    return None


def _place_on_floor(ctx: PlacementContext, cat, parts, attrs, room: Room) -> Instance | None:
    lo, hi = object_bounds(parts)
    hx, hy = (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2
    x0, y0, x1, y1 = room.bounds
    g = FLOOR_TARGET_GAP
    rng = ctx.rng
    for _ in range(FLOOR_TRIES):
        mode = _FLOOR_MODES.get(cat, "wall")
        if rng.random() < 0.3:
            mode = "wall" if mode == "corner" else "free"
        yaw = float(rng.uniform(-math.pi, math.pi))
        side = ["W", "E", "S", "N"][int(rng.integers(4))]
        if cat == "BaseballBat":  # lies parallel to the wall
            yaw = (0.0 if side in ("S", "N") else math.pi / 2) + float(rng.uniform(-0.15, 0.15))
        c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
        ex, ey = c * hx + s * hy, s * hx + c * hy
        off = g + float(rng.uniform(0.0, 0.15)) + 1e-3
        if mode == "corner":
            cx = x0 + off + ex if rng.random() < 0.5 else x1 - off - ex
            cy = y0 + off + ey if rng.random() < 0.5 else y1 - off - ey
        elif mode == "wall":
            if side in ("W", "E"):
                cx = x0 + off + ex if side == "W" else x1 - off - ex
                cy = float(rng.uniform(y0 + g + ey, y1 - g - ey))
            else:
                cy = y0 + off + ey if side == "S" else y1 - off - ey
                cx = float(rng.uniform(x0 + g + ex, x1 - g - ex))
        else:
            cx = float(rng.uniform(x0 + g + ex, x1 - g - ex))
            cy = float(rng.uniform(y0 + g + ey, y1 - g - ey))
        inst = floor_instance_at(ctx, cat, parts, attrs, room, cx, cy, yaw)
        if inst is not None:
            return inst
    return None


def floor_instance_at(
    ctx: PlacementContext, cat, parts, attrs, room: Room, cx, cy, yaw
) -> Instance | None:
    """The target standing on the floor with its footprint centred at (cx, cy), or None when that spot
    breaks a rule (room margin, doorways, furniture, other floor objects, navigability); reserves it."""
    lo, hi = object_bounds(parts)
    hx, hy = (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2
    g = FLOOR_TARGET_GAP
    nav = ctx.navs[room.id]
    rect = Rect(cx, cy, hx, hy, yaw)
    if not rect_inside(rect, room.bounds, g):
        return None
    if any(rects_overlap(rect, z) for z in ctx.zones[room.id]):
        return None
    if any(p.inst.room == room.id and rects_overlap(rect, p.rect, g) for p in ctx.furniture):
        return None
    if any(rects_overlap(rect, o, g) for o in ctx.floor_rects.get(room.id, [])):
        return None
    mask = nav.rect_mask(rect.grow(0.02))
    if not nav.ok(extra=mask, access=[(cx, cy, 0.9)]):
        return None
    nav.obst |= mask
    ctx.floor_rects.setdefault(room.id, []).append(rect)
    px, py = frame_origin_for_center(lo, hi, (cx, cy), yaw)
    return target_instance(cat, parts, attrs, room.id, (px, py, 0.0), yaw)


def _weighted_order(rng, items, weights):
    """``items`` in a random order, heavier ones earlier (weighted sampling without replacement)."""
    w = np.asarray(weights, dtype=float)
    if len(items) == 0:
        return []
    keys = rng.random(len(items)) ** (1.0 / np.maximum(w, 1e-9))
    return [items[i] for i in np.argsort(-keys)]


def place_target(
    ctx: PlacementContext,
    cat: str,
    build=None,
    priors=None,
    avoid: frozenset[str] = frozenset(),
) -> Instance | None:
    """Place one object of ``cat`` by its priors, with fallbacks and smaller sizes if nothing fits.

    ``build(size)`` makes the model (default: :func:`build_target`), ``priors`` replaces
    :data:`PLACEMENT_PRIORS` (uncommon objects), ``avoid`` names support ids and room ids (for floor
    spots) that must not be used (a distractor goes somewhere else than its original).
    """
    build = build or (lambda size: build_target(cat, ctx.rng, size=size))
    priors = priors or PLACEMENT_PRIORS[cat]
    floor_only = all(s == "floor" for _, s, _ in priors)
    rooms_by_type: dict[str, list[Room]] = {}
    for r in ctx.rooms:
        rooms_by_type.setdefault(r.type, []).append(r)
    room_of = {r.id: r for r in ctx.rooms}
    surfaces = ctx.surfaces
    first_size = None
    for size_try in range(3):
        parts, attrs = build(first_size)
        if size_try == 0:
            first_size = attrs["size"]
        cands, weights = [], []
        for room_type, support, w in priors:
            for room in rooms_by_type.get(room_type, []):
                if support == "floor":
                    cands.append(("floor", room))
                    weights.append(w)
                    continue
                for p in ctx.furniture:
                    if p.inst.room == room.id and p.inst.category == support:
                        srfs = surfaces[p.inst.id]
                        for k, srf in enumerate(srfs):
                            cands.append(("surface", srf))
                            weights.append(w * (1.0 if k == 0 else 0.4) / len(srfs))
        order = _weighted_order(ctx.rng, cands, weights)
        # fallbacks: any support surface (surface categories) or any floor (floor categories)
        if floor_only:
            fallback = [("floor", r) for r in ctx.rooms]
        else:
            fallback = [("surface", s) for p in ctx.furniture for s in surfaces[p.inst.id]]
        order += _weighted_order(ctx.rng, fallback, [1.0] * len(fallback))
        for kind, obj in order:
            if (obj.id if kind == "floor" else obj.support_id) in avoid:
                continue
            if kind == "floor":
                inst = _place_on_floor(ctx, cat, parts, attrs, obj)
            else:
                room_id = next(p.inst.room for p in ctx.furniture if p.inst.id == obj.support_id)
                inst = place_on_surface(ctx, cat, parts, attrs, obj, room_id)
            if inst is not None:
                assert inst.room in room_of
                return inst
        # nothing fitted: try a smaller model
        smaller = [s for s in SIZE_SCALES if SIZE_SCALES[s] < SIZE_SCALES[first_size]]
        first_size = smaller[-1] if smaller else "small"
    if not floor_only:  # last resort: on the floor somewhere
        parts, attrs = build("small")
        for r in ctx.rooms:
            if r.id in avoid:
                continue
            inst = _place_on_floor(ctx, cat, parts, attrs, r)
            if inst is not None:
                return inst
    return None
