"""Part builders of the 12 uncommon categories (see :mod:`.uncommon`), in the object frame.

A builder takes ``(rgb, scale, material, rng)`` and returns parts before
:func:`.objects.normalize_parts` centres them.
"""

from __future__ import annotations

import math

import numpy as np

from vista_mani.envs.scenes.assets.object_builders import QX90, QY90, qmul, qx, qy
from vista_mani.envs.scenes.spec import Part, rgba

_DARK = (0.07, 0.07, 0.08)
_WHITE = (0.95, 0.95, 0.93)
_IDENTITY = (1.0, 0.0, 0.0, 0.0)


def _mesh(size, pos, mesh, rgb, mat="matte", quat=_IDENTITY):
    return Part("mesh", tuple(size), tuple(pos), quat, rgba(rgb), mat, mesh=mesh)


def _cyl(r, ln, pos, rgb, mat="matte", quat=_IDENTITY):
    return Part("cylinder", (r, ln), tuple(pos), quat, rgba(rgb), mat)


def _box(size, pos, rgb, mat="matte", quat=_IDENTITY):
    return Part("box", tuple(size), tuple(pos), quat, rgba(rgb), mat)


def _sph(r, pos, rgb, mat="matte"):
    return Part("sphere", (r,), tuple(pos), color=rgba(rgb), material=mat)


# ----------------------------------------------------------------------------- builders
def _teapot(rgb, s, mat, rng):
    rb, hb = 0.095 * s, 0.075 * s  # body radii (horizontal, vertical)
    zc = hb + 0.004 * s
    spout_a = 0.85  # tilt of the spout from vertical, towards +x
    spout_l = 0.12 * s
    sp0 = (rb * 0.75, 0.0, zc - 0.01 * s)  # where the spout leaves the body
    d = (math.sin(spout_a), 0.0, math.cos(spout_a))
    return [
        _mesh((rb, rb, hb), (0, 0, zc), "ellipsoid", rgb, mat),
        _cyl(0.065 * s, 0.01 * s, (0, 0, 0.005 * s), rgb, mat),  # foot ring
        _mesh((0.055 * s, 0.055 * s, 0.028 * s), (0, 0, zc + hb * 0.88), "lathe:bell", rgb, mat),
        _sph(0.014 * s, (0, 0, zc + hb * 0.88 + 0.034 * s), rgb, mat),  # lid knob
        _cyl(
            0.013 * s,
            spout_l,
            tuple(p + q * spout_l / 2 for p, q in zip(sp0, d, strict=True)),
            rgb,
            mat,
            qy(spout_a),
        ),
        # handle: a ring in the x-z plane at the back
        _mesh(
            (0.05 * s, 0.055 * s, 0.05 * s),
            (-rb * 1.02, 0, zc + 0.01 * s),
            "torus:0.18",
            rgb,
            mat,
            QX90,
        ),
    ]


def _globe(rgb, s, mat, rng):
    r = 0.1 * s
    base_h, stem_h = 0.014 * s, 0.045 * s
    zc = base_h + stem_h + r + 0.012 * s
    tilt = 0.41  # 23.5 deg axial tilt, towards -x
    land = (0.2, 0.55, 0.22) if rgb[2] > rgb[0] else (0.55, 0.38, 0.2)
    metal = (0.82, 0.66, 0.25) if rng.random() < 0.5 else (0.12, 0.12, 0.12)
    parts = [
        _cyl(0.075 * s, base_h, (0, 0, base_h / 2), metal, "metal"),
        _cyl(0.01 * s, stem_h + 0.01 * s, (0, 0, base_h + stem_h / 2), metal, "metal"),
        _sph(r, (0, 0, zc), rgb, "plastic"),
        # meridian ring (plane x-z) holding the tilted axis
        _mesh(
            (r * 1.12, r * 1.12, r * 1.12),
            (0, 0, zc),
            "torus:0.05",
            metal,
            "metal",
            qmul(qy(-tilt), QX90),
        ),
        # axis pins sticking out at both poles
        _cyl(0.006 * s, 2.5 * r, (0, 0, zc), metal, "metal", qy(-tilt)),
    ]
    # continents: flattened ellipsoids half-sunk into the sphere
    for lon, lat, a, b in (
        (0.3, 0.5, 0.6, 0.45),
        (0.5, -0.35, 0.45, 0.6),
        (-1.9, 0.3, 0.7, 0.5),
        (2.6, 0.6, 0.5, 0.35),
        (-2.5, -0.4, 0.4, 0.4),
    ):
        n = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
        # tilt the geographic frame with the axis
        n = np.array(
            [
                n[0] * math.cos(tilt) - n[2] * math.sin(tilt),
                n[1],
                n[0] * math.sin(tilt) + n[2] * math.cos(tilt),
            ]
        )
        yaw, pitch = math.atan2(n[1], n[0]), math.asin(float(np.clip(n[2], -1, 1)))
        q = qmul((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)), qy(math.pi / 2 - pitch))
        pos = (r * 0.93 * n[0], r * 0.93 * n[1], zc + r * 0.93 * n[2])
        parts.append(_mesh((a * r, b * r, 0.12 * r), pos, "ellipsoid", land, "plastic", q))
    return parts


