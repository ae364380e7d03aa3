"""Procedural apartments: ``generate_scene(scene_id) -> SceneSpec``, deterministic from the scene's seed.

Pipeline (each step checks what later steps rely on, so a scene is valid by construction):

1. layout: 1-4 axis-aligned rooms packed into a rectangle by guillotine cuts (rooms ~3-5.5 m a side);
2. room types by area (living room largest, bathroom smallest, distinct types);
3. doors: a random spanning tree over adjacent rooms (+ maybe one extra door), 0.9-1.1 m wide;
4. walls (one instance per room side, 0.05 m half-walls inside, 0.1 m outside; gaps at doors) and floors;
5. furniture per room type, backed against walls or placed relative to other pieces, never in a door's
   0.9 m clear zone, footprints disjoint, and a navigation check (free space eroded by 0.3 m, i.e. 0.6 m
   corridors, stays one connected piece reaching every door and the front of every support);
6. the 12 targets, each exactly once, placed by :data:`PLACEMENT_PRIORS` (room, support) with fallbacks.

If a scene cannot be completed the generator retries with the next sub-seed, so every id always yields a
scene. Coordinates: z up, floor z = 0, metres, yaw radians (see :mod:`.scene_spec`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import ndimage

from vista_mani.envs.scenes.assets import furniture as fur
from vista_mani.envs.scenes.assets.meshes import instance_local_bounds
from vista_mani.envs.scenes.assets.objects import SIZE_SCALES, build_target
from vista_mani.envs.scenes.spec import TARGET_CATEGORIES, Door, Instance, Part, Room, SceneSpec
from vista_mani.envs.scenes.splits import parse_scene_id, scene_seed, split_styles
from vista_mani.envs.scenes.styles import Style, get_style

WALL_T = 0.1  # outer wall thickness; inner walls are two 0.05 m halves, one per room
HALF_T = WALL_T / 2
WALL_HEIGHT = 2.7  # no ceiling: taller walls fill more of a 90 deg view
FLOOR_T = 0.02
DOOR_CLEAR = 0.9  # furniture-free depth on both sides of a doorway
CORRIDOR = 0.6  # minimum free corridor width
AGENT_RADIUS = 0.18
CEILING_COLOR = (0.93, 0.93, 0.91, 1.0)
FLOOR_TARGET_GAP = 0.25  # floor targets keep this from walls, furniture and other floor targets
GRID_RES = 0.05
MAX_ATTEMPTS = 20

#: category -> [(room_type, support_type, weight)]; support_type is a furniture type or "floor".
#: Exported as data so a commonsense agent can learn/compare them (they are the generator's priors).
PLACEMENT_PRIORS: dict[str, list[tuple[str, str, float]]] = {
    "AlarmClock": [("bedroom", "dresser", 4.0), ("bedroom", "desk", 2.0), ("bedroom", "shelf", 1.0),
                   ("office", "desk", 2.0), ("office", "shelf", 1.0), ("living_room", "shelf", 0.5)],
    "Apple": [("kitchen", "counter", 3.0), ("kitchen", "table", 3.0), ("living_room", "table", 1.0),
              ("living_room", "counter", 1.0)],
    "BaseballBat": [("bedroom", "floor", 3.0), ("living_room", "floor", 1.0), ("office", "floor", 1.0)],
    "BasketBall": [("bedroom", "floor", 3.0), ("living_room", "floor", 2.0), ("office", "floor", 1.0)],
    "Bowl": [("kitchen", "counter", 3.0), ("kitchen", "table", 2.0), ("kitchen", "shelf", 1.0),
             ("living_room", "table", 1.0), ("living_room", "counter", 1.0)],
    "GarbageCan": [("kitchen", "floor", 4.0), ("bathroom", "floor", 2.0), ("office", "floor", 2.0),
                   ("living_room", "floor", 0.5)],
    "HousePlant": [("living_room", "floor", 4.0), ("office", "floor", 1.0), ("bedroom", "floor", 1.0)],
    "Laptop": [("office", "desk", 4.0), ("bedroom", "desk", 3.0), ("living_room", "table", 1.0),
               ("living_room", "desk", 2.0), ("kitchen", "table", 1.0), ("bedroom", "dresser", 0.5)],
    "Mug": [("kitchen", "counter", 3.0), ("kitchen", "table", 2.0), ("office", "desk", 2.0),
            ("living_room", "table", 1.0), ("living_room", "counter", 1.0)],
    "SprayBottle": [("kitchen", "counter", 3.0), ("bathroom", "counter", 3.0), ("bathroom", "shelf", 2.0),
                    ("living_room", "counter", 1.0)],
    "Television": [("living_room", "tv_stand", 6.0), ("bedroom", "dresser", 2.0), ("bedroom", "tv_stand", 2.0),
                   ("office", "shelf", 0.2)],
    "Vase": [("living_room", "shelf", 2.0), ("living_room", "table", 2.0), ("living_room", "tv_stand", 2.0),
             ("bedroom", "dresser", 1.0), ("kitchen", "table", 1.0), ("office", "shelf", 1.0)],
}  # fmt: skip
FLOOR_CATEGORIES: tuple[str, ...] = tuple(
    c for c, pri in PLACEMENT_PRIORS.items() if all(s == "floor" for _, s, _ in pri)
)
_TARGET_ORDER = ("Television", "Laptop", "GarbageCan", "HousePlant", "BasketBall", "BaseballBat", "Vase",
                 "AlarmClock", "Bowl", "SprayBottle", "Mug", "Apple")  # fmt: skip
assert sorted(_TARGET_ORDER) == sorted(TARGET_CATEGORIES) == sorted(PLACEMENT_PRIORS)
_KIND_ORDER = {"structure": 0, "furniture": 1, "target": 2}


class SceneGenerationError(RuntimeError):
    """No valid scene could be generated for a scene id (should not happen for the shipped splits)."""


class TargetNotFindable(SceneGenerationError):
    """A target of a generated layout cannot be won from the navigable area (``target_id`` says which)."""

    def __init__(self, message: str, target_id: str):
        super().__init__(message)
        self.target_id = target_id


# ----------------------------------------------------------------------------- rectangles
@dataclass(frozen=True)
class Rect:
    """A rotated rectangle on the floor: centre, half extents along its own axes, yaw (radians)."""

    cx: float
    cy: float
    hx: float
    hy: float
    yaw: float = 0.0

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([c, s]), np.array([-s, c])

    def corners(self) -> np.ndarray:
        ax, ay = self.axes()
        c = np.array([self.cx, self.cy])
        return np.array(
            [
                c + sx * self.hx * ax + sy * self.hy * ay
                for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
            ]
        )

    def grow(self, m: float) -> Rect:
        return Rect(self.cx, self.cy, self.hx + m, self.hy + m, self.yaw)

    def aabb(self) -> tuple[float, float, float, float]:
        c = self.corners()
        return (
            float(c[:, 0].min()),
            float(c[:, 1].min()),
            float(c[:, 0].max()),
            float(c[:, 1].max()),
        )

    def contains_points(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = x - self.cx, y - self.cy
        return (np.abs(c * dx + s * dy) <= self.hx) & (np.abs(-s * dx + c * dy) <= self.hy)


def rects_overlap(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    """Separating-axis test; True if the rectangles overlap or are closer than ``gap`` along an axis."""
    ca, cb = a.corners(), b.corners()
    for ax in (*a.axes(), *b.axes()):
        pa, pb = ca @ ax, cb @ ax
        if pa.max() + gap <= pb.min() or pb.max() + gap <= pa.min():
            return False
    return True


def rect_inside(r: Rect, bounds, margin: float = 0.0) -> bool:
    x0, y0, x1, y1 = r.aabb()
    return (
        x0 >= bounds[0] + margin - 1e-9
        and y0 >= bounds[1] + margin - 1e-9
        and x1 <= bounds[2] - margin + 1e-9
        and y1 <= bounds[3] - margin + 1e-9
    )


def _local_rect(lo, hi, position, yaw) -> Rect:
    c, s = math.cos(yaw), math.sin(yaw)
    mx, my = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    return Rect(
        position[0] + c * mx - s * my,
        position[1] + s * mx + c * my,
        (hi[0] - lo[0]) / 2,
        (hi[1] - lo[1]) / 2,
        yaw,
    )


def footprint(inst: Instance) -> Rect:
    """The floor footprint of an instance: its geometry's bounding box in its own frame, placed in the world."""
    lo, hi = instance_local_bounds(inst)
    return _local_rect(lo, hi, inst.position, inst.yaw)


