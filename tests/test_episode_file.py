"""``--episodes-file``: a user's episode file is checked whole, against the record format and the
scene, and every refusal is one line naming the file, the line and the field."""

from __future__ import annotations

import copy
import gzip
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from vista_mani.envs.episodes.io import load_split
from vista_mani.envs.geometry import scene_geometry
from vista_mani.envs.scenes.catalog import get_scene
from vista_mani.eval.run.episode_file import EpisodeFileError, load_episodes_file

OBJNAV = "VistaObjectNav-v1"
R2R = "VistaR2R-v1"
LANG = "VistaLangObjectNav-v1"


def _three(task: str, split: str) -> list[dict]:
    """The first three packaged episodes of ``split`` in scene val_000 (one scene: fast checks)."""
    eps = [e for e in load_split(split, task=task).episodes if e["scene"] == "val_000"][:3]
    assert len(eps) == 3
    return copy.deepcopy(eps)


@pytest.fixture(scope="module")
def objnav() -> list[dict]:
    return _three("objectnav", "val")


@pytest.fixture(scope="module")
def r2r() -> list[dict]:
    return _three("r2r", "val_unseen")


@pytest.fixture(scope="module")
def lang() -> list[dict]:
    return _three("langobjectnav", "appearance")


def _write(path: Path, records: list, gz: bool = False) -> Path:
    text = "".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in records)
    path.write_bytes(gzip.compress(text.encode()) if gz else text.encode())
    return path


def _blocked_start() -> dict:
    """A point inside a room of val_000 that is not navigable (furniture or too close to a wall)."""
    scene = get_scene("val_000")
    geom = scene_geometry(scene.to_json())
    x0, y0, x1, y1 = scene.bounds
    for x in np.arange(x0 + 0.3, x1, 0.25):
        for y in np.arange(y0 + 0.3, y1, 0.25):
            if scene.room_of(x, y) is not None and not geom.is_navigable(x, y):
                return {"x": float(x), "y": float(y), "z": 0.0}
    raise AssertionError("val_000 has no blocked point inside a room")


def _set(path: str, value):
    """A mutation setting ``a.b`` (dotted) to ``value``; ``value`` DELETE removes the key."""

    def apply(ep: dict) -> None:
        *parents, last = path.split(".")
        d = ep
        for p in parents:
            d = d[p]
        if value is DELETE:
            del d[last]
        else:
            d[last] = value(ep) if callable(value) else value

    return apply


DELETE = object()