def _traffic_cone(rgb, s, mat, rng):
    base_w, base_h = 0.36 * s, 0.03 * s
    r0, h = 0.15 * s, 0.64 * s  # cone radius at the base, height to the (virtual) apex
    parts = [
        _box((base_w, base_w, base_h), (0, 0, base_h / 2), rgb, mat),
        _mesh((r0, r0, h), (0, 0, base_h * 0.9), "lathe:cone", rgb, mat),
        # flat top (real cones are truncated)
        _cyl(r0 * 0.12, 0.02 * s, (0, 0, base_h + h * 0.9 - 0.01 * s), rgb, mat),
    ]
    for f0, f1 in ((0.42, 0.54), (0.64, 0.72)):  # reflective white bands (fractions of h)
        rad = r0 * (1 - f0) + 0.002
        parts.append(
            _cyl(rad, (f1 - f0) * h, (0, 0, base_h * 0.9 + (f0 + f1) / 2 * h), _WHITE, "plastic")
        )
    return parts


def _rubber_duck(rgb, s, mat, rng):
    beak = (0.95, 0.45, 0.05)
    bx, by, bz = 0.075 * s, 0.058 * s, 0.048 * s
    hr = 0.042 * s
    head = (0.03 * s, 0.0, 2 * bz + hr * 0.55)
    parts = [
        _mesh((bx, by, bz), (0, 0, bz), "ellipsoid", rgb, mat),
        # tail: a small upturned point at the back
        _mesh(
            (0.03 * s, 0.025 * s, 0.018 * s),
            (-bx * 0.9, 0, bz * 1.45),
            "ellipsoid",
            rgb,
            mat,
            qy(0.7),
        ),
        _sph(hr, head, rgb, mat),
        _mesh(
            (0.026 * s, 0.022 * s, 0.008 * s),
            (head[0] + hr * 0.95, 0, head[2] - hr * 0.2),
            "ellipsoid",
            beak,
            mat,
        ),
    ]
    for sy in (-1, 1):
        parts.append(
            _sph(0.0065 * s, (head[0] + hr * 0.72, sy * hr * 0.5, head[2] + hr * 0.35), _DARK, mat)
        )
        # wings
        parts.append(
            _mesh(
                (0.04 * s, 0.01 * s, 0.022 * s),
                (-0.005 * s, sy * by * 0.92, bz * 1.1),
                "ellipsoid",
                rgb,
                mat,
                qy(0.25),
            )
        )
    return parts


def _toaster(rgb, s, mat, rng):
    d, w, h = 0.17 * s, 0.28 * s, 0.18 * s
    foot = 0.012 * s
    top = foot + h
    parts = [
        _box((d * 0.9, w * 0.95, foot), (0, 0, foot / 2), _DARK, "plastic"),
        _box((d, w, h - 0.02 * s), (0, 0, foot + (h - 0.02 * s) / 2), rgb, mat),
    ]
    # rounded top edges: two cylinders along y plus a filler box
    rr = 0.02 * s
    for sx in (-1, 1):
        parts.append(_cyl(rr, w, (sx * (d / 2 - rr), 0, top - rr), rgb, mat, QX90))
    parts.append(_box((d - 2 * rr, w, 2 * rr), (0, 0, top - rr), rgb, mat))
    for sx in (-1, 1):  # two bread slots
        parts.append(_box((0.028 * s, w * 0.72, 0.004 * s), (sx * 0.036 * s, 0, top), _DARK))
    # lever on the +y end, a knob below it
    parts.append(
        _box(
            (0.014 * s, 0.02 * s, 0.05 * s),
            (0, w / 2 + 0.006 * s, foot + h * 0.62),
            _DARK,
            "plastic",
        )
    )
    parts.append(
        _box(
            (0.03 * s, 0.03 * s, 0.016 * s),
            (0, w / 2 + 0.02 * s, foot + h * 0.75),
            _DARK,
            "plastic",
        )
    )
    parts.append(
        _cyl(0.012 * s, 0.012 * s, (0, w / 2 + 0.006 * s, foot + h * 0.3), _DARK, "plastic", QX90)
    )
    return parts


