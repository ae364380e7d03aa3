"""A user's own episodes (``vista-mani eval --episodes-file PATH``): a ``.jsonl`` or ``.jsonl.gz``
file of records in the packaged data sets' format (docs/episode_format.md), checked whole before
anything runs or is written.

Why so many checks: an episode the env cannot play as meant is scored silently wrong. An unknown
category was scored as a success, a start inside a wall ran the whole budget and counted as the
agent's exploration failure, and a 1e-9 m shortest path makes SPL meaningless. So every record gets
the checks of the packaged splits (:mod:`vista_mani.envs.episodes.schema`, which the env applies
again at reset) and the facts that the data set generator guarantees by construction, measured on
the scene the env builds: the scene and target instance exist and agree with the category, the
start lies on the navigable area and reaches the goal, and ``shortest_path_length`` is that
geodesic distance.

Every problem is one line, ``<file>:<line>: field 'x': <problem> (value ...)``. The first one (by
line) becomes the :class:`EpisodeFileError` message; ``.problems`` holds up to :data:`MAX_PROBLEMS`.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import os
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vista_mani.envs.episodes.language.descriptions import DescriptionError, check_description
from vista_mani.envs.episodes.schema import (
    INSTRUCTIONS_PER_EPISODE,
    LANGOBJECTNAV,
    OBJECTNAV,
    OBJECTNAV_SUCCESS_DISTANCE,
    R2R,
    R2R_GOAL_RADIUS,
    REQUIRED_FIELDS,
    TASKS,
    EpisodeError,
    validate_episode,
    validate_r2r_episode,
)
from vista_mani.envs.geometry import goal_field, scene_geometry
from vista_mani.envs.presets import AGENT_RADIUS
from vista_mani.envs.r2r_goal import goal_geometry
from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_CATEGORIES
from vista_mani.envs.scenes.catalog import get_scene
from vista_mani.envs.scenes.spec import TARGET_CATEGORIES, SceneSpec
from vista_mani.envs.scenes.splits import LANG_SPLITS

MIN_SHORTEST_PATH = 0.01
"""``shortest_path_length`` below this (m) is refused: a start (almost) inside the goal region."""
PATH_TOLERANCE_M = 0.1
PATH_TOLERANCE_REL = 0.05
"""``shortest_path_length`` may differ from the geodesic distance the env measures by at most
max(PATH_TOLERANCE_M, PATH_TOLERANCE_REL x distance); the packaged splits agree to 1e-4."""
TARGET_POSITION_TOLERANCE = 0.05
"""``target_position`` within this (m) of the target instance's position (R2R: of the goal)."""
ROUTE_END_TOLERANCE = 0.5
"""An R2R ``reference_path`` starts within this (m, on the floor) of the start and ends as near
the goal."""
MAX_PROBLEMS = 20
GZIP_MAGIC = b"\x1f\x8b"
LANG_CATEGORIES: tuple[str, ...] = TARGET_CATEGORIES + UNCOMMON_CATEGORIES
_NO_VALUE = object()


class EpisodeFileError(ValueError):
    """An episode file is unreadable or holds a bad record. The message is one line naming the file,
    line and field (the first problem); ``problems`` lists up to :data:`MAX_PROBLEMS`, ``total``
    counts all."""

    def __init__(self, problems: list[str], total: int | None = None):
        self.problems = list(problems)
        self.total = len(problems) if total is None else int(total)
        more = self.total - 1
        super().__init__(
            problems[0] + (f" [and {more} more problem(s) in the file]" if more else "")
        )


@dataclass
class EpisodeFile:
    """A checked episode file: its records in file order (evaluation order), the sha256 of the
    file's bytes (provenance), its path and task. Usable wherever a loaded split (``EpisodeSet``)
    is."""

    path: str
    task: str
    episodes: list[dict]
    sha256: str

    def __len__(self) -> int:
        return len(self.episodes)

    def by_id(self) -> dict[str, dict]:
        return {e["id"]: e for e in self.episodes}


class _Bad(Exception):
    """One record's first problem: the field, what is wrong, and the offending value."""

    def __init__(self, field: str, problem: str, value: Any = _NO_VALUE):
        super().__init__(field)
        self.field, self.problem, self.value = field, problem, value

    def line(self, where: str) -> str:
        text = f"{where}: field '{self.field}': {self.problem}"
        return text if self.value is _NO_VALUE else f"{text} (value {_short(self.value)})"