# (case, env, fixture, mutation of the record on line 2, field named, words in the message)
BAD_RECORDS = [
    ("missing scene", OBJNAV, "objnav", _set("scene", DELETE), "scene", "missing"),
    (
        "missing length",
        OBJNAV,
        "objnav",
        _set("shortest_path_length", DELETE),
        "shortest_path_length",
        "missing",
    ),
    (
        "NaN length",
        OBJNAV,
        "objnav",
        _set("shortest_path_length", math.nan),
        "shortest_path_length",
        "not a finite number",
    ),
    (
        "inf start",
        OBJNAV,
        "objnav",
        _set("initial_position.x", math.inf),
        "initial_position.x",
        "not a finite number",
    ),
    (
        "NaN target",
        OBJNAV,
        "objnav",
        _set("target_position", [1.0, math.nan, 0.5]),
        "target_position[1]",
        "not a finite number",
    ),
    (
        "string yaw",
        OBJNAV,
        "objnav",
        _set("initial_orientation", "90"),
        "initial_orientation",
        "must be a number",
    ),
    (
        "boolean length",
        OBJNAV,
        "objnav",
        _set("shortest_path_length", True),
        "shortest_path_length",
        "must be a number",
    ),
    (
        "yaw not 30",
        OBJNAV,
        "objnav",
        _set("initial_orientation", 45),
        "initial_orientation",
        "multiple of 30",
    ),
    (
        "missing z",
        OBJNAV,
        "objnav",
        _set("initial_position.z", DELETE),
        "initial_position.z",
        "missing",
    ),
    (
        "bad path point",
        OBJNAV,
        "objnav",
        _set("shortest_path", [{"x": 1.0}]),
        "shortest_path[0]",
        "point",
    ),
    ("empty id", OBJNAV, "objnav", _set("id", " "), "id", "must not be empty"),
    ("other task", OBJNAV, "objnav", _set("task", "r2r"), "task", "plays 'objectnav' episodes"),
    ("unknown scene", OBJNAV, "objnav", _set("scene", "val_999"), "scene", "unknown scene"),
    ("unknown variant", OBJNAV, "objnav", _set("scene", "val_000~nope"), "scene", "unknown scene"),
    (
        "unknown category",
        OBJNAV,
        "objnav",
        _set("object_type", "Unicorn"),
        "object_type",
        "unknown category",
    ),
    (
        "unknown instance",
        OBJNAV,
        "objnav",
        _set("target_instance_id", "Apple_07"),
        "target_instance_id",
        "unknown target instance",
    ),
    (
        "category mismatch",
        OBJNAV,
        "objnav",
        _set("object_type", "Mug"),
        "object_type",
        "does not match target instance 'Apple_00'",
    ),
    (
        "target moved",
        OBJNAV,
        "objnav",
        _set("target_position", [0.0, 0.0, 0.0]),
        "target_position",
        "m from instance",
    ),
    (
        "start off the map",
        OBJNAV,
        "objnav",
        _set("initial_position", {"x": -5.0, "y": -5.0, "z": 0}),
        "initial_position",
        "outside every room",
    ),
    (
        "start in an obstacle",
        OBJNAV,
        "objnav",
        _set("initial_position", lambda ep: _blocked_start()),
        "initial_position",
        "inside an obstacle",
    ),
    (
        "zero length",
        OBJNAV,
        "objnav",
        _set("shortest_path_length", 0),
        "shortest_path_length",
        "must be > 0",
    ),
    (
        "negative length",
        OBJNAV,
        "objnav",
        _set("shortest_path_length", -2.0),
        "shortest_path_length",
        "must be > 0",
    ),
    (
        "tiny length",
        OBJNAV,
        "objnav",
        _set("shortest_path_length", 1e-9),
        "shortest_path_length",
        ">= 0.01 m",
    ),
    (
        "wrong length",
        OBJNAV,
        "objnav",
        _set("shortest_path_length", lambda ep: 2.0 * ep["shortest_path_length"]),
        "shortest_path_length",
        "geodesic distance",
    ),
    (
        "duplicate id",
        OBJNAV,
        "objnav",
        _set("id", "val_000_AlarmClock_00"),
        "id",
        "duplicate of line 1",
    ),
    ("r2r missing instruction", R2R, "r2r", _set("instruction", DELETE), "instruction", "missing"),
    (
        "r2r instruction mismatch",
        R2R,
        "r2r",
        _set("instruction", "go"),
        "instruction",
        "instructions[0]",
    ),
    (
        "r2r two instructions",
        R2R,
        "r2r",
        _set("instructions", ["a", "b"]),
        "instructions",
        "3 non-empty strings",
    ),
    (
        "r2r one-point path",
        R2R,
        "r2r",
        _set("reference_path", [[2.75, 3.75, 0.0]]),
        "reference_path",
        ">= 2",
    ),
    ("r2r not a route", R2R, "r2r", _set("object_type", "Mug"), "object_type", "'route'"),
    (
        "r2r goal off the map",
        R2R,
        "r2r",
        lambda ep: ep.update(goal_position=[40.0, 40.0, 0.0], target_position=[40.0, 40.0, 0.0]),
        "goal_position",
        "cannot be reached",
    ),
    (
        "r2r path elsewhere",
        R2R,
        "r2r",
        _set("reference_path", [[0.0, 0.0, 0.0], [7.0, 4.5, 0.0]]),
        "reference_path",
        "start within",
    ),
    (
        "r2r wrong length",
        R2R,
        "r2r",
        _set("shortest_path_length", 0.5),
        "shortest_path_length",
        "geodesic distance",
    ),
    (
        "lang missing description",
        LANG,
        "lang",
        _set("description", DELETE),
        "description",
        "missing",
    ),
    (
        "lang description mismatch",
        LANG,
        "lang",
        _set("description", "a clock"),
        "description",
        "descriptions[0]",
    ),
    (
        "lang text not the clauses",
        LANG,
        "lang",
        lambda ep: ep.update(
            descriptions=["the red apple", *ep["descriptions"][1:]], description="the red apple"
        ),
        "descriptions[0]",
        "not a valid description of the target",
    ),
    ("lang bad split", LANG, "lang", _set("lang_split", "easy"), "lang_split", "must be one of"),
]


