"""Structure stage: the floor, ceiling and four walls of each room, the walls split at its doorways.

One wall instance per room side: 0.05 m half-walls inside (one per room), 0.1 m outside.
"""

from __future__ import annotations

from vista_mani.envs.scenes.gen.layout import HALF_T, WALL_T, Cell
from vista_mani.envs.scenes.gen.rects import rounded
from vista_mani.envs.scenes.spec import Door, Instance, Part, Room

WALL_HEIGHT = 2.7  # taller walls fill more of a 90 deg view
FLOOR_T = 0.02
CEILING_COLOR = (0.93, 0.93, 0.91, 1.0)


def room_structure(
    room: Room,
    cell: Cell,
    width: float,
    height: float,
    doors: list[Door],
    wall_h: float,
    start: int,
) -> tuple[list[Instance], int]:
    """Floor, ceiling and 4 wall instances of one room, and the next free wall number (from ``start``)."""
    x0, y0, x1, y1 = room.bounds
    outer = {
        "W": cell[0] <= 1e-6,
        "E": cell[2] >= width - 1e-6,
        "S": cell[1] <= 1e-6,
        "N": cell[3] >= height - 1e-6,
    }
    t = {k: (WALL_T if v else HALF_T) for k, v in outer.items()}
    insts = []
    fx0, fy0, fx1, fy1 = x0 - t["W"], y0 - t["S"], x1 + t["E"], y1 + t["N"]
    floor_part = Part(
        "box",
        rounded((fx1 - fx0, fy1 - fy0, FLOOR_T)),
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
            rounded(((fx0 + fx1) / 2, (fy0 + fy1) / 2, 0.0)),
            0.0,
            (floor_part,),
            room=room.id,
        )
    )
    # a ceiling keeps the 90-degree camera from looking into the void above the walls; the occupancy
    # grid ignores the "ceiling" category (geometry casts its floor-plan rays from above)
    ceiling_part = Part(
        "box",
        rounded((fx1 - fx0, fy1 - fy0, FLOOR_T)),
        (0.0, 0.0, FLOOR_T / 2),
        color=CEILING_COLOR,
    )
    insts.append(
        Instance(
            f"ceiling_{room.id.split('_')[1]}",
            "structure",
            "ceiling",
            rounded(((fx0 + fx1) / 2, (fy0 + fy1) / 2, wall_h)),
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
                    rounded(size),
                    rounded(p),
                    color=room.wall_color,
                    texture=room.wall_texture,
                    material="ceramic" if room.wall_texture == "bath_tiles" else "matte",
                )
            )
        insts.append(
            Instance(
                f"wall_{k:02d}", "structure", "wall", rounded(pos), 0.0, tuple(parts), room=room.id
            )
        )
        k += 1
    return insts, k
