"""The navigation check every placement must pass, room by room.

Free space eroded by half a corridor (0.6 m corridors) must stay one connected piece that reaches every
door and the access point of every support piece; door clear zones keep doorways free of furniture.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from vista_mani.envs.scenes.gen.layout import HALF_T
from vista_mani.envs.scenes.gen.rects import Rect
from vista_mani.envs.scenes.spec import Door, Room

GRID_RES = 0.05
DOOR_CLEAR = 0.9  # furniture-free depth on both sides of a doorway
CORRIDOR = 0.6  # minimum free corridor width
AGENT_RADIUS = 0.18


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


def door_zones(room: Room, doors: list[Door]) -> list[Rect]:
    """The furniture-free rectangles in front of and behind each doorway of ``room``."""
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
