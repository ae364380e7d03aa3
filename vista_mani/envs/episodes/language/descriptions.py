"""Object descriptions for the Pasture-style language task: clauses, text, parser and uniqueness checker.

A description is a set of **clauses** about one object instance, e.g.
``{"category": "Apple", "color": "red", "size": "small", "relations": [["on", "desk"], ["near", "Laptop"]]}``,
rendered to text with one of at least three phrasings per attribute and relation ("the little red apple
sitting on the desk next to the laptop"). The generator (:mod:`vista_mani.envs.episodes.gen.langobjectnav`) only emits a description
after :func:`check_description` has

1. **parsed the text back** into clauses with :func:`parse_description` (a strict parser of this module's
   grammar: anything it cannot account for is an error), checked that they equal the stored clauses, and
2. **evaluated** those clauses against the scene's ground truth (:func:`referents`) and found exactly the
   target instance.

The relations are predicates on the scene geometry, not on how the scene was generated:

* ``on X``: the instance stands on a piece of furniture of type ``X`` (``X = "floor"``: on no support);
* ``near X``: the horizontal gap between the instance's centre and the footprint of some other instance of
  category/type ``X`` is below :data:`NEAR_M`;
* ``in X``: the room containing the instance's centre has type ``X``;
* ``under X``: the instance stands on the floor inside the footprint of a furniture piece of type ``X`` and
  below its lowest covering part;
* ``inside X``: the instance stands on an inner level of a furniture piece of type ``X`` (a support surface
  with something above it, e.g. a lower shelf).

Uncommon objects (:mod:`.uncommon`) are described by their own short noun phrases (with ``{color}``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vista_mani.envs.scenes.spec import (
    FURNITURE_TYPES,
    ROOM_TYPES,
    TARGET_CATEGORIES,
    Instance,
    SceneSpec,
)

NEAR_M = 1.0
"""``near``: the gap from the instance's centre to the landmark's footprint is below this (m)."""

CATEGORY_NOUNS: dict[str, tuple[str, ...]] = {
    "AlarmClock": ("alarm clock", "clock", "bedside clock"),
    "Apple": ("apple",),
    "BaseballBat": ("baseball bat", "bat"),
    "BasketBall": ("basketball", "ball"),
    "Bowl": ("bowl",),
    "GarbageCan": ("garbage can", "trash can", "bin"),
    "HousePlant": ("house plant", "potted plant", "plant"),
    "Laptop": ("laptop", "notebook computer"),
    "Mug": ("mug", "coffee mug"),
    "SprayBottle": ("spray bottle", "sprayer"),
    "Television": ("television", "TV", "TV set"),
    "Vase": ("vase", "flower vase"),
}
FURNITURE_NOUNS: dict[str, tuple[str, ...]] = {
    "table": ("table",),
    "desk": ("desk", "writing desk", "work desk"),
    "sofa": ("sofa", "couch"),
    "bed": ("bed",),
    "shelf": ("shelf", "bookshelf", "shelving unit"),
    "tv_stand": ("TV stand", "television stand", "media console"),
    "counter": ("counter", "kitchen counter", "countertop"),
    "chair": ("chair",),
    "dresser": ("dresser", "chest of drawers"),
}
ROOM_NOUNS: dict[str, tuple[str, ...]] = {
    "living_room": ("living room", "lounge"),
    "kitchen": ("kitchen",),
    "bedroom": ("bedroom",),
    "office": ("office", "study"),
    "bathroom": ("bathroom",),
}
SIZE_WORDS: dict[str, tuple[str, ...]] = {
    "small": ("small", "little", "tiny"),
    "medium": ("medium-sized", "mid-sized", "average-sized"),
    "large": ("large", "big", "oversized"),
}
COLOR_FORMS: tuple[str, ...] = ("{c} {n}", "{c}-coloured {n}", "{n} that is {c}")
"""Three phrasings of a colour: before the noun, as "-coloured", and as a relative clause."""

RELATION_PHRASES: dict[str, tuple[str, ...]] = {
    "on": ("on the {x}", "sitting on the {x}", "resting on top of the {x}"),
    "on_floor": ("on the floor", "sitting on the floor", "down on the floor"),
    "near": ("next to the {x}", "near the {x}", "beside the {x}", "close to the {x}"),
    "in": ("in the {x}", "somewhere in the {x}", "located in the {x}"),
    "under": ("under the {x}", "beneath the {x}", "underneath the {x}", "hidden under the {x}"),
    "inside": ("inside the {x}", "tucked inside the {x}", "on a lower level of the {x}"),
}
RELATIONS: tuple[str, ...] = ("on", "near", "in", "under", "inside")
HIDDEN_RELATIONS: tuple[str, ...] = ("under", "inside")


class DescriptionError(ValueError):
    """A description text does not parse, or does not pick out exactly its target."""


# ----------------------------------------------------------------------------- vocabulary
def _colors() -> tuple[str, ...]:
    from vista_mani.envs.scenes.assets.objects import COLOR_PALETTES
    from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_PALETTES

    names = {c for p in COLOR_PALETTES.values() for c in p} | {
        c for p in UNCOMMON_PALETTES.values() for c in p
    }
    return tuple(sorted(names, key=lambda s: (-len(s), s)))


def _uncommon_templates() -> dict[str, tuple[str, ...]]:
    from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_DESCRIPTIONS

    return UNCOMMON_DESCRIPTIONS


def _landmark_nouns() -> dict[str, str]:
    """Noun -> category or furniture type, for ``near`` (targets, uncommon objects and furniture)."""
    out = {n: c for c, ns in CATEGORY_NOUNS.items() for n in ns}
    out.update({n: f for f, ns in FURNITURE_NOUNS.items() for n in ns})
    out.update({n: c for c, n in uncommon_nouns().items()})
    return out


@lru_cache(maxsize=1)
def uncommon_nouns() -> dict[str, str]:
    """Category -> the plain noun used when an uncommon object is a landmark ("the teapot")."""
    from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_CATEGORIES

    return {c: re.sub(r"(?<!^)(?=[A-Z])", " ", c).lower() for c in UNCOMMON_CATEGORIES}


# ----------------------------------------------------------------------------- rendering
def render(clauses: dict, rng: np.random.Generator) -> str:
    """Text for ``clauses``; the phrasing of every part is drawn from ``rng``."""
    cat = clauses["category"]
    if cat in _uncommon_templates():
        tpls = _uncommon_templates()[cat]
        tpl = tpls[int(rng.integers(len(tpls)))]
        color = clauses.get("color")
        if ("{color}" in tpl) != (color is not None):
            # the template's colour slot and the clause must agree; pick one that does
            ok = [t for t in tpls if ("{color}" in t) == (color is not None)]
            if not ok:
                raise DescriptionError(f"{cat}: no description template fits color={color!r}")
            tpl = ok[int(rng.integers(len(ok)))]
        head = tpl.format(color=color) if color else tpl
    else:
        ns = CATEGORY_NOUNS[cat]
        noun = ns[int(rng.integers(len(ns)))]
        color, size = clauses.get("color"), clauses.get("size")
        if color:
            form = COLOR_FORMS[int(rng.integers(len(COLOR_FORMS)))]
            noun = form.format(c=color, n=noun)
        if size:
            words = SIZE_WORDS[size]
            noun = f"{words[int(rng.integers(len(words)))]} {noun}"
        head = f"the {noun}"
    parts = [head]
    for rel, arg in clauses.get("relations", []):
        if rel == "on" and arg == "floor":
            phrases = RELATION_PHRASES["on_floor"]
            parts.append(phrases[int(rng.integers(len(phrases)))])
            continue
        phrases = RELATION_PHRASES[rel]
        if rel == "in":
            ns = ROOM_NOUNS[arg]
        elif arg in FURNITURE_NOUNS:
            ns = FURNITURE_NOUNS[arg]
        elif arg in CATEGORY_NOUNS:
            ns = CATEGORY_NOUNS[arg]
        else:
            ns = (uncommon_nouns()[arg],)
        phrase = phrases[int(rng.integers(len(phrases)))]
        parts.append(phrase.format(x=ns[int(rng.integers(len(ns)))]))
    return " ".join(parts)


# ----------------------------------------------------------------------------- parsing
def _longest_first(words) -> list[str]:
    return sorted(words, key=lambda w: (-len(w), w))


def _match_prefix(text: str, options) -> str | None:
    for o in _longest_first(options):
        if text == o or text.startswith(o + " "):
            return o
    return None


def _parse_head(text: str) -> tuple[dict, str]:
    """Parse the noun phrase at the start of ``text``; returns (clauses, rest)."""
    colors = _colors()
    # uncommon objects: their own templates, with an optional colour slot
    for cat, tpls in _uncommon_templates().items():
        for tpl in tpls:
            color_group = "(?P<color>" + "|".join(re.escape(c) for c in colors) + ")"
            pat = re.escape(tpl).replace(re.escape("{color}"), color_group)
            m = re.match(pat + r"(?= |$)", text)
            if m:
                color = m.groupdict().get("color")
                return {"category": cat, "color": color, "size": None}, text[m.end() :].strip()
    m = re.match(r"(the|a|an) ", text)
    if not m:
        raise DescriptionError(f"description {text!r}: expected 'the <object>' at the start")
    rest = text[m.end() :]
    size = None
    for sz, words in SIZE_WORDS.items():
        w = _match_prefix(rest, words)
        if w:
            size, rest = sz, rest[len(w) :].strip()
            break
    color = None
    c = _match_prefix(rest, colors)
    if c is None:  # "<c>-coloured"
        for col in colors:
            if rest.startswith(col + "-coloured "):
                c = col + "-coloured"
                break
    if c is not None:
        color = c.removesuffix("-coloured")
        rest = rest[len(c) :].strip()
    nouns = {n: cat for cat, ns in CATEGORY_NOUNS.items() for n in ns}
    n = _match_prefix(rest, nouns)
    if n is None:
        raise DescriptionError(f"description {text!r}: no object noun at {rest!r}")
    cat = nouns[n]
    rest = rest[len(n) :].strip()
    if color is None and rest.startswith("that is "):
        c = _match_prefix(rest[len("that is ") :], colors)
        if c is None:
            raise DescriptionError(f"description {text!r}: 'that is' without a colour")
        color = c
        rest = rest[len("that is ") + len(c) :].strip()
    return {"category": cat, "color": color, "size": size}, rest


def parse_description(text: str) -> dict:
    """Clauses of a description in this module's grammar; raises :class:`DescriptionError` otherwise."""
    clauses, rest = _parse_head(text.strip())
    relations: list[list[str]] = []
    landmarks = _landmark_nouns()
    furniture = {n: f for f, ns in FURNITURE_NOUNS.items() for n in ns}
    rooms = {n: r for r, ns in ROOM_NOUNS.items() for n in ns}
    while rest:
        found = None
        for p in _longest_first(RELATION_PHRASES["on_floor"]):
            if rest == p or rest.startswith(p + " "):
                found = (["on", "floor"], rest[len(p) :].strip())
                break
        if found is None:
            cands = []
            for rel in RELATIONS:
                lex = rooms if rel == "in" else landmarks if rel == "near" else furniture
                for p in RELATION_PHRASES[rel]:
                    pre = p.split("{x}")[0]
                    if rest.startswith(pre):
                        n = _match_prefix(rest[len(pre) :], lex)
                        if n is not None:
                            cands.append((len(pre) + len(n), [rel, lex[n]]))
            if cands:
                length, rel = max(cands, key=lambda c: c[0])
                found = (rel, rest[length:].strip())
        if found is None:
            raise DescriptionError(f"description {text!r}: cannot parse {rest!r}")
        relations.append(found[0])
        rest = found[1]
    clauses["relations"] = relations
    return clauses


