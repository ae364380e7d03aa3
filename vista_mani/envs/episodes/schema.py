"""What an episode is, task by task: its fields, their validation, the task and split names, and the
constants that define success and scoring.

The env classes, the episode generators and the evaluation's scorers read these names, so a rule such
as R2R's 3.0 m success radius is written once.

Every record has the RoboTHOR fields of :data:`REQUIRED_FIELDS` (positions in the ManiSkill world
frame, z up; ``initial_orientation`` a multiple of 30 deg; ``shortest_path_length`` finite and > 0).
Per task (``task`` field):

* ``objectnav``: those fields only; the target is the instance ``target_instance_id`` of category
  ``object_type``.
* ``langobjectnav``: adds ``lang_split`` (the Pasture split), ``descriptions``
  (:data:`DESCRIPTIONS_PER_EPISODE` texts, each picking out the target alone), ``description`` (the
  first of them) and ``description_clauses`` (the clauses of each text).
* ``r2r``: adds :data:`R2R_FIELDS`: ``goal_position`` [x, y, z], ``reference_path`` (>= 2 [x, y, z]
  points), ``instructions`` (:data:`INSTRUCTIONS_PER_EPISODE` texts) and ``instruction`` (the first);
  also the route's facts ``rooms``, ``room_ids``, ``doors``, ``landmarks``, ``goal_landmark``, and
  ``sub_instructions``: per instruction the list of its gold labels in order, each a dict with the
  keys :data:`R2R_LABEL_KEYS` (``kind`` in :data:`R2R_LABEL_KINDS`, ``stop`` last and only last),
  for scoring instruction parsers; the evaluation never gives them to a policy.
  ``object_type`` is ``"route"``, ``target_instance_id`` empty, ``target_position`` the goal.
"""

from __future__ import annotations

import math

from vista_mani.envs.actions import AgentPose
from vista_mani.envs.scenes.splits import ALL_SPLITS as SCENE_SPLITS
from vista_mani.envs.scenes.splits import LANG_SPLITS

OBJECTNAV = "objectnav"
LANGOBJECTNAV = "langobjectnav"
R2R = "r2r"
TASKS: tuple[str, ...] = (OBJECTNAV, LANGOBJECTNAV, R2R)

OBJECTNAV_SPLITS: tuple[str, ...] = SCENE_SPLITS
"""ObjectNav splits: one per scene split (``mini`` is the first episodes of ``val``)."""
LANGOBJECTNAV_SPLITS: tuple[str, ...] = (
    LANG_SPLITS + tuple(f"train_{s}" for s in LANG_SPLITS) + ("mini",)
)
"""The Pasture splits on val scenes, the same on train scenes (``train_<split>``), and ``mini``."""
R2R_SPLITS: tuple[str, ...] = (
    "train",
    "val_seen",
    "val_unseen",
    "val_unseen_phrasing",
    "test",
    "mini",
)
"""R2R splits; ``val_unseen_phrasing`` is val_unseen's routes with held-out wording, ``mini`` the
first episodes of ``val_unseen``."""

OBJECTNAV_SUCCESS_DISTANCE = 1.0
"""ObjectNav / described objects: horizontal distance (m) from the agent's axis to the target's surface."""

R2R_SUCCESS_DISTANCE = 3.0
"""R2R routes: success = Stop with geodesic distance to the goal < this (m, strict)."""

R2R_NDTW_THRESHOLD = 3.0
"""R2R routes: the distance threshold d_th (m) of nDTW / SDTW."""

R2R_GOAL_RADIUS = 0.15
"""R2R routes: the goal disc (m). Geodesic distances to the goal (``shortest_path_length``, the env's
``distance_to_goal``) are the fast-marching distance to the navigable cells of this disc plus it."""

DESCRIPTIONS_PER_EPISODE = 3
INSTRUCTIONS_PER_EPISODE = 3

REQUIRED_FIELDS: dict[str, type | tuple[type, ...]] = {
    "id": str,
    "scene": str,
    "split": str,
    "task": str,
    "object_type": str,
    "target_instance_id": str,
    "target_position": list,
    "initial_position": dict,
    "initial_orientation": (int, float),
    "initial_horizon": (int, float),
    "shortest_path": list,
    "shortest_path_length": (int, float),
}
"""The fields every task's record has, with their JSON types."""

R2R_FIELDS: tuple[str, ...] = (
    "goal_position",
    "reference_path",
    "instructions",
    "instruction",
    "sub_instructions",
)
R2R_LABEL_KINDS: tuple[str, ...] = ("turn", "leave", "enter", "pass", "stop")
"""Kinds of R2R's gold sub-instruction labels (the instruction generator's ``SUB_KINDS``)."""
R2R_LABEL_KEYS: tuple[str, ...] = ("kind", "direction", "room", "landmark", "side")
#: the field a label of each kind must fill (a non-empty string)
_LABEL_NEEDS = {"turn": "direction", "leave": "room", "enter": "room", "pass": "landmark"}


class EpisodeError(ValueError):
    """A data set file or record is malformed; the message names the file, episode, field and value."""


