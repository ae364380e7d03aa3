"""Named interior styles: palettes (floors, walls, wood, fabric, counter tops) and furniture variants.

Generalisation to unseen scenes should also mean unseen *looks*, as in RoboTHOR where val/test apartments are
furnished differently from train. So styles come in three disjoint sets: train styles use the first two
variants of every furniture type and their own colours; val and test styles use held-out variants
(index 2 for val, 3 for test, see :data:`vista_mani.envs.scenes.assets.furniture.VARIANTS`) and palettes whose colours
appear in no train style. Target objects keep the same category palettes everywhere (the categories must
stay recognisable); only their surroundings change.
"""

from __future__ import annotations

from dataclasses import dataclass

from vista_mani.envs.scenes.assets.furniture import VARIANTS

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Style:
    name: str
    split_set: str  # "train", "val" or "test"
    floors: dict[str, tuple[str, RGB]]  # room type -> (texture, colour)
    walls: dict[str, tuple[str, RGB]]  # room type -> (texture, colour)
    woods: tuple[tuple[str, RGB], ...]
    fabrics: tuple[tuple[str, RGB], ...]
    tops: tuple[tuple[str, RGB], ...]  # counter / vanity tops
    metal: RGB
    variants: dict[str, tuple[str, ...]]  # furniture type -> allowed variant names


def _pool(split_set: str) -> dict[str, tuple[str, ...]]:
    if split_set == "train":
        return {t: v[:2] for t, v in VARIANTS.items()}
    idx = {"val": 2, "test": 3}[split_set]
    return {t: (v[idx],) for t, v in VARIANTS.items()}


def _style(
    name,
    split_set,
    *,
    wood_floor,
    tile_floor,
    carpet,
    wall,
    wall2,
    bath,
    woods,
    fabrics,
    tops,
    metal,
):
    floors = {
        "living_room": ("wood", wood_floor),
        "kitchen": ("tiles", tile_floor),
        "bedroom": ("carpet", carpet),
        "office": ("wood", wood_floor),
        "bathroom": ("bath_tiles", tile_floor),
    }
    walls = {
        "living_room": ("plaster", wall),
        "kitchen": ("plaster", wall2),
        "bedroom": ("plaster", wall2),
        "office": ("plaster", wall),
        "bathroom": ("bath_tiles", bath),
    }
    return Style(
        name,
        split_set,
        floors,
        walls,
        tuple(woods),
        tuple(fabrics),
        tuple(tops),
        metal,
        _pool(split_set),
    )


