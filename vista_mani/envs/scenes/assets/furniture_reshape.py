"""The fifth variant of every furniture type: shapes no split's style uses (the ``reshape`` proxy).

Why: val and test furnish their apartments with variants train never shows (index 2 and 3 of
:data:`.furniture.VARIANTS`), and a localizer or verifier tuned on train meets those shapes only on
val. These builders give every type one more variant (index 4), used only by the ``reshape`` scene
variant of train apartments (:mod:`vista_mani.envs.scenes.reshape`), so shape generalisation can be
measured and trained for on train apartments without looking at a val or test shape. They are
designed from the furniture types alone, not from the val or test builders.

Same contract as :mod:`.furniture_builders`: ``(variant, depth, width, height, palette)`` -> parts
in the furniture frame (+x forward, floor at z = 0); support types keep their top at ``height``.
"""

from __future__ import annotations

from vista_mani.envs.scenes.assets.furniture_builders import (
    Palette,
    _legs4,
    _shade,
    box,
    vcyl,
)
from vista_mani.envs.scenes.spec import Part, rgba

#: furniture type -> the reshape variant's name (index 4 of :data:`.furniture.VARIANTS`)
RESHAPE_NAMES: dict[str, str] = {
    "table": "box_base",
    "desk": "u_frame",
    "sofa": "tuxedo",
    "bed": "slatted",
    "shelf": "spine",
    "tv_stand": "floating",
    "counter": "open_shelves",
    "chair": "stool_back",
    "dresser": "low_wide",
}


def _table(v, d, w, h, p: Palette):
    t = 0.05
    return [
        box(0, 0, h - t, d, w, t, _shade(p.wood, 1.05)),
        box(0, 0, 0.0, d * 0.45, w * 0.55, h - t, _shade(p.wood, 0.75)),
        box(0, 0, 0.0, d * 0.6, w * 0.7, 0.04, _shade(p.wood, 0.6)),
    ]


def _desk(v, d, w, h, p: Palette):
    t = 0.03
    parts = [box(0, 0, h - t, d, w, t, _shade(p.wood, 1.1))]
    bar = 0.04
    for sy in (-1, 1):
        y = sy * (w / 2 - bar / 2 - 0.02)
        for sx in (-1, 1):
            parts.append(box(sx * (d / 2 - bar / 2), y, 0.0, bar, bar, h - t, p.metal, "metal"))
        parts.append(box(0, y, h - t - bar, d, bar, bar, p.metal, "metal"))
        parts.append(box(0, y, 0.0, d, bar, 0.02, p.metal, "metal"))
    parts.append(box(d / 2 - 0.2, w / 4, h - t - 0.1, 0.36, w / 2 - 0.1, 0.08, p.wood2))
    return parts


def _sofa(v, d, w, h, p: Palette):
    fab, fab2 = _shade(p.fabric, 1.05), _shade(p.fabric, 0.8)
    arm, lift, base_h = 0.16, 0.06, 0.3
    parts = _legs4(d, w, lift, 0.05, 0.05, p.metal, "metal", round_=True)
    parts.append(box(0, 0, lift, d, w, base_h, fab2, "fabric"))
    parts.append(box(0.08, 0, lift + base_h, d - 0.36, w - 2 * arm, 0.14, fab, "fabric"))
    parts.append(box(-d / 2 + 0.1, 0, lift + base_h, 0.2, w, h - lift - base_h, fab2, "fabric"))
    for sy in (-1, 1):  # arms as high as the back: the tuxedo outline
        parts.append(box(0, sy * (w / 2 - arm / 2), lift + base_h, d, arm, h - lift - base_h, fab2))
    return parts


def _bed(v, d, w, h, p: Palette):
    lift, frame_h, mat_h = 0.14, 0.12, 0.24
    white = (0.9, 0.91, 0.93)
    parts = _legs4(d, w, lift, 0.08, 0.06, _shade(p.wood, 0.8))
    parts.append(box(0, 0, lift, d, w, frame_h, p.wood))
    top = lift + frame_h
    parts.append(box(0.02, 0, top, d - 0.1, w - 0.06, mat_h, white, "fabric"))
    parts.append(box(0.25, 0, top + mat_h, d * 0.55, w, 0.05, p.fabric2, "fabric"))
    parts.append(box(-d / 2 + 0.3, 0, top + mat_h, 0.34, w - 0.2, 0.12, white, "fabric"))
    n = 7  # a slatted headboard: vertical slats under one rail
    for i in range(n):
        y = -w / 2 + 0.04 + i * (w - 0.08) / (n - 1)
        parts.append(box(-d / 2 + 0.02, y, 0.0, 0.04, 0.05, h - 0.05, _shade(p.wood, 0.9)))
    parts.append(box(-d / 2 + 0.02, 0, h - 0.05, 0.05, w, 0.05, _shade(p.wood, 0.9)))
    return parts