# ----------------------------------------------------------------------------- semantics
@dataclass(frozen=True)
class Shape:
    """What the predicates need of one instance: footprint, heights, support surface."""

    inst: Instance
    rect: object  # scene_gen.Rect
    z0: float
    z1: float


_SHAPES_CACHE: dict[int, tuple[SceneSpec, dict[str, Shape]]] = {}


def scene_shapes(scene: SceneSpec) -> dict[str, Shape]:
    """Shapes of a scene's non-structure instances, cached per scene object (scenes are immutable)."""
    hit = _SHAPES_CACHE.get(id(scene))
    if hit is not None and hit[0] is scene:
        return hit[1]
    from vista_mani.envs.scenes.assets.meshes import instance_local_bounds
    from vista_mani.envs.scenes.gen.rects import footprint

    out = {}
    for inst in scene.instances:
        if inst.kind == "structure":
            continue
        lo, hi = instance_local_bounds(inst)
        out[inst.id] = Shape(
            inst, footprint(inst), inst.position[2] + lo[2], inst.position[2] + hi[2]
        )
    if len(_SHAPES_CACHE) > 64:
        _SHAPES_CACHE.clear()
    _SHAPES_CACHE[id(scene)] = (scene, out)
    return out


def rect_gap(rect, x: float, y: float) -> float:
    c, s = math.cos(rect.yaw), math.sin(rect.yaw)
    dx, dy = x - rect.cx, y - rect.cy
    u, v = abs(c * dx + s * dy) - rect.hx, abs(-s * dx + c * dy) - rect.hy
    return math.hypot(max(u, 0.0), max(v, 0.0))