def _kettlebell(rgb, s, mat, rng):
    r = 0.1 * s
    zc = r * 0.94
    ring = 0.07 * s
    handle_z = zc + r * 0.75 + ring * 0.55
    return [
        _sph(r, (0, 0, zc), rgb, mat),
        _cyl(r * 0.62, 0.02 * s, (0, 0, 0.01 * s), rgb, mat),  # flat base
        # handle: a thick loop in the y-z plane (seen from the front)
        _mesh((ring * 0.9, ring * 1.15, ring), (0, 0, handle_z), "torus:0.2", rgb, mat, QY90),
    ]


def _hourglass(rgb, s, mat, rng):
    pr, pt = 0.065 * s, 0.016 * s  # plate radius, thickness
    br, bh = 0.045 * s, 0.06 * s  # bulb radii
    neck = 0.004 * s
    glass = (0.82, 0.9, 0.93)
    sand = (0.9, 0.75, 0.45)
    zl = pt + bh  # lower bulb centre
    zu = zl + 2 * bh - neck  # upper bulb centre
    top = zu + bh
    parts = [
        _cyl(pr, pt, (0, 0, pt / 2), rgb, mat),
        _cyl(pr, pt, (0, 0, top + pt / 2), rgb, mat),
        _mesh((br, br, bh), (0, 0, zl), "ellipsoid", glass, "glass"),
        _mesh((br, br, bh), (0, 0, zu), "ellipsoid", glass, "glass"),
        # sand heaped in the lower bulb (shows through as its lower half)
        _mesh((br * 1.03, br * 1.03, bh * 0.75), (0, 0, zl - bh * 0.25), "ellipsoid", sand),
        _mesh((br * 0.55, br * 0.55, bh * 0.45), (0, 0, zu - bh * 0.4), "ellipsoid", sand),
    ]
    post_h = top - pt
    for k in range(3):  # three posts
        a = 2 * math.pi * k / 3 + math.pi / 6
        parts.append(
            _cyl(
                0.006 * s,
                post_h,
                (pr * 0.8 * math.cos(a), pr * 0.8 * math.sin(a), pt + post_h / 2),
                rgb,
                mat,
            )
        )
    return parts


def _snowman(rgb, s, mat, rng):
    snow = (0.96, 0.96, 0.97)
    carrot = (0.95, 0.45, 0.08)
    r1, r2, r3 = 0.065 * s, 0.048 * s, 0.036 * s
    c1 = r1
    c2 = c1 + r1 + r2 - 0.022 * s
    c3 = c2 + r2 + r3 - 0.014 * s
    parts = [
        _sph(r1, (0, 0, c1), snow),
        _sph(r2, (0, 0, c2), snow),
        _sph(r3, (0, 0, c3), snow),
        # carrot nose pointing +x
        _mesh(
            (0.009 * s, 0.009 * s, 0.04 * s),
            (r3 * 0.85, 0, c3),
            "lathe:cone",
            carrot,
            "matte",
            QY90,
        ),
        # top hat: brim + crown
        _cyl(r3 * 1.05, 0.006 * s, (0, 0, c3 + r3 * 0.82), _DARK),
        _cyl(r3 * 0.68, 0.036 * s, (0, 0, c3 + r3 * 0.82 + 0.018 * s), _DARK),
        # scarf around the neck
        _mesh(
            (r2 * 0.72, r2 * 0.72, r2 * 0.72), (0, 0, c2 + r2 * 0.72), "torus:0.26", rgb, "fabric"
        ),
        _box(
            (0.012 * s, 0.022 * s, 0.05 * s),
            (r2 * 0.55, r2 * 0.45, c2 + r2 * 0.2),
            rgb,
            "fabric",
            qx(0.25),
        ),
    ]
    for sy in (-1, 1):  # eyes
        parts.append(_sph(0.005 * s, (r3 * 0.86, sy * r3 * 0.38, c3 + r3 * 0.3), _DARK))
    for c, rad, el in ((c2, r2, 0.35), (c2, r2, -0.1), (c1, r1, 0.45)):  # buttons
        parts.append(_sph(0.0055 * s, (rad * math.cos(el), 0, c + rad * math.sin(el)), _DARK))
    return parts


