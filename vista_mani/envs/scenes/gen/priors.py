"""Where the 12 target categories go: the generator's placement priors, also exported as data so a
commonsense agent can learn or compare them."""

from __future__ import annotations

from vista_mani.envs.scenes.spec import TARGET_CATEGORIES

#: category -> [(room_type, support_type, weight)]; support_type is a furniture type or "floor".
PLACEMENT_PRIORS: dict[str, list[tuple[str, str, float]]] = {
    "AlarmClock": [
        ("bedroom", "dresser", 4.0),
        ("bedroom", "desk", 2.0),
        ("bedroom", "shelf", 1.0),
        ("office", "desk", 2.0),
        ("office", "shelf", 1.0),
        ("living_room", "shelf", 0.5),
    ],
    "Apple": [
        ("kitchen", "counter", 3.0),
        ("kitchen", "table", 3.0),
        ("living_room", "table", 1.0),
        ("living_room", "counter", 1.0),
    ],
    "BaseballBat": [
        ("bedroom", "floor", 3.0),
        ("living_room", "floor", 1.0),
        ("office", "floor", 1.0),
    ],
    "BasketBall": [
        ("bedroom", "floor", 3.0),
        ("living_room", "floor", 2.0),
        ("office", "floor", 1.0),
    ],
    "Bowl": [
        ("kitchen", "counter", 3.0),
        ("kitchen", "table", 2.0),
        ("kitchen", "shelf", 1.0),
        ("living_room", "table", 1.0),
        ("living_room", "counter", 1.0),
    ],
    "GarbageCan": [
        ("kitchen", "floor", 4.0),
        ("bathroom", "floor", 2.0),
        ("office", "floor", 2.0),
        ("living_room", "floor", 0.5),
    ],
    "HousePlant": [
        ("living_room", "floor", 4.0),
        ("office", "floor", 1.0),
        ("bedroom", "floor", 1.0),
    ],
    "Laptop": [
        ("office", "desk", 4.0),
        ("bedroom", "desk", 3.0),
        ("living_room", "table", 1.0),
        ("living_room", "desk", 2.0),
        ("kitchen", "table", 1.0),
        ("bedroom", "dresser", 0.5),
    ],
    "Mug": [
        ("kitchen", "counter", 3.0),
        ("kitchen", "table", 2.0),
        ("office", "desk", 2.0),
        ("living_room", "table", 1.0),
        ("living_room", "counter", 1.0),
    ],
    "SprayBottle": [
        ("kitchen", "counter", 3.0),
        ("bathroom", "counter", 3.0),
        ("bathroom", "shelf", 2.0),
        ("living_room", "counter", 1.0),
    ],
    "Television": [
        ("living_room", "tv_stand", 6.0),
        ("bedroom", "dresser", 2.0),
        ("bedroom", "tv_stand", 2.0),
        ("office", "shelf", 0.2),
    ],
    "Vase": [
        ("living_room", "shelf", 2.0),
        ("living_room", "table", 2.0),
        ("living_room", "tv_stand", 2.0),
        ("bedroom", "dresser", 1.0),
        ("kitchen", "table", 1.0),
        ("office", "shelf", 1.0),
    ],
}
#: Categories that only ever stand on the floor.
FLOOR_CATEGORIES: tuple[str, ...] = tuple(
    c for c, pri in PLACEMENT_PRIORS.items() if all(s == "floor" for _, s, _ in pri)
)
#: The order targets are placed in, roughly largest first so the big ones still find room.
TARGET_ORDER: tuple[str, ...] = (
    "Television",
    "Laptop",
    "GarbageCan",
    "HousePlant",
    "BasketBall",
    "BaseballBat",
    "Vase",
    "AlarmClock",
    "Bowl",
    "SprayBottle",
    "Mug",
    "Apple",
)
assert sorted(TARGET_ORDER) == sorted(TARGET_CATEGORIES) == sorted(PLACEMENT_PRIORS)