def _shelf(v, d, w, h, p: Palette):
    t = 0.03
    n = 5 if h > 1.65 else 4
    parts = [box(0, 0, 0.0, d, 0.04, h, p.wood)]  # the spine, boards on both sides
    half = w / 2 - 0.02
    zs = [0.1 + i * (h - 0.1 - t) / (n - 1) for i in range(n)]
    for i, z in enumerate(zs):
        for sy in (-1, 1):
            if i == n - 1 or (i + (sy > 0)) % 2 == 0:  # staggered below the full top board
                parts.append(box(0, sy * (0.02 + half / 2), z, d, half, t, _shade(p.wood, 1.1)))
    parts.append(box(0, 0, 0.0, d * 0.9, w * 0.5, 0.04, p.metal, "metal"))  # foot
    return parts


def _tv_stand(v, d, w, h, p: Palette):
    t = 0.04
    lift = h * 0.45
    body = _shade(p.wood2, 0.9)
    parts = [
        box(0, 0, h - t, d, w, t, p.wood2),
        box(-0.02, 0, lift, d - 0.04, w, h - t - lift, body),
    ]
    parts.append(box(d / 2 - 0.02, 0, lift + 0.03, 0.01, w * 0.4, h - t - lift - 0.06, (0, 0, 0)))
    for sy in (-1, 1):
        parts.append(vcyl(0, sy * (w / 2 - 0.1), 0.0, 0.015, lift, p.metal, "metal"))
    return parts


def _counter(v, d, w, h, p: Palette):
    t = 0.04
    parts = [box(0.04, 0, h - t, d + 0.08, w, t, p.top, "ceramic")]
    body = _shade(p.wood, 0.8)
    n = max(2, int(round(w / 0.7)))
    for i in range(n + 1):  # uprights between open bays
        y = -w / 2 + 0.015 + i * (w - 0.03) / n
        parts.append(box(0, y, 0.0, d, 0.03, h - t, body))
    parts.append(box(-d / 2 + 0.01, 0, 0.0, 0.02, w, h - t, _shade(body, 0.7)))
    for z in (0.02, (h - t) / 2):
        parts.append(box(0, 0, z, d - 0.02, w - 0.04, 0.03, body))
    return parts


def _chair(v, d, w, h, p: Palette):
    seat_z, r = 0.46, min(d, w) / 2
    parts = [
        vcyl(0, 0, 0.0, r * 0.8, 0.03, p.metal, "metal"),
        vcyl(0, 0, 0.03, 0.03, seat_z - 0.03, p.metal, "metal"),
        vcyl(0, 0, seat_z, r, 0.06, p.fabric, "fabric"),
    ]
    parts.append(box(-r + 0.03, 0, seat_z + 0.06, 0.04, 0.04, (h - seat_z) * 0.5, p.metal, "metal"))
    parts.append(
        Part(
            "cylinder",
            (0.06, w * 0.8),
            (-r + 0.04, 0.0, seat_z + 0.06 + (h - seat_z) * 0.55),
            (0.7071068, 0.7071068, 0.0, 0.0),  # local +z -> +y: a horizontal back roll
            rgba(p.fabric2),
            "fabric",
        )
    )
    return parts


def _dresser(v, d, w, h, p: Palette):
    t = 0.03
    lift = 0.2
    parts = [box(0, 0, h - t, d + 0.02, w + 0.04, t, p.wood)]
    parts.append(box(-0.01, 0, lift, d - 0.02, w, h - t - lift, _shade(p.wood2, 0.95)))
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(
                vcyl(sx * (d / 2 - 0.06), sy * (w / 2 - 0.06), 0.0, 0.02, lift, p.metal, "metal")
            )
    cols, rows = 3, 2
    fw, rh = (w - 0.02) / cols, (h - t - lift - 0.02) / rows
    for i in range(cols):
        for j in range(rows):
            y = -(w - 0.02) / 2 + fw * (i + 0.5)
            z = lift + 0.01 + j * rh
            parts.append(box(d / 2 - 0.01, y, z + 0.01, 0.02, fw - 0.02, rh - 0.02, p.wood2))
            parts.append(box(d / 2 + 0.01, y, z + rh - 0.06, 0.015, fw * 0.6, 0.015, p.metal))
    return parts


#: furniture type -> builder of its reshape variant
RESHAPE_BUILDERS = {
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