def _trophy(rgb, s, mat, rng):
    plinth = (0.12 * s, 0.12 * s, 0.055 * s)
    plinth_rgb = _DARK if rng.random() < 0.5 else (0.35, 0.2, 0.1)
    z = plinth[2]
    foot_r, foot_t = 0.04 * s, 0.012 * s
    stem_h = 0.055 * s
    cup_r, cup_h = 0.065 * s, 0.1 * s
    zcup = z + foot_t + stem_h - 0.005 * s
    parts = [
        _box(plinth, (0, 0, z / 2), plinth_rgb, "wood"),
        # name plate on the front
        _box((0.002, 0.07 * s, 0.025 * s), (plinth[0] / 2 + 0.001, 0, z / 2), rgb, mat),
        _cyl(foot_r, foot_t, (0, 0, z + foot_t / 2), rgb, mat),
        _cyl(0.011 * s, stem_h, (0, 0, z + foot_t + stem_h / 2), rgb, mat),
        _sph(0.018 * s, (0, 0, z + foot_t + stem_h * 0.45), rgb, mat),  # knop
        _mesh((cup_r, cup_r, cup_h), (0, 0, zcup), "lathe:bowl", rgb, mat),
    ]
    for sy in (-1, 1):  # ear handles in the y-z plane
        parts.append(
            _mesh(
                (0.032 * s, 0.026 * s, 0.032 * s),
                (0, sy * cup_r * 1.08, zcup + cup_h * 0.6),
                "torus:0.18",
                rgb,
                mat,
                QY90,
            )
        )
    return parts


def _dumbbell(rgb, s, mat, rng):
    bar_l, bar_r = 0.36 * s, 0.014 * s
    big_r, big_t = 0.07 * s, 0.028 * s
    small_r, small_t = 0.055 * s, 0.022 * s
    zc = big_r
    chrome = (0.78, 0.78, 0.8)
    parts = [_cyl(bar_r, bar_l, (0, 0, zc), chrome, "metal", QX90)]
    for sy in (-1, 1):
        y_in = sy * 0.085 * s  # inner face of the weight stack
        yb = y_in + sy * big_t / 2
        ys = y_in + sy * (big_t + small_t / 2)
        yc = y_in + sy * (big_t + small_t + 0.008 * s)
        parts.append(_cyl(big_r, big_t, (0, yb, zc), rgb, mat, QX90))
        parts.append(_cyl(small_r, small_t, (0, ys, zc), rgb, mat, QX90))
        parts.append(_cyl(bar_r * 1.8, 0.016 * s, (0, yc, zc), chrome, "metal", QX90))  # collar
    # knurled grip: slightly thicker dark sleeve in the middle
    parts.append(_cyl(bar_r * 1.25, 0.1 * s, (0, 0, zc), (0.3, 0.3, 0.32), "metal", QX90))
    return parts


def _fire_extinguisher(rgb, s, mat, rng):
    r, h = 0.075 * s, 0.42 * s
    black = (0.06, 0.06, 0.06)
    silver = (0.75, 0.75, 0.78)
    neck_r = r * 0.45
    parts = [
        _mesh((r, r, h), (0, 0, 0), "lathe:bottle", rgb, mat),
        _cyl(r * 1.01, 0.02 * s, (0, 0, 0.01 * s), black, "plastic"),  # foot ring
        _box((0.002, r * 1.0, 0.12 * s), (r + 0.001, 0, h * 0.45), _WHITE, "plastic"),  # label
        _cyl(neck_r * 1.05, 0.035 * s, (0, 0, h + 0.0175 * s), silver, "metal"),  # valve
        # carrying handle + squeeze lever above it, both reaching back (-x)
        _box(
            (0.11 * s, 0.022 * s, 0.01 * s),
            (-0.035 * s, 0, h + 0.035 * s),
            black,
            "metal",
            qy(0.12),
        ),
        _box((0.1 * s, 0.022 * s, 0.01 * s), (-0.03 * s, 0, h + 0.06 * s), black, "metal", qy(0.3)),
        _cyl(0.009 * s, 0.03 * s, (0, 0, h + 0.075 * s), silver, "metal"),  # gauge stem
    ]
    # hose: from the valve out to +y, then down the side, ending in a nozzle
    hx, hy = 0.0, r + 0.014 * s
    top_z, bot_z = h + 0.015 * s, h * 0.3
    parts.append(_cyl(0.009 * s, hy, (0, hy / 2, top_z), black, "plastic", QX90))
    parts.append(_cyl(0.009 * s, top_z - bot_z, (hx, hy, (top_z + bot_z) / 2), black, "plastic"))
    parts.append(_cyl(0.014 * s, 0.05 * s, (hx, hy, bot_z - 0.02 * s), black, "plastic"))
    return parts