# ----------------------------------------------------------------------------- layout
def _layout(rng: np.random.Generator, n: int) -> list[tuple[float, float, float, float]]:
    """Partition cells (x0, y0, x1, y1) of the apartment [0, W] x [0, H] (inner faces of the outer walls)."""
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    if n == 1:
        cells = [(0.0, 0.0, u(4.0, 5.5), u(4.0, 5.5))]
    elif n == 2:
        wa, wb, h = u(3.2, 5.5), u(3.0, 5.0), u(3.2, 5.2)
        cells = [(0.0, 0.0, wa, h), (wa, 0.0, wa + wb, h)]
    elif n == 3 and rng.random() < 0.35:
        w = [u(3.0, 5.0) for _ in range(3)]
        h = u(3.2, 5.0)
        xs = np.cumsum([0.0, *w])
        cells = [(float(xs[i]), 0.0, float(xs[i + 1]), h) for i in range(3)]
    elif n == 3:
        wa, wb, h = u(3.5, 5.5), u(3.0, 4.8), u(6.2, 8.0)
        hb = u(max(3.0, h - 5.0), min(5.0, h - 3.0))
        cells = [(0.0, 0.0, wa, h), (wa, 0.0, wa + wb, hb), (wa, hb, wa + wb, h)]
    else:
        wa, wb, h = u(3.2, 5.5), u(3.0, 5.0), u(6.2, 8.5)
        ha = u(max(3.0, h - 5.5), min(5.5, h - 3.0))
        hb = u(max(3.0, h - 5.5), min(5.5, h - 3.0))
        cells = [(0.0, 0.0, wa, ha), (0.0, ha, wa, h), (wa, 0.0, wa + wb, hb), (wa, hb, wa + wb, h)]
    # random transpose / mirror so the living room is not always on the same side
    W = max(c[2] for c in cells)
    H = max(c[3] for c in cells)
    if rng.random() < 0.5:
        cells = [(y0, x0, y1, x1) for x0, y0, x1, y1 in cells]
        W, H = H, W
    if rng.random() < 0.5:
        cells = [(W - x1, y0, W - x0, y1) for x0, y0, x1, y1 in cells]
    if rng.random() < 0.5:
        cells = [(x0, H - y1, x1, H - y0) for x0, y0, x1, y1 in cells]
    return [tuple(round(v, 4) for v in c) for c in cells]