def _short(value: Any, limit: int = 80) -> str:
    try:
        text = json.dumps(value, sort_keys=True)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ------------------------------------------------------------------------------------ reading


def _read_text_lines(path: Path) -> tuple[list[tuple[int, str]], bytes]:
    """The file's non-blank lines as (line number, text) and its raw bytes; gzip is detected by its
    magic bytes, whatever the name."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise EpisodeFileError([f"{path}: no such episode file"]) from None
    except IsADirectoryError:
        raise EpisodeFileError([f"{path}: is a directory, not an episode file"]) from None
    except OSError as e:
        raise EpisodeFileError([f"{path}: cannot read ({e.strerror or e})"]) from None
    raw = data
    if data[:2] == GZIP_MAGIC:
        try:
            raw = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as e:
            raise EpisodeFileError([f"{path}: corrupt gzip file ({e})"]) from None
    elif path.name.endswith(".gz"):
        raise EpisodeFileError(
            [
                f"{path}: not a gzip file (the name ends in .gz but the file does not start "
                "with the gzip magic bytes 1f 8b); name it .jsonl or compress it with gzip"
            ]
        )
    lines: list[tuple[int, str]] = []
    for lineno, chunk in enumerate(raw.split(b"\n"), 1):
        if not chunk.strip():
            continue
        try:
            text = chunk.decode("utf-8-sig" if lineno == 1 else "utf-8")
        except UnicodeDecodeError as e:
            raise EpisodeFileError(
                [
                    f"{path}:{lineno}: not UTF-8 text (byte 0x{chunk[e.start]:02x} at column "
                    f"{e.start + 1})"
                ]
            ) from None
        lines.append((lineno, text))
    if not lines:
        raise EpisodeFileError([f"{path}: holds no episodes (empty file)"])
    return lines, data


def _parse(line: str) -> Any:
    """The line's JSON value; ``ValueError`` saying why for text that is not JSON."""
    try:
        return json.loads(line)
    except json.JSONDecodeError as e:
        raise ValueError(f"not valid JSON ({e.msg} at column {e.colno})") from None
    except RecursionError:
        raise ValueError("not valid JSON (nested too deeply)") from None