def parse_lang_split(split: str) -> tuple[str, str]:
    """``"train_hidden" -> ("train", "hidden")``, ``"hidden" -> ("val", "hidden")``: the scene split
    and the Pasture split of a ``langobjectnav`` split name (``ValueError`` for any other name)."""
    scene_split, kind = ("train", split[6:]) if split.startswith("train_") else ("val", split)
    if kind not in LANG_SPLITS:
        raise ValueError(
            f"split {split!r}: not a {LANGOBJECTNAV} split (known: {', '.join(LANGOBJECTNAV_SPLITS)})"
        )
    return scene_split, kind


def start_pose(episode: dict, horizon: float) -> AgentPose:
    """The episode's start on the floor; the horizon is the caller's (the preset's: SPEC §3 presets
    differ in it, the episodes do not)."""
    pos = episode["initial_position"]
    return AgentPose(
        float(pos["x"]),
        float(pos["y"]),
        float(episode["initial_orientation"]) % 360.0,
        horizon,
    )


def validate_episode(ep: dict, where: str = "episode") -> None:
    """Raise :class:`EpisodeError` naming the field when ``ep`` is not a valid episode record."""
    if not isinstance(ep, dict):
        raise EpisodeError(f"{where}: expected a JSON object, got {type(ep).__name__}")
    eid = ep.get("id", "?")
    for name, typ in REQUIRED_FIELDS.items():
        if name not in ep:
            raise EpisodeError(f"{where} {eid}: missing field {name!r}")
        if not isinstance(ep[name], typ) or isinstance(ep[name], bool):
            raise EpisodeError(
                f"{where} {eid}: field {name!r} has type {type(ep[name]).__name__}, value {ep[name]!r}"
            )
    for axis in ("x", "y", "z"):
        value = ep["initial_position"].get(axis)
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise EpisodeError(f"{where} {eid}: field 'initial_position.{axis}' is {value!r}")
    spl = ep["shortest_path_length"]
    if not math.isfinite(spl) or spl <= 0:
        raise EpisodeError(
            f"{where} {eid}: field 'shortest_path_length' is {spl!r}; unreachable (inf) or degenerate (0) "
            "episodes must be rejected when the data set is generated"
        )
    if float(ep["initial_orientation"]) % 30 != 0:
        raise EpisodeError(
            f"{where} {eid}: field 'initial_orientation' {ep['initial_orientation']!r} is not a multiple of 30"
        )


def _is_point(value) -> bool:
    """An [x, y, z] of finite numbers."""
    return (
        isinstance(value, (list, tuple))
        and len(value) == 3
        and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
            for c in value
        )
    )


def validate_r2r_episode(ep: dict, where: str = "episode") -> None:
    """:func:`validate_episode` plus the R2R fields; raises :class:`EpisodeError`."""
    validate_episode(ep, where)
    eid = ep.get("id", "?")
    if ep["task"] != R2R:
        raise EpisodeError(f"{where} {eid}: field 'task' is {ep['task']!r}, expected {R2R!r}")
    for name in R2R_FIELDS:
        if name not in ep:
            raise EpisodeError(f"{where} {eid}: missing field {name!r}")
    if not _is_point(ep["goal_position"]):
        raise EpisodeError(f"{where} {eid}: field 'goal_position' is {ep['goal_position']!r}")
    ref = ep["reference_path"]
    if not isinstance(ref, list) or len(ref) < 2 or not all(_is_point(p) for p in ref):
        raise EpisodeError(
            f"{where} {eid}: field 'reference_path' must be a list of >= 2 [x, y, z] points"
        )
    texts = ep["instructions"]
    if (
        not isinstance(texts, list)
        or len(texts) != INSTRUCTIONS_PER_EPISODE
        or not all(isinstance(s, str) and s.strip() for s in texts)
    ):
        raise EpisodeError(
            f"{where} {eid}: field 'instructions' must be {INSTRUCTIONS_PER_EPISODE} non-empty strings"
        )
    if ep["instruction"] != texts[0]:
        raise EpisodeError(f"{where} {eid}: field 'instruction' is not instructions[0]")
    _validate_sub_instructions(ep["sub_instructions"], f"{where} {eid}")


def _validate_sub_instructions(labels, where: str) -> None:
    """Gold labels: one list per instruction, each label's five keys, a known kind, ``stop`` last."""
    field = "field 'sub_instructions'"
    if not isinstance(labels, list) or len(labels) != INSTRUCTIONS_PER_EPISODE:
        raise EpisodeError(f"{where}: {field} must be {INSTRUCTIONS_PER_EPISODE} lists of labels")
    for i, seq in enumerate(labels):
        if not isinstance(seq, list) or not seq:
            raise EpisodeError(f"{where}: {field}[{i}] must be a non-empty list, got {seq!r}")
        for j, lab in enumerate(seq):
            at = f"{where}: {field}[{i}][{j}]"
            if not isinstance(lab, dict) or set(lab) != set(R2R_LABEL_KEYS):
                raise EpisodeError(f"{at} must be a dict with exactly the keys {R2R_LABEL_KEYS}")
            kind = lab["kind"]
            if kind not in R2R_LABEL_KINDS:
                raise EpisodeError(f"{at}: kind {kind!r} is not one of {R2R_LABEL_KINDS}")
            if (kind == "stop") != (j == len(seq) - 1):
                raise EpisodeError(f"{at}: kind {kind!r}; the last label, and only it, is 'stop'")
            need = _LABEL_NEEDS.get(kind, "landmark")
            if not isinstance(lab[need], str) or not lab[need]:
                raise EpisodeError(f"{at}: a {kind!r} label needs {need!r}, got {lab[need]!r}")