def _room_types(rng: np.random.Generator, cells) -> list[str]:
    n = len(cells)
    if n == 1:
        return ["living_room"]
    if n == 2:
        others = [["kitchen"], ["bedroom"], ["office"]][int(rng.choice(3, p=[0.45, 0.4, 0.15]))]
    elif n == 3:
        opts = [
            ["kitchen", "bedroom"],
            ["kitchen", "bathroom"],
            ["bedroom", "office"],
            ["kitchen", "office"],
        ]
        others = opts[int(rng.choice(4, p=[0.5, 0.2, 0.15, 0.15]))]
    else:
        others = ["kitchen", "bedroom", "bathroom" if rng.random() < 0.6 else "office"]
    area = [(c[2] - c[0]) * (c[3] - c[1]) for c in cells]
    order = sorted(range(n), key=lambda i: -area[i])
    types = [""] * n
    types[order[0]] = "living_room"
    rest = order[1:]
    if "bathroom" in others:
        types[rest[-1]] = "bathroom"
        rest = rest[:-1]
        others = [o for o in others if o != "bathroom"]
    perm = rng.permutation(len(others))
    for i, k in zip(rest, perm, strict=True):
        types[i] = others[int(k)]
    return types


def _shared_edges(cells):
    """(i, j, axis, c, a, b): cells i and j share the cut line ``c`` over [a, b] (axis = wall direction)."""
    out = []
    for i in range(len(cells)):
        for j in range(i + 1, len(cells)):
            a, b = cells[i], cells[j]
            for lo_i, hi_j, axis in (
                (a[2], b[0], "y"),
                (b[2], a[0], "y"),
                (a[3], b[1], "x"),
                (b[3], a[1], "x"),
            ):
                if abs(lo_i - hi_j) < 1e-6:
                    if axis == "y":  # vertical cut x = c, overlap in y
                        lo, hi = max(a[1], b[1]), min(a[3], b[3])
                    else:
                        lo, hi = max(a[0], b[0]), min(a[2], b[2])
                    if hi - lo >= 1.9:
                        out.append((i, j, axis, float(lo_i), lo, hi))
    return out


def _doors(rng, cells, room_ids) -> list[Door]:
    edges = _shared_edges(cells)
    order = list(rng.permutation(len(edges)))
    parent = list(range(len(cells)))

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    chosen, spare = [], []
    for e in order:
        i, j = edges[e][:2]
        if find(i) != find(j):
            parent[find(i)] = find(j)
            chosen.append(edges[e])
        else:
            spare.append(edges[e])
    if len({find(k) for k in range(len(cells))}) != 1:
        raise SceneGenerationError("layout is not connected")
    if spare and rng.random() < 0.35:
        chosen.append(spare[0])
    doors = []
    for i, j, axis, c, lo, hi in chosen:
        w = round(float(rng.uniform(0.9, 1.1)), 3)
        t = float(rng.uniform(lo + 0.4 + w / 2, hi - 0.4 - w / 2))
        center = (round(t, 4), c) if axis == "x" else (c, round(t, 4))
        doors.append(Door((room_ids[i], room_ids[j]), center, w, axis))
    return doors


def _room_bounds(cell, W, H):
    """Inner faces of a room: a cell shrunk by half an inner wall on every side that is not outer."""
    x0, y0, x1, y1 = cell
    return (
        x0 + (HALF_T if x0 > 1e-6 else 0.0),
        y0 + (HALF_T if y0 > 1e-6 else 0.0),
        x1 - (HALF_T if x1 < W - 1e-6 else 0.0),
        y1 - (HALF_T if y1 < H - 1e-6 else 0.0),
    )


