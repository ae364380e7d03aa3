"""Part builders of the 12 target categories (see :mod:`.objects`), and the quaternion helpers they share
with the uncommon-object builders.

A builder takes ``(rgb, scale, material, rng)`` and returns parts in the object frame, before
:func:`.objects.normalize_parts` centres them.
"""

from __future__ import annotations

import math

from vista_mani.envs.scenes.spec import TARGET_CATEGORIES, Part, rgba, yaw_quat

_DARK = (0.07, 0.07, 0.08)
_SCREEN = (0.04, 0.06, 0.1)


def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def qx(a):
    return (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)


def qy(a):
    return (math.cos(a / 2), 0.0, math.sin(a / 2), 0.0)


def _rot_y(v, a):
    """Rotate vector v about +y by angle a."""
    x, y, z = v
    return (math.cos(a) * x + math.sin(a) * z, y, -math.sin(a) * x + math.cos(a) * z)


def _rot_x(v, a):
    x, y, z = v
    return (x, math.cos(a) * y - math.sin(a) * z, math.sin(a) * y + math.cos(a) * z)


def _add(a, b):
    return tuple(float(p + q) for p, q in zip(a, b, strict=True))


QY90 = qy(math.pi / 2)  # local +z -> +x
QX90 = qx(math.pi / 2)  # local +z -> -y


# ----------------------------------------------------------------------------- builders
def _alarm_clock(rgb, s, mat, rng):
    if rng.random() < 0.3:  # digital bedside clock
        d, w, h = 0.07 * s, 0.15 * s, 0.085 * s
        return [
            Part("box", (d, w, h), (0, 0, h / 2), color=rgba(rgb), material=mat),
            Part(
                "box",
                (0.004, w * 0.85, h * 0.6),
                (d / 2 + 0.002, 0, h * 0.52),
                color=rgba(_DARK),
                material="glass",
            ),
            Part(
                "box",
                (0.003, w * 0.55, h * 0.25),
                (d / 2 + 0.005, 0, h * 0.52),
                color=rgba((0.95, 0.2, 0.15)),
            ),
        ]
    r, ln, foot = 0.058 * s, 0.045 * s, 0.014 * s
    zc = foot + r
    face_x = ln / 2 + 0.002
    parts = [
        Part("cylinder", (r, ln), (0, 0, zc), QY90, rgba(rgb), mat),
        Part(
            "cylinder", (r * 0.86, 0.004), (face_x, 0, zc), QY90, rgba((0.96, 0.95, 0.9)), "plastic"
        ),
    ]
    for length, ang in (
        (0.5 * r, rng.uniform(0, 2 * math.pi)),
        (0.78 * r, rng.uniform(0, 2 * math.pi)),
    ):
        off = _rot_x((0.0, 0.0, length / 2), ang)
        parts.append(
            Part(
                "box",
                (0.003, 0.006 * s, length),
                _add((face_x + 0.003, 0, zc), off),
                qx(ang),
                rgba(_DARK),
            )
        )
    for sy in (-1, 1):
        tilt = sy * 0.45
        base = _add((0, 0, zc), _rot_x((0, 0, r * 0.92), tilt))
        parts.append(
            Part(
                "mesh",
                (0.03 * s, 0.03 * s, 0.026 * s),
                base,
                qx(tilt),
                rgba(rgb),
                "metal",
                mesh="lathe:bell",
            )
        )
        parts.append(
            Part("sphere", (foot,), (0, sy * r * 0.55, foot), color=rgba(_DARK), material="metal")
        )
    parts.append(
        Part(
            "cylinder",
            (0.004 * s, 0.03 * s),
            (0, 0, zc + r + 0.012 * s),
            color=rgba(_DARK),
            material="metal",
        )
    )
    return parts