def _guitar(rgb, s, mat, rng):
    """Acoustic guitar standing on an A-frame stand, face towards +x, leaning back by ``lean``."""
    lean = 0.2
    s *= 0.78  # "medium" is a 3/4-size guitar, so "large" (full size) still fits under 1.05 m
    t = 0.09 * s  # body depth
    rl, ru = 0.165 * s, 0.125 * s  # lower / upper bout radii
    z_l = 0.07 * s + rl  # built upright first; bottom of the body at 0.07 (stand cradle)
    z_u = z_l + rl + ru - 0.075 * s
    neck_l = 0.33 * s
    z_n0 = z_u + ru * 0.85
    z_head = z_n0 + neck_l + 0.07 * s
    wood = (0.35, 0.2, 0.1)
    dark = (0.06, 0.05, 0.04)
    stand = (0.12, 0.12, 0.12)
    upright = [
        _cyl(rl, t, (0, 0, z_l), rgb, mat, QY90),
        _cyl(ru, t, (0, 0, z_u), rgb, mat, QY90),
        _mesh((t / 2, 0.1 * s, 0.09 * s), (0, 0, (z_l + z_u) / 2), "ellipsoid", rgb, mat),  # waist
        _cyl(0.042 * s, 0.004, (t / 2 + 0.001, 0, z_u - 0.02 * s), dark, "matte", QY90),  # hole
        _box((0.008, 0.1 * s, 0.018 * s), (t / 2 + 0.004, 0, z_l - 0.06 * s), dark, "wood"),
        _box(
            (0.025 * s, 0.05 * s, neck_l + 0.04 * s), (t * 0.2, 0, z_n0 + neck_l / 2), wood, "wood"
        ),
        _box(
            (0.006, 0.048 * s, neck_l + ru * 0.5),
            (t * 0.2 + 0.0155 * s, 0, z_n0 + neck_l / 2 - ru * 0.25),
            dark,
            "wood",
        ),
        _box((0.02 * s, 0.075 * s, 0.16 * s), (t * 0.1, 0, z_head), wood, "wood", qy(-0.25)),
    ]
    q_lean = qy(-lean)  # top goes towards -x
    parts = []
    for p in upright:
        x, y, z = p.pos
        pos = (math.cos(lean) * x - math.sin(lean) * z, y, math.sin(lean) * x + math.cos(lean) * z)
        parts.append(
            Part(p.shape, p.size, pos, qmul(q_lean, p.quat), p.color, p.material, p.texture, p.mesh)
        )
    # stand: two floor legs, a cradle under the body and a back post up to the neck
    foot_x = -math.sin(lean) * 0.07 * s
    for sy in (-1, 1):
        parts.append(
            _box(
                (0.36 * s, 0.022 * s, 0.022 * s),
                (foot_x - 0.05 * s, sy * 0.13 * s, 0.011 * s),
                stand,
                "metal",
            )
        )
        parts.append(
            _box(
                (0.05 * s, 0.02 * s, 0.08 * s),
                (t / 2 + 0.02 * s, sy * 0.09 * s, 0.04 * s),
                stand,
                "metal",
            )
        )
    post_top = z_u * math.cos(lean)
    post_x = -math.sin(lean) * z_u - t / 2 - 0.02 * s
    parts.append(_box((0.02 * s, 0.02 * s, post_top), (post_x, 0, post_top / 2), stand, "metal"))
    return parts


#: category -> builder ``(rgb, scale, material, rng) -> parts``
BUILDERS = {
    "Teapot": _teapot,
    "Globe": _globe,
    "TrafficCone": _traffic_cone,
    "RubberDuck": _rubber_duck,
    "Toaster": _toaster,
    "Kettlebell": _kettlebell,
    "Hourglass": _hourglass,
    "Snowman": _snowman,
    "Trophy": _trophy,
    "Dumbbell": _dumbbell,
    "FireExtinguisher": _fire_extinguisher,
    "Guitar": _guitar,
}
