"""Per-episode videos (``--video``): the agent's RGB view beside a top-down map.

The map comes from ``vista_mani.envs.topdown.topdown_map(scene_id)``, an object with ``.image``
(uint8, H x W x 3) and ``.world_to_pixel(xy) -> (N, 2)`` mapping world (x, y) metres to pixel
(column, row). On it each frame draws the episode's shortest path (blue), the target (red ring),
the trajectory so far (orange) and the agent with its heading (green). Frames are streamed to
``imageio``'s ffmpeg writer, so memory does not grow with the episode length.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

PATH_COLOR = (60, 110, 255)
TARGET_COLOR = (230, 30, 30)
TRAJ_COLOR = (255, 150, 0)
AGENT_COLOR = (20, 200, 60)
_BLOCK = 16  # ffmpeg macro block size: frame sides are padded to a multiple of it


def _pad_to_block(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    ph, pw = (-h) % _BLOCK, (-w) % _BLOCK
    if ph or pw:
        img = np.pad(img, ((0, ph), (0, pw), (0, 0)), constant_values=0)
    return img


def _resize(img: np.ndarray, height: int) -> tuple[np.ndarray, float]:
    import cv2

    h, w = img.shape[:2]
    scale = height / float(h)
    width = max(1, int(round(w * scale)))
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA), scale


def _as_rgb(img: Any) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.shape[2] == 4:
        a = a[..., :3]
    if a.dtype != np.uint8:
        a = np.clip(a * (255.0 if a.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


class MapPainter:
    """Draws one episode's overlays on a top-down map, scaled to ``height`` pixels."""

    def __init__(self, topdown: Any, height: int, episode: dict) -> None:
        base = _as_rgb(topdown.image)
        self.base, self.scale = _resize(base, height)
        self.topdown = topdown
        sp = episode.get("shortest_path") or []
        self.path_px = self._px([[p["x"], p["y"]] for p in sp]) if sp else None
        tp = episode.get("target_position")
        self.target_px = self._px([tp[:2]])[0] if tp is not None else None
        self.traj: list[tuple[int, int]] = []

    def _px(self, xy: Sequence[Sequence[float]]) -> np.ndarray:
        pts = np.asarray(self.topdown.world_to_pixel(np.asarray(xy, dtype=np.float64)), dtype=float)
        return np.round(pts.reshape(-1, 2) * self.scale).astype(np.int32)

    def draw(self, pose: Sequence[float] | None) -> np.ndarray:
        import cv2

        img = self.base.copy()
        r = max(2, img.shape[0] // 60)
        if self.path_px is not None and len(self.path_px) > 1:
            cv2.polylines(img, [self.path_px.reshape(-1, 1, 2)], False, PATH_COLOR, 2, cv2.LINE_AA)
        if pose is not None:
            p = tuple(int(v) for v in self._px([pose[:2]])[0])
            if not self.traj or self.traj[-1] != p:
                self.traj.append(p)
        if len(self.traj) > 1:
            pts = np.asarray(self.traj, dtype=np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], False, TRAJ_COLOR, 2, cv2.LINE_AA)
        if self.target_px is not None:
            cv2.circle(
                img, tuple(int(v) for v in self.target_px), r + 2, TARGET_COLOR, 2, cv2.LINE_AA
            )
        if pose is not None and self.traj:
            c = self.traj[-1]
            yaw = math.radians(float(pose[3]))
            tip_world = [pose[0] + 0.4 * math.cos(yaw), pose[1] + 0.4 * math.sin(yaw)]
            tip = tuple(int(v) for v in self._px([tip_world])[0])
            cv2.circle(img, c, r, AGENT_COLOR, -1, cv2.LINE_AA)
            cv2.arrowedLine(img, c, tip, AGENT_COLOR, 2, cv2.LINE_AA, tipLength=0.4)
        return img