# ----------------------------------------------------------------------------- structure
def _c4(rgb):
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def _structure(room: Room, cell, W, H, doors: list[Door], wall_h: float, start: int):
    """Floor + 4 wall instances of one room; wall boxes are split at the room's doorways."""
    x0, y0, x1, y1 = room.bounds
    outer = {
        "W": cell[0] <= 1e-6,
        "E": cell[2] >= W - 1e-6,
        "S": cell[1] <= 1e-6,
        "N": cell[3] >= H - 1e-6,
    }
    t = {k: (WALL_T if v else HALF_T) for k, v in outer.items()}
    insts = []
    fx0, fy0, fx1, fy1 = x0 - t["W"], y0 - t["S"], x1 + t["E"], y1 + t["N"]
    floor_part = Part(
        "box",
        _r((fx1 - fx0, fy1 - fy0, FLOOR_T)),
        (0.0, 0.0, -FLOOR_T / 2),
        color=room.floor_color,
        material="wood" if room.floor_texture == "wood" else "matte",
        texture=room.floor_texture,
    )
    floor_id = f"floor_{room.id.split('_')[1]}"
    insts.append(
        Instance(
            floor_id,
            "structure",
            "floor",
            _r(((fx0 + fx1) / 2, (fy0 + fy1) / 2, 0.0)),
            0.0,
            (floor_part,),
            room=room.id,
        )
    )
    # a ceiling keeps the 90-degree camera from looking into the void above the walls; the occupancy
    # grid ignores the "ceiling" category (geometry casts its floor-plan rays from above)
    ceiling_part = Part(
        "box", _r((fx1 - fx0, fy1 - fy0, FLOOR_T)), (0.0, 0.0, FLOOR_T / 2), color=CEILING_COLOR
    )
    insts.append(
        Instance(
            f"ceiling_{room.id.split('_')[1]}",
            "structure",
            "ceiling",
            _r(((fx0 + fx1) / 2, (fy0 + fy1) / 2, wall_h)),
            0.0,
            (ceiling_part,),
            room=room.id,
        )
    )
    sides = {
        # side: (axis of the wall, fixed coordinate of the wall centre, span along the wall)
        "S": ("x", y0 - t["S"] / 2, (x0 - t["W"], x1 + t["E"])),
        "N": ("x", y1 + t["N"] / 2, (x0 - t["W"], x1 + t["E"])),
        "W": ("y", x0 - t["W"] / 2, (y0 - t["S"], y1 + t["N"])),
        "E": ("y", x1 + t["E"] / 2, (y0 - t["S"], y1 + t["N"])),
    }
    k = start
    for side in ("S", "E", "N", "W"):
        axis, fixed, (a, b) = sides[side]
        holes = []
        for d in doors:
            if room.id not in d.rooms or d.axis != axis:
                continue
            dc_fixed, dc_along = (
                (d.center[1], d.center[0]) if axis == "x" else (d.center[0], d.center[1])
            )
            if abs(dc_fixed - fixed) <= HALF_T + 1e-6 and a < dc_along < b:
                holes.append((dc_along - d.width / 2, dc_along + d.width / 2))
        segs, cur = [], a
        for h0, h1 in sorted(holes):
            segs.append((cur, h0))
            cur = h1
        segs.append((cur, b))
        mid_along = (a + b) / 2
        pos = (mid_along, fixed, 0.0) if axis == "x" else (fixed, mid_along, 0.0)
        parts = []
        for s0, s1 in segs:
            if s1 - s0 < 0.01:
                continue
            m = (s0 + s1) / 2 - mid_along
            size = (s1 - s0, t[side], wall_h) if axis == "x" else (t[side], s1 - s0, wall_h)
            p = (m, 0.0, wall_h / 2) if axis == "x" else (0.0, m, wall_h / 2)
            parts.append(
                Part(
                    "box",
                    _r(size),
                    _r(p),
                    color=room.wall_color,
                    texture=room.wall_texture,
                    material="ceramic" if room.wall_texture == "bath_tiles" else "matte",
                )
            )
        insts.append(
            Instance(f"wall_{k:02d}", "structure", "wall", _r(pos), 0.0, tuple(parts), room=room.id)
        )
        k += 1
    return insts, k


def _r(v, nd: int = 6):
    return tuple(round(float(x), nd) for x in v)


