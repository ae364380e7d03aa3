"""Pure-data description of a procedural apartment.

A :class:`SceneSpec` is everything the simulator, the geometry checks and the data set generator need to
know about one apartment. It holds no renderer objects, round-trips through JSON exactly, and is the single
source of truth: the SAPIEN scene, the open3d meshes and the navigation grid are all built from it.

Conventions (ManiSkill's world frame): z is up, the floor is z = 0, lengths are metres, angles radians.
Every :class:`Instance` has a frame at ``position`` rotated by ``yaw`` about +z; its :class:`Part`
primitives are placed in that frame. One instance becomes one SAPIEN actor, so segmentation masks are per
instance.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

SCENE_SCHEMA_VERSION = 1

TARGET_CATEGORIES: tuple[str, ...] = (
    "AlarmClock",
    "Apple",
    "BaseballBat",
    "BasketBall",
    "Bowl",
    "GarbageCan",
    "HousePlant",
    "Laptop",
    "Mug",
    "SprayBottle",
    "Television",
    "Vase",
)
ROOM_TYPES: tuple[str, ...] = ("living_room", "kitchen", "bedroom", "office", "bathroom")
FURNITURE_TYPES: tuple[str, ...] = (
    "table",
    "desk",
    "sofa",
    "bed",
    "shelf",
    "tv_stand",
    "counter",
    "chair",
    "dresser",
)
STRUCTURE_TYPES: tuple[str, ...] = ("floor", "wall", "ceiling")
PART_SHAPES: tuple[str, ...] = ("box", "cylinder", "sphere", "mesh")
MATERIALS: tuple[str, ...] = ("matte", "plastic", "metal", "wood", "glass", "fabric", "ceramic")
INSTANCE_KINDS: tuple[str, ...] = ("structure", "furniture", "target")


class SceneSpecError(ValueError):
    """A scene description is malformed; the message names the field and the value."""


@dataclass(frozen=True)
class Part:
    """One primitive of an instance, in the instance's frame.

    ``size`` by shape: box -> full extents (sx, sy, sz); cylinder -> (radius, length) with its axis along
    the part's local +z; sphere -> (radius,); mesh -> scale (sx, sy, sz) of the mesh named in ``mesh``.
    ``quat`` is (w, x, y, z). ``color`` is sRGB(A) in [0, 1]. ``texture`` names a procedural texture
    (see :mod:`vista_mani.envs.scenes.assets.textures`), ``mesh`` a procedural mesh (see
    :mod:`vista_mani.envs.scenes.assets.meshes`).
    """

    shape: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    color: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    material: str = "matte"
    texture: str | None = None
    mesh: str | None = None

    def __post_init__(self) -> None:
        if self.shape not in PART_SHAPES:
            raise SceneSpecError(f"Part.shape: {self.shape!r} is not one of {PART_SHAPES}")
        expected = {"box": 3, "cylinder": 2, "sphere": 1, "mesh": 3}[self.shape]
        if len(self.size) != expected:
            raise SceneSpecError(
                f"Part.size: {self.shape} needs {expected} numbers, got {list(self.size)!r}"
            )
        if any((not math.isfinite(v)) or v <= 0 for v in self.size):
            raise SceneSpecError(
                f"Part.size: values must be finite and > 0, got {list(self.size)!r}"
            )
        if self.shape == "mesh" and not self.mesh:
            raise SceneSpecError("Part.mesh: a 'mesh' part needs a mesh name")
        if self.material not in MATERIALS:
            raise SceneSpecError(f"Part.material: {self.material!r} is not one of {MATERIALS}")
        if len(self.color) != 4:
            raise SceneSpecError(f"Part.color: needs RGBA, got {list(self.color)!r}")

    def local_matrix(self) -> np.ndarray:
        """4x4 transform from the part's own frame to the instance frame."""
        return pose_matrix(self.pos, self.quat)


@dataclass(frozen=True)
class Instance:
    """One object instance: a wall, a floor, a piece of furniture or a target object.

    ``support`` is the id of the instance it stands on (``None`` = the floor). ``attributes`` carries the
    human-readable attribute values used by language tasks (e.g. ``{"color": "red", "size": "small"}``).
    """

    id: str
    kind: str
    category: str
    position: tuple[float, float, float]
    yaw: float
    parts: tuple[Part, ...]
    room: str | None = None
    support: str | None = None
    attributes: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in INSTANCE_KINDS:
            raise SceneSpecError(f"Instance {self.id}.kind: {self.kind!r} not in {INSTANCE_KINDS}")
        if not self.parts:
            raise SceneSpecError(f"Instance {self.id}.parts: an instance needs at least one part")

    def matrix(self) -> np.ndarray:
        """4x4 transform from the instance frame to the world."""
        return pose_matrix(self.position, yaw_quat(self.yaw))


@dataclass(frozen=True)
class Room:
    """An axis-aligned rectangular room ``bounds = (xmin, ymin, xmax, ymax)`` (inner wall faces)."""

    id: str
    type: str
    bounds: tuple[float, float, float, float]
    floor_color: tuple[float, float, float, float] = (0.6, 0.5, 0.4, 1.0)
    floor_texture: str | None = None
    wall_color: tuple[float, float, float, float] = (0.9, 0.9, 0.88, 1.0)
    wall_texture: str | None = None

    def __post_init__(self) -> None:
        if self.type not in ROOM_TYPES:
            raise SceneSpecError(f"Room {self.id}.type: {self.type!r} not in {ROOM_TYPES}")
        x0, y0, x1, y1 = self.bounds
        if not (x1 > x0 and y1 > y0):
            raise SceneSpecError(f"Room {self.id}.bounds: {list(self.bounds)!r} is empty")

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        x0, y0, x1, y1 = self.bounds
        return x0 + margin <= x <= x1 - margin and y0 + margin <= y <= y1 - margin


