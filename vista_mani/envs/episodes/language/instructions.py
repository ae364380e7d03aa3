"""Route instructions (R2R style) generated from a :class:`~vista_mani.envs.episodes.language.routes.Route` and its scene.

An instruction is a sequence of clauses, each true of the route's reference path:

* start: the room the path starts in ("Leave the bedroom"); how to face the first leg (the start yaw
  against the first path direction): "turn around" always when the start faces away, "turn left" /
  "turn right" in some of the instructions;
* turns: heading changes of more than :data:`TURN_THRESHOLD` deg between segments of the simplified path
  (Douglas-Peucker, then segments shorter than :data:`MIN_SEGMENT` m merged); the sign of the z component of
  prev x next says the side (z up: positive = left); above :data:`SHARP_THRESHOLD` deg it is a sharp turn;
* doorways: each door the path crosses, named by the room it leads into;
* landmarks: furniture and large targets visible along the path (the route's landmarks), named with their
  attributes and, when clearly to one side, the side ("walk past the linen sofa on your right");
* goal: the salient landmark nearest the goal (within 1.5 m, seen from the goal): "stop beside the counter".

Each kind of clause has at least three phrasings; the seeded ``rng`` picks phrasings, which landmarks to
mention and how clauses are joined, so the ``k`` instructions of a route differ. Lengths are kept in R2R's
range (:data:`MIN_WORDS` - :data:`MAX_WORDS` words) by dropping or adding optional clauses.

``val_unseen_phrasing`` composes with :data:`HELDOUT_PHRASINGS` instead (:mod:`.heldout_phrasings`:
the same keys, wording no train instruction uses; room, landmark and direction words stay).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from vista_mani.envs.episodes.language.heldout_phrasings import (
    HELDOUT_PHRASINGS as HELDOUT_PHRASINGS,
)
from vista_mani.envs.episodes.schema import R2R_LABEL_KINDS
from vista_mani.envs.scenes.spec import Instance, SceneSpec

TURN_THRESHOLD = 40.0
SHARP_THRESHOLD = 120.0
AROUND_THRESHOLD = 135.0
SIMPLIFY_TOLERANCE = 0.3
MIN_SEGMENT = 1.0
MIN_WORDS = 15
MAX_WORDS = 60
#: mention a passed landmark only when it is at most this far (m) from the path
PASS_DISTANCE = 2.0
LARGE_TARGETS = frozenset({"Television", "HousePlant", "GarbageCan", "BasketBall"})
SMALL_TARGET_DISTANCE = 1.25

ROOM_NAMES = {
    "living_room": "living room",
    "kitchen": "kitchen",
    "bedroom": "bedroom",
    "office": "office",
    "bathroom": "bathroom",
}
CATEGORY_NAMES = {
    "table": "table",
    "desk": "desk",
    "sofa": "sofa",
    "bed": "bed",
    "shelf": "shelf",
    "tv_stand": "TV stand",
    "counter": "counter",
    "chair": "chair",
    "dresser": "dresser",
    "AlarmClock": "alarm clock",
    "Apple": "apple",
    "BaseballBat": "baseball bat",
    "BasketBall": "basketball",
    "Bowl": "bowl",
    "GarbageCan": "garbage can",
    "HousePlant": "house plant",
    "Laptop": "laptop",
    "Mug": "mug",
    "SprayBottle": "spray bottle",
    "Television": "television",
    "Vase": "vase",
}
VARIANT_WORDS = {
    "four_leg": "four-legged",
    "round_leg": "round-legged",
    "side_drawers": "side-drawer",
    "drawers3": "three-drawer",
    "drawer_grid": "many-drawered",
    "metal_frame": "metal-framed",
    "low_back": "low-backed",
    "round_arm": "round-armed",
    "four_poster": "four-poster",
    "open_shelf": "open-shelf",
    "open_base": "open-base",
    "slat_back": "slat-backed",
}

# ----------------------------------------------------------------------------- phrasings
START = (
    "leave the {room}",
    "exit the {room}",
    "walk out of the {room}",
    "head out of the {room}",
)
ORIENT = {
    "left": ("turn left", "turn to your left", "face left"),
    "right": ("turn right", "turn to your right", "face right"),
    "around": ("turn around", "turn all the way around", "face the other way"),
}
TURN = {
    "left": ("turn left", "take a left", "make a left turn", "go left"),
    "right": ("turn right", "take a right", "make a right turn", "go right"),
    "sharp left": ("make a sharp left", "turn hard left", "take a sharp left turn"),
    "sharp right": ("make a sharp right", "turn hard right", "take a sharp right turn"),
}
DOOR = (
    "go through the doorway into the {room}",
    "pass through the door into the {room}",
    "walk through the doorway to the {room}",
    "enter the {room}",
    "continue through the door into the {room}",
)
PASS = (
    "walk past the {lm}",
    "pass the {lm}",
    "continue past the {lm}",
    "go by the {lm}",
)
PASS_SIDE = (
    "walk past the {lm} on your {side}",
    "pass the {lm} on your {side}",
    "keep the {lm} on your {side}",
    "go by the {lm}, which will be on your {side}",
)
GOAL = (
    "stop beside the {lm}",
    "stop next to the {lm}",
    "wait by the {lm}",
    "stop when you reach the {lm}",
    "halt near the {lm}",
)
GOAL_ROOM = (
    "stop beside the {lm} in the {room}",
    "wait next to the {lm} in the {room}",
    "stop by the {lm} in the {room}",
)
JOINERS = (" and ", ", then ", ". ", ", and then ")
PHRASINGS = {
    "start": START,
    "orient": ORIENT,
    "turn": TURN,
    "door": DOOR,
    "pass": PASS,
    "pass_side": PASS_SIDE,
    "goal": GOAL,
    "goal_room": GOAL_ROOM,
    "joiners": JOINERS,
}


# ----------------------------------------------------------------------------- geometry
def turn_angle(prev_dir, next_dir) -> float:
    """Signed heading change in degrees from ``prev_dir`` to ``next_dir`` (z up: positive = left)."""
    a = np.asarray(prev_dir, dtype=float)[:2]
    b = np.asarray(next_dir, dtype=float)[:2]
    cross = a[0] * b[1] - a[1] * b[0]
    dot = a[0] * b[0] + a[1] * b[1]
    return math.degrees(math.atan2(cross, dot))


def describe_turn(prev_dir, next_dir, threshold: float = TURN_THRESHOLD) -> str | None:
    """ "left" / "right" / "sharp left" / "sharp right", or None when the heading changes by <= threshold."""
    ang = turn_angle(prev_dir, next_dir)
    if abs(ang) <= threshold:
        return None
    side = "left" if ang > 0 else "right"
    return f"sharp {side}" if abs(ang) > SHARP_THRESHOLD else side


def describe_orientation(
    yaw_deg: float, first_dir, threshold: float = TURN_THRESHOLD
) -> str | None:
    """How to face the first leg from the start yaw: "left" / "right" / "around", None when ahead."""
    facing = (math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg)))
    ang = turn_angle(facing, first_dir)
    if abs(ang) <= threshold:
        return None
    if abs(ang) > AROUND_THRESHOLD:
        return "around"
    return "left" if ang > 0 else "right"


def simplify(points, tolerance: float = SIMPLIFY_TOLERANCE) -> list[int]:
    """Douglas-Peucker: indices of the points kept (first and last always)."""
    p = np.asarray(points, dtype=float)[:, :2]
    if len(p) <= 2:
        return list(range(len(p)))
    keep = {0, len(p) - 1}
    stack = [(0, len(p) - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = p[i], p[j]
        ab = b - a
        n = np.linalg.norm(ab)
        q = p[i + 1 : j] - a
        if n < 1e-9:
            d = np.linalg.norm(q, axis=1)
        else:
            d = np.abs(ab[0] * q[:, 1] - ab[1] * q[:, 0]) / n
        k = int(np.argmax(d))
        if d[k] > tolerance:
            m = i + 1 + k
            keep.add(m)
            stack += [(i, m), (m, j)]
    return sorted(keep)


@dataclass(frozen=True)
class Turn:
    path_index: int
    angle: float  # signed degrees, positive = left
    word: str  # describe_turn's answer


def path_turns(
    path,
    threshold: float = TURN_THRESHOLD,
    tolerance: float = SIMPLIFY_TOLERANCE,
    min_segment: float = MIN_SEGMENT,
) -> list[Turn]:
    """Turns of a path: corners of its simplified polyline where the heading changes by > threshold."""
    p = np.asarray(path, dtype=float)[:, :2]
    idx = simplify(p, tolerance)

    def seg_len(k: int) -> float:
        return float(np.linalg.norm(p[idx[k + 1]] - p[idx[k]]))

    def corner(k: int) -> float:  # k: interior position in idx
        return turn_angle(p[idx[k]] - p[idx[k - 1]], p[idx[k + 1]] - p[idx[k]])

    # merge short segments: drop the interior corner next to a short segment with the smallest turn
    while len(idx) > 2:
        short = [k for k in range(1, len(idx) - 1) if min(seg_len(k - 1), seg_len(k)) < min_segment]
        if not short:
            break
        k = min(short, key=lambda k: abs(corner(k)))
        idx.pop(k)
    out = []
    for k in range(1, len(idx) - 1):
        a, b = p[idx[k]] - p[idx[k - 1]], p[idx[k + 1]] - p[idx[k]]
        word = describe_turn(a, b, threshold)
        if word is not None:
            out.append(Turn(idx[k], round(turn_angle(a, b), 1), word))
    return out


def first_direction(path, min_distance: float = 1.0) -> np.ndarray:
    """Direction from the start to the first path point at least ``min_distance`` m away."""
    p = np.asarray(path, dtype=float)[:, :2]
    d = np.linalg.norm(p - p[0], axis=1)
    far = np.nonzero(d >= min_distance)[0]
    j = int(far[0]) if len(far) else len(p) - 1
    return p[j] - p[0]


# ----------------------------------------------------------------------------- naming
def room_name(room_type: str) -> str:
    return ROOM_NAMES.get(room_type, room_type.replace("_", " "))


def category_name(category: str) -> str:
    return CATEGORY_NAMES.get(category, category.replace("_", " ").lower())


def variant_word(variant: str) -> str:
    return VARIANT_WORDS.get(variant, variant.replace("_", "-"))


def landmark_phrases(inst: Instance) -> list[str]:
    """Noun phrases for an instance, from its attributes (without the article)."""
    cat = category_name(inst.category)
    a = inst.attributes or {}
    color, material = a.get("color"), a.get("material")
    out = []
    if inst.kind == "target":
        size = a.get("size")
        if color:
            out.append(f"{color} {cat}")
        if size and color:
            out.append(f"{size} {color} {cat}")
        if color and material and material != "matte":
            out.append(f"{color} {material} {cat}")
        if size:
            out.append(f"{size} {cat}")
    else:
        variant = a.get("variant")
        if color:
            out.append(f"{color} {cat}")
        if color and material and material not in color and color not in ("white", "black"):
            out.append(f"{color} {material} {cat}")
        if variant:
            out.append(f"{variant_word(variant)} {cat}")
        if variant and color:
            out.append(f"{color} {variant_word(variant)} {cat}")
    return out or [cat]


def distinctive_phrases(inst: Instance, scene: SceneSpec) -> list[str]:
    """Phrases of ``inst`` that no other instance of its category in the scene shares (all if none)."""
    mine = landmark_phrases(inst)
    others = set()
    for o in scene.instances:
        if o.id != inst.id and o.category == inst.category:
            others.update(landmark_phrases(o))
    unique = [p for p in mine if p not in others]
    return unique or mine


def is_salient(inst: Instance, distance: float) -> bool:
    if inst.kind == "furniture":
        return True
    return inst.kind == "target" and (
        inst.category in LARGE_TARGETS or distance <= SMALL_TARGET_DISTANCE
    )


# ----------------------------------------------------------------------------- composing
@dataclass
class Clause:
    """One clause of an instruction; ``label`` is its sub-instruction (see :func:`sub_instruction`)."""

    kind: str  # start, orient, turn, door, pass, goal
    path_index: int
    text: str
    optional: bool = False
    instance_id: str | None = None
    label: dict | None = None


#: sub-instruction kinds of the gold labels (``sub_instructions`` in the R2R episode files)
SUB_KINDS = R2R_LABEL_KINDS


def sub_instruction(
    kind: str,
    *,
    direction: str | None = None,
    room: str | None = None,
    landmark: str | None = None,
    side: str | None = None,
) -> dict:
    """The gold label of one clause: what a parser must recover from its text.

    ``turn``: ``direction`` (left / right / around / sharp left / sharp right); ``leave`` and
    ``enter``: ``room`` (a doorway clause is an ``enter``); ``pass``: ``landmark`` and ``side``
    (left / right / None); ``stop``: ``landmark`` and ``room`` (None unless said). Unused fields are
    None so that every label has the same five keys."""
    if kind not in SUB_KINDS:
        raise ValueError(f"sub_instruction: kind {kind!r} is not one of {SUB_KINDS}")
    return {"kind": kind, "direction": direction, "room": room, "landmark": landmark, "side": side}


def instruction_rng(route) -> np.random.Generator:
    """The seeded generator :func:`~vista_mani.envs.episodes.language.routes.route_episode` uses for a route."""
    key = f"instr/{route.scene_id}/{route.start}/{route.goal}/{route.start_yaw}"
    return np.random.default_rng(int(hashlib.sha256(key.encode()).hexdigest()[:12], 16))


def _pick(rng: np.random.Generator, options) -> str:
    return options[int(rng.integers(len(options)))]


def _clauses(
    route, scene: SceneSpec, rng: np.random.Generator, phrasings: dict | None = None
) -> list[Clause]:
    ph = PHRASINGS if phrasings is None else phrasings
    types = {r.id: r.type for r in scene.rooms}
    path = np.asarray(route.path, dtype=float)
    last = len(path) - 1
    clauses: list[Clause] = []
    start_room = room_name(types[route.rooms[0]])
    orient = describe_orientation(route.start_yaw, first_direction(path))
    if orient is not None:
        # facing away from the route is always said; a quarter turn may be left to the reader
        clauses.append(
            Clause(
                "orient",
                0,
                _pick(rng, ph["orient"][orient]),
                optional=orient != "around",
                label=sub_instruction("turn", direction=orient),
            )
        )
    # "leave the bedroom" either opens the instruction or comes right before the first doorway
    leave_at = route.doors[0].path_index if route.doors and rng.random() < 0.5 else 0
    clauses.append(
        Clause(
            "start",
            leave_at,
            _pick(rng, ph["start"]).format(room=start_room),
            label=sub_instruction("leave", room=start_room),
        )
    )
    for t in path_turns(path):
        clauses.append(
            Clause(
                "turn",
                t.path_index,
                _pick(rng, ph["turn"][t.word]),
                label=sub_instruction("turn", direction=t.word),
            )
        )
    for d in route.doors:
        to_room = room_name(types[d.to_room])
        clauses.append(
            Clause(
                "door",
                d.path_index,
                _pick(rng, ph["door"]).format(room=to_room),
                label=sub_instruction("enter", room=to_room),
            )
        )
    for lm in route.landmarks:
        inst = scene.instance(lm.instance_id)
        if (
            lm.instance_id == route.goal_landmark
            or lm.path_index in (0, last)
            or lm.distance > PASS_DISTANCE
            or not is_salient(inst, lm.distance)
        ):
            continue
        name = _pick(rng, distinctive_phrases(inst, scene))
        if lm.side is not None and rng.random() < 0.6:
            text = _pick(rng, ph["pass_side"]).format(lm=name, side=lm.side)
            label = sub_instruction("pass", landmark=name, side=lm.side)
        else:
            text = _pick(rng, ph["pass"]).format(lm=name)
            label = sub_instruction("pass", landmark=name)
        clauses.append(
            Clause("pass", lm.path_index, text, optional=True, instance_id=inst.id, label=label)
        )
    goal_inst = scene.instance(route.goal_landmark)
    name = _pick(rng, distinctive_phrases(goal_inst, scene))
    goal_room = room_name(types[route.rooms[-1]])
    if rng.random() < 0.4:
        goal_text = _pick(rng, ph["goal_room"]).format(lm=name, room=goal_room)
        goal_label = sub_instruction("stop", landmark=name, room=goal_room)
    else:
        goal_text = _pick(rng, ph["goal"]).format(lm=name)
        goal_label = sub_instruction("stop", landmark=name)
    clauses.append(Clause("goal", last, goal_text, instance_id=goal_inst.id, label=goal_label))
    order = {"orient": 0, "start": 1, "turn": 2, "door": 3, "pass": 4, "goal": 5}
    clauses.sort(key=lambda c: (c.path_index, order[c.kind]))
    return clauses


def _join(texts: list[str], rng: np.random.Generator, joiners=JOINERS) -> str:
    """Clauses joined into sentences of at most two clauses (R2R's short imperative sentences)."""
    out = ""
    in_sentence = 0
    for i, t in enumerate(texts):
        if i == 0:
            out = t[0].upper() + t[1:]
            in_sentence = 1
            continue
        j = ". " if in_sentence >= 2 else _pick(rng, joiners)
        if j == ". ":
            out += ". " + t[0].upper() + t[1:]
            in_sentence = 1
        else:
            out += j + t
            in_sentence += 1
    return out + "."


def word_count(text: str) -> int:
    return len(text.split())


def compose_labeled(
    route, scene: SceneSpec, rng: np.random.Generator, phrasings: dict | None = None
) -> tuple[str, list[str], list[dict]]:
    """One instruction, the ids of the instances it names and its gold sub-instructions in order.

    Each label is :func:`sub_instruction`'s dict plus ``clause``: the clause's own text as it appears
    in the instruction (lower case where the joiner did not capitalise it), so that a tagger can
    align labels to tokens; the data set files drop ``clause``.
    ``phrasings`` (default :data:`PHRASINGS`) is the table of clause phrasings and joiners; the
    ``val_unseen_phrasing`` split passes a disjoint one. The labels cost no random draws, so the
    texts are those of the generator before labels existed."""
    ph = PHRASINGS if phrasings is None else phrasings
    clauses = _clauses(route, scene, rng, ph)
    optional = [c for c in clauses if c.optional]
    # keep a random subset of the optional clauses (at most 3 landmarks), then fix the length
    n_pass = sum(c.kind == "pass" for c in optional)
    keep_pass = int(rng.integers(1, 4)) if n_pass else 0
    pass_order = [c for c in optional if c.kind == "pass"]
    chosen = set()
    if pass_order:
        for k in rng.permutation(len(pass_order))[:keep_pass]:
            chosen.add(id(pass_order[int(k)]))
    for c in optional:
        if c.kind == "orient" and rng.random() < 0.5:
            chosen.add(id(c))
    used = [c for c in clauses if not c.optional or id(c) in chosen]
    spare = [c for c in optional if id(c) not in chosen]
    rng.shuffle(spare)

    def text_of(cs):
        return _join([c.text for c in cs], rng_join, ph["joiners"])

    seed = int(rng.integers(2**31))
    rng_join = np.random.default_rng(seed)
    text = text_of(used)
    while word_count(text) < MIN_WORDS and spare:
        used.append(spare.pop())
        used.sort(key=lambda c: clauses.index(c))
        rng_join = np.random.default_rng(seed)
        text = text_of(used)
    while word_count(text) > MAX_WORDS:
        drop = [c for c in used if c.optional] or [c for c in used if c.kind == "turn"]
        drop = drop or [c for c in used if c.kind == "door"][1:]
        if not drop:
            break
        used.remove(drop[-1])
        rng_join = np.random.default_rng(seed)
        text = text_of(used)
    return (
        text,
        [c.instance_id for c in used if c.instance_id],
        [dict(c.label, clause=c.text) for c in used],
    )


def make_labeled_instructions(
    route, scene: SceneSpec, rng: np.random.Generator, k: int = 3, phrasings: dict | None = None
) -> list[tuple[str, list[str], list[dict]]]:
    """``k`` different instructions, each with the instance ids it mentions and its gold labels."""
    ph = PHRASINGS if phrasings is None else phrasings
    out: list[tuple[str, list[str], list[dict]]] = []
    seen = set()
    for _ in range(20 * k):
        text, refs, labels = compose_labeled(route, scene, rng, ph)
        if text in seen:
            continue
        seen.add(text)
        out.append((text, refs, labels))
        if len(out) == k:
            break
    # a route with almost nothing to vary: still give k distinct strings (same clauses, same labels)
    waits = ph.get("padding", ("and wait there", "then stop"))
    while len(out) < k:
        text, refs, labels = out[len(out) % len(out)]
        extra = f"{text[:-1]} {waits[0]}."
        if extra not in seen:
            seen.add(extra)
            out.append((extra, refs, labels))
        else:
            out.append((f"{text[:-1]}, {waits[1]}.", refs, labels))
    return out


def make_instructions_with_refs(
    route, scene: SceneSpec, rng: np.random.Generator, k: int = 3
) -> list[tuple[str, list[str]]]:
    """``k`` different instructions, each with the instance ids it mentions."""
    return [(t, r) for t, r, _ in make_labeled_instructions(route, scene, rng, k)]


def make_instructions(route, scene: SceneSpec, rng: np.random.Generator, k: int = 3) -> list[str]:
    """``k`` different instructions for ``route``, each true of its reference path."""
    return [t for t, _ in make_instructions_with_refs(route, scene, rng, k)]
