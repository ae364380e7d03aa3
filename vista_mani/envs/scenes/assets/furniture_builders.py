"""Parts of each furniture type in the furniture frame (see :mod:`.furniture`), one builder per type.

Builders take ``(variant, depth, width, height, palette)`` and return the parts; the variant names are
those of :data:`.furniture.VARIANTS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vista_mani.envs.scenes.spec import Part, rgba

_Y90 = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # local +z -> +x


def box(x, y, z0, sx, sy, sz, rgb, material="wood") -> Part:
    """Box with its *bottom* at height ``z0`` (easier to stack than centres)."""
    return Part("box", (sx, sy, sz), (x, y, z0 + sz / 2), color=rgba(rgb), material=material)


def vcyl(x, y, z0, r, length, rgb, material="wood") -> Part:
    return Part(
        "cylinder", (r, length), (x, y, z0 + length / 2), color=rgba(rgb), material=material
    )


def _shade(rgb, f):
    return tuple(min(1.0, max(0.0, c * f)) for c in rgb)


@dataclass(frozen=True)
class Palette:
    """The colours one room's furniture is built from (drawn from the scene's style)."""

    wood: tuple[float, float, float]
    wood2: tuple[float, float, float]
    fabric: tuple[float, float, float]
    fabric2: tuple[float, float, float]
    top: tuple[float, float, float]
    metal: tuple[float, float, float]


def _legs4(d, w, h, inset, size, rgb, material="wood", round_=False):
    out = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (d / 2 - inset), sy * (w / 2 - inset)
            if round_:
                out.append(vcyl(x, y, 0.0, size / 2, h, rgb, material))
            else:
                out.append(box(x, y, 0.0, size, size, h, rgb, material))
    return out


def _table(v, d, w, h, p: Palette):
    t = 0.04
    parts = [box(0, 0, h - t, d, w, t, p.wood)]
    if v == "four_leg":
        parts += _legs4(d, w, h - t, 0.06, 0.05, _shade(p.wood, 0.85))
    elif v == "trestle":
        for sy in (-1, 1):
            parts.append(
                box(0, sy * (w / 2 - 0.15), 0.0, d - 0.16, 0.05, h - t, _shade(p.wood, 0.85))
            )
            parts.append(
                box(0, sy * (w / 2 - 0.15), 0.0, d - 0.06, 0.08, 0.05, _shade(p.wood, 0.8))
            )
        parts.append(box(0, 0, (h - t) * 0.35, 0.05, w - 0.35, 0.06, _shade(p.wood, 0.85)))
    elif v == "pedestal":
        parts.append(vcyl(0, 0, 0.03, 0.06, h - t - 0.03, p.metal, "metal"))
        parts.append(vcyl(0, 0, 0.0, min(d, w) * 0.32, 0.03, p.metal, "metal"))
    else:  # round_leg
        parts += _legs4(d, w, h - t, 0.07, 0.045, p.metal, "metal", round_=True)
        parts.append(box(0, 0, (h - t) * 0.2, d - 0.14, w - 0.14, 0.02, _shade(p.wood, 0.9)))
    return parts


def _desk(v, d, w, h, p: Palette):
    t = 0.035
    parts = [box(0, 0, h - t, d, w, t, p.wood)]
    body = _shade(p.wood, 0.85)
    if v == "four_leg":
        parts += _legs4(d, w, h - t, 0.04, 0.05, body)
        parts.append(box(-d / 2 + 0.05, 0, h - t - 0.12, 0.02, w - 0.12, 0.1, body))
    elif v == "side_drawers":
        pw = 0.42
        py = w / 2 - pw / 2
        parts.append(box(-0.01, py, 0.0, d - 0.04, pw, h - t, body))
        for i in range(3):
            zz = 0.04 + i * (h - t - 0.06) / 3
            parts.append(
                box(d / 2 - 0.025, py, zz, 0.02, pw - 0.04, (h - t - 0.06) / 3 - 0.02, p.wood)
            )
            parts.append(box(d / 2 - 0.005, py, zz + 0.1, 0.02, 0.12, 0.02, p.metal, "metal"))
        parts.append(box(0, -w / 2 + 0.02, 0.0, d - 0.04, 0.04, h - t, body))
    elif v == "panel":
        for sy in (-1, 1):
            parts.append(box(0, sy * (w / 2 - 0.02), 0.0, d, 0.04, h - t, body))
        parts.append(box(-d / 2 + 0.03, 0, 0.3, 0.02, w - 0.08, h - t - 0.3, body))
    else:  # metal_frame
        parts += _legs4(d, w, h - t, 0.04, 0.035, p.metal, "metal", round_=True)
        for sy in (-1, 1):
            parts.append(
                box(0, sy * (w / 2 - 0.04), 0.08, d - 0.08, 0.025, 0.025, p.metal, "metal")
            )
    return parts


def _sofa(v, d, w, h, p: Palette):
    fab, fab2 = p.fabric, _shade(p.fabric, 0.85)
    lift = 0.12 if v == "legged" else 0.0
    arm = 0.0 if v == "low_back" else (0.13 if v == "legged" else 0.2)
    back_d = 0.22
    base_h = 0.22
    parts = []
    if lift:
        parts += _legs4(d, w, lift, 0.06, 0.045, p.wood2)
    parts.append(box(0, 0, lift, d, w - 2 * arm, base_h, fab2, "fabric"))
    # seat cushions
    n = 3 if w - 2 * arm > 1.6 else 2
    cw = (w - 2 * arm - 0.02) / n
    for i in range(n):
        cy = -(w - 2 * arm) / 2 + 0.01 + cw * (i + 0.5)
        parts.append(
            box(back_d / 2, cy, lift + base_h, d - back_d - 0.02, cw - 0.02, 0.16, fab, "fabric")
        )
    back_h = (0.62 if v == "low_back" else h) - lift
    parts.append(box(-d / 2 + back_d / 2, 0, lift, back_d, w - 2 * arm, back_h, fab2, "fabric"))
    # back cushions
    for i in range(n):
        cy = -(w - 2 * arm) / 2 + 0.01 + cw * (i + 0.5)
        parts.append(
            box(
                -d / 2 + back_d + 0.06,
                cy,
                lift + base_h + 0.16,
                0.12,
                cw - 0.03,
                back_h - base_h - 0.2,
                fab,
                "fabric",
            )
        )
    if arm:
        arm_h = 0.6 - lift
        for sy in (-1, 1):
            y = sy * (w / 2 - arm / 2)
            if v == "round_arm":
                parts.append(box(0, y, lift, d, arm, arm_h - 0.1, fab2, "fabric"))
                parts.append(
                    Part(
                        "cylinder",
                        (arm / 2 + 0.02, d),
                        (0.0, y, lift + arm_h - 0.12),
                        _Y90,
                        rgba(fab2),
                        "fabric",
                    )
                )
            else:
                parts.append(box(0, y, lift, d, arm, arm_h, fab2, "fabric"))
    else:  # throw pillows at both ends
        for sy in (-1, 1):
            parts.append(
                box(
                    -d / 2 + back_d + 0.14,
                    sy * (w / 2 - 0.3),
                    lift + base_h + 0.16,
                    0.1,
                    0.36,
                    0.34,
                    p.wood2,
                    "fabric",
                )
            )
    return parts


def _bed(v, d, w, h, p: Palette):
    frame_h = 0.16 if v == "platform" else 0.28
    mat_h = 0.22
    hb = 0.06
    white = (0.93, 0.93, 0.91)
    parts = []
    if v == "platform":
        parts.append(box(0.02, 0, 0.0, d - 0.04, w + 0.1, frame_h, p.wood))
    else:
        parts.append(box(hb / 2, 0, 0.0, d - hb, w, frame_h, p.wood))
    parts.append(box(hb / 2 + 0.01, 0, frame_h, d - hb - 0.06, w - 0.08, mat_h, white, "fabric"))
    top = frame_h + mat_h
    blanket_d = 0.62 * (d - hb)
    parts.append(
        box(d / 2 - blanket_d / 2 - 0.02, 0, top, blanket_d, w - 0.04, 0.04, p.fabric, "fabric")
    )
    npil = 2 if w > 1.2 else 1
    for i in range(npil):
        y = 0.0 if npil == 1 else (-1 + 2 * i) * w / 4
        parts.append(
            box(
                -d / 2 + hb + 0.25,
                y,
                top,
                0.36,
                min(0.6, w / npil - 0.1),
                0.11,
                _shade(white, 0.97),
                "fabric",
            )
        )
    parts.append(
        box(
            -d / 2 + hb / 2,
            0,
            0.0,
            hb,
            w + (0.1 if v == "platform" else 0.0),
            h,
            _shade(p.wood, 0.9),
        )
    )
    if v == "footboard":
        parts.append(box(d / 2 - 0.025, 0, 0.0, 0.05, w, 0.62, _shade(p.wood, 0.9)))
    if v == "four_poster":
        for sx in (-1, 1):
            for sy in (-1, 1):
                x = -d / 2 + hb + 0.04 if sx < 0 else d / 2 - 0.04
                parts.append(vcyl(x, sy * (w / 2 - 0.04), 0.0, 0.035, 1.7, p.wood2))
    return parts


def _shelf(v, d, w, h, p: Palette):
    t = 0.025
    n = 5 if h > 1.65 else 4
    parts = []
    back = 0.015 if v in ("backed", "cubby") else 0.0
    inner = w - 2 * t
    if v == "ladder":
        post = 0.03
        for sx in (-1, 1):
            for sy in (-1, 1):
                parts.append(
                    vcyl(
                        sx * (d / 2 - post / 2),
                        sy * (w / 2 - post / 2),
                        0.0,
                        post / 2,
                        h,
                        p.metal,
                        "metal",
                    )
                )
        inner = w - 2 * post - 0.01
    else:
        for sy in (-1, 1):
            parts.append(box(0, sy * (w / 2 - t / 2), 0.0, d, t, h, p.wood))
    if back:
        parts.append(box(-d / 2 + back / 2, 0, 0.0, back, inner, h, _shade(p.wood, 0.8)))
    bd = d - back - (0.02 if v == "ladder" else 0.0)
    bx = back / 2
    zs = [0.05 + i * (h - 0.05 - t) / (n - 1) for i in range(n)]
    board = _shade(p.wood, 1.05) if v != "ladder" else p.wood2
    for z in zs:
        if v == "cubby":
            half = (inner - t) / 2
            for sy in (-1, 1):
                parts.append(box(bx, sy * (t / 2 + half / 2), z, bd, half, t, board))
        else:
            parts.append(box(bx, 0, z, bd, inner, t, board))
    if v == "cubby":
        parts.append(box(bx, 0, 0.0, bd, t, h, p.wood))
    if v != "ladder":
        parts.append(box(bx, 0, 0.0, bd, inner, 0.05, _shade(p.wood, 0.7)))  # plinth
    return parts


def _door_fronts(d, w, z0, hgt, n, rgb, metal, handle_z=None):
    out = []
    fw = w / n
    for i in range(n):
        y = -w / 2 + fw * (i + 0.5)
        out.append(box(d / 2 - 0.01, y, z0 + 0.01, 0.02, fw - 0.02, hgt - 0.02, rgb))
        hz = z0 + hgt * 0.75 if handle_z is None else handle_z
        out.append(
            box(
                d / 2 + 0.01,
                y + (0.3 * fw if i % 2 == 0 else -0.3 * fw),
                hz - 0.05,
                0.02,
                0.02,
                0.1,
                metal,
                "metal",
            )
        )
    return out


def _tv_stand(v, d, w, h, p: Palette):
    t = 0.03
    top = box(0, 0, h - t, d, w, t, p.wood2)
    body = _shade(p.wood, 0.95)
    if v == "cabinet":
        parts = [top, box(-0.01, 0, 0.0, d - 0.02, w, h - t, body)]
        parts += _door_fronts(
            d - 0.02 - 0.01, w - 0.04, 0.04, h - t - 0.06, 2 if w < 1.4 else 3, p.wood, p.metal
        )
    elif v == "legged":
        lift = 0.14
        parts = [top, box(-0.01, 0, lift, d - 0.02, w, h - t - lift, body)]
        parts += _legs4(d, w, lift, 0.05, 0.04, p.metal, "metal", round_=True)
        parts += _door_fronts(
            d - 0.03, w - 0.04, lift + 0.02, h - t - lift - 0.04, 2, p.wood, p.metal
        )
    elif v == "open_shelf":
        parts = [top]
        for sy in (-1, 1):
            parts.append(box(0, sy * (w / 2 - 0.015), 0.0, d, 0.03, h - t, body))
        parts.append(box(0, 0, 0.0, d, w - 0.06, 0.04, body))
        parts.append(box(0, 0, (h - t) / 2, d, w - 0.06, 0.025, body))
    else:  # plinth
        parts = [
            top,
            box(-0.01, 0, 0.06, d - 0.02, w, h - t - 0.06, body),
            box(-0.04, 0, 0.0, d - 0.1, w - 0.1, 0.06, (0.1, 0.1, 0.1)),
        ]
        parts.append(box(d / 2 - 0.01 - 0.01, 0, 0.08, 0.02, w - 0.06, h - t - 0.1, p.wood))
    return parts


def _counter(v, d, w, h, p: Palette):
    t = 0.04
    parts = [box(0.01, 0, h - t, d + 0.02, w, t, p.top, "ceramic")]
    body = p.wood
    kick = 0.1
    if v == "cabinet":
        parts.append(box(-0.03, 0, 0.0, d - 0.1, w, kick, _shade(body, 0.5)))
        parts.append(box(-0.01, 0, kick, d - 0.02, w, h - t - kick, _shade(body, 0.92)))
        n = max(2, int(round(w / 0.5)))
        parts += _door_fronts(d - 0.02 - 0.01, w - 0.02, kick, h - t - kick, n, body, p.metal)
    elif v == "drawers":
        parts.append(box(-0.03, 0, 0.0, d - 0.1, w, kick, _shade(body, 0.5)))
        parts.append(box(-0.01, 0, kick, d - 0.02, w, h - t - kick, _shade(body, 0.92)))
        n = max(2, int(round(w / 0.6)))
        fw = (w - 0.02) / n
        rows = 3
        rh = (h - t - kick) / rows
        for i in range(n):
            for j in range(rows):
                y = -(w - 0.02) / 2 + fw * (i + 0.5)
                z = kick + j * rh
                parts.append(box(d / 2 - 0.02, y, z + 0.01, 0.02, fw - 0.02, rh - 0.02, body))
                parts.append(box(d / 2, y, z + rh - 0.07, 0.02, fw * 0.4, 0.02, p.metal, "metal"))
    elif v == "open_base":
        parts += _legs4(d, w, h - t, 0.04, 0.05, p.metal, "metal")
        parts.append(box(0, 0, 0.15, d - 0.04, w - 0.04, 0.03, body))
        parts.append(box(-d / 2 + 0.03, 0, h - t - 0.12, 0.02, w - 0.1, 0.1, body))
    else:  # plinth
        parts.append(box(-0.01, 0, 0.0, d - 0.02, w, h - t, _shade(body, 0.92)))
        parts.append(box(d / 2 - 0.02, 0, h - t - 0.06, 0.02, w - 0.02, 0.03, p.metal, "metal"))
    return parts


def _chair(v, d, w, h, p: Palette):
    seat_z = 0.45
    st = 0.05
    if v == "armchair":
        fab, fab2 = p.fabric, _shade(p.fabric, 0.85)
        arm = 0.14
        parts = _legs4(d, w, 0.1, 0.05, 0.04, p.wood2)
        parts.append(box(0, 0, 0.1, d, w - 2 * arm, 0.3, fab2, "fabric"))
        parts.append(box(0.08, 0, 0.4, d - 0.2, w - 2 * arm - 0.02, 0.1, fab, "fabric"))
        parts.append(box(-d / 2 + 0.1, 0, 0.1, 0.2, w - 2 * arm, h - 0.1, fab2, "fabric"))
        for sy in (-1, 1):
            parts.append(box(0, sy * (w / 2 - arm / 2), 0.1, d, arm, 0.52, fab2, "fabric"))
        return parts
    metal = v == "round_leg"
    leg_rgb = p.metal if metal else _shade(p.wood, 0.85)
    parts = _legs4(d, w, seat_z, 0.035, 0.04, leg_rgb, "metal" if metal else "wood", round_=metal)
    seat_rgb = p.fabric if metal else p.wood
    parts.append(box(0, 0, seat_z, d, w, st, seat_rgb, "fabric" if metal else "wood"))
    back_h = h - seat_z - st
    if v == "slat_back":
        for sy in (-1, 1):
            parts.append(
                box(-d / 2 + 0.02, sy * (w / 2 - 0.02), seat_z + st, 0.04, 0.04, back_h, leg_rgb)
            )
        for k in range(3):
            parts.append(
                box(
                    -d / 2 + 0.02,
                    0,
                    seat_z + st + back_h * (0.35 + 0.25 * k),
                    0.025,
                    w - 0.08,
                    0.06,
                    p.wood,
                )
            )
    else:
        parts.append(
            box(
                -d / 2 + 0.02,
                0,
                seat_z + st + 0.1,
                0.03,
                w,
                back_h - 0.1,
                seat_rgb,
                "fabric" if metal else "wood",
            )
        )
        for sy in (-1, 1):
            parts.append(
                box(
                    -d / 2 + 0.02,
                    sy * (w / 2 - 0.02),
                    seat_z + st,
                    0.03,
                    0.03,
                    0.1,
                    leg_rgb,
                    "metal" if metal else "wood",
                )
            )
    return parts


def _dresser(v, d, w, h, p: Palette):
    t = 0.03
    lift = 0.16 if v == "legged" else 0.06
    parts = [box(0, 0, h - t, d, w + 0.02, t, p.wood2)]
    parts.append(box(-0.01, 0, lift, d - 0.02, w, h - t - lift, p.wood))
    if v == "legged":
        parts += _legs4(d, w, lift, 0.04, 0.04, _shade(p.wood, 0.8))
    else:
        parts.append(box(-0.02, 0, 0.0, d - 0.06, w - 0.04, lift, _shade(p.wood, 0.6)))
    cols = 2 if v == "drawer_grid" else 1
    rows = 5 if v == "tall" else 3
    fw = (w - 0.02) / cols
    rh = (h - t - lift - 0.02) / rows
    front = _shade(p.wood, 1.08)
    for i in range(cols):
        for j in range(rows):
            y = -(w - 0.02) / 2 + fw * (i + 0.5)
            z = lift + 0.01 + j * rh
            parts.append(box(d / 2 - 0.01, y, z + 0.01, 0.02, fw - 0.02, rh - 0.02, front))
            for sy in (-1, 1) if fw > 0.5 else (0,):
                parts.append(
                    Part(
                        "sphere",
                        (0.015,),
                        (d / 2 + 0.012, y + sy * fw * 0.25, z + rh / 2),
                        color=rgba(p.metal),
                        material="metal",
                    )
                )
    return parts


#: furniture type -> builder
BUILDERS = {
    "table": _table,
    "desk": _desk,
    "sofa": _sofa,
    "bed": _bed,
    "shelf": _shelf,
    "tv_stand": _tv_stand,
    "counter": _counter,
    "chair": _chair,
    "dresser": _dresser,
}
