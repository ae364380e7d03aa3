"""ManiSkill conventions the navigation envs follow for plain gym users: partial resets of batched
sub-envs and the human render camera behind ``render_mode="rgb_array"`` (RecordEpisode's default).

Partial resets (``reset(options={"env_idx": [...]})``): ManiSkill cannot rebuild one sub-scene
alone (``reconfigure`` with a partial ``env_idx`` is an error), so a partially reset sub-env keeps
its apartment: a given episode must be in it, a drawn one is drawn among the split's episodes in
it. The other sub-envs keep their episodes and states. Pure python, so the bookkeeping is tested
without a GPU.

The render camera looks straight down from :data:`RENDER_HEIGHT` above the agent, mounted on the
agent's translation-only link (the view follows the agent, north up). The apartments have
ceilings (the 90 deg nav camera must not see the void above the walls), and from above a ceiling
is all a camera sees: a white square on the grey background. The camera's near plane therefore
lies just below the ceilings (:data:`RENDER_CLIP_Z`), so the rooms show, walls cut open at that
height. The agent has no visual (it must never show in its own camera), so
:func:`draw_agent_marker` paints a heading triangle at the image centre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

RENDER_CAMERA_UID = "render_camera"
RENDER_HEIGHT = 20.0
"""Metres above the floor: high, so that the walls (2.7 m) barely lean in the perspective view."""
RENDER_CLIP_Z = 2.6
"""The near plane's height (m): ceilings (2.70-2.72 m) above it are clipped."""
RENDER_VIEW_HALF_WIDTH = 4.0
"""Half the floor width (m) the render camera shows around the agent."""
RENDER_SIZE = 512
MARKER_RADIUS = 0.3
"""Metres from the marker's centre to its tip (the agent's radius is 0.18 m)."""
MARKER_COLOR = (220, 30, 30)


def reset_indices(env_idx, num_envs: int) -> list[int]:
    """The sub-envs a reset names (``options["env_idx"]``; all when None), each in range once."""
    if env_idx is None:
        return list(range(num_envs))
    if hasattr(env_idx, "tolist"):
        env_idx = env_idx.tolist()
    idx = [int(i) for i in np.asarray(env_idx).reshape(-1)]
    bad = [i for i in idx if not 0 <= i < num_envs]
    if bad or len(set(idx)) != len(idx):
        raise ValueError(
            f"reset: options['env_idx'] = {idx} must name distinct sub-envs in range({num_envs})"
        )
    return idx


def check_seed(seed, num_envs: int) -> None:
    """ManiSkill's ``reset(seed=...)``: None, an int, or a list of one seed or of one per sub-env
    (indexed by sub-env, also on a partial reset); refuse other lengths in one line."""
    if seed is not None and np.iterable(seed) and len(list(seed)) not in (1, num_envs):
        raise ValueError(
            f"reset: seed has {len(list(seed))} values for num_envs={num_envs}; give an int, "
            f"one seed, or one per sub-env (sub-env i takes seed[i], also with options['env_idx'])"
        )


def _env_seed(seed, i: int):
    """Sub-env ``i``'s seed: ``seed[i]`` of a per-sub-env list, the one seed of a 1-list."""
    if seed is None or not np.iterable(seed):
        return seed
    seq = list(seed)
    if len(seq) != 1 and i >= len(seq):
        raise ValueError(
            f"reset: seed has {len(seq)} values, none for sub-env {i} (see check_seed)"
        )
    return seq[0] if len(seq) == 1 else seq[i]


