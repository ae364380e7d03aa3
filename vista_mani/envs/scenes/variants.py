"""Scene variants for the Pasture-style described-object splits.

A variant is a base apartment (:func:`~.gen.generate.generate_scene`) with objects added or moved, under the
scene id ``"<base>~<variant>"`` (e.g. ``"val_003~hidden"``). Rooms, furniture and the 12 base targets are
those of the base scene (same layout sub-seed); the variant's own objects are placed by the same rules
(overlap, doorways, navigability) and the result must pass the same findability check.

Variants (:data:`VARIANTS`):

* ``uncommon``: the 12 long-tail objects of :mod:`.assets.uncommon` (``Teapot_00`` ...) are added;
* ``appearance_distractors``: per category one more instance (``Apple_01``) with another colour;
* ``spatial_distractors``: per category one more instance with the *same* appearance, on another type of
  furniture (or, for floor objects, in another room) than the original. A category whose distractor
  fits nowhere has none (rare: a full studio); the distractor splits leave such targets out;
* ``hidden``: each target is moved where it is partly hidden: on the floor under a table, desk or chair, or
  on an inner level of a shelf or TV stand; the move is recorded in ``attributes["placement"]``
  (e.g. ``"under table_01"``). A target that fits nowhere hidden, or whose hiding places cannot be seen
  from the navigable area in any of the retries, stays where it was (no placement key);
* ``hidden_control``: the same targets in plain view at the furniture they hide under or in, in the
  ``hidden`` variant of the scene: on its top when it has one below 1.2 m, else on the floor beside it
  (``attributes["placement"]``: ``"on table_01"`` / ``"beside chair_00"``), or on another top within
  reach of it (``"near shelf_00"``). A target with no such spot stays at its base place, without a
  placement, and both hidden splits leave it out;
* ``repaint``: the same apartment with every surrounding colour changed, targets untouched
  (:mod:`.repaint`): a development proxy on train apartments for val's unseen palettes; no language
  split uses it;
* ``reshape``: the apartment's layout seed and colours with furniture shapes no style uses
  (:mod:`.reshape`): the proxy for val's unseen furniture shapes; own episodes, no language split.
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

from vista_mani.envs.scenes.assets import furniture as fur
from vista_mani.envs.scenes.assets.objects import COLOR_PALETTES, SIZE_SCALES, build_target
from vista_mani.envs.scenes.gen.errors import SceneGenerationError, TargetNotFindable
from vista_mani.envs.scenes.gen.generate import generate_scene, generate_variant
from vista_mani.envs.scenes.gen.rects import footprint
from vista_mani.envs.scenes.gen.targets import (
    PlacementContext,
    floor_instance_at,
    object_bounds,
    place_on_surface,
    place_target,
    target_instance,
)
from vista_mani.envs.scenes.spec import Instance, SceneSpec

VARIANTS: tuple[str, ...] = (
    "uncommon",
    "appearance_distractors",
    "spatial_distractors",
    "hidden",
    "hidden_control",
    "repaint",
    "reshape",
)
UNDER_TYPES: tuple[str, ...] = ("table", "desk", "chair")
INSIDE_TYPES: tuple[str, ...] = ("shelf", "tv_stand")
SEP = "~"


class VariantError(ValueError):
    """Unknown variant or malformed variant scene id."""


def variant_id(base: str, variant: str) -> str:
    if variant not in VARIANTS:
        raise VariantError(f"variant: {variant!r} is not one of {VARIANTS}")
    return f"{base}{SEP}{variant}"


def split_variant_id(scene_id: str) -> tuple[str, str | None]:
    """``"val_003~hidden" -> ("val_003", "hidden")``; plain ids give ``(id, None)``."""
    if SEP not in scene_id:
        return scene_id, None
    base, variant = scene_id.split(SEP, 1)
    if variant not in VARIANTS:
        raise VariantError(f"scene id {scene_id!r}: variant {variant!r} is not one of {VARIANTS}")
    return base, variant


def _renamed(inst: Instance, k: int) -> Instance:
    return replace(inst, id=f"{inst.category}_{k:02d}")


# ----------------------------------------------------------------------------- uncommon
def _uncommon(ctx: PlacementContext, targets: list[Instance]) -> list[Instance]:
    from vista_mani.envs.scenes.assets.uncommon import (
        UNCOMMON_CATEGORIES,
        UNCOMMON_PLACEMENT,
        build_uncommon,
    )

    out = list(targets)
    for cat in UNCOMMON_CATEGORIES:
        inst = place_target(
            ctx,
            cat,
            build=lambda size, c=cat: build_uncommon(c, ctx.rng, size=size),
            priors=UNCOMMON_PLACEMENT[cat],
        )
        if inst is None:
            raise SceneGenerationError(f"could not place uncommon object {cat}")
        out.append(_renamed(inst, 0))
    return out


# ----------------------------------------------------------------------------- distractors
def _appearance_distractors(ctx: PlacementContext, targets: list[Instance]) -> list[Instance]:
    out = list(targets)
    for t in targets:
        colors = sorted(c for c in COLOR_PALETTES[t.category] if c != t.attributes["color"])
        color = colors[int(ctx.rng.integers(len(colors)))]
        inst = None
        for avoid in (frozenset({t.support or t.room}), frozenset({t.support} - {None})):
            inst = place_target(
                ctx,
                t.category,
                build=lambda size, c=t.category, col=color: build_target(c, ctx.rng, size, col),
                avoid=avoid,
            )
            if inst is not None:
                break
        if inst is not None:  # else the category has no distractor and leaves the split
            out.append(_renamed(inst, 1))
    return out


def _spatial_distractors(ctx: PlacementContext, targets: list[Instance]) -> list[Instance]:
    out = list(targets)
    for t in targets:
        if t.support is not None:
            sup_cat = next(p.inst.category for p in ctx.furniture if p.inst.id == t.support)
            strict = frozenset(p.inst.id for p in ctx.furniture if p.inst.category == sup_cat)
        else:
            strict = frozenset({t.room})
        inst = None
        loose = frozenset({t.support}) if t.support else frozenset()
        for avoid in (strict, loose):
            inst = place_target(
                ctx, t.category, build=lambda size, t=t: (t.parts, dict(t.attributes)), avoid=avoid
            )
            if inst is not None:
                break
        if inst is not None:  # else the category has no distractor and leaves the split
            out.append(_renamed(inst, 1))
    return out


# ----------------------------------------------------------------------------- hidden
def _try_under(ctx: PlacementContext, cat, parts, attrs, furn: Instance) -> Instance | None:
    """On the floor under ``furn``'s top, clear of its legs and panels, or None."""
    lo, hi = object_bounds(parts)
    h = hi[2] - lo[2]
    hx, hy = (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2
    boxes = [fur.part_aabb(p) for p in furn.parts]
    covers = [b for b in boxes if b[0][2] >= h + 0.06]
    if not covers:
        return None
    top = max(covers, key=lambda b: (b[1][0] - b[0][0]) * (b[1][1] - b[0][1]))
    rng = ctx.rng
    for _ in range(25):
        rel = (0.0 if rng.random() < 0.5 else math.pi / 2) + float(rng.uniform(-0.2, 0.2))
        c, s = abs(math.cos(rel)), abs(math.sin(rel))
        ex, ey = c * hx + s * hy, s * hx + c * hy
        u0, u1 = top[0][0] + ex + 0.03, top[1][0] - ex - 0.03
        v0, v1 = top[0][1] + ey + 0.03, top[1][1] - ey - 0.03
        if u0 > u1 or v0 > v1:
            return None
        u, v = float(rng.uniform(u0, u1)), float(rng.uniform(v0, v1))
        clash = any(
            b[0][2] < h + 0.03
            and b[0][0] < u + ex + 0.02
            and b[1][0] > u - ex - 0.02
            and b[0][1] < v + ey + 0.02
            and b[1][1] > v - ey - 0.02
            for b in boxes
        )
        if clash:
            continue
        cf, sf = math.cos(furn.yaw), math.sin(furn.yaw)
        x = furn.position[0] + cf * u - sf * v
        y = furn.position[1] + sf * u + cf * v
        yaw = math.atan2(math.sin(furn.yaw + rel), math.cos(furn.yaw + rel))
        return target_instance(cat, parts, attrs, furn.room, (x, y, 0.0), yaw)
    return None


def _hide(ctx: PlacementContext, t: Instance) -> Instance | None:
    rng = ctx.rng
    furn = [p.inst for p in ctx.furniture if p.inst.category in UNDER_TYPES + INSIDE_TYPES]
    order = [furn[i] for i in rng.permutation(len(furn))]
    sizes = [t.attributes["size"]] + [
        s for s in ("medium", "small") if SIZE_SCALES[s] < SIZE_SCALES[t.attributes["size"]]
    ]
    for size in sizes:
        parts, attrs = build_target(t.category, rng, size=size, color=t.attributes["color"])
        for f in order:
            if f.category in UNDER_TYPES:
                inst = _try_under(ctx, t.category, parts, attrs, f)
                rel = "under"
            else:
                inst = None
                rel = "inside"
                for srf in fur.support_surfaces(f):
                    if math.isfinite(srf.clearance):
                        inst = place_on_surface(ctx, t.category, parts, attrs, srf, f.room)
                        if inst is not None:
                            break
            if inst is not None:
                attrs = dict(inst.attributes, placement=f"{rel} {f.id}")
                return replace(inst, id=t.id, attributes=attrs)
    return None


def _hidden(
    ctx: PlacementContext, targets: list[Instance], keep: frozenset[str] = frozenset()
) -> list[Instance]:
    return [t if t.id in keep else (_hide(ctx, t) or t) for t in targets]


def _beside(ctx: PlacementContext, t: Instance, furn: Instance) -> Instance | None:
    """On the floor in plain view beside ``furn`` (centre at most 0.9 m from its footprint)."""
    lo, hi = object_bounds(t.parts)
    ext = max(hi[0] - lo[0], hi[1] - lo[1]) / 2
    room = next(r for r in ctx.rooms if r.id == furn.room)
    rect = footprint(furn)
    rng = ctx.rng
    for _ in range(80):
        side = int(rng.integers(4))
        d = float(rng.uniform(0.26 + ext, 0.9))
        if side < 2:
            u = (rect.hx + d) * (1 if side == 0 else -1)
            v = float(rng.uniform(-rect.hy, rect.hy))
        else:
            u = float(rng.uniform(-rect.hx, rect.hx))
            v = (rect.hy + d) * (1 if side == 2 else -1)
        c, s = math.cos(rect.yaw), math.sin(rect.yaw)
        cx, cy = rect.cx + c * u - s * v, rect.cy + s * u + c * v
        yaw = float(rng.uniform(-math.pi, math.pi))
        inst = floor_instance_at(ctx, t.category, t.parts, dict(t.attributes), room, cx, cy, yaw)
        if inst is not None:
            return replace(inst, id=t.id)
    return None


def _on_nearby(ctx: PlacementContext, t: Instance, furn: Instance) -> Instance | None:
    """On the top of another piece of furniture whose footprint is close enough to ``furn`` that the
    object's centre is within :data:`~.descriptions.NEAR_M` of it."""
    from vista_mani.envs.episodes.language.descriptions import NEAR_M, rect_gap

    rect = footprint(furn)
    for p in ctx.furniture:
        if p.inst.id == furn.id or p.inst.room != furn.room:
            continue
        for srf in fur.support_surfaces(p.inst):
            if math.isfinite(srf.clearance) or srf.z > 1.2:
                continue
            inst = place_on_surface(ctx, t.category, t.parts, dict(t.attributes), srf, furn.room)
            if inst is not None and rect_gap(rect, *inst.position[:2]) < NEAR_M - 0.1:
                return inst
    return None


def _hidden_control(
    ctx: PlacementContext, targets: list[Instance], hidden: SceneSpec
) -> list[Instance]:
    out = []
    for t in targets:
        h = hidden.instance(t.id)
        placement = h.attributes.get("placement")
        if placement is None:
            out.append(t)
            continue
        furn = hidden.instance(placement.split(" ", 1)[1])
        moved, where = None, "on"
        for srf in fur.support_surfaces(furn):  # plain view on its top (tables, desks, stands)
            if not math.isfinite(srf.clearance) and srf.z < 1.2:
                moved = place_on_surface(
                    ctx, t.category, h.parts, dict(h.attributes), srf, furn.room
                )
                if moved is not None:
                    break
        if moved is None:
            moved, where = _beside(ctx, h, furn), "beside"
        if moved is None:
            moved, where = _on_nearby(ctx, h, furn), "near"
        if (
            moved is None
        ):  # no plain-view spot: the target keeps its base place and leaves both splits
            out.append(t)
            continue
        attrs = dict(h.attributes, placement=f"{where} {furn.id}")
        out.append(replace(moved, id=t.id, attributes=attrs))
    return out


# ----------------------------------------------------------------------------- entry point
@lru_cache(maxsize=128)
def variant_scene(scene_id: str) -> SceneSpec:
    """The scene of a variant id (``"val_003~hidden"``); identical on every call and machine."""
    base, variant = split_variant_id(scene_id)
    if variant is None:
        return generate_scene(base)
    if variant == "repaint":
        from vista_mani.envs.scenes.repaint import repaint

        return repaint(generate_scene(base), scene_id)
    if variant == "reshape":
        from vista_mani.envs.scenes.reshape import reshape

        return reshape(base, scene_id)
    if variant == "hidden":
        # a target none of whose hiding places can be seen from the navigable area stays in plain view
        keep: frozenset[str] = frozenset()
        for _ in range(13):
            try:
                return generate_variant(base, scene_id, lambda c, t, k=keep: _hidden(c, t, k))
            except TargetNotFindable as e:
                if e.target_id in keep:
                    raise
                keep = keep | {e.target_id}
        raise VariantError(f"{scene_id}: could not hide the targets")  # unreachable: 12 targets
    if variant == "hidden_control":
        hidden = variant_scene(variant_id(base, "hidden"))

        def extras(ctx, targets):
            return _hidden_control(ctx, targets, hidden)
    else:
        extras = {
            "uncommon": _uncommon,
            "appearance_distractors": _appearance_distractors,
            "spatial_distractors": _spatial_distractors,
        }[variant]
    return generate_variant(base, scene_id, extras)


def hidden_targets(scene: SceneSpec) -> list[Instance]:
    """Targets of a hidden(-control) variant that were actually moved (have a ``placement``)."""
    return [t for t in scene.targets() if "placement" in t.attributes]


__all__ = [
    "VARIANTS",
    "VariantError",
    "hidden_targets",
    "split_variant_id",
    "variant_id",
    "variant_scene",
]
