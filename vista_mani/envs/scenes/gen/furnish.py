"""Furniture stage: each room's plan (:mod:`.furniture_plan`) placed piece by piece.

A piece is backed against a wall or placed relative to an earlier piece, never in a door's clear zone,
its footprint disjoint from the others, and only where the room stays navigable (:class:`.RoomNav`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vista_mani.envs.scenes.assets import furniture as fur
from vista_mani.envs.scenes.assets.furniture_builders import Palette
from vista_mani.envs.scenes.assets.meshes import instance_local_bounds
from vista_mani.envs.scenes.gen.furniture_plan import (
    WALL_RULES,
    AcrossFrom,
    AtSideOf,
    InCentre,
    InFrontOf,
    PlacementRule,
    PlanStep,
    furniture_plan,
)
from vista_mani.envs.scenes.gen.navigation import RoomNav, door_zones
from vista_mani.envs.scenes.gen.rects import (
    Rect,
    frame_origin_for_center,
    local_rect,
    rect_inside,
    rects_overlap,
    rounded,
)
from vista_mani.envs.scenes.spec import Door, Instance, Part, Room
from vista_mani.envs.scenes.styles import Style

PLACEMENT_TRIES = 30  # poses drawn per piece before it is left out
_SIDES = ("W", "E", "S", "N")
_SIDE_YAW = {"W": 0.0, "E": math.pi, "S": math.pi / 2, "N": -math.pi / 2}
_OPPOSITE = {"W": "E", "E": "W", "S": "N", "N": "S"}


@dataclass
class Placed:
    """A placed piece of furniture and its floor footprint."""

    inst: Instance
    rect: Rect


@dataclass(frozen=True)
class _Pose:
    """A candidate footprint centre and yaw; ``side`` is the wall a wall rule backed the piece against."""

    center: tuple[float, float]
    yaw: float
    side: str | None = None


def _palette(style: Style, rng: np.random.Generator) -> tuple[Palette, dict[str, str]]:
    wi = int(rng.integers(len(style.woods)))
    fi = int(rng.integers(len(style.fabrics)))
    wood, wood2 = style.woods[wi], style.woods[(wi + 1) % len(style.woods)]
    fab, fab2 = style.fabrics[fi], style.fabrics[(fi + 1) % len(style.fabrics)]
    pal = Palette(wood[1], wood2[1], fab[1], fab2[1], style.tops[0][1], style.metal)
    return pal, {"wood": wood[0], "fabric": fab[0], "top": style.tops[0][0]}


def _instance_at(
    iid, ftype, parts, rect_lo_hi, center_xy, yaw, room_id, attrs
) -> tuple[Instance, Rect]:
    """Instance whose footprint centre lands on ``center_xy`` (turns a rect centre into a frame origin)."""
    lo, hi = rect_lo_hi
    px, py = frame_origin_for_center(lo, hi, center_xy, yaw)
    inst = Instance(
        iid,
        "furniture",
        ftype,
        rounded((px, py, 0.0)),
        round(yaw, 9),
        parts,
        room=room_id,
        attributes=attrs,
    )
    return inst, local_rect(lo, hi, inst.position, inst.yaw)


def _front_access(rect: Rect, dist: float = 0.45) -> tuple[float, float, float]:
    ax, _ = rect.axes()
    return (rect.cx + ax[0] * (rect.hx + dist), rect.cy + ax[1] * (rect.hx + dist), 0.2)


def _build_piece(
    step: PlanStep,
    style: Style,
    variants: dict[str, str],
    pal: Palette,
    names: dict[str, str],
    rng: np.random.Generator,
) -> tuple[tuple[Part, ...], dict[str, str]]:
    """Parts and attributes of one piece: the room's variant of its type, sampled dimensions."""
    ftype, role = step.ftype, step.role
    pool = style.variants[ftype]
    if ftype == "chair":  # armchairs stand alone; desk/dining chairs are upright ones
        if role == "armchair":
            variant = "armchair" if "armchair" in pool else pool[0]
        else:
            variant = next((v for v in pool if v != "armchair"), pool[0])
    else:
        variant = variants[ftype]
    dims = fur.furniture_dims(ftype, variant, rng, role)
    parts = fur.build_furniture(ftype, variant, dims, pal)
    soft = ftype in ("sofa", "bed") or variant == "armchair"
    attrs = {
        "variant": variant,
        "color": names["fabric" if soft else "wood"],
        "material": "fabric" if soft else "wood",
    }
    return parts, attrs


# ----------------------------------------------------------------------------- one pose per rule
def _wall_pose(rng, bounds, ld: float, lw: float, side: str) -> _Pose | None:
    """Back against wall ``side`` at a random spot along it; None if the piece is wider than the wall."""
    x0, y0, x1, y1 = bounds
    yaw = _SIDE_YAW[side]
    along_len = (x1 - x0) if side in ("S", "N") else (y1 - y0)
    slack = along_len - lw - 0.04
    if slack < 0:
        return None
    t = float(rng.uniform(0.02, 0.02 + slack)) - along_len / 2 + lw / 2
    gap = 0.01
    if side == "W":
        cxy = (x0 + gap + ld / 2, (y0 + y1) / 2 + t)
    elif side == "E":
        cxy = (x1 - gap - ld / 2, (y0 + y1) / 2 + t)
    elif side == "S":
        cxy = ((x0 + x1) / 2 + t, y0 + gap + ld / 2)
    else:
        cxy = ((x0 + x1) / 2 + t, y1 - gap - ld / 2)
    return _Pose(cxy, yaw, side)