# ------------------------------------------------------------------------------- field checks


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _nonfinite(value: Any, at: str) -> tuple[str, float] | None:
    """The first (path, value) of a NaN / inf number inside ``value``, else None."""
    if isinstance(value, float) and not math.isfinite(value):
        return at, value
    if isinstance(value, dict):
        items = ((f"{at}.{k}" if at else str(k), v) for k, v in value.items())
    elif isinstance(value, list):
        items = ((f"{at}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for sub, v in items:
        hit = _nonfinite(v, sub)
        if hit is not None:
            return hit
    return None


def _type_name(typ: type | tuple[type, ...]) -> str:
    names = {str: "a string", list: "a list", dict: "an object", int: "a number", float: "a number"}
    types = typ if isinstance(typ, tuple) else (typ,)
    return " or ".join(dict.fromkeys(names[t] for t in types))


def _json_type(v: Any) -> str:
    return {bool: "boolean", str: "string", list: "list", dict: "object", type(None): "null"}.get(
        type(v), "number"
    )


def _point3(value: Any) -> bool:
    return isinstance(value, list) and len(value) == 3 and all(_is_num(c) for c in value)


def _nonempty_str(value: Any) -> bool:
    return isinstance(value, str) and bool(value.strip())


def _check_common(ep: dict, task: str, env_id: str) -> None:
    """The fields every task's record has (schema.REQUIRED_FIELDS), with what each must hold."""
    for name, typ in REQUIRED_FIELDS.items():
        if name not in ep:
            raise _Bad(name, "missing")
        v = ep[name]
        if not isinstance(v, typ) or isinstance(v, bool):
            raise _Bad(name, f"must be {_type_name(typ)}, not a {_json_type(v)}", v)
    hit = _nonfinite(ep, "")
    if hit is not None:
        raise _Bad(hit[0], "not a finite number", hit[1])
    for name in ("id", "scene"):
        if not ep[name].strip():
            raise _Bad(name, "must not be empty", ep[name])
    if ep["task"] != task:
        raise _Bad("task", f"--env {env_id} plays {task!r} episodes", ep["task"])
    pos = ep["initial_position"]
    for axis in ("x", "y", "z"):
        if axis not in pos:
            raise _Bad(f"initial_position.{axis}", "missing")
        if not _is_num(pos[axis]):
            raise _Bad(f"initial_position.{axis}", "must be a number (m)", pos[axis])
    if float(ep["initial_orientation"]) % 30 != 0:
        raise _Bad(
            "initial_orientation", "must be a multiple of 30 (degrees)", ep["initial_orientation"]
        )
    if not _point3(ep["target_position"]):
        raise _Bad("target_position", "must be [x, y, z] (m)", ep["target_position"])
    for i, p in enumerate(ep["shortest_path"]):
        if not isinstance(p, dict) or not all(_is_num(p.get(k)) for k in ("x", "y", "z")):
            raise _Bad(f"shortest_path[{i}]", "must be an {x, y, z} point (m)", p)
    spl = ep["shortest_path_length"]
    if spl <= 0:
        raise _Bad("shortest_path_length", "must be > 0 (m)", spl)
    if spl < MIN_SHORTEST_PATH:
        raise _Bad(
            "shortest_path_length",
            f"must be >= {MIN_SHORTEST_PATH} m (a start inside the goal region makes SPL "
            "meaningless)",
            spl,
        )


def _check_object_goal(ep: dict, categories: tuple[str, ...], kind: str) -> None:
    if ep["object_type"] not in categories:
        raise _Bad(
            "object_type",
            f"unknown category; {kind} categories: {', '.join(categories)}",
            ep["object_type"],
        )
    if not ep["target_instance_id"].strip():
        raise _Bad("target_instance_id", "must name the target instance, e.g. 'Mug_00'", "")


def _check_lang(ep: dict) -> None:
    _check_object_goal(ep, LANG_CATEGORIES, "described-object")
    if "description" not in ep:
        raise _Bad("description", "missing (the text the policy is given)")
    if not _nonempty_str(ep["description"]):
        raise _Bad("description", "must be a non-empty string", ep["description"])
    texts = ep.get("descriptions")
    if texts is not None:
        if not isinstance(texts, list) or not texts or not all(_nonempty_str(t) for t in texts):
            raise _Bad("descriptions", "must be a list of non-empty strings", texts)
        if texts[0] != ep["description"]:
            raise _Bad("description", "must equal descriptions[0]", ep["description"])
    clauses = ep.get("description_clauses")
    if clauses is not None:
        if texts is None:
            raise _Bad(
                "descriptions", "missing (description_clauses has one entry per description)"
            )
        if not isinstance(clauses, list) or len(clauses) != len(texts):
            raise _Bad(
                "description_clauses", f"must be a list of {len(texts)} clause objects", clauses
            )
        for i, c in enumerate(clauses):
            if not isinstance(c, dict) or not isinstance(c.get("category"), str):
                raise _Bad(f"description_clauses[{i}]", "must be an object with a 'category'", c)
    lang_split = ep.get("lang_split")
    if lang_split is not None and lang_split not in LANG_SPLITS:
        raise _Bad("lang_split", f"must be one of {', '.join(LANG_SPLITS)}", lang_split)


def _check_r2r(ep: dict) -> None:
    if ep["object_type"] != "route":
        raise _Bad("object_type", "must be 'route' for an R2R episode", ep["object_type"])
    if ep["target_instance_id"] != "":
        raise _Bad("target_instance_id", "must be '' for an R2R episode", ep["target_instance_id"])
    for name in (
        "goal_position",
        "reference_path",
        "instructions",
        "instruction",
        "sub_instructions",
    ):
        if name not in ep:
            raise _Bad(name, "missing")
    if not _point3(ep["goal_position"]):
        raise _Bad("goal_position", "must be [x, y, z] (m)", ep["goal_position"])
    ref = ep["reference_path"]
    if not isinstance(ref, list) or len(ref) < 2 or not all(_point3(p) for p in ref):
        raise _Bad("reference_path", "must be a list of >= 2 [x, y, z] points (m)", ref)
    texts = ep["instructions"]
    if (
        not isinstance(texts, list)
        or len(texts) != INSTRUCTIONS_PER_EPISODE
        or not all(_nonempty_str(t) for t in texts)
    ):
        raise _Bad("instructions", f"must be {INSTRUCTIONS_PER_EPISODE} non-empty strings", texts)
    if ep["instruction"] != texts[0]:
        raise _Bad("instruction", "must equal instructions[0]", ep["instruction"])
    if math.dist(ep["target_position"], ep["goal_position"]) > TARGET_POSITION_TOLERANCE:
        raise _Bad(
            "target_position", "must equal goal_position for an R2R episode", ep["target_position"]
        )


_TASK_CHECKS = {
    OBJECTNAV: lambda ep: _check_object_goal(ep, TARGET_CATEGORIES, "ObjectNav"),
    LANGOBJECTNAV: _check_lang,
    R2R: _check_r2r,
}
_SCHEMA = {OBJECTNAV: validate_episode, LANGOBJECTNAV: validate_episode, R2R: validate_r2r_episode}


def check_record(ep: Any, task: str, env_id: str, where: str) -> str | None:
    """The first problem of one parsed record as a one-line message, or None when it is well formed
    (the scene is not looked at: :func:`load_episodes_file` does that for whole scenes at once)."""
    if not isinstance(ep, dict):
        return f"{where}: expected a JSON object (one episode per line), got a {_json_type(ep)}"
    try:
        _check_common(ep, task, env_id)
        _TASK_CHECKS[task](ep)
    except _Bad as bad:
        return bad.line(where)
    try:  # the packaged splits' own validation, which the env repeats at reset
        _SCHEMA[task](ep, where=where)
    except EpisodeError as e:
        return str(e)
    return None


# ------------------------------------------------------------------------------- scene checks


def _tolerance(distance: float) -> float:
    return max(PATH_TOLERANCE_M, PATH_TOLERANCE_REL * distance)


def _check_length(ep: dict, distance: float, goal: str) -> None:
    spl = float(ep["shortest_path_length"])
    if abs(spl - distance) > _tolerance(distance):
        raise _Bad(
            "shortest_path_length",
            f"is not the geodesic distance from the start to {goal}, {distance:.4f} m "
            f"(allowed difference {_tolerance(distance):.2f} m)",
            spl,
        )


def _check_start(ep: dict, scene: SceneSpec, geom) -> tuple[float, float]:
    pos = ep["initial_position"]
    x, y = float(pos["x"]), float(pos["y"])
    if not geom.is_navigable(x, y):
        why = (
            "outside every room"
            if scene.room_of(x, y) is None
            else f"inside an obstacle or within the agent radius ({AGENT_RADIUS} m) of one"
        )
        raise _Bad(
            "initial_position",
            f"off the navigable area of scene {scene.scene_id}: {why}",
            {"x": pos["x"], "y": pos["y"]},
        )
    return x, y


def _check_in_scene(ep: dict, task: str, scene: SceneSpec, geom) -> None:
    """The record against its scene: target, start, reachability, the stated path length."""
    sid = scene.scene_id
    if task == R2R:
        x, y = _check_start(ep, scene, geom)
        goal = goal_geometry(geom, ep)
        distance = goal.distance(geom, x, y)
        if not math.isfinite(distance):
            raise _Bad(
                "goal_position",
                f"cannot be reached from the start in scene {sid} (no navigable floor within "
                f"{R2R_GOAL_RADIUS} m of it connected to the start)",
                ep["goal_position"],
            )
        _check_length(ep, distance, "the goal")
        ref = ep["reference_path"]
        if math.dist(ref[0][:2], (x, y)) > ROUTE_END_TOLERANCE:
            raise _Bad(
                "reference_path",
                f"must start within {ROUTE_END_TOLERANCE} m of initial_position",
                ref[0],
            )
        if math.dist(ref[-1][:2], ep["goal_position"][:2]) > ROUTE_END_TOLERANCE:
            raise _Bad(
                "reference_path",
                f"must end within {ROUTE_END_TOLERANCE} m of goal_position",
                ref[-1],
            )
        return
    tid, cat = ep["target_instance_id"], ep["object_type"]
    try:
        index = scene.instance_index(tid)
    except KeyError:
        same = [i.id for i in scene.targets(cat)]
        raise _Bad(
            "target_instance_id",
            f"unknown target instance in scene {sid} (its {cat} "
            f"instances: {', '.join(same) or 'none'})",
            tid,
        ) from None
    inst = scene.instances[index]
    if inst.category != cat:
        raise _Bad(
            "object_type",
            f"does not match target instance {tid!r} of scene {sid}, which is a {inst.category!r}",
            cat,
        )
    off = math.dist(ep["target_position"], inst.position)
    if off > TARGET_POSITION_TOLERANCE:
        at = [round(float(v), 4) for v in inst.position]
        raise _Bad(
            "target_position",
            f"is {off:.2f} m from instance {tid}'s position {at}",
            ep["target_position"],
        )
    x, y = _check_start(ep, scene, geom)
    distance = geom.lookup(goal_field(geom, index, OBJECTNAV_SUCCESS_DISTANCE), x, y)
    if not math.isfinite(distance):
        raise _Bad(
            "initial_position",
            f"cannot reach the success region of {tid} (within "
            f"{OBJECTNAV_SUCCESS_DISTANCE} m and in view) in scene {sid}",
            {"x": ep["initial_position"]["x"], "y": ep["initial_position"]["y"]},
        )
    _check_length(ep, distance, f"the success region of {tid}")
    if task == LANGOBJECTNAV and ep.get("description_clauses") is not None:
        relax = ep.get("lang_split") == "hidden_control"
        for i, (text, clauses) in enumerate(
            zip(ep["descriptions"], ep["description_clauses"], strict=True)
        ):
            try:
                check_description(text, clauses, scene, tid, relax_hidden=relax)
            except DescriptionError as e:
                raise _Bad(
                    f"descriptions[{i}]", f"not a valid description of the target ({e})"
                ) from None
            except (KeyError, TypeError, ValueError) as e:
                raise _Bad(
                    f"description_clauses[{i}]", f"malformed clauses ({e})", clauses
                ) from None


def _check_scenes(good: list[tuple[str, dict]], task: str) -> list[tuple[str, str]]:
    """(where, problem) for the well-formed records ``(where, record)``, one scene at a time so each
    scene and its geometry is built once."""
    by_scene: dict[str, list[tuple[str, dict]]] = {}
    for where, ep in good:
        by_scene.setdefault(ep["scene"], []).append((where, ep))
    problems: list[tuple[str, str]] = []
    for sid, items in by_scene.items():
        try:
            scene = get_scene(sid)
        except (ValueError, KeyError) as e:
            msg = str(e.args[0]) if e.args else str(e)
            problems += [
                (w, _Bad("scene", f"unknown scene ({msg})", sid).line(w)) for w, _ in items
            ]
            continue
        geom = scene_geometry(scene.to_json())
        for where, ep in items:
            try:
                _check_in_scene(ep, task, scene, geom)
            except _Bad as bad:
                problems.append((where, bad.line(where)))
    return problems


# ------------------------------------------------------------------------------------ loading


def load_episodes_file(
    path: str | os.PathLike, env_id: str, dataset_root: str | os.PathLike | None = None
) -> EpisodeFile:
    """Read and check the episode file ``path`` for the env ``env_id``; raise
    :class:`EpisodeFileError` (one line: file, line, field, value) when anything is wrong.

    Nothing is written. ``dataset_root`` is accepted so that callers can pass
    ``EvalConfig.dataset_root`` through; the checks do not depend on it (scenes are built from
    their ids, not read from the data root).
    """
    from vista_mani.eval.run.config import env_task  # config may import this module

    del dataset_root
    p = Path(path)
    task = env_task(env_id)
    if task not in TASKS:
        raise EpisodeFileError([f"--env {env_id}: task {task!r} has no episode format"])
    lines, data = _read_text_lines(p)
    problems: list[tuple[int, str]] = []
    good: list[tuple[str, dict]] = []
    episodes: list[dict] = []
    first_line: dict[str, int] = {}
    line_of: dict[str, int] = {}
    for lineno, text in lines:
        where = f"{p}:{lineno}"
        try:
            ep = _parse(text)
        except ValueError as e:
            problems.append((lineno, f"{where}: {e}"))
            continue
        problem = check_record(ep, task, env_id, where)
        if problem is None:
            eid = ep["id"]
            if eid in first_line:
                problem = _Bad("id", f"duplicate of line {first_line[eid]}", eid).line(where)
            else:
                first_line[eid] = lineno
        if problem is not None:
            problems.append((lineno, problem))
            continue
        episodes.append(ep)
        good.append((where, ep))
        line_of[where] = lineno
    problems += [(line_of[w], text) for w, text in _check_scenes(good, task)]
    if problems:
        problems.sort(key=lambda t: t[0])
        raise EpisodeFileError([t for _, t in problems[:MAX_PROBLEMS]], total=len(problems))
    return EpisodeFile(str(p), task, episodes, hashlib.sha256(data).hexdigest())