# ----------------------------------------------------------------------------- navigation check
class RoomNav:
    """Occupancy grid of one room (plus its doorways) for the corridor / reachability checks."""

    def __init__(self, bounds, doors: list[Door], res: float = GRID_RES):
        self.bounds = bounds
        self.res = res
        pad = 0.25
        x0, y0, x1, y1 = bounds
        nx = int(math.ceil((x1 - x0 + 2 * pad) / res))
        ny = int(math.ceil((y1 - y0 + 2 * pad) / res))
        xs = x0 - pad + (np.arange(nx) + 0.5) * res
        ys = y0 - pad + (np.arange(ny) + 0.5) * res
        self.X, self.Y = np.meshgrid(xs, ys, indexing="ij")
        base = (self.X >= x0) & (self.X <= x1) & (self.Y >= y0) & (self.Y <= y1)
        self.approach = []
        for d in doors:
            cx, cy = d.center
            if d.axis == "x":
                gap = (np.abs(self.X - cx) <= d.width / 2) & (np.abs(self.Y - cy) <= pad + HALF_T)
                inward = 1.0 if abs(cy - y0) < abs(cy - y1) else -1.0
                self.approach.append((cx, cy + inward * (HALF_T + 0.5)))
            else:
                gap = (np.abs(self.Y - cy) <= d.width / 2) & (np.abs(self.X - cx) <= pad + HALF_T)
                inward = 1.0 if abs(cx - x0) < abs(cx - x1) else -1.0
                self.approach.append((cx + inward * (HALF_T + 0.5), cy))
            base |= gap
        self.base = base
        self.obst = np.zeros_like(base)
        self.access: list[tuple[float, float, float]] = []  # (x, y, radius)

    def rect_mask(self, r: Rect) -> np.ndarray:
        return r.contains_points(self.X, self.Y)

    def _cell(self, x, y):
        i = int((x - self.X[0, 0]) / self.res + 0.5)
        j = int((y - self.Y[0, 0]) / self.res + 0.5)
        return min(max(i, 0), self.X.shape[0] - 1), min(max(j, 0), self.X.shape[1] - 1)

    def main_component(self, extra: np.ndarray | None = None) -> np.ndarray | None:
        free = self.base & ~self.obst
        if extra is not None:
            free &= ~extra
        dist = ndimage.distance_transform_edt(free) * self.res
        clear = dist > CORRIDOR / 2
        lab, n = ndimage.label(clear)
        if n == 0:
            return None
        if self.approach:
            ids = {int(lab[self._cell(x, y)]) for x, y in self.approach}
            if len(ids) != 1 or 0 in ids:
                return None
            main = ids.pop()
        else:
            main = int(np.argmax(np.bincount(lab.ravel())[1:])) + 1
        sizes = np.bincount(lab.ravel())
        small = 0.3 / self.res**2
        if any(sizes[k] > small for k in range(1, n + 1) if k != main):
            return None
        return lab == main

    def ok(self, extra: np.ndarray | None = None, access=()) -> bool:
        comp = self.main_component(extra)
        if comp is None:
            return False
        for x, y, rad in [*self.access, *access]:
            near = (self.X - x) ** 2 + (self.Y - y) ** 2 <= rad * rad
            if not np.any(comp & near):
                return False
        return True


# ----------------------------------------------------------------------------- furniture
@dataclass
class Placed:
    inst: Instance
    rect: Rect


_SIDE_YAW = {"W": 0.0, "E": math.pi, "S": math.pi / 2, "N": -math.pi / 2}
_OPPOSITE = {"W": "E", "E": "W", "S": "N", "N": "S"}


def _plan(room_type: str, rng, studio: bool) -> list[tuple[str, str, str | None, float]]:
    """(furniture type, placement, role, probability) in placement order."""
    if room_type == "living_room":
        plan = [
            ("sofa", "wall", None, 1.0),
            ("tv_stand", "opposite:0", None, 1.0),
            ("table", "front:0", "coffee", 0.9),
            ("shelf", "wall", None, 0.9),
        ]
        if studio:
            plan += [("counter", "wall", "kitchen", 0.9), ("desk", "wall", None, 0.5)]
        plan += [("chair", "wall", "armchair", 0.5)]
        return plan
    if room_type == "kitchen":
        return [
            ("counter", "wall", "kitchen", 1.0),
            ("counter", "wall", "kitchen", 0.6),
            ("table", "center", "dining", 0.9),
            ("chair", "beside:2", None, 0.9),
            ("chair", "beside:2", None, 0.7),
            ("shelf", "wall", None, 0.3),
        ]
    if room_type == "bedroom":
        plan = [("bed", "wall", None, 1.0), ("dresser", "wall", None, 1.0)]
        if rng.random() < 0.5:
            plan += [
                ("desk", "wall", None, 1.0),
                ("chair", "front:2", None, 0.8),
                ("shelf", "wall", None, 0.3),
            ]
        else:
            plan += [("shelf", "wall", None, 1.0)]
        return plan
    if room_type == "office":
        return [
            ("desk", "wall", None, 1.0),
            ("chair", "front:0", None, 1.0),
            ("shelf", "wall", None, 1.0),
            ("shelf", "wall", None, 0.4),
            ("chair", "wall", "armchair", 0.3),
        ]
    return [("counter", "wall", "vanity", 1.0), ("shelf", "wall", None, 0.8)]  # bathroom


def _palette(style: Style, rng) -> tuple[fur.Palette, dict[str, str]]:
    wi = int(rng.integers(len(style.woods)))
    fi = int(rng.integers(len(style.fabrics)))
    wood, wood2 = style.woods[wi], style.woods[(wi + 1) % len(style.woods)]
    fab, fab2 = style.fabrics[fi], style.fabrics[(fi + 1) % len(style.fabrics)]
    pal = fur.Palette(wood[1], wood2[1], fab[1], fab2[1], style.tops[0][1], style.metal)
    return pal, {"wood": wood[0], "fabric": fab[0], "top": style.tops[0][0]}


