"""R2R-style routes: determinism, the R2R constraints, reference paths, doorways, landmarks, episodes."""

import numpy as np
import pytest

from vista_mani.envs.episodes.language.routes import (
    LANDMARK_DISTANCE,
    MAX_LENGTH,
    MIN_LENGTH,
    ROUTES_PER_SCENE,
    door_crossings,
    generate_split,
    room_sequence,
    route_episode,
    sample_routes,
    scene_routes,
    side_of,
)
from vista_mani.envs.episodes.schema import validate_episode
from vista_mani.envs.geometry import scene_geometry
from vista_mani.envs.presets import CAMERA_HEIGHT
from vista_mani.envs.scenes.gen.generate import generate_scene

SCENES = ("val_000", "train_000")


@pytest.fixture(scope="module")
def routes():
    return {sid: sample_routes(sid, 4, seed=0) for sid in SCENES}


def test_deterministic(routes):
    for sid in SCENES:
        assert sample_routes(sid, 4, seed=0) == routes[sid]
    assert sample_routes("val_000", 4, seed=1) != routes["val_000"]


def test_route_constraints(routes):
    for sid, rs in routes.items():
        assert len(rs) == 4
        scene = generate_scene(sid)
        geom = scene_geometry(scene.to_json(), 0.18, CAMERA_HEIGHT)
        for r in rs:
            assert MIN_LENGTH <= r.length <= MAX_LENGTH
            assert r.start_yaw % 30 == 0 and 0 <= r.start_yaw < 360
            assert len(set(r.rooms)) >= 2
            p = np.array(r.path)
            assert p.shape[1] == 3 and np.all(p[:, 2] == 0.0)
            assert np.allclose(p[0, :2], r.start, atol=1e-3)
            assert np.allclose(p[-1, :2], r.goal, atol=1e-3)
            assert geom.navigable_at(p[:, :2]).all()
            assert geom.moves_allowed(p[:-1, :2], p[1:, :2]).all()
            step = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
            assert step.max() <= 0.6 and step.min() > 0.0
            # the reference path is a near-geodesic: not shorter than the geodesic, not much longer
            assert 0.97 * r.length <= step.sum() <= 1.3 * r.length
            # the room sequence starts in the start's room and ends in the goal's
            assert scene.room_of(*r.start).id == r.rooms[0]
            assert scene.room_of(*r.goal).id == r.rooms[-1]
            assert len(r.doors) >= 1
            for d in r.doors:
                assert {d.from_room, d.to_room} == set(scene.doors[d.door_index].rooms)
                assert 0 <= d.path_index < len(p)
            idx = [lm.path_index for lm in r.landmarks]
            assert idx == sorted(idx)
            for lm in r.landmarks:
                inst_i = scene.instance_index(lm.instance_id)
                x, y = p[lm.path_index, :2]
                assert geom.horizontal_distance(inst_i, x, y) < LANDMARK_DISTANCE
                assert geom.line_of_sight(inst_i, np.array([x, y, CAMERA_HEIGHT]))
            assert r.goal_landmark is not None and r.goal_landmark_distance < 1.5
        assert len({r.key() for r in rs}) == len(rs)


def test_one_room_scene_gives_no_routes():
    stats = {}
    assert sample_routes("val_001", 3, seed=0, stats=stats) == []
    assert stats["one_room_scene"] == 3


def test_room_sequence_and_door_crossing_on_handmade_line():
    scene = generate_scene("val_000")  # kitchen x in [0, 3.07], living room x in [3.17, 7.98]
    door = scene.doors[0]
    y = door.center[1]
    pts = np.stack([np.linspace(2.0, 4.5, 51), np.full(51, y)], axis=1)
    assert room_sequence(scene, pts) == ["room_01", "room_00"]
    ref = np.concatenate([pts[::10], np.zeros((6, 1))], axis=1)
    (c,) = door_crossings(scene, pts, ref)
    assert (c.door_index, c.from_room, c.to_room) == (0, "room_01", "room_00")
    # a line at the same x but beside the door opening crosses the wall, not the door
    off = pts + np.array([0.0, door.width])
    assert door_crossings(scene, off, ref) == []


def test_side_of():
    assert side_of(np.zeros(2), np.array([1.0, 0.0]), np.array([1.0, 1.0])) == "left"
    assert side_of(np.zeros(2), np.array([1.0, 0.0]), np.array([1.0, -1.0])) == "right"
    assert side_of(np.zeros(2), np.array([1.0, 0.0]), np.array([3.0, 0.1])) is None


def test_route_episode_fields(routes):
    scene = generate_scene("val_000")
    eps = [route_episode(r, "val_unseen", i, scene) for i, r in enumerate(routes["val_000"])]
    assert len({e["id"] for e in eps}) == len(eps)
    for e, r in zip(eps, routes["val_000"], strict=True):
        validate_episode(e)
        assert e["task"] == "r2r" and e["object_type"] == "route"
        assert e["target_instance_id"] == ""
        assert e["target_position"] == [r.goal[0], r.goal[1], 0.0] == e["goal_position"]
        assert e["reference_path"] == r.path
        assert [[p["x"], p["y"], p["z"]] for p in e["shortest_path"]] == r.path
        assert len(e["instructions"]) == 3 and e["instruction"] == e["instructions"][0]
        assert e["rooms"][0] == scene.room_of(*r.start).type
    assert eps == [
        route_episode(r, "val_unseen", i, scene) for i, r in enumerate(routes["val_000"])
    ]


def test_val_seen_avoids_train_pairs():
    n_train = ROUTES_PER_SCENE["train"][1]
    train = {r.key() for r in sample_routes("train_000", n_train, seed=0)}
    val_seen, _ = scene_routes("val_seen", "train_000")
    assert len(val_seen) == ROUTES_PER_SCENE["val_seen"][1]
    assert not train & {r.key() for r in val_seen}


def test_generate_split_order_and_ids():
    eps, _ = generate_split("test", scene_ids=["test_000", "test_001"])
    n = ROUTES_PER_SCENE["test"][1]
    assert len(eps) == 2 * n
    assert [e["scene"] for e in eps[:4]] == ["test_000", "test_001"] * 2
    assert len({e["id"] for e in eps}) == len(eps)
