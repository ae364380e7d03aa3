"""Furniture builders (parts in the furniture frame) and their support surfaces.

Furniture frame: origin on the floor at the centre of the footprint, the *front* faces local +x (the side
a person uses; the back goes against a wall), depth ``d`` along x, width ``w`` along y, height ``h``.
Every type has five variants (:data:`VARIANTS`); train styles use the first two, val the third
and test the fourth, so held-out scenes also look different; the fifth is used by no style, only
by the ``reshape`` variant of train apartments (:mod:`.furniture_reshape`). Support surfaces are
derived from the geometry (:func:`support_surfaces`), so they need no extra field in the scene spec
and always match what is drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vista_mani.envs.scenes.assets.furniture_builders import BUILDERS, Palette
from vista_mani.envs.scenes.assets.furniture_reshape import RESHAPE_BUILDERS, RESHAPE_NAMES
from vista_mani.envs.scenes.spec import Instance, Part

_BASE_VARIANTS: dict[str, tuple[str, ...]] = {
    "table": ("four_leg", "trestle", "pedestal", "round_leg"),
    "desk": ("four_leg", "side_drawers", "panel", "metal_frame"),
    "sofa": ("block", "legged", "round_arm", "low_back"),
    "bed": ("headboard", "footboard", "platform", "four_poster"),
    "shelf": ("open", "backed", "cubby", "ladder"),
    "tv_stand": ("cabinet", "legged", "open_shelf", "plinth"),
    "counter": ("cabinet", "drawers", "open_base", "plinth"),
    "chair": ("four_leg", "armchair", "slat_back", "round_leg"),
    "dresser": ("drawers3", "drawer_grid", "legged", "tall"),
}
VARIANTS: dict[str, tuple[str, ...]] = {
    t: (*vs, RESHAPE_NAMES[t]) for t, vs in _BASE_VARIANTS.items()
}
#: index of the reshape variant in every :data:`VARIANTS` tuple (no split's style uses it)
RESHAPE_INDEX = len(_BASE_VARIANTS["table"])
#: Furniture types whose top surfaces may carry target objects.
SUPPORT_TYPES: tuple[str, ...] = ("table", "desk", "shelf", "tv_stand", "counter", "dresser")


# ----------------------------------------------------------------------------- dimensions
def furniture_dims(ftype: str, variant: str, rng: np.random.Generator, role: str | None = None):
    """Sampled (depth, width, height) in metres, realistic for the type/role."""
    u = rng.uniform
    if ftype == "table":
        if role == "coffee":
            return u(0.5, 0.62), u(0.9, 1.2), u(0.4, 0.46)
        return u(0.75, 0.9), u(1.1, 1.4), u(0.73, 0.77)
    if ftype == "desk":
        return u(0.6, 0.7), u(1.1, 1.4), u(0.73, 0.77)
    if ftype == "sofa":
        return u(0.82, 0.95), u(1.7, 2.2), u(0.8, 0.9)
    if ftype == "bed":
        return u(1.95, 2.1), u(1.3, 1.65), u(0.9, 1.1) if variant != "platform" else u(0.65, 0.75)
    if ftype == "shelf":
        return u(0.32, 0.38), u(0.75, 1.0), u(1.5, 1.8)
    if ftype == "tv_stand":
        return u(0.4, 0.46), u(1.2, 1.6), u(0.45, 0.55)
    if ftype == "counter":
        if role == "vanity":
            return u(0.5, 0.56), u(0.8, 1.0), u(0.82, 0.86)
        return 0.6, u(1.4, 2.2), u(0.88, 0.92)
    if ftype == "chair":
        if variant == "armchair":
            return u(0.72, 0.8), u(0.72, 0.8), u(0.8, 0.9)
        return u(0.46, 0.52), u(0.44, 0.5), u(0.85, 0.95)
    if ftype == "dresser":
        if variant == "tall":
            return u(0.45, 0.5), u(0.75, 0.9), u(1.1, 1.25)
        return u(0.45, 0.52), u(0.95, 1.3), u(0.78, 0.9)
    raise KeyError(f"unknown furniture type {ftype!r}")


def build_furniture(ftype: str, variant: str, dims, palette: Palette) -> tuple[Part, ...]:
    """Parts of one piece of furniture (furniture frame, see the module docstring)."""
    if variant not in VARIANTS[ftype]:
        raise KeyError(f"{ftype}: unknown variant {variant!r} (known: {VARIANTS[ftype]})")
    d, w, h = (float(x) for x in dims)
    if variant == RESHAPE_NAMES[ftype]:
        return tuple(RESHAPE_BUILDERS[ftype](variant, d, w, h, palette))
    return tuple(BUILDERS[ftype](variant, d, w, h, palette))


# ----------------------------------------------------------------------------- support surfaces
@dataclass(frozen=True)
class Surface:
    """A horizontal rectangle objects may stand on, in WORLD coordinates.

    ``center`` (x, y) and half extents ``half`` (hx, hy) along the rectangle's own axes, which are rotated by
    ``yaw`` (the furniture's yaw); ``z`` is the height of the top face; ``clearance`` the free height above it
    (``inf`` for a top surface).
    """

    support_id: str
    center: tuple[float, float]
    half: tuple[float, float]
    yaw: float
    z: float
    clearance: float

    def to_local(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = x - self.center[0], y - self.center[1]
        return c * dx + s * dy, -s * dx + c * dy

    def to_world(self, u: float, v: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return self.center[0] + c * u - s * v, self.center[1] + s * u + c * v


def _is_upright(q) -> bool:
    return abs(abs(q[0]) - 1.0) < 1e-9


def part_aabb(part: Part) -> np.ndarray:
    """Axis-aligned bounds ``[lo, hi]`` (2 x 3) of one part in its instance's frame."""
    from vista_mani.envs.scenes.assets.meshes import part_triangles

    v = part_triangles(part)[0] @ part.local_matrix()[:3, :3].T + np.asarray(part.pos)
    return np.stack([v.min(0), v.max(0)])


def local_support_surfaces(
    parts, min_side: float = 0.15
) -> list[tuple[float, float, float, float, float, float]]:
    """``(cx, cy, hx, hy, z, clearance)`` in the furniture frame: tops of upright non-fabric boxes with
    nothing resting on them; ``clearance`` is the gap to the next part above."""
    boxes = [part_aabb(p) for p in parts]
    out = []
    for i, p in enumerate(parts):
        if p.shape != "box" or not _is_upright(p.quat) or p.material == "fabric":
            continue
        lo, hi = boxes[i]
        if min(hi[0] - lo[0], hi[1] - lo[1]) < min_side:
            continue
        ztop = hi[2]
        clearance = math.inf
        ok = True
        for j, (lo2, hi2) in enumerate(boxes):
            if j == i or hi2[2] <= ztop + 1e-6:
                continue
            if (
                lo2[0] >= hi[0] - 0.01
                or hi2[0] <= lo[0] + 0.01
                or lo2[1] >= hi[1] - 0.01
                or hi2[1] <= lo[1] + 0.01
            ):
                continue
            if lo2[2] < ztop + 0.05:
                ok = False
                break
            clearance = min(clearance, lo2[2] - ztop)
        if ok:
            out.append(
                (
                    (lo[0] + hi[0]) / 2,
                    (lo[1] + hi[1]) / 2,
                    (hi[0] - lo[0]) / 2,
                    (hi[1] - lo[1]) / 2,
                    ztop,
                    clearance,
                )
            )
    return out


def support_surfaces(inst: Instance) -> list[Surface]:
    """World-frame support surfaces of a furniture instance (empty for non-support types), highest first."""
    if inst.kind != "furniture" or inst.category not in SUPPORT_TYPES:
        return []
    c, s = math.cos(inst.yaw), math.sin(inst.yaw)
    out = []
    for cx, cy, hx, hy, z, clr in local_support_surfaces(inst.parts):
        wx = inst.position[0] + c * cx - s * cy
        wy = inst.position[1] + s * cx + c * cy
        out.append(Surface(inst.id, (wx, wy), (hx, hy), inst.yaw, inst.position[2] + z, clr))
    out.sort(key=lambda srf: -srf.z)
    return out