def _door_zones(room: Room, doors: list[Door]) -> list[Rect]:
    zones = []
    for d in doors:
        if room.id not in d.rooms:
            continue
        hw = d.width / 2 + 0.15
        if d.axis == "x":
            zones.append(Rect(d.center[0], d.center[1], hw, DOOR_CLEAR + HALF_T))
        else:
            zones.append(Rect(d.center[0], d.center[1], DOOR_CLEAR + HALF_T, hw))
    return zones


def _instance_at(
    iid, ftype, parts, rect_lo_hi, center_xy, yaw, room_id, attrs
) -> tuple[Instance, Rect]:
    """Instance whose footprint centre lands on ``center_xy`` (turns a rect centre into a frame origin)."""
    lo, hi = rect_lo_hi
    c, s = math.cos(yaw), math.sin(yaw)
    mx, my = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    px, py = center_xy[0] - (c * mx - s * my), center_xy[1] - (s * mx + c * my)
    inst = Instance(
        iid,
        "furniture",
        ftype,
        _r((px, py, 0.0)),
        round(yaw, 9),
        parts,
        room=room_id,
        attributes=attrs,
    )
    return inst, _local_rect(lo, hi, inst.position, inst.yaw)


def _front_access(rect: Rect, dist: float = 0.45) -> tuple[float, float, float]:
    ax, _ = rect.axes()
    return (rect.cx + ax[0] * (rect.hx + dist), rect.cy + ax[1] * (rect.hx + dist), 0.2)


def _place_furniture(
    rng, room: Room, doors, nav: RoomNav, style: Style, variants, counters, studio
) -> list[Placed]:
    pal, names = _palette(style, rng)
    zones = _door_zones(room, doors)
    x0, y0, x1, y1 = room.bounds
    placed: list[Placed | None] = []
    sides_used: dict[int, str] = {}
    for idx, (ftype, how, role, prob) in enumerate(_plan(room.type, rng, studio)):
        if rng.random() > prob:
            placed.append(None)
            continue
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
        lo, hi = instance_local_bounds(Instance("tmp", "furniture", ftype, (0, 0, 0), 0.0, parts))
        ld, lw = hi[0] - lo[0], hi[1] - lo[1]
        soft = ftype in ("sofa", "bed") or variant == "armchair"
        attrs = {
            "variant": variant,
            "color": names["fabric" if soft else "wood"],
            "material": "fabric" if soft else "wood",
        }
        iid = f"{ftype}_{counters.get(ftype, 0):02d}"
        result = None
        for _ in range(30):
            ref = None
            if how.startswith(("front:", "beside:")):
                ref = placed[int(how.split(":")[1])]
                if ref is None:
                    break
            if how in ("wall",) or how.startswith("opposite:"):
                sides = ["W", "E", "S", "N"]
                if (
                    how.startswith("opposite:")
                    and int(how.split(":")[1]) in sides_used
                    and rng.random() < 0.8
                ):
                    side = _OPPOSITE[sides_used[int(how.split(":")[1])]]
                else:
                    side = sides[int(rng.integers(4))]
                yaw = _SIDE_YAW[side]
                along_len = (x1 - x0) if side in ("S", "N") else (y1 - y0)
                slack = along_len - lw - 0.04
                if slack < 0:
                    continue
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
            elif how == "center":
                yaw = float(rng.choice([0.0, math.pi / 2]))
                ext = max(ld, lw) / 2 + 0.7
                if x1 - x0 < 2 * ext or y1 - y0 < 2 * ext:
                    ext = max(ld, lw) / 2 + 0.3
                cxy = (
                    float(rng.uniform(x0 + ext, max(x0 + ext, x1 - ext))),
                    float(rng.uniform(y0 + ext, max(y0 + ext, y1 - ext))),
                )
            elif how.startswith("front:"):
                rr = ref.rect
                ax, ay = rr.axes()
                if ftype == "chair":  # tucked in front of a desk, facing it
                    yaw = rr.yaw + math.pi
                    dist = rr.hx + 0.06 + ld / 2
                    lat = float(rng.uniform(-0.25, 0.25)) * rr.hy
                else:  # coffee table in front of the sofa
                    yaw = rr.yaw
                    dist = rr.hx + float(rng.uniform(0.38, 0.5)) + ld / 2
                    lat = float(rng.uniform(-0.1, 0.1))
                cxy = (rr.cx + ax[0] * dist + ay[0] * lat, rr.cy + ax[1] * dist + ay[1] * lat)
            else:  # beside: chair at a long side of a dining table, facing it
                rr = ref.rect
                ax, ay = rr.axes()
                sgn = 1.0 if rng.random() < 0.5 else -1.0
                yaw = rr.yaw + (math.pi if sgn > 0 else 0.0)
                dist = rr.hx + 0.05 + ld / 2
                lat = float(rng.uniform(-0.3, 0.3)) * rr.hy
                cxy = (
                    rr.cx + sgn * ax[0] * dist + ay[0] * lat,
                    rr.cy + sgn * ax[1] * dist + ay[1] * lat,
                )
            yaw = math.atan2(math.sin(yaw), math.cos(yaw))
            inst, rect = _instance_at(iid, ftype, parts, (lo, hi), cxy, yaw, room.id, attrs)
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
            if how == "wall" or how.startswith("opposite:"):
                sides_used[idx] = side
            break
        placed.append(result)
        if result is not None:
            counters[ftype] = counters.get(ftype, 0) + 1
    return [p for p in placed if p is not None]