def _covered_height(furn: Instance, x: float, y: float) -> float:
    """Lowest bottom of a furniture part above the floor point (x, y) (inf if none covers it)."""
    from vista_mani.envs.scenes.assets.furniture import part_aabb

    c, s = math.cos(furn.yaw), math.sin(furn.yaw)
    dx, dy = x - furn.position[0], y - furn.position[1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    best = math.inf
    for p in furn.parts:
        lo, hi = part_aabb(p)
        if lo[0] <= u <= hi[0] and lo[1] <= v <= hi[1] and lo[2] > 0.05:
            best = min(best, furn.position[2] + lo[2])
    return best


def holds(rel: str, arg: str, sh: Shape, scene: SceneSpec, shapes: dict[str, Shape]) -> bool:
    """Whether relation ``rel`` with argument ``arg`` is true of the instance ``sh``."""
    inst = sh.inst
    cx, cy = sh.rect.cx, sh.rect.cy
    if rel == "on":
        if arg == "floor":
            return inst.support is None and abs(sh.z0) < 0.02
        return inst.support is not None and scene.instance(inst.support).category == arg
    if rel == "in":
        room = scene.room_of(cx, cy)
        return room is not None and room.type == arg
    if rel == "near":
        return any(
            o.inst.id != inst.id and o.inst.category == arg and rect_gap(o.rect, cx, cy) < NEAR_M
            for o in shapes.values()
        )
    if rel == "under":
        if inst.support is not None or abs(sh.z0) > 0.02:
            return False
        return any(
            o.inst.kind == "furniture"
            and o.inst.category == arg
            and o.rect.contains_points(np.array([cx]), np.array([cy]))[0]
            and _covered_height(o.inst, cx, cy) > sh.z1
            for o in shapes.values()
        )
    if rel == "inside":
        if inst.support is None:
            return False
        from vista_mani.envs.scenes.assets.furniture import support_surfaces

        sup = scene.instance(inst.support)
        if sup.category != arg:
            return False
        return any(
            abs(s.z - inst.position[2]) < 1e-3 and math.isfinite(s.clearance)
            for s in support_surfaces(sup)
        )
    raise DescriptionError(f"unknown relation {rel!r}")


def referents(clauses: dict, scene: SceneSpec, relax_hidden: bool = False) -> list[str]:
    """Ids of the scene's instances of which every clause is true.

    ``relax_hidden`` reads ``under X`` / ``inside X`` as ``near X``: the hidden-control split keeps the
    hidden split's text while its object stands in plain view beside the same furniture.
    """
    shapes = scene_shapes(scene)
    out = []
    for sh in shapes.values():
        inst = sh.inst
        if inst.kind != "target" or inst.category != clauses["category"]:
            continue
        if clauses.get("color") is not None and inst.attributes.get("color") != clauses["color"]:
            continue
        if clauses.get("size") is not None and inst.attributes.get("size") != clauses["size"]:
            continue
        ok = True
        for rel, arg in clauses.get("relations", []):
            if relax_hidden and rel in HIDDEN_RELATIONS:
                rel = "near"
            if not holds(rel, arg, sh, scene, shapes):
                ok = False
                break
        if ok:
            out.append(inst.id)
    return out


def normalize_clauses(clauses: dict) -> dict:
    """Canonical form (all keys present, relations as lists) for comparing clauses."""
    return {
        "category": clauses["category"],
        "color": clauses.get("color"),
        "size": clauses.get("size"),
        "relations": [list(r) for r in clauses.get("relations", [])],
    }


def check_description(
    text: str, clauses: dict, scene: SceneSpec, target_id: str, relax_hidden: bool = False
) -> None:
    """Raise :class:`DescriptionError` unless ``text`` parses to ``clauses`` and picks out only
    ``target_id`` in ``scene``."""
    parsed = normalize_clauses(parse_description(text))
    if parsed != normalize_clauses(clauses):
        raise DescriptionError(f"{scene.scene_id}: {text!r} parses to {parsed}, not {clauses}")
    refs = referents(parsed, scene, relax_hidden)
    if refs != [target_id]:
        raise DescriptionError(
            f"{scene.scene_id}: {text!r} picks out {refs or 'nothing'}, not exactly {target_id!r}"
        )


assert set(FURNITURE_NOUNS) == set(FURNITURE_TYPES)
assert set(ROOM_NOUNS) == set(ROOM_TYPES)
assert set(CATEGORY_NOUNS) == set(TARGET_CATEGORIES)