def _apple(rgb, s, mat, rng):
    r = 0.045 * s
    h = 1.84 * r
    return [
        Part(
            "mesh",
            (r, r, 0.92 * r),
            (0, 0, 0.92 * r),
            color=rgba(rgb),
            material=mat,
            mesh="ellipsoid",
        ),
        Part(
            "cylinder",
            (0.004 * s, 0.028 * s),
            (0.002, 0, h + 0.008 * s),
            qy(0.2),
            rgba((0.35, 0.22, 0.1)),
        ),
        Part(
            "mesh",
            (0.022 * s, 0.009 * s, 0.003 * s),
            (0.014 * s, 0, h + 0.012 * s),
            qy(-0.5),
            rgba((0.2, 0.55, 0.15)),
            mesh="ellipsoid",
        ),
    ]


def _baseball_bat(rgb, s, mat, rng):
    ln, r = 0.84 * s, 0.034 * s
    grip = (0.1, 0.1, 0.1) if rng.random() < 0.5 else rgb
    return [
        Part("mesh", (r, r, ln), (-ln / 2, 0, r), QY90, rgba(rgb), mat, mesh="lathe:bat"),
        # grip tape around the handle
        Part(
            "cylinder",
            (r * 0.4, 0.18 * ln),
            (-ln / 2 + 0.13 * ln, 0, r),
            QY90,
            rgba(grip),
            "fabric",
        ),
    ]


def _basketball(rgb, s, mat, rng):
    r = 0.12 * s
    seam = rgba((0.08, 0.06, 0.05))
    parts = [Part("sphere", (r,), (0, 0, r), color=rgba(rgb), material=mat)]
    for q in ((1.0, 0.0, 0.0, 0.0), QY90, QX90):
        parts.append(Part("mesh", (r, r, r), (0, 0, r), q, seam, "matte", mesh="torus:0.03"))
    return parts


def _bowl(rgb, s, mat, rng):
    r = 0.09 * s * rng.uniform(0.9, 1.1)
    return [
        Part("mesh", (r, r, 0.72 * r), (0, 0, 0), color=rgba(rgb), material=mat, mesh="lathe:bowl")
    ]


def _garbage_can(rgb, s, mat, rng):
    r, h = 0.16 * s, 0.44 * s
    if rng.random() < 0.35:  # square open bin
        t = 0.012
        parts = [Part("box", (2 * r, 2 * r, t), (0, 0, t / 2), color=rgba(rgb), material=mat)]
        for ax in (0, 1):
            for sg in (-1, 1):
                size = (t, 2 * r, h) if ax == 0 else (2 * r, t, h)
                pos = (sg * (r - t / 2), 0, h / 2) if ax == 0 else (0, sg * (r - t / 2), h / 2)
                parts.append(Part("box", size, pos, color=rgba(rgb), material=mat))
        return parts
    return [
        Part("mesh", (r, r, h), (0, 0, 0), color=rgba(rgb), material=mat, mesh="lathe:bin"),
        Part(
            "mesh",
            (r * 1.0, r * 1.0, r * 1.0),
            (0, 0, h),
            color=rgba(_DARK),
            material="plastic",
            mesh="torus:0.06",
        ),
        Part(
            "box",
            (0.07 * s, 0.1 * s, 0.02),
            (r + 0.02 * s, 0, 0.012),
            color=rgba(_DARK),
            material="metal",
        ),
    ]