# ----------------------------------------------------------------------------- targets
@dataclass
class _Ctx:
    rng: np.random.Generator
    rooms: list[Room]
    furniture: list[Placed]
    navs: dict[str, RoomNav]
    floor_rects: dict[str, list[Rect]]
    on_surface: dict[
        tuple[str, float], list[Rect]
    ]  # (support id, surface z) -> placed target rects (surface frame)
    zones: dict[str, list[Rect]]
    surfaces: dict[str, list[fur.Surface]]


ExtrasFn = Callable[["_Ctx", list[Instance]], list[Instance]]


def _obj_bounds(parts):
    return instance_local_bounds(Instance("tmp", "target", "tmp", (0, 0, 0), 0.0, tuple(parts)))


def _try_surface(ctx: _Ctx, cat, parts, attrs, srf: fur.Surface, room_id) -> Instance | None:
    lo, hi = _obj_bounds(parts)
    height = hi[2] - lo[2]
    if height > srf.clearance - 0.02:
        return None
    fixed = cat in ("Television", "Laptop")
    margin = 0.015
    key = (srf.support_id, round(srf.z, 4))
    others = ctx.on_surface.get(key, [])
    for _ in range(12):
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
        inst = Instance(
            f"{cat}_00",
            "target",
            cat,
            _r((x, y, srf.z)),
            round(yaw, 9),
            tuple(parts),
            room=room_id,
            support=srf.support_id,
            attributes=attrs,
        )
        ctx.on_surface.setdefault(key, []).append(local)
        return inst
    return None


