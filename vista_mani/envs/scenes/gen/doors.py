"""Connectivity stage: doors on a random spanning tree over adjacent rooms (+ maybe one extra door)."""

from __future__ import annotations

import numpy as np

from vista_mani.envs.scenes.gen.errors import SceneGenerationError
from vista_mani.envs.scenes.gen.layout import Cell
from vista_mani.envs.scenes.spec import Door

MIN_SHARED_WALL = 1.9  # two rooms get a door only where they share at least this much wall (m)
EXTRA_DOOR_P = 0.35  # chance of one door beyond the spanning tree (a loop through the apartment)

#: ``(i, j, axis, c, a, b)``: cells ``i`` and ``j`` share the cut line ``c`` over ``[a, b]``.
SharedEdge = tuple[int, int, str, float, float, float]


def shared_edges(cells: list[Cell]) -> list[SharedEdge]:
    """Walls two cells share (``axis`` is the wall direction), long enough for a door."""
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
                    if hi - lo >= MIN_SHARED_WALL:
                        out.append((i, j, axis, float(lo_i), lo, hi))
    return out


def place_doors(rng: np.random.Generator, cells: list[Cell], room_ids: list[str]) -> list[Door]:
    """Doors 0.9-1.1 m wide, each at least 0.4 m from the ends of its wall; every room reachable."""
    edges = shared_edges(cells)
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
    if spare and rng.random() < EXTRA_DOOR_P:
        chosen.append(spare[0])
    doors = []
    for i, j, axis, c, lo, hi in chosen:
        w = round(float(rng.uniform(0.9, 1.1)), 3)
        t = float(rng.uniform(lo + 0.4 + w / 2, hi - 0.4 - w / 2))
        center = (round(t, 4), c) if axis == "x" else (c, round(t, 4))
        doors.append(Door((room_ids[i], room_ids[j]), center, w, axis))
    return doors
