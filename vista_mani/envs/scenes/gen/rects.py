"""Floor-plan geometry of the generator: rotated rectangles, footprints and coordinate rounding."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vista_mani.envs.scenes.assets.meshes import instance_local_bounds
from vista_mani.envs.scenes.spec import Instance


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


def local_rect(lo, hi, position, yaw) -> Rect:
    """The world rectangle of the local box ``[lo, hi]`` (x/y) of a frame at ``position``, ``yaw``."""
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
    return local_rect(lo, hi, inst.position, inst.yaw)


def frame_origin_for_center(lo, hi, center_xy, yaw) -> tuple[float, float]:
    """The frame origin (x, y) that puts the centre of the local box ``[lo, hi]`` at ``center_xy``."""
    c, s = math.cos(yaw), math.sin(yaw)
    mx, my = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    return center_xy[0] - (c * mx - s * my), center_xy[1] - (s * mx + c * my)


def rounded(values, digits: int = 6) -> tuple[float, ...]:
    """Coordinates as stored in a scene spec: floats rounded to ``digits`` decimals (stable JSON)."""
    return tuple(round(float(x), digits) for x in values)