def _try_floor(ctx: _Ctx, cat, parts, attrs, room: Room) -> Instance | None:
    lo, hi = _obj_bounds(parts)
    hx, hy = (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2
    x0, y0, x1, y1 = room.bounds
    g = FLOOR_TARGET_GAP
    rng = ctx.rng
    for _ in range(40):
        mode = {"HousePlant": "corner", "GarbageCan": "corner", "BaseballBat": "wall"}.get(
            cat, "wall"
        )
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


def floor_instance_at(ctx: _Ctx, cat, parts, attrs, room: Room, cx, cy, yaw) -> Instance | None:
    """The target standing on the floor with its footprint centred at (cx, cy), or None when that spot
    breaks a rule (room margin, doorways, furniture, other floor objects, navigability); reserves it."""
    lo, hi = _obj_bounds(parts)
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
    # the frame origin so that the footprint centre lands at (cx, cy)
    mx, my = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    cc, ss = math.cos(yaw), math.sin(yaw)
    px, py = cx - (cc * mx - ss * my), cy - (ss * mx + cc * my)
    return Instance(
        f"{cat}_00",
        "target",
        cat,
        _r((px, py, 0.0)),
        round(yaw, 9),
        tuple(parts),
        room=room.id,
        attributes=attrs,
    )


def _weighted_order(rng, items, weights):
    w = np.asarray(weights, dtype=float)
    if len(items) == 0:
        return []
    keys = rng.random(len(items)) ** (
        1.0 / np.maximum(w, 1e-9)
    )  # weighted sampling without replacement
    return [items[i] for i in np.argsort(-keys)]


def _place_target(
    ctx: _Ctx, cat: str, build=None, priors=None, avoid: frozenset[str] = frozenset()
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
                inst = _try_floor(ctx, cat, parts, attrs, obj)
            else:
                room_id = next(p.inst.room for p in ctx.furniture if p.inst.id == obj.support_id)
                inst = _try_surface(ctx, cat, parts, attrs, obj, room_id)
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
            inst = _try_floor(ctx, cat, parts, attrs, r)
            if inst is not None:
                return inst
    return None


# ----------------------------------------------------------------------------- main entry
def _generate(
    scene_id: str, split: str, seed: int, attempt: int, extras: ExtrasFn | None = None
) -> SceneSpec:
    """One layout try. ``extras(ctx, targets)`` (language-task variants, :mod:`.lang_scenes`) may add,
    move or replace target instances after the 12 base targets are placed; it runs on the same placement
    context, so what it adds obeys the same navigability and overlap rules."""
    rng = np.random.default_rng([seed, attempt])
    styles = split_styles(split)
    style = get_style(styles[int(rng.integers(len(styles)))])
    n_rooms = int(rng.choice([1, 2, 3, 4], p=[0.12, 0.28, 0.3, 0.3]))
    cells = _layout(rng, n_rooms)
    W, H = max(c[2] for c in cells), max(c[3] for c in cells)
    types = _room_types(rng, cells)
    room_ids = [f"room_{i:02d}" for i in range(len(cells))]
    rooms = []
    for rid, cell, rtype in zip(room_ids, cells, types, strict=True):
        ftex, fcol = style.floors[rtype]
        wtex, wcol = style.walls[rtype]
        rooms.append(
            Room(rid, rtype, _r(_room_bounds(cell, W, H)), _c4(fcol), ftex, _c4(wcol), wtex)
        )
    doors = _doors(rng, cells, room_ids)
    instances: list[Instance] = []
    k = 0
    for room, cell in zip(rooms, cells, strict=True):
        insts, k = _structure(room, cell, W, H, doors, WALL_HEIGHT, k)
        instances += insts
    variants = {t: str(v[int(rng.integers(len(v)))]) for t, v in style.variants.items()}
    navs = {r.id: RoomNav(r.bounds, [d for d in doors if r.id in d.rooms]) for r in rooms}
    for r in rooms:
        if not navs[r.id].ok():
            raise SceneGenerationError(f"{scene_id}: empty room {r.id} is not navigable")
    counters: dict[str, int] = {}
    placed: list[Placed] = []
    for r in rooms:
        placed += _place_furniture(
            rng, r, doors, navs[r.id], style, variants, counters, studio=len(rooms) == 1
        )
    ctx = _Ctx(
        rng,
        rooms,
        placed,
        navs,
        {},
        {},
        {r.id: _door_zones(r, doors) for r in rooms},
        {p.inst.id: fur.support_surfaces(p.inst) for p in placed},
    )
    targets = []
    for cat in _TARGET_ORDER:
        inst = _place_target(ctx, cat)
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


MIN_GOAL_CELLS = 10
VIEW_PROBES = 10
"""A target must be seen from at least this many 5 cm cells of the main navigable area (0.025 m^2)."""


def check_targets_findable(spec: SceneSpec) -> None:
    """Reject a layout in which some target cannot be won from the main navigable area.

    A target counts as findable when at least :data:`MIN_GOAL_CELLS` cells of the largest connected
    navigable component lie within 0.85 m of it (the follower's margin inside the 1.0 m success
    distance) with line of sight from the camera height. Without this check, an apple deep on a high
    shelf could sit where no agent can ever succeed, and the data set would silently lose episodes.
    """
    import numpy as np

    from vista_mani.envs.geometry import geometric_target_pixels, min_target_pixels, scene_geometry
    from vista_mani.envs.oracle import ORACLE_MARGIN, view_towards

    # built through the cache, so the environment and the data set generator reuse this geometry
    geom = scene_geometry(spec.to_json())
    labels = geom.components
    if labels.max() == 0:
        raise SceneGenerationError(f"{spec.scene_id}: no navigable area")
    main = labels == (np.argmax(np.bincount(labels.ravel())[1:]) + 1)
    for inst in spec.targets():
        ti = spec.instance_index(inst.id)
        region = geom.goal_region(ti, 1.0, ORACLE_MARGIN) & main
        cells = np.stack(np.nonzero(region), axis=1)
        if len(cells) < MIN_GOAL_CELLS:
            raise TargetNotFindable(
                f"{spec.scene_id}: target {inst.id} cannot be seen from the main area", inst.id
            )
        samples = geom.target_samples(ti)
        center = 0.5 * (samples.min(axis=0) + samples.max(axis=0))
        good = 0
        for x, y in geom.frame.to_world(
            cells[np.linspace(0, len(cells) - 1, VIEW_PROBES).astype(int)]
        ):
            yaw, horizon = view_towards(center, x, y, geom.camera_height, 30.0, 30.0)
            px = geometric_target_pixels(geom, ti, x, y, yaw, horizon, 224, 224, 90.0, scale=0.5)
            good += px >= 2 * min_target_pixels(224, 224)
        if good < 2:
            raise TargetNotFindable(
                f"{spec.scene_id}: target {inst.id} shows too few pixels from nearby", inst.id
            )


@lru_cache(maxsize=256)
def base_attempt(scene_id: str) -> int:
    """The layout sub-seed that produced ``scene_id`` (variants rebuild the same layout from it)."""
    split, _ = parse_scene_id(scene_id)
    seed = scene_seed(scene_id)
    last: Exception | None = None
    for attempt in range(MAX_ATTEMPTS):
        try:
            check_targets_findable(_generate(scene_id, split, seed, attempt))
            return attempt
        except SceneGenerationError as e:
            last = e
    raise SceneGenerationError(f"{scene_id}: no valid scene after {MAX_ATTEMPTS} attempts ({last})")


@lru_cache(maxsize=256)
def generate_scene(scene_id: str) -> SceneSpec:
    """The apartment of ``scene_id`` (e.g. ``"val_003"``); identical on every call and machine."""
    split, _ = parse_scene_id(scene_id)
    return _generate(scene_id, split, scene_seed(scene_id), base_attempt(scene_id))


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
            spec = _generate(variant_id, split, seed, attempt, extras=run)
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