def draw_episodes(
    episodes: Sequence[dict],
    seed,
    env_indices: Sequence[int],
    stride: int,
    scenes: Sequence[str | None] | None = None,
    num_envs: int | None = None,
) -> list[dict]:
    """One episode per sub-env in ``env_indices``: sub-env ``i`` draws with ``seed + i * stride``
    (``seed`` an int, None, one seed, or one per sub-env: see :func:`check_seed`, checked against
    ``num_envs`` when given), among the episodes in ``scenes[k]`` where that is not None (a
    partial reset keeps the sub-scene's apartment)."""
    if num_envs is not None:
        check_seed(seed, num_envs)
    out = []
    for k, i in enumerate(env_indices):
        env_seed = _env_seed(seed, i)
        rng = np.random.default_rng(None if env_seed is None else int(env_seed) + stride * i)
        scene = None if scenes is None else scenes[k]
        pool = episodes if scene is None else [e for e in episodes if e["scene"] == scene]
        if not pool:
            raise ValueError(
                f"reset: sub-env {i} keeps scene {scene!r} on a partial reset, and the split has "
                "no episode in it; reset all sub-envs instead"
            )
        out.append(pool[int(rng.integers(len(pool)))])
    return out


def check_partial_scenes(
    episodes: Sequence[dict], env_indices: Sequence[int], loaded: Sequence[str]
) -> None:
    """A partial reset cannot change a sub-env's scene: refuse an episode in another one."""
    for i, ep in zip(env_indices, episodes, strict=True):
        if ep["scene"] != loaded[i]:
            raise ValueError(
                f"reset: episode {ep.get('id')!r} is in scene {ep['scene']!r}, but sub-env {i} has "
                f"{loaded[i]!r} and a partial reset (options['env_idx']) cannot rebuild one "
                "sub-scene; reset all sub-envs to change scenes"
            )


def replace_at(items: list, env_indices: Sequence[int], new: Sequence) -> list:
    """``items`` with ``items[i]`` replaced by ``new[k]`` for the k-th index ``i`` (a copy)."""
    out = list(items)
    for i, v in zip(env_indices, new, strict=True):
        out[i] = v
    return out


def render_camera_matrix() -> np.ndarray:
    """The render camera's pose on its mount (SAPIEN camera frame: x forward, y left, z up):
    :data:`RENDER_HEIGHT` up, looking down, image up = world +y, image right = world +x."""
    m = np.eye(4)
    m[:3, 0] = (0.0, 0.0, -1.0)  # forward: down
    m[:3, 1] = (-1.0, 0.0, 0.0)  # left: -x
    m[:3, 2] = (0.0, 1.0, 0.0)  # up: +y
    m[:3, 3] = (0.0, 0.0, RENDER_HEIGHT)
    return m


def render_camera_fov() -> float:
    """Vertical = horizontal field of view (rad) showing :data:`RENDER_VIEW_HALF_WIDTH` on the floor."""
    return 2.0 * math.atan(RENDER_VIEW_HALF_WIDTH / RENDER_HEIGHT)


def draw_agent_marker(image: np.ndarray, yaws_deg: Sequence[float]) -> np.ndarray:
    """Paint a triangle pointing along each sub-env's yaw (deg, CCW from +x) at the centre of
    ``image`` (N, H, W, 3) uint8, the render camera's view (a copy)."""
    img = np.array(image, copy=True)
    n, h, w = img.shape[:3]
    px = MARKER_RADIUS / RENDER_VIEW_HALF_WIDTH * (w / 2.0)  # metres -> pixels at the floor
    cols, rows = np.meshgrid(np.arange(w) + 0.5 - w / 2.0, np.arange(h) + 0.5 - h / 2.0)
    for i, yaw in enumerate(list(yaws_deg)[:n]):
        a = math.radians(float(yaw))
        d = np.array([math.cos(a), -math.sin(a)])  # image (col, row): +y world is up
        p = np.array([-d[1], d[0]])
        tri = [px * d, -0.6 * px * d + 0.6 * px * p, -0.6 * px * d - 0.6 * px * p]
        inside = np.ones((h, w), dtype=bool)
        for k in range(3):
            (x0, y0), (x1, y1) = tri[k], tri[(k + 1) % 3]
            side = (x1 - x0) * (rows - y0) - (y1 - y0) * (cols - x0)
            inside &= side >= 0 if _ccw(tri) else side <= 0
        img[i][inside] = MARKER_COLOR
    return img


def _ccw(tri) -> bool:
    (x0, y0), (x1, y1), (x2, y2) = tri
    return (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) > 0