def _house_plant(rgb, s, mat, rng):
    r, h = 0.12 * s, 0.24 * s
    parts = [
        Part("mesh", (r, r, h), (0, 0, 0), color=rgba(rgb), material=mat, mesh="lathe:pot"),
        Part(
            "cylinder", (0.85 * r, 0.012), (0, 0, 0.9 * h + 0.006), color=rgba((0.22, 0.14, 0.08))
        ),
    ]
    kind = rng.choice(["leafy", "bushy", "tree"])
    greens = [(0.12, 0.45, 0.15), (0.2, 0.55, 0.2), (0.1, 0.35, 0.12), (0.3, 0.6, 0.22)]
    g = lambda: rgba(greens[int(rng.integers(len(greens)))])  # noqa: E731
    if kind == "leafy":
        parts.append(
            Part(
                "cylinder",
                (0.012 * s, 0.3 * s),
                (0, 0, h + 0.14 * s),
                color=rgba((0.25, 0.45, 0.15)),
            )
        )
        n = int(rng.integers(8, 12))
        for i in range(n):
            yaw = 2 * math.pi * i / n + rng.uniform(-0.2, 0.2)
            tilt = rng.uniform(0.25, 0.9)
            zc = h + rng.uniform(0.05, 0.3) * s
            ll = rng.uniform(0.13, 0.2) * s
            q = qmul(yaw_quat(yaw), qy(-tilt))
            ctr = (
                math.cos(yaw) * ll * 0.85 * math.cos(tilt),
                math.sin(yaw) * ll * 0.85 * math.cos(tilt),
                zc + 0.5 * ll * math.sin(tilt),
            )
            parts.append(Part("mesh", (ll, 0.045 * s, 0.008 * s), ctr, q, g(), mesh="ellipsoid"))
    elif kind == "bushy":
        for _ in range(int(rng.integers(5, 8))):
            a, rr = rng.uniform(0, 2 * math.pi), rng.uniform(0, 0.1) * s
            rad = rng.uniform(0.1, 0.15) * s
            parts.append(
                Part(
                    "mesh",
                    (rad, rad, rad * 0.9),
                    (rr * math.cos(a), rr * math.sin(a), h + rng.uniform(0.06, 0.25) * s),
                    color=g(),
                    mesh="ellipsoid",
                )
            )
    else:  # small tree
        trunk = rng.uniform(0.45, 0.65) * s
        parts.append(
            Part(
                "cylinder",
                (0.02 * s, trunk),
                (0, 0, 0.9 * h + trunk / 2),
                color=rgba((0.4, 0.28, 0.16)),
                material="wood",
            )
        )
        for _ in range(int(rng.integers(4, 7))):
            a, rr = rng.uniform(0, 2 * math.pi), rng.uniform(0.0, 0.12) * s
            rad = rng.uniform(0.1, 0.16) * s
            parts.append(
                Part(
                    "mesh",
                    (rad, rad, rad),
                    (
                        rr * math.cos(a),
                        rr * math.sin(a),
                        0.9 * h + trunk + rng.uniform(-0.05, 0.12) * s,
                    ),
                    color=g(),
                    mesh="ellipsoid",
                )
            )
    return parts


def _laptop(rgb, s, mat, rng):
    d, w, t = 0.24 * s, 0.34 * s, 0.018 * s
    ln = 0.22 * s
    tilt = -rng.uniform(0.15, 0.35)  # top of the lid leans back (towards -x)
    parts = [
        Part("box", (d, w, t), (0, 0, t / 2), color=rgba(rgb), material=mat),
        Part(
            "box",
            (d * 0.42, w * 0.86, 0.002),
            (-d * 0.12, 0, t + 0.001),
            color=rgba(_DARK),
            material="plastic",
        ),
        Part(
            "box",
            (d * 0.22, w * 0.3, 0.0015),
            (d * 0.3, 0, t + 0.00075),
            color=rgba(tuple(0.85 * c for c in rgb)),
        ),
    ]
    hinge = (-d / 2 + 0.005 * s, 0.0, t)
    lid_c = _add(hinge, _rot_y((0, 0, ln / 2), tilt))
    parts.append(Part("box", (0.008 * s, w, ln), lid_c, qy(tilt), rgba(rgb), mat))
    face_c = _add(lid_c, _rot_y((0.0045 * s, 0, 0.01 * s), tilt))
    parts.append(Part("box", (0.002, w * 0.9, ln * 0.82), face_c, qy(tilt), rgba(_SCREEN), "glass"))
    return parts


def _mug(rgb, s, mat, rng):
    r, h = 0.045 * s, 0.1 * s
    return [
        Part("mesh", (r, r, h), (0, 0, 0), color=rgba(rgb), material=mat, mesh="lathe:mug"),
        Part(
            "mesh",
            (0.03 * s, 0.03 * s, 0.03 * s),
            (0, r + 0.01 * s, h * 0.52),
            QY90,
            rgba(rgb),
            mat,
            mesh="torus:0.22",
        ),
    ]


