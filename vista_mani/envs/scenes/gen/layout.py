"""Layout stage: 1-4 axis-aligned room cells packed by guillotine cuts, and their room types.

Cells are ``(x0, y0, x1, y1)`` within the apartment ``[0, width] x [0, height]`` (the inner faces of the
outer walls); a room's bounds are its cell shrunk by half an inner wall on every side that is not outer.
"""

from __future__ import annotations

import numpy as np

WALL_T = 0.1  # outer wall thickness; inner walls are two 0.05 m halves, one per room
HALF_T = WALL_T / 2

Cell = tuple[float, float, float, float]


def partition_cells(rng: np.random.Generator, n: int) -> list[Cell]:
    """Partition cells of the apartment, randomly transposed and mirrored (rooms ~3-5.5 m a side)."""

    def u(a: float, b: float) -> float:
        return float(rng.uniform(a, b))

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
    width, height = apartment_size(cells)
    if rng.random() < 0.5:
        cells = [(y0, x0, y1, x1) for x0, y0, x1, y1 in cells]
        width, height = height, width
    if rng.random() < 0.5:
        cells = [(width - x1, y0, width - x0, y1) for x0, y0, x1, y1 in cells]
    if rng.random() < 0.5:
        cells = [(x0, height - y1, x1, height - y0) for x0, y0, x1, y1 in cells]
    return [tuple(round(v, 4) for v in c) for c in cells]


def apartment_size(cells: list[Cell]) -> tuple[float, float]:
    """``(width, height)``: the far corner of the cells (the near one is the origin)."""
    return max(c[2] for c in cells), max(c[3] for c in cells)


def assign_room_types(rng: np.random.Generator, cells: list[Cell]) -> list[str]:
    """Room type per cell: the living room is the largest, a bathroom the smallest, types distinct."""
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


def room_bounds(cell: Cell, width: float, height: float) -> Cell:
    """Inner faces of a room: a cell shrunk by half an inner wall on every side that is not outer."""
    x0, y0, x1, y1 = cell
    return (
        x0 + (HALF_T if x0 > 1e-6 else 0.0),
        y0 + (HALF_T if y0 > 1e-6 else 0.0),
        x1 - (HALF_T if x1 < width - 1e-6 else 0.0),
        y1 - (HALF_T if y1 < height - 1e-6 else 0.0),
    )