@pytest.mark.parametrize(
    "env,fixture,mutate,field,words", [c[1:] for c in BAD_RECORDS], ids=[c[0] for c in BAD_RECORDS]
)
def test_bad_record_is_refused_in_one_line(tmp_path, request, env, fixture, mutate, field, words):
    records = copy.deepcopy(request.getfixturevalue(fixture))
    mutate(records[1])
    path = _write(tmp_path / "mine.jsonl", records)
    before = sorted(tmp_path.iterdir())
    with pytest.raises(EpisodeFileError) as err:
        load_episodes_file(path, env)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}:2: field '{field}'"), msg
    assert words in msg, msg
    assert sorted(tmp_path.iterdir()) == before  # nothing written


def test_r2r_label_errors_come_from_the_packaged_schema(tmp_path, r2r):
    records = copy.deepcopy(r2r)
    records[2]["sub_instructions"][0][0]["kind"] = "jump"
    path = _write(tmp_path / "mine.jsonl", records)
    with pytest.raises(
        EpisodeFileError, match=r"mine\.jsonl:3 .*field 'sub_instructions'\[0\]\[0\]"
    ):
        load_episodes_file(path, R2R)


def _gz_truncated(text: bytes) -> bytes:
    return gzip.compress(text)[:-12]


# (case, file name, bytes (from the valid file's text), words in the message)
BAD_FILES = [
    (
        "corrupt gzip",
        "mine.jsonl.gz",
        lambda t: b"\x1f\x8b" + b"\x08\x00garbage" * 4,
        "corrupt gzip file",
    ),
    ("truncated gzip", "mine.jsonl.gz", _gz_truncated, "corrupt gzip file"),
    ("plain text named .gz", "mine.jsonl.gz", lambda t: t, "not a gzip file"),
    (
        "bad UTF-8",
        "mine.jsonl",
        lambda t: t.replace(b"Apple_00", b"Apple\xff00", 1),
        ":2: not UTF-8 text (byte 0xff",
    ),
    ("not JSON", "mine.jsonl", lambda t: t + b'{"id": "x",\n', ":4: not valid JSON"),
    ("not an object", "mine.jsonl", lambda t: b"[1, 2]\n" + t, ":1: expected a JSON object"),
    ("empty", "mine.jsonl", lambda t: b"\n\n", "holds no episodes"),
]


@pytest.mark.parametrize(
    "name,make,words", [c[1:] for c in BAD_FILES], ids=[c[0] for c in BAD_FILES]
)
def test_bad_file_is_refused_in_one_line(tmp_path, objnav, name, make, words):
    text = "".join(json.dumps(e) + "\n" for e in objnav).encode()
    path = tmp_path / name
    path.write_bytes(make(text))
    with pytest.raises(EpisodeFileError) as err:
        load_episodes_file(path, OBJNAV)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(str(path)) and words in msg, msg


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(EpisodeFileError, match="no such episode file"):
        load_episodes_file(tmp_path / "nope.jsonl", OBJNAV)
    with pytest.raises(EpisodeFileError, match="is a directory"):
        load_episodes_file(tmp_path, OBJNAV)


def test_every_problem_is_found_and_the_first_line_reported(tmp_path, objnav):
    records = copy.deepcopy(objnav)
    records[0]["object_type"] = "Unicorn"
    records[2]["scene"] = "bogus"
    path = _write(tmp_path / "mine.jsonl", [*records, "not json"])
    with pytest.raises(EpisodeFileError) as err:
        load_episodes_file(path, OBJNAV)
    e = err.value
    assert e.total == 3 and len(e.problems) == 3
    assert [p.split(": ", 1)[0] for p in e.problems] == [f"{path}:{n}" for n in (1, 3, 4)]
    assert str(e).startswith(f"{path}:1: field 'object_type': unknown category")
    assert str(e).endswith("[and 2 more problem(s) in the file]")


@pytest.mark.parametrize(
    "env,fixture,gz", [(OBJNAV, "objnav", True), (R2R, "r2r", False), (LANG, "lang", False)]
)
def test_a_copy_of_packaged_episodes_loads(tmp_path, request, env, fixture, gz):
    records = request.getfixturevalue(fixture)
    path = _write(tmp_path / ("mine.jsonl.gz" if gz else "mine.jsonl"), records, gz=gz)
    f = load_episodes_file(path, env)
    assert f.episodes == records and len(f) == 3
    assert f.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert f.task == records[0]["task"] and f.path == str(path)
    assert list(f.by_id()) == [e["id"] for e in records]


def test_gzip_is_detected_by_its_bytes_not_its_name(tmp_path, objnav):
    path = _write(tmp_path / "mine.jsonl", objnav, gz=True)
    assert load_episodes_file(path, OBJNAV).episodes == objnav
