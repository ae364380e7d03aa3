"""Colour words judged against rendered colour, per object category.

Why per category: a colour word names a *part* of some objects ("a white plant" is its pot, "a silver
TV" its frame), so the pixels the segmenter marks (leaves, screen) are far from that colour's mean
over all objects. A plant called white is still told from a plant called terracotta by what its
pixels look like, so each category's palette gets its own prototypes: the median of the rendered
median colours of its instances on TRAIN frames (:mod:`vista_mani.offline.color_calibration`).

:class:`ColorCalibration` is the shipped table (``data/models/localizer_colors.json``);
:func:`judge_color` is the rule :mod:`.describe` applies to each component: the named colour holds
when its prototype is within ``margin`` CIE76 dE of the nearest prototype of the same table. The
table is the category's palette when it has the named colour, else the pooled colour prototypes of
the segmenter's vocabulary.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

SCHEMA_VERSION = 1
COLORS_FILE = "localizer_colors.json"


def srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) sRGB 0-255 -> CIELAB (D65)."""
    c = np.asarray(rgb, np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = lin @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack(
        [116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])],
        axis=-1,
    )


@dataclass(frozen=True)
class ColorTable:
    """Named colour prototypes in CIELAB, in name order."""

    names: tuple[str, ...]
    lab: np.ndarray  # (C, 3)

    @classmethod
    def from_rgb(cls, colors: Mapping[str, Sequence[float]]) -> ColorTable:
        names = tuple(sorted(colors))
        rgb = np.array([colors[n] for n in names], np.float64).reshape(-1, 3)
        return cls(names, srgb_to_lab(rgb))


def check_rgb_table(colors: Mapping, where: str) -> dict[str, tuple[float, float, float]]:
    """``{word: (r, g, b)}`` with every value in 0-255, or ValueError naming ``where`` and the word."""
    out = {}
    for w, v in colors.items():
        t = tuple(float(x) for x in v) if isinstance(v, list | tuple) else ()
        if len(t) != 3 or not all(0.0 <= x <= 255.0 for x in t):
            raise ValueError(f"{where}[{w!r}]: {v!r} is not an RGB triple in 0-255")
        out[str(w)] = t
    return out


def judge_color(
    color: str, med_rgb: np.ndarray, pooled: ColorTable, palette: ColorTable | None, margin: float
) -> tuple[str, str]:
    """("holds" | "contradicted" | "unknown", detail) of ``color`` for a component of median RGB
    ``med_rgb``; ``palette`` is its category's table (used when it names ``color``)."""
    table = palette if palette is not None and color in palette.names else pooled
    if color not in table.names:
        return "unknown", "no prototype for this colour"
    d = np.linalg.norm(table.lab - srgb_to_lab(np.asarray(med_rgb, np.float64)), axis=1)
    dq = float(d[table.names.index(color)])
    which = "category palette" if table is palette else "pooled"
    detail = (
        f"{which}: nearest {table.names[int(np.argmin(d))]} dE {d.min():.1f}; {color} dE {dq:.1f}"
    )
    return ("holds" if dq - float(d.min()) <= margin else "contradicted"), detail


@dataclass(frozen=True)
class ColorCalibration:
    """Per-category colour prototypes and the margin chosen on held-out TRAIN apartments."""

    palettes: Mapping[str, Mapping[str, tuple[float, float, float]]]
    margin: float
    meta: Mapping = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "colour calibration") -> ColorCalibration:
        if d.get("schema_version") != SCHEMA_VERSION:
            raise ValueError(
                f"{where}: schema_version {d.get('schema_version')!r}, expected {SCHEMA_VERSION}"
            )
        for key in ("palettes", "margin"):
            if key not in d:
                raise ValueError(f"{where}: missing field {key!r}")
        margin = d["margin"]
        if not isinstance(margin, int | float) or not 0.0 <= float(margin) < 100.0:
            raise ValueError(f"{where}: margin {margin!r} is not a dE in [0, 100)")
        if not isinstance(d["palettes"], Mapping):
            raise ValueError(f"{where}: palettes is {type(d['palettes']).__name__}, not an object")
        pal = {
            str(c): check_rgb_table(t, f"{where}: palettes[{c!r}]")
            for c, t in d["palettes"].items()
        }
        meta = {k: v for k, v in d.items() if k not in ("palettes", "margin")}
        return cls(pal, float(margin), meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ColorCalibration:
        """Read and check ``path``; every error names the file and the field."""
        try:
            d = json.loads(open(path, encoding="utf-8").read())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"colour calibration {path}: {e}") from e
        if not isinstance(d, dict):
            raise ValueError(f"colour calibration {path}: top level is not an object")
        return cls.from_dict(d, where=f"colour calibration {path}")
