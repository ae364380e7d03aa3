"""Route instructions: turn words from geometry, phrasing variety, truthful landmarks, lengths."""

import re

import numpy as np
import pytest

from vista_mani.envs.episodes.language.instructions import (
    DOOR,
    GOAL,
    MAX_WORDS,
    MIN_WORDS,
    PASS,
    PHRASINGS,
    START,
    TURN,
    describe_orientation,
    describe_turn,
    first_direction,
    instruction_rng,
    landmark_phrases,
    make_instructions,
    make_instructions_with_refs,
    path_turns,
    simplify,
    turn_angle,
    word_count,
)
from vista_mani.envs.episodes.language.routes import Route, sample_routes
from vista_mani.envs.scenes.gen.generate import generate_scene

SCENES = ("val_000", "train_000")


def _poly(*corners, step=0.5):
    pts = [np.array(corners[0], float)]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        a, b = np.array(a, float), np.array(b, float)
        n = int(round(np.linalg.norm(b - a) / step))
        pts += [a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:]]
    return np.array([[p[0], p[1], 0.0] for p in pts])


def test_turn_angle_and_describe_turn():
    east, north, south = (1, 0), (0, 1), (0, -1)
    assert turn_angle(east, north) == pytest.approx(90.0)
    assert turn_angle(east, south) == pytest.approx(-90.0)
    assert describe_turn(east, north) == "left"
    assert describe_turn(east, south) == "right"
    assert describe_turn(north, east) == "right"
    assert describe_turn(east, (1, 0.3)) is None  # ~17 deg: straight on
    assert describe_turn(east, (1, 1)) == "left"  # 45 deg > 40 deg
    assert describe_turn(east, (-1, 0.2)) == "sharp left"
    assert describe_turn(east, (-1, -0.2)) == "sharp right"


def test_describe_orientation():
    assert describe_orientation(0, (1, 0)) is None
    assert describe_orientation(0, (0, 1)) == "left"
    assert describe_orientation(90, (1, 0)) == "right"
    assert describe_orientation(180, (1, 0.05)) == "around"


def test_path_turns_on_synthetic_paths():
    left = path_turns(_poly((0, 0), (3, 0), (3, 3)))
    assert [t.word for t in left] == ["left"]
    assert np.allclose(_poly((0, 0), (3, 0), (3, 3))[left[0].path_index, :2], (3, 0))
    assert [t.word for t in path_turns(_poly((0, 0), (3, 0), (3, -3)))] == ["right"]
    assert [t.word for t in path_turns(_poly((0, 0), (3, 0), (3, 3), (0, 3)))] == ["left", "left"]
    assert [t.word for t in path_turns(_poly((0, 0), (3, 0), (3, -3), (6, -3)))] == [
        "right",
        "left",
    ]
    # a 0.3 m jog (e.g. to line up with a doorway) and gentle bends are not turns
    assert path_turns(_poly((0, 0), (3, 0), (3.3, 0.3), (6, 0.3))) == []
    assert path_turns(_poly((0, 0), (3, 0), (6, 1))) == []
    assert path_turns(_poly((0, 0), (6, 0))) == []


def test_simplify_keeps_corners():
    p = _poly((0, 0), (3, 0), (3, 3))
    idx = simplify(p)
    assert idx[0] == 0 and idx[-1] == len(p) - 1
    assert any(np.allclose(p[i, :2], (3, 0)) for i in idx)


def test_at_least_three_phrasings_per_clause():
    for name, opts in PHRASINGS.items():
        groups = opts.values() if isinstance(opts, dict) else [opts]
        for g in groups:
            assert len(set(g)) >= 3, name
    for g in (START, DOOR, PASS, GOAL, *TURN.values()):
        assert len(g) >= 3


def _handmade_route(corners, yaw):
    scene = generate_scene("val_000")
    path = _poly(*corners).tolist()
    return scene, Route(
        scene_id="val_000",
        start=tuple(path[0][:2]),
        start_yaw=yaw,
        goal=tuple(path[-1][:2]),
        path=path,
        length=6.0,
        rooms=["room_01", "room_00"],
        goal_landmark="sofa_00",
        goal_landmark_distance=0.5,
    )


def test_left_turning_path_says_left_and_never_right():
    scene, route = _handmade_route([(0, 0), (3, 0), (3, 3)], yaw=0)
    ins = make_instructions(route, scene, np.random.default_rng(0), k=3)
    for text in ins:
        words = re.findall(r"[a-z]+", text.lower())
        assert "left" in words and "right" not in words, text
        assert "kitchen" in text.lower() and "sofa" in text.lower()
    scene, route = _handmade_route([(0, 0), (3, 0), (3, -3)], yaw=0)
    for text in make_instructions(route, scene, np.random.default_rng(0), k=3):
        words = re.findall(r"[a-z]+", text.lower())
        assert "right" in words and "left" not in words, text


def test_start_facing_away_says_turn_around_or_omits_it():
    scene, route = _handmade_route([(0, 0), (6, 0)], yaw=180)
    for text in make_instructions(route, scene, np.random.default_rng(1), k=3):
        words = re.findall(r"[a-z]+", text.lower())
        assert "left" not in words and "right" not in words, text


@pytest.fixture(scope="module")
def scene_routes():
    return {sid: (generate_scene(sid), sample_routes(sid, 4, seed=0)) for sid in SCENES}


def test_instructions_distinct_deterministic_and_in_length(scene_routes):
    for scene, routes in scene_routes.values():
        for r in routes:
            a = make_instructions(r, scene, instruction_rng(r))
            b = make_instructions(r, scene, instruction_rng(r))
            assert a == b
            assert len(a) == 3 and len(set(a)) == 3
            for t in a:
                assert MIN_WORDS <= word_count(t) <= MAX_WORDS, t


def test_named_landmarks_exist_and_lie_along_the_path(scene_routes):
    for scene, routes in scene_routes.values():
        types = {room.id: room.type.replace("_", " ") for room in scene.rooms}
        for r in routes:
            for text, refs in make_instructions_with_refs(r, scene, instruction_rng(r)):
                assert r.goal_landmark in refs
                for iid in refs:
                    inst = scene.instance(iid)  # raises KeyError if it does not exist
                    assert iid == r.goal_landmark or r.landmark(iid) is not None
                    assert any(p in text for p in landmark_phrases(inst)), (iid, text)
                # every room named is one the route visits
                for rtype in ("living room", "kitchen", "bedroom", "office", "bathroom"):
                    if rtype in text:
                        assert rtype in {types[x] for x in r.rooms}, text
                # every "left" / "right" is backed by a turn, a landmark's side or the start orientation
                words = set(re.findall(r"[a-z]+", text.lower()))
                backed = {t.word.split()[-1] for t in path_turns(r.path)}
                backed |= {lm.side for lm in r.landmarks if lm.side}
                backed.add(describe_orientation(r.start_yaw, first_direction(r.path)))
                assert words & {"left", "right"} <= backed, text