_STYLES = (
    # ------------------------------------------------------------------ train
    _style(
        "nordic",
        "train",
        wood_floor=(0.80, 0.68, 0.52),
        tile_floor=(0.85, 0.85, 0.83),
        carpet=(0.70, 0.70, 0.68),
        wall=(0.93, 0.93, 0.91),
        wall2=(0.82, 0.86, 0.88),
        bath=(0.90, 0.93, 0.95),
        woods=[("birch", (0.86, 0.76, 0.60)), ("white", (0.92, 0.92, 0.90))],
        fabrics=[("grey", (0.55, 0.56, 0.58)), ("light blue", (0.60, 0.70, 0.80))],
        tops=[("white", (0.95, 0.95, 0.95))],
        metal=(0.75, 0.75, 0.76),
    ),
    _style(
        "farmhouse",
        "train",
        wood_floor=(0.58, 0.42, 0.28),
        tile_floor=(0.78, 0.72, 0.62),
        carpet=(0.72, 0.64, 0.52),
        wall=(0.94, 0.91, 0.84),
        wall2=(0.84, 0.88, 0.80),
        bath=(0.86, 0.90, 0.86),
        woods=[("oak", (0.62, 0.45, 0.28)), ("cream", (0.90, 0.86, 0.76))],
        fabrics=[("beige", (0.80, 0.73, 0.60)), ("sage", (0.56, 0.64, 0.50))],
        tops=[("butcher block", (0.70, 0.52, 0.32))],
        metal=(0.30, 0.30, 0.30),
    ),
    _style(
        "industrial",
        "train",
        wood_floor=(0.40, 0.32, 0.26),
        tile_floor=(0.52, 0.52, 0.52),
        carpet=(0.36, 0.36, 0.38),
        wall=(0.72, 0.70, 0.68),
        wall2=(0.62, 0.40, 0.33),
        bath=(0.60, 0.62, 0.64),
        woods=[("walnut", (0.38, 0.26, 0.18)), ("black", (0.15, 0.15, 0.16))],
        fabrics=[("brown leather", (0.42, 0.26, 0.16)), ("charcoal", (0.25, 0.25, 0.27))],
        tops=[("concrete", (0.60, 0.60, 0.58))],
        metal=(0.20, 0.20, 0.22),
    ),
    _style(
        "coastal",
        "train",
        wood_floor=(0.76, 0.70, 0.60),
        tile_floor=(0.88, 0.88, 0.86),
        carpet=(0.78, 0.80, 0.82),
        wall=(0.90, 0.95, 0.96),
        wall2=(0.76, 0.86, 0.90),
        bath=(0.70, 0.85, 0.90),
        woods=[("driftwood", (0.72, 0.66, 0.58)), ("white", (0.95, 0.95, 0.94))],
        fabrics=[("navy", (0.18, 0.24, 0.42)), ("sand", (0.86, 0.80, 0.66))],
        tops=[("white marble", (0.92, 0.92, 0.90))],
        metal=(0.80, 0.80, 0.80),
    ),
    _style(
        "mid_century",
        "train",
        wood_floor=(0.62, 0.40, 0.22),
        tile_floor=(0.90, 0.84, 0.70),
        carpet=(0.60, 0.50, 0.34),
        wall=(0.95, 0.92, 0.86),
        wall2=(0.42, 0.56, 0.52),
        bath=(0.95, 0.86, 0.70),
        woods=[("teak", (0.60, 0.38, 0.20)), ("mustard", (0.80, 0.62, 0.20))],
        fabrics=[("orange", (0.82, 0.46, 0.18)), ("teal", (0.16, 0.46, 0.48))],
        tops=[("white", (0.93, 0.93, 0.92))],
        metal=(0.72, 0.60, 0.36),
    ),
    _style(
        "bohemian",
        "train",
        wood_floor=(0.50, 0.34, 0.22),
        tile_floor=(0.76, 0.56, 0.42),
        carpet=(0.62, 0.30, 0.26),
        wall=(0.92, 0.84, 0.72),
        wall2=(0.86, 0.70, 0.55),
        bath=(0.40, 0.60, 0.62),
        woods=[("rattan", (0.72, 0.56, 0.36)), ("dark wood", (0.30, 0.20, 0.14))],
        fabrics=[("terracotta", (0.70, 0.36, 0.24)), ("mustard", (0.78, 0.60, 0.22))],
        tops=[("green tile", (0.30, 0.52, 0.42))],
        metal=(0.68, 0.52, 0.30),
    ),
    _style(
        "minimal",
        "train",
        wood_floor=(0.86, 0.84, 0.80),
        tile_floor=(0.70, 0.70, 0.70),
        carpet=(0.86, 0.86, 0.86),
        wall=(0.97, 0.97, 0.97),
        wall2=(0.90, 0.90, 0.90),
        bath=(0.96, 0.96, 0.96),
        woods=[("white", (0.96, 0.96, 0.96)), ("light grey", (0.78, 0.78, 0.78))],
        fabrics=[("black", (0.12, 0.12, 0.12)), ("off-white", (0.90, 0.88, 0.84))],
        tops=[("black", (0.10, 0.10, 0.11))],
        metal=(0.55, 0.55, 0.56),
    ),
    _style(
        "rustic",
        "train",
        wood_floor=(0.46, 0.30, 0.18),
        tile_floor=(0.66, 0.50, 0.36),
        carpet=(0.55, 0.44, 0.36),
        wall=(0.88, 0.82, 0.72),
        wall2=(0.80, 0.74, 0.62),
        bath=(0.80, 0.76, 0.66),
        woods=[("pine", (0.74, 0.56, 0.34)), ("chestnut", (0.46, 0.28, 0.16))],
        fabrics=[("red plaid", (0.62, 0.18, 0.16)), ("olive", (0.44, 0.44, 0.24))],
        tops=[("granite", (0.36, 0.34, 0.32))],
        metal=(0.25, 0.24, 0.22),
    ),
    # ------------------------------------------------------------------ val (held out)
    _style(
        "art_deco",
        "val",
        wood_floor=(0.30, 0.18, 0.12),
        tile_floor=(0.14, 0.14, 0.16),
        carpet=(0.20, 0.30, 0.34),
        wall=(0.88, 0.80, 0.62),
        wall2=(0.16, 0.30, 0.28),
        bath=(0.12, 0.12, 0.14),
        woods=[("ebony", (0.18, 0.12, 0.10)), ("gold lacquer", (0.78, 0.62, 0.28))],
        fabrics=[("emerald velvet", (0.06, 0.40, 0.30)), ("burgundy", (0.46, 0.08, 0.16))],
        tops=[("black marble", (0.16, 0.16, 0.17))],
        metal=(0.83, 0.69, 0.22),
    ),
    _style(
        "japandi",
        "val",
        wood_floor=(0.70, 0.58, 0.44),
        tile_floor=(0.60, 0.58, 0.54),
        carpet=(0.66, 0.62, 0.56),
        wall=(0.90, 0.87, 0.80),
        wall2=(0.74, 0.72, 0.66),
        bath=(0.66, 0.66, 0.62),
        woods=[("ash", (0.78, 0.68, 0.54)), ("charred", (0.22, 0.20, 0.18))],
        fabrics=[("linen", (0.84, 0.80, 0.70)), ("moss", (0.40, 0.46, 0.34))],
        tops=[("stone", (0.52, 0.50, 0.46))],
        metal=(0.16, 0.16, 0.15),
    ),
    _style(
        "mediterranean",
        "val",
        wood_floor=(0.66, 0.44, 0.30),
        tile_floor=(0.80, 0.48, 0.32),
        carpet=(0.76, 0.70, 0.56),
        wall=(0.98, 0.95, 0.88),
        wall2=(0.94, 0.84, 0.62),
        bath=(0.16, 0.36, 0.66),
        woods=[("olive wood", (0.62, 0.50, 0.30)), ("blue paint", (0.22, 0.40, 0.66))],
        fabrics=[("cobalt", (0.12, 0.26, 0.62)), ("ochre", (0.80, 0.56, 0.22))],
        tops=[("travertine", (0.86, 0.80, 0.68))],
        metal=(0.40, 0.30, 0.20),
    ),
    # ------------------------------------------------------------------ test (held out)
    _style(
        "victorian",
        "test",
        wood_floor=(0.36, 0.20, 0.12),
        tile_floor=(0.74, 0.70, 0.66),
        carpet=(0.44, 0.12, 0.14),
        wall=(0.54, 0.16, 0.20),
        wall2=(0.30, 0.36, 0.26),
        bath=(0.84, 0.82, 0.76),
        woods=[("mahogany", (0.40, 0.16, 0.10)), ("rosewood", (0.34, 0.18, 0.14))],
        fabrics=[("plum", (0.40, 0.18, 0.36)), ("gold damask", (0.72, 0.58, 0.30))],
        tops=[("veined marble", (0.87, 0.85, 0.81))],
        metal=(0.62, 0.48, 0.24),
    ),
    _style(
        "tropical",
        "test",
        wood_floor=(0.68, 0.52, 0.34),
        tile_floor=(0.92, 0.90, 0.80),
        carpet=(0.56, 0.70, 0.52),
        wall=(0.96, 0.94, 0.80),
        wall2=(0.62, 0.82, 0.72),
        bath=(0.40, 0.74, 0.70),
        woods=[("bamboo", (0.82, 0.70, 0.42)), ("coral paint", (0.92, 0.50, 0.42))],
        fabrics=[("palm green", (0.20, 0.52, 0.32)), ("flamingo", (0.92, 0.56, 0.60))],
        tops=[("terrazzo", (0.88, 0.84, 0.78))],
        metal=(0.86, 0.84, 0.78),
    ),
    _style(
        "brutalist",
        "test",
        wood_floor=(0.48, 0.47, 0.45),
        tile_floor=(0.40, 0.40, 0.39),
        carpet=(0.30, 0.31, 0.33),
        wall=(0.66, 0.65, 0.62),
        wall2=(0.58, 0.57, 0.55),
        bath=(0.50, 0.50, 0.49),
        woods=[("smoked oak", (0.32, 0.27, 0.22)), ("raw steel", (0.46, 0.47, 0.48))],
        fabrics=[("rust", (0.56, 0.26, 0.14)), ("slate", (0.30, 0.34, 0.40))],
        tops=[("poured concrete", (0.54, 0.53, 0.50))],
        metal=(0.36, 0.37, 0.38),
    ),
)

STYLES: dict[str, Style] = {s.name: s for s in _STYLES}
STYLE_SETS: dict[str, tuple[str, ...]] = {
    k: tuple(s.name for s in _STYLES if s.split_set == k) for k in ("train", "val", "test")
}


def get_style(name: str) -> Style:
    try:
        return STYLES[name]
    except KeyError:
        raise KeyError(f"unknown style {name!r} (known: {sorted(STYLES)})") from None


def style_colors(style: Style) -> set[RGB]:
    """Every palette colour of a style (for the disjointness test)."""
    cols = {c for _, c in style.floors.values()} | {c for _, c in style.walls.values()}
    cols |= {c for _, c in style.woods} | {c for _, c in style.fabrics} | {c for _, c in style.tops}
    return cols | {style.metal}