def _spray_bottle(rgb, s, mat, rng):
    r, h = 0.04 * s, 0.18 * s
    head = (0.95, 0.95, 0.95) if sum(rgb) < 2.4 and rng.random() < 0.6 else (0.1, 0.1, 0.1)
    hw = 0.032 * s
    return [
        Part("mesh", (r, r, h), (0, 0, 0), color=rgba(rgb, 1.0), material=mat, mesh="lathe:bottle"),
        Part(
            "cylinder",
            (0.45 * r, 0.02 * s),
            (0, 0, h + 0.01 * s),
            color=rgba(head),
            material="plastic",
        ),
        Part(
            "box",
            (0.075 * s, hw, 0.04 * s),
            (0.018 * s, 0, h + 0.04 * s),
            color=rgba(head),
            material="plastic",
        ),
        Part(
            "cylinder",
            (0.008 * s, 0.02 * s),
            (0.065 * s, 0, h + 0.045 * s),
            QY90,
            rgba(head),
            "plastic",
        ),
        Part(
            "box",
            (0.012 * s, 0.018 * s, 0.045 * s),
            (0.04 * s, 0, h - 0.005 * s),
            qy(0.35),
            rgba(head),
            "plastic",
        ),
    ]


def _television(rgb, s, mat, rng):
    w = 1.0 * s * rng.uniform(0.92, 1.08)
    h = 0.58 * w
    d = 0.05
    z0 = 0.09 * s + 0.02
    parts = [
        Part("box", (d, w, h), (0, 0, z0 + h / 2), color=rgba(rgb), material=mat),
        Part(
            "box",
            (0.004, w - 0.04, h - 0.04),
            (d / 2 + 0.002, 0, z0 + h / 2),
            color=rgba(_SCREEN),
            material="glass",
        ),
    ]
    if rng.random() < 0.5:  # central foot
        parts.append(
            Part(
                "box",
                (0.04, 0.1, z0 + 0.05),
                (-0.01, 0, (z0 + 0.05) / 2),
                color=rgba(rgb),
                material=mat,
            )
        )
        parts.append(
            Part("box", (0.22, 0.38 * s, 0.015), (0, 0, 0.0075), color=rgba(rgb), material=mat)
        )
    else:  # two feet near the edges
        for sy in (-1, 1):
            parts.append(
                Part(
                    "box",
                    (0.2, 0.05, 0.015),
                    (0, sy * w * 0.38, 0.0075),
                    color=rgba(rgb),
                    material=mat,
                )
            )
            parts.append(
                Part(
                    "box",
                    (0.03, 0.04, z0 + 0.04),
                    (0, sy * w * 0.38, (z0 + 0.04) / 2),
                    color=rgba(rgb),
                    material=mat,
                )
            )
    return parts


def _vase(rgb, s, mat, rng):
    prof = ["vase_amphora", "vase_bulb", "vase_cylinder", "vase_trumpet"][int(rng.integers(4))]
    r = 0.075 * s * rng.uniform(0.85, 1.1)
    h = 0.3 * s * rng.uniform(0.85, 1.1)
    return [Part("mesh", (r, r, h), (0, 0, 0), color=rgba(rgb), material=mat, mesh="lathe:" + prof)]


#: category -> builder ``(rgb, scale, material, rng) -> parts``
BUILDERS = {
    "AlarmClock": _alarm_clock,
    "Apple": _apple,
    "BaseballBat": _baseball_bat,
    "BasketBall": _basketball,
    "Bowl": _bowl,
    "GarbageCan": _garbage_can,
    "HousePlant": _house_plant,
    "Laptop": _laptop,
    "Mug": _mug,
    "SprayBottle": _spray_bottle,
    "Television": _television,
    "Vase": _vase,
}
assert set(BUILDERS) == set(TARGET_CATEGORIES)