@dataclass(frozen=True)
class Door:
    """A doorway (an opening in a wall) between two rooms, centred at ``center`` (x, y)."""

    rooms: tuple[str, str]
    center: tuple[float, float]
    width: float
    axis: str  # "x": the wall runs along x (the doorway is crossed along y); "y": the reverse

    def __post_init__(self) -> None:
        if self.axis not in ("x", "y"):
            raise SceneSpecError(f"Door.axis: {self.axis!r} is not 'x' or 'y'")


@dataclass(frozen=True)
class SceneSpec:
    """A whole apartment. ``scene_id`` is unique across splits; ``style`` names the palette/variant set."""

    scene_id: str
    seed: int
    split: str
    style: str
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    instances: tuple[Instance, ...]
    wall_height: float = 2.5
    version: int = SCENE_SCHEMA_VERSION

    # ------------------------------------------------------------------ queries
    def instance(self, instance_id: str) -> Instance:
        for inst in self.instances:
            if inst.id == instance_id:
                return inst
        raise KeyError(f"scene {self.scene_id}: no instance with id {instance_id!r}")

    def instance_index(self, instance_id: str) -> int:
        for i, inst in enumerate(self.instances):
            if inst.id == instance_id:
                return i
        raise KeyError(f"scene {self.scene_id}: no instance with id {instance_id!r}")

    def targets(self, category: str | None = None) -> list[Instance]:
        return [
            i
            for i in self.instances
            if i.kind == "target" and (category is None or i.category == category)
        ]

    def room_of(self, x: float, y: float) -> Room | None:
        for room in self.rooms:
            if room.contains(x, y):
                return room
        return None

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Union of all room bounds, (xmin, ymin, xmax, ymax)."""
        b = np.array([r.bounds for r in self.rooms], dtype=float)
        return (
            float(b[:, 0].min()),
            float(b[:, 1].min()),
            float(b[:, 2].max()),
            float(b[:, 3].max()),
        )

    # ------------------------------------------------------------- (de)serialise
    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SceneSpec:
        try:
            version = int(d.get("version", SCENE_SCHEMA_VERSION))
            if version != SCENE_SCHEMA_VERSION:
                raise SceneSpecError(
                    f"SceneSpec.version: {version} is not supported (expected {SCENE_SCHEMA_VERSION})"
                )
            rooms = tuple(
                Room(
                    id=r["id"],
                    type=r["type"],
                    bounds=_tuple(r["bounds"]),
                    floor_color=_tuple(r["floor_color"]),
                    floor_texture=r.get("floor_texture"),
                    wall_color=_tuple(r["wall_color"]),
                    wall_texture=r.get("wall_texture"),
                )
                for r in d["rooms"]
            )
            doors = tuple(
                Door(
                    rooms=_tuple(x["rooms"]),
                    center=_tuple(x["center"]),
                    width=float(x["width"]),
                    axis=x["axis"],
                )
                for x in d["doors"]
            )
            instances = tuple(
                Instance(
                    id=i["id"],
                    kind=i["kind"],
                    category=i["category"],
                    position=_tuple(i["position"]),
                    yaw=float(i["yaw"]),
                    parts=tuple(
                        Part(
                            shape=p["shape"],
                            size=_tuple(p["size"]),
                            pos=_tuple(p["pos"]),
                            quat=_tuple(p["quat"]),
                            color=_tuple(p["color"]),
                            material=p["material"],
                            texture=p.get("texture"),
                            mesh=p.get("mesh"),
                        )
                        for p in i["parts"]
                    ),
                    room=i.get("room"),
                    support=i.get("support"),
                    attributes=dict(i.get("attributes", {})),
                )
                for i in d["instances"]
            )
            return cls(
                scene_id=d["scene_id"],
                seed=int(d["seed"]),
                split=d["split"],
                style=d["style"],
                rooms=rooms,
                doors=doors,
                instances=instances,
                wall_height=float(d.get("wall_height", 2.5)),
                version=version,
            )
        except KeyError as e:
            raise SceneSpecError(f"SceneSpec: missing field {e.args[0]!r}") from None

    @classmethod
    def from_json(cls, text: str) -> SceneSpec:
        return cls.from_dict(json.loads(text))


def _tuple(v: Any) -> tuple:
    return tuple(_tuple(x) if isinstance(x, list) else x for x in v)


def rgba(rgb, alpha: float = 1.0) -> tuple[float, float, float, float]:
    """A :class:`Part` colour from an sRGB triple (opaque unless ``alpha`` says otherwise)."""
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), alpha)


# ---------------------------------------------------------------------- transforms
def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about +z."""
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


def quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_matrix(pos, quat) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(tuple(quat))
    m[:3, 3] = pos
    return m


def part_world_matrix(inst: Instance, part: Part) -> np.ndarray:
    """4x4 transform from a part's own frame to the world."""
    return inst.matrix() @ part.local_matrix()