def _centre_pose(rng, bounds, ld: float, lw: float) -> _Pose:
    x0, y0, x1, y1 = bounds
    yaw = float(rng.choice([0.0, math.pi / 2]))
    ext = max(ld, lw) / 2 + 0.7
    if x1 - x0 < 2 * ext or y1 - y0 < 2 * ext:
        ext = max(ld, lw) / 2 + 0.3
    cxy = (
        float(rng.uniform(x0 + ext, max(x0 + ext, x1 - ext))),
        float(rng.uniform(y0 + ext, max(y0 + ext, y1 - ext))),
    )
    return _Pose(cxy, yaw)


def _front_pose(rng, rr: Rect, ftype: str, ld: float) -> _Pose:
    ax, ay = rr.axes()
    if ftype == "chair":  # tucked in front of a desk, facing it
        yaw = rr.yaw + math.pi
        dist = rr.hx + 0.06 + ld / 2
        lat = float(rng.uniform(-0.25, 0.25)) * rr.hy
    else:  # coffee table in front of the sofa
        yaw = rr.yaw
        dist = rr.hx + float(rng.uniform(0.38, 0.5)) + ld / 2
        lat = float(rng.uniform(-0.1, 0.1))
    return _Pose((rr.cx + ax[0] * dist + ay[0] * lat, rr.cy + ax[1] * dist + ay[1] * lat), yaw)


def _side_pose(rng, rr: Rect, ld: float) -> _Pose:
    """A chair at a long side of a dining table, facing it."""
    ax, ay = rr.axes()
    sgn = 1.0 if rng.random() < 0.5 else -1.0
    yaw = rr.yaw + (math.pi if sgn > 0 else 0.0)
    dist = rr.hx + 0.05 + ld / 2
    lat = float(rng.uniform(-0.3, 0.3)) * rr.hy
    cxy = (
        rr.cx + sgn * ax[0] * dist + ay[0] * lat,
        rr.cy + sgn * ax[1] * dist + ay[1] * lat,
    )
    return _Pose(cxy, yaw)


def _propose(
    rule: PlacementRule,
    rng,
    bounds,
    ftype: str,
    ld: float,
    lw: float,
    ref: Placed | None,
    sides_used: dict[int, str],
) -> _Pose | None:
    """One candidate pose under ``rule`` (``ref``: the piece it refers to); None: draw again."""
    if isinstance(rule, WALL_RULES):
        if isinstance(rule, AcrossFrom) and rule.of in sides_used and rng.random() < 0.8:
            side = _OPPOSITE[sides_used[rule.of]]
        else:
            side = _SIDES[int(rng.integers(4))]
        return _wall_pose(rng, bounds, ld, lw, side)
    if isinstance(rule, InCentre):
        return _centre_pose(rng, bounds, ld, lw)
    assert ref is not None
    if isinstance(rule, InFrontOf):
        return _front_pose(rng, ref.rect, ftype, ld)
    return _side_pose(rng, ref.rect, ld)


# ----------------------------------------------------------------------------- one room
def place_furniture(
    rng: np.random.Generator,
    room: Room,
    doors: list[Door],
    nav: RoomNav,
    style: Style,
    variants: dict[str, str],
    counters: dict[str, int],
    studio: bool,
) -> list[Placed]:
    """The furniture of one room; reserves its footprints in ``nav`` and counts ids in ``counters``."""
    pal, names = _palette(style, rng)
    zones = door_zones(room, doors)
    placed: list[Placed | None] = []
    sides_used: dict[int, str] = {}
    for idx, step in enumerate(furniture_plan(room.type, rng, studio)):
        ftype, rule = step.ftype, step.rule
        if rng.random() > step.prob:
            placed.append(None)
            continue
        parts, attrs = _build_piece(step, style, variants, pal, names, rng)
        lo, hi = instance_local_bounds(Instance("tmp", "furniture", ftype, (0, 0, 0), 0.0, parts))
        ld, lw = hi[0] - lo[0], hi[1] - lo[1]
        iid = f"{ftype}_{counters.get(ftype, 0):02d}"
        needs_ref = isinstance(rule, (InFrontOf, AtSideOf))
        ref = placed[rule.of] if needs_ref else None
        tries = 0 if needs_ref and ref is None else PLACEMENT_TRIES  # no piece to stand by
        result = None
        for _ in range(tries):
            pose = _propose(rule, rng, room.bounds, ftype, ld, lw, ref, sides_used)
            if pose is None:
                continue
            yaw = math.atan2(math.sin(pose.yaw), math.cos(pose.yaw))
            inst, rect = _instance_at(iid, ftype, parts, (lo, hi), pose.center, yaw, room.id, attrs)
            if not rect_inside(rect, room.bounds, 0.005):
                continue
            if any(rects_overlap(rect, z) for z in zones):
                continue
            gap = 0.05 if ftype == "chair" else 0.1
            if any(p is not None and rects_overlap(rect, p.rect, gap) for p in placed):
                continue
            access = [_front_access(rect)] if ftype in fur.SUPPORT_TYPES else []
            mask = nav.rect_mask(rect)
            if not nav.ok(extra=mask, access=access):
                continue
            nav.obst |= mask
            nav.access += access
            result = Placed(inst, rect)
            if pose.side is not None:
                sides_used[idx] = pose.side
            break
        placed.append(result)
        if result is not None:
            counters[ftype] = counters.get(ftype, 0) + 1
    return [p for p in placed if p is not None]
