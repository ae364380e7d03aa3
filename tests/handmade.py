"""A hand-made two-room scene with known geometry, shared by the geometry and environment tests.

Room 0.0..5.0 x 0.0..4.0; a wall at x = 2.5 from y = 0 to y = 2.4 (the rooms connect above it); a table
(top 1.0 x 0.6 at z 0.70-0.75) centred at (4.0, 3.0) with a red mug on it; a second mug on the floor
in the left room, hidden behind a free-standing panel (x 1.0-1.1, y 0.2-1.6, 2 m high).
"""

from __future__ import annotations

from vista_mani.envs.scenes.spec import Instance, Part, Room, SceneSpec


def _box(sx, sy, sz, pos, color=(0.8, 0.8, 0.8, 1.0)):
    return Part("box", (sx, sy, sz), pos, color=color)


def handmade_scene(scene_id: str = "hand_000") -> SceneSpec:
    inst = [
        Instance(
            "floor_00",
            "structure",
            "floor",
            (2.5, 2.0, 0.0),
            0.0,
            (_box(5, 4, 0.02, (0, 0, -0.01), (0.6, 0.4, 0.3, 1)),),
            room="r0",
        ),
    ]
    walls = [
        ((2.5, -0.05, 1.25), (5.2, 0.1, 2.5)),
        ((2.5, 4.05, 1.25), (5.2, 0.1, 2.5)),
        ((-0.05, 2.0, 1.25), (0.1, 4.0, 2.5)),
        ((5.05, 2.0, 1.25), (0.1, 4.0, 2.5)),
        ((2.5, 1.2, 1.25), (0.1, 2.4, 2.5)),
        ((1.05, 0.9, 1.0), (0.1, 1.4, 2.0)),
    ]
    for i, (p, s) in enumerate(walls):
        inst.append(Instance(f"wall_{i:02d}", "structure", "wall", p, 0.0, (_box(*s, (0, 0, 0)),)))
    inst.append(
        Instance(
            "table_00",
            "furniture",
            "table",
            (4.0, 3.0, 0.0),
            0.0,
            (_box(1.0, 0.6, 0.05, (0, 0, 0.725)), _box(0.06, 0.06, 0.7, (0.0, 0.0, 0.35))),
            room="r0",
        )
    )
    mug = (Part("cylinder", (0.045, 0.1), (0, 0, 0.05), color=(0.9, 0.1, 0.1, 1)),)
    inst.append(
        Instance(
            "Mug_00", "target", "Mug", (4.0, 3.0, 0.75), 0.0, mug, room="r0", support="table_00"
        )
    )
    inst.append(Instance("Mug_01", "target", "Mug", (0.6, 0.9, 0.0), 0.0, mug, room="r0"))
    return SceneSpec(
        scene_id,
        0,
        "train",
        "test",
        (Room("r0", "kitchen", (0.0, 0.0, 5.0, 4.0)),),
        (),
        tuple(inst),
    )


def handmade_episode(target="Mug_00", x=1.0, y=1.6, yaw=0, scene_id="hand_000", length=3.0) -> dict:
    return {
        "id": f"{scene_id}_{target}_{x}_{y}_{yaw}",
        "scene": scene_id,
        "split": "train",
        "task": "objectnav",
        "object_type": "Mug",
        "target_instance_id": target,
        "target_position": [4.0, 3.0, 0.75],
        "initial_position": {"x": x, "y": y, "z": 0.0},
        "initial_orientation": yaw,
        "initial_horizon": 0,
        "shortest_path": [{"x": x, "y": y, "z": 0.0}],
        "shortest_path_length": length,
    }
