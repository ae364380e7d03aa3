"""Top-down map images of a scene (occupancy, rooms, targets) for videos and data set figures."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vista_mani.envs.geometry import scene_geometry
from vista_mani.envs.presets import AGENT_RADIUS, CAMERA_HEIGHT
from vista_mani.envs.scenes.catalog import get_scene

_ROOM_TINT = {
    "living_room": (236, 226, 205),
    "kitchen": (214, 232, 214),
    "bedroom": (222, 214, 236),
    "office": (210, 226, 238),
    "bathroom": (206, 236, 238),
}


@dataclass(frozen=True)
class TopDown:
    """An RGB map (row 0 = max y, so north is up) and its world -> pixel mapping."""

    image: np.ndarray
    origin: tuple[float, float]
    res: float
    scale: int

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) world x, y -> (N, 2) pixel (col, row) floats."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        h = self.image.shape[0]
        col = (xy[:, 0] - self.origin[0]) / self.res * self.scale
        row = h - (xy[:, 1] - self.origin[1]) / self.res * self.scale
        return np.stack([col, row], axis=1)


@lru_cache(maxsize=16)
def topdown_map(
    scene_id: str,
    scale: int = 2,
    agent_radius: float = AGENT_RADIUS,
    camera_height: float = CAMERA_HEIGHT,
) -> TopDown:
    """Rooms tinted by type, obstacles dark grey, non-navigable free space light grey."""
    scene = get_scene(scene_id)
    geom = scene_geometry(scene.to_json(), agent_radius, camera_height)
    h, w = geom.frame.shape
    img = np.full((h, w, 3), 255, dtype=np.uint8)
    centers = geom.frame.to_world(np.stack(np.mgrid[0:h, 0:w], axis=-1).reshape(-1, 2)).reshape(
        h, w, 2
    )
    for room in scene.rooms:
        x0, y0, x1, y1 = room.bounds
        m = (
            (centers[..., 0] >= x0)
            & (centers[..., 0] <= x1)
            & (centers[..., 1] >= y0)
            & (centers[..., 1] <= y1)
        )
        img[m] = _ROOM_TINT.get(room.type, (230, 230, 230))
    img[~geom.navigable & ~geom.occupied] = (200, 200, 200)
    img[geom.occupied] = (90, 90, 90)
    img = img[::-1]  # row 0 = max y
    img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    return TopDown(image=img, origin=geom.frame.origin, res=geom.frame.res, scale=scale)