def _column(panels: Sequence[tuple[str, np.ndarray]], height: int) -> np.ndarray:
    """Small labelled panels (a policy's own images: imagination, attention) stacked to ``height``."""
    import cv2

    side = max(16, height // max(1, len(panels)))
    tiles = []
    for label, img in panels:
        a = np.asarray(img)
        if a.ndim == 2:  # a [0, 1] map: colour it
            a = cv2.applyColorMap((np.clip(a, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_MAGMA)
            a = a[..., ::-1]
        a = cv2.resize(_as_rgb(a), (side, side), interpolation=cv2.INTER_NEAREST)
        cv2.putText(a, label, (2, 10), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (255, 255, 0), 1, cv2.LINE_AA)
        tiles.append(a)
    col = np.concatenate(tiles, axis=0)[:height]
    if col.shape[0] < height:
        col = np.concatenate([col, np.zeros((height - col.shape[0], side, 3), np.uint8)], axis=0)
    return col


def compose_frame(
    rgb: np.ndarray,
    map_img: np.ndarray | None,
    caption: str | None = None,
    panels: Sequence[tuple[str, np.ndarray]] | None = None,
    lines: Sequence[str] | None = None,
) -> np.ndarray:
    """RGB view on the left, map on the right (same height), then the policy's own ``panels`` in a
    column; the caption and the policy's text ``lines`` below. Padded for ffmpeg."""
    import cv2

    view = _as_rgb(rgb)
    parts = [view]
    if map_img is not None:
        if map_img.shape[0] != view.shape[0]:
            map_img, _ = _resize(map_img, view.shape[0])
        parts.append(np.full((view.shape[0], 4, 3), 255, np.uint8))
        parts.append(map_img)
    if panels:
        parts.append(np.full((view.shape[0], 4, 3), 255, np.uint8))
        parts.append(_column(panels, view.shape[0]))
    frame = np.concatenate(parts, axis=1)
    texts = ([caption] if caption else []) + list(lines or [])
    if texts:
        row = max(18, view.shape[0] // 12)
        bar = np.zeros((row * len(texts), frame.shape[1], 3), np.uint8)
        scale = row / 30.0
        for i, t in enumerate(texts):
            origin = (4, int(row * (i + 0.75)))
            white = (255, 255, 255)
            font = cv2.FONT_HERSHEY_SIMPLEX
            cv2.putText(bar, t[:160], origin, font, scale, white, 1, cv2.LINE_AA)
        frame = np.concatenate([frame, bar], axis=0)
    return _pad_to_block(frame)


class EpisodeVideo:
    """Streams one episode to ``path`` (mp4, H.264 via imageio-ffmpeg).

    ``add(rgb, pose, caption)`` once for the start and once per step; ``close()`` finishes the file
    (written to a temporary name and renamed, so an interrupted episode leaves no broken mp4).
    ``topdown`` may be ``None`` (the map panel is then left out).
    """

    def __init__(self, path: str | os.PathLike, episode: dict, topdown: Any | None, fps: int = 8):
        self._shape: tuple[int, ...] | None = None
        self.path = Path(path)
        self.episode = episode
        self.topdown = topdown
        self.fps = int(fps)
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self._writer = None
        self._painter: MapPainter | None = None
        self.frames = 0

    def add(
        self,
        rgb: np.ndarray,
        pose: Sequence[float] | None,
        caption: str | None = None,
        panels: Sequence[tuple[str, np.ndarray]] | None = None,
        lines: Sequence[str] | None = None,
    ) -> None:
        import imageio.v2 as imageio

        view = _as_rgb(rgb)
        if self._painter is None and self.topdown is not None:
            self._painter = MapPainter(self.topdown, view.shape[0], self.episode)
        map_img = self._painter.draw(pose) if self._painter is not None else None
        frame = compose_frame(view, map_img, caption, panels, lines)
        if self._shape is None:
            self._shape = frame.shape
        elif frame.shape != self._shape:  # ffmpeg needs one size: pad or crop to the first frame
            fixed = np.zeros(self._shape, np.uint8)
            h, w = min(frame.shape[0], self._shape[0]), min(frame.shape[1], self._shape[1])
            fixed[:h, :w] = frame[:h, :w]
            frame = fixed
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = imageio.get_writer(
                self._tmp,
                format="FFMPEG",
                mode="I",
                fps=self.fps,
                codec="libx264",
                quality=7,
                pixelformat="yuv420p",
                macro_block_size=_BLOCK,
                ffmpeg_log_level="error",
            )
        self._writer.append_data(frame)
        self.frames += 1

    def close(self) -> Path | None:
        """Finish the file; returns its path, or None when no frame was added."""
        if self._writer is None:
            return None
        self._writer.close()
        self._writer = None
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        if self._writer is not None:
            try:
                self._writer.close()
            finally:
                self._writer = None
                self._tmp.unlink(missing_ok=True)


def load_topdown(scene_id: str) -> Any | None:
    """The lead's top-down map for ``scene_id``, or ``None`` if ``vista_mani.envs.topdown`` is absent."""
    try:
        from vista_mani.envs.topdown import topdown_map
    except ImportError:
        return None
    return topdown_map(scene_id)
