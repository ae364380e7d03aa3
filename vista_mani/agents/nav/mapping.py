"""Egocentric mapping from the agent's own sensors: dead-reckoned pose + depth -> 2-D grid.

Nothing here reads privileged observations. The map frame is the agent's body frame at the start of
the episode (x forward, y left, z up, yaw counter-clockwise from +x, metres / degrees), so the start
pose is (0, 0, 0) and the pose is integrated from the discrete actions (MoveAhead 0.25 m, turns of
30 degrees). The simulator's motion is exact, so dead reckoning is exact as long as failed moves are
recognised: a blocked MoveAhead leaves the agent (and therefore the rendered frame) exactly where it
was, so "the depth and RGB images did not change after MoveAhead" means "blocked".

Grid: ``cell_size`` 0.05 m by default (the simulator's own navigability grid is 5 cm; with the
0.18 m agent radius a coarser grid loses too much of the 0.9-1.1 m doorways and furniture gaps),
``size_m`` 30 m square centred on the start, so any apartment up to 15 x 15 m fits wherever the agent
starts in it. Row = y, column = x (as in :class:`vista_mani.envs.geometry.GridFrame`).

Per frame (:meth:`OccupancyMap.integrate`):

- depth pixels are back-projected with the intrinsics (pixel centres at u + 0.5) and ``camera_pose``
  (camera -> body; it carries the 0.88 m camera height and the tilt) and moved into the map frame;
- points within ``floor_height`` of the floor mark their cell *free*; points between
  ``obstacle_min_height`` and ``obstacle_max_height`` mark it *occupied* (the simulator blocks any
  overhang below the 2.7 m ceiling, hence the 2.0 m default rather than CoW's 1.6 m); the ceiling is
  ignored;
- free space is carved between the camera and the first obstacle: points are binned by azimuth
  around the camera; within each bin, cells nearer than the nearest obstacle (and not farther than
  the farthest floor / obstacle point) are free. This also fills the floor right in front of the
  agent that a level camera cannot see, without carving through low furniture into what lies behind.

Occupied evidence always wins over free evidence (the scene is static and the depth is exact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vista_mani.envs.actions import MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT


@dataclass(frozen=True)
class MapConfig:
    """Grid geometry and the height bands that separate floor from obstacles (metres)."""

    cell_size: float = 0.05
    size_m: float = 30.0
    floor_height: float = 0.04
    obstacle_min_height: float = 0.06
    obstacle_max_height: float = 2.0
    max_range: float = 8.0
    pixel_stride: int = 2
    """Back-project every ``pixel_stride``-th pixel in each direction (speed; 2 still gives ~12k
    points at 224x224, several per cell at 5 m)."""
    carve_bin_deg: float = 0.5
    """Smallest azimuth bin; widened to 1.5 sampled pixel columns when those are coarser."""
    carve_margin: float = 0.05
    """Free carving stops this far before the first obstacle of a bin."""

    @property
    def n(self) -> int:
        return int(math.ceil(self.size_m / self.cell_size))


@dataclass(frozen=True)
class Pose2D:
    """Body pose in the start frame: position (m) and yaw (deg, CCW from +x, in [0, 360))."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw)


def apply_action(
    pose: Pose2D, action: int, step_size: float = 0.25, rotate_deg: float = 30.0
) -> Pose2D:
    """The pose after ``action`` succeeded (MoveAhead moves, turns turn, everything else stays)."""
    if action == MOVE_AHEAD:
        return Pose2D(
            round(pose.x + step_size * math.cos(pose.yaw_rad), 9),
            round(pose.y + step_size * math.sin(pose.yaw_rad), 9),
            pose.yaw,
        )
    if action == ROTATE_LEFT:
        return Pose2D(pose.x, pose.y, (pose.yaw + rotate_deg) % 360.0)
    if action == ROTATE_RIGHT:
        return Pose2D(pose.x, pose.y, (pose.yaw - rotate_deg) % 360.0)
    return pose


def frames_identical(a: dict, b: dict) -> bool:
    """Whether two observations show exactly the same frame (depth, and RGB when both have it)."""
    da = np.asarray(a["depth"], dtype=np.float32)
    db = np.asarray(b["depth"], dtype=np.float32)
    if da.shape != db.shape or np.max(np.abs(da - db), initial=0.0) > 1e-4:
        return False
    if "rgb" in a and "rgb" in b:
        ra, rb = np.asarray(a["rgb"]), np.asarray(b["rgb"])
        return ra.shape == rb.shape and bool(np.array_equal(ra, rb))
    return True


class PoseTracker:
    """Dead reckoning of the discrete actions, with blocked-MoveAhead detection from the frames.

    Call :meth:`update` once per observation with the action that led to it (``None`` for the first
    observation). A MoveAhead after which depth and RGB are unchanged was blocked: the pose stays.
    """

    def __init__(self, step_size: float = 0.25, rotate_deg: float = 30.0) -> None:
        self.step_size = float(step_size)
        self.rotate_deg = float(rotate_deg)
        self.reset()

    def reset(self) -> None:
        self.pose = Pose2D()
        self.last_move_blocked = False
        self._last_obs: dict | None = None

    def update(self, action: int | None, observation: dict) -> Pose2D:
        self.last_move_blocked = False
        if action is not None and self._last_obs is not None:
            if action == MOVE_AHEAD and frames_identical(self._last_obs, observation):
                self.last_move_blocked = True
            else:
                self.pose = apply_action(self.pose, action, self.step_size, self.rotate_deg)
        self._last_obs = {
            "depth": np.array(observation["depth"], dtype=np.float32, copy=True),
            **({"rgb": np.array(observation["rgb"], copy=True)} if "rgb" in observation else {}),
        }
        return self.pose


def backproject(
    depth: np.ndarray,
    intrinsics: np.ndarray,
    camera_pose: np.ndarray,
    stride: int = 1,
    mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame points (N, 3) of the valid depth pixels (depth > 0, and ``mask`` if given).

    Returns ``(points, pixels)``, ``pixels`` (N, 2) as (row, col). Depth is the OpenCV z-depth.
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim == 3:
        depth = depth[..., 0]
    K = np.asarray(intrinsics, dtype=np.float64)
    T = np.asarray(camera_pose, dtype=np.float64)
    d = depth[::stride, ::stride]
    valid = d > 0
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)[::stride, ::stride]
    vi, ui = np.nonzero(valid)
    z = d[vi, ui].astype(np.float64)
    v = vi * stride
    u = ui * stride
    x = (u + 0.5 - K[0, 2]) / K[0, 0] * z
    y = (v + 0.5 - K[1, 2]) / K[1, 1] * z
    pts = (T[:3, :3] @ np.stack([x, y, z]) + T[:3, 3:4]).T
    return pts, np.stack([v, u], axis=1)


def body_to_map(points: np.ndarray, pose: Pose2D) -> np.ndarray:
    """Body-frame points (N, 3) -> map frame (N, 3) for a body at ``pose`` (z unchanged)."""
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    out = np.empty_like(points, dtype=np.float64)
    out[:, 0] = pose.x + c * points[:, 0] - s * points[:, 1]
    out[:, 1] = pose.y + s * points[:, 0] + c * points[:, 1]
    out[:, 2] = points[:, 2]
    return out


def grid_origin(n: int, cell_size: float) -> tuple[float, float]:
    """Map metres of the corner of an ``n x n`` grid whose centre cell holds the start (0, 0)."""
    return (-(n // 2 + 0.5) * cell_size, -(n // 2 + 0.5) * cell_size)


def xy_to_cell(xy: np.ndarray, origin: tuple[float, float], cell_size: float) -> np.ndarray:
    """Map metres (..., 2) -> integer (row, col) (..., 2) of a grid at ``origin``; may lie outside."""
    xy = np.asarray(xy, dtype=np.float64)
    col = np.floor((xy[..., 0] - origin[0]) / cell_size).astype(np.int64)
    row = np.floor((xy[..., 1] - origin[1]) / cell_size).astype(np.int64)
    return np.stack([row, col], axis=-1)


def cell_to_xy(rc: np.ndarray, origin: tuple[float, float], cell_size: float) -> np.ndarray:
    """Cell (row, col) (..., 2) -> map metres of the cell centre (..., 2)."""
    rc = np.asarray(rc, dtype=np.float64)
    return np.stack(
        [origin[0] + (rc[..., 1] + 0.5) * cell_size, origin[1] + (rc[..., 0] + 0.5) * cell_size],
        axis=-1,
    )


class OccupancyMap:
    """Occupied / free / explored grid in the start frame (goal evidence lives in
    :mod:`.goal_map`).

    Arrays (``n x n``, row = y, col = x): ``occ_hits`` (obstacle points seen per cell), ``free``
    (floor seen or carved), ``blocked`` (cells marked in front of failed moves), ``visited`` (cells
    the agent's centre has been in: navigable for certain).
    """

    def __init__(self, config: MapConfig | None = None) -> None:
        self.config = config or MapConfig()
        n = self.config.n
        self.n = n
        cs = self.config.cell_size
        self.origin = grid_origin(n, cs)
        self.occ_hits = np.zeros((n, n), dtype=np.int32)
        self.free = np.zeros((n, n), dtype=bool)
        self.blocked = np.zeros((n, n), dtype=bool)
        self.visited = np.zeros((n, n), dtype=bool)
        self.bbox = [n, n, -1, -1]  # r0, c0, r1, c1 of everything observed (inclusive)

    # ------------------------------------------------------------- coordinates
    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Map metres (..., 2) -> integer (row, col) (..., 2); may lie outside the grid."""
        return xy_to_cell(xy, self.origin, self.config.cell_size)

    def to_xy(self, rc: np.ndarray) -> np.ndarray:
        """Cell (row, col) (..., 2) -> map metres of the cell centre (..., 2)."""
        return cell_to_xy(rc, self.origin, self.config.cell_size)

    def inside(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc)
        return (rc[..., 0] >= 0) & (rc[..., 0] < self.n) & (rc[..., 1] >= 0) & (rc[..., 1] < self.n)

    # ------------------------------------------------------------------ views
    @property
    def occupied(self) -> np.ndarray:
        return (self.occ_hits > 0) | self.blocked

    @property
    def known_free(self) -> np.ndarray:
        return self.free & ~self.occupied

    @property
    def explored(self) -> np.ndarray:
        return self.free | self.occupied

    @property
    def unknown(self) -> np.ndarray:
        return ~self.explored

    def _grow_bbox(self, rc: np.ndarray) -> None:
        if len(rc) == 0:
            return
        lo, hi = rc.min(axis=0), rc.max(axis=0)
        b = self.bbox
        self.bbox = [
            min(b[0], int(lo[0])),
            min(b[1], int(lo[1])),
            max(b[2], int(hi[0])),
            max(b[3], int(hi[1])),
        ]

    # ------------------------------------------------------------ integration
    def mark_free_disc(self, xy: tuple[float, float], radius: float) -> None:
        """The agent's own footprint is free by definition."""
        cs = self.config.cell_size
        rc0 = self.to_cell(np.array(xy))
        k = int(math.ceil(radius / cs))
        dr, dc = np.mgrid[-k : k + 1, -k : k + 1]
        keep = (dr * cs) ** 2 + (dc * cs) ** 2 <= radius**2
        rc = np.stack([dr[keep] + rc0[0], dc[keep] + rc0[1]], axis=1)
        rc = rc[self.inside(rc)]
        self.free[rc[:, 0], rc[:, 1]] = True
        self._grow_bbox(rc)

    def mark_visited(self, a: tuple[float, float], b: tuple[float, float] | None = None) -> None:
        """The agent stood at ``a`` (and moved in a straight line from ``b``): those cells are
        navigable whatever the inflated map says."""
        b = a if b is None else b
        length = math.hypot(a[0] - b[0], a[1] - b[1])
        n = max(2, int(math.ceil(length / (self.config.cell_size / 4))) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts = np.asarray(b, dtype=np.float64) + t * (np.asarray(a) - np.asarray(b))
        rc = self.to_cell(pts)
        rc = rc[self.inside(rc)]
        self.visited[rc[:, 0], rc[:, 1]] = True

    def integrate(
        self, depth: np.ndarray, intrinsics: np.ndarray, camera_pose: np.ndarray, pose: Pose2D
    ) -> None:
        """Add one depth frame taken at body pose ``pose``."""
        cfg = self.config
        body, _ = backproject(depth, intrinsics, camera_pose, stride=cfg.pixel_stride)
        cam_xy = body_to_map(np.asarray(camera_pose, dtype=np.float64)[None, :3, 3], pose)[0, :2]
        if len(body) == 0:
            return
        pts = body_to_map(body, pose)
        rel = pts[:, :2] - cam_xy
        rng = np.hypot(rel[:, 0], rel[:, 1])
        near = rng <= cfg.max_range
        pts, rel, rng = pts[near], rel[near], rng[near]
        z = pts[:, 2]
        is_floor = np.abs(z) <= cfg.floor_height
        is_obst = (z >= cfg.obstacle_min_height) & (z <= cfg.obstacle_max_height)
        rc = self.to_cell(pts[:, :2])
        ok = self.inside(rc)
        f = ok & is_floor
        self.free[rc[f, 0], rc[f, 1]] = True
        o = ok & is_obst
        np.add.at(self.occ_hits, (rc[o, 0], rc[o, 1]), 1)
        self._grow_bbox(rc[f | o])
        # bins at least 1.5 pixel columns wide, so that none inside the view stays empty
        fx = float(np.asarray(intrinsics, dtype=np.float64)[0, 0])
        bin_deg = max(cfg.carve_bin_deg, 1.5 * math.degrees(cfg.pixel_stride / fx))
        self._carve(cam_xy, rel, rng, is_floor, is_obst, bin_deg)

    def _carve(
        self,
        cam_xy: np.ndarray,
        rel: np.ndarray,
        rng: np.ndarray,
        is_floor: np.ndarray,
        is_obst: np.ndarray,
        bin_deg: float,
    ) -> None:
        """Free every cell nearer the camera than the first obstacle in its azimuth bin."""
        cfg = self.config
        nb = int(round(360.0 / bin_deg))
        az = np.arctan2(rel[:, 1], rel[:, 0])
        b = (np.floor((az + math.pi) / (2 * math.pi) * nb).astype(np.int64)) % nb
        first_obst = np.full(nb, np.inf)
        np.minimum.at(first_obst, b[is_obst], rng[is_obst])
        farthest = np.zeros(nb)
        sel = is_floor | is_obst
        np.maximum.at(farthest, b[sel], rng[sel])
        limit = np.minimum(first_obst - cfg.carve_margin, farthest)
        if not np.any(limit > 0):
            return
        cs = cfg.cell_size
        reach = float(np.max(limit))
        c0 = self.to_cell(cam_xy)
        k = int(math.ceil(reach / cs)) + 1
        r_lo, r_hi = max(0, c0[0] - k), min(self.n, c0[0] + k + 1)
        q_lo, q_hi = max(0, c0[1] - k), min(self.n, c0[1] + k + 1)
        rows = np.arange(r_lo, r_hi)
        cols = np.arange(q_lo, q_hi)
        cy = self.origin[1] + (rows + 0.5) * cs - cam_xy[1]
        cx = self.origin[0] + (cols + 0.5) * cs - cam_xy[0]
        dy, dx = np.meshgrid(cy, cx, indexing="ij")
        d = np.hypot(dx, dy)
        cb = (np.floor((np.arctan2(dy, dx) + math.pi) / (2 * math.pi) * nb).astype(np.int64)) % nb
        carve = d < limit[cb]
        if np.any(carve):
            self.free[r_lo:r_hi, q_lo:q_hi] |= carve
            rr, qq = np.nonzero(carve)
            self._grow_bbox(np.stack([rr + r_lo, qq + q_lo], axis=1))

    def mark_blocked_ahead(
        self, pose: Pose2D, distance: float = 0.3, half_width: float = 0.1
    ) -> None:
        """A MoveAhead from ``pose`` failed: something the camera missed is in front; mark a short bar
        of cells across the heading ``distance`` m ahead so the planner routes around it."""
        cs = self.config.cell_size
        c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        offs = np.arange(-half_width, half_width + 1e-9, cs / 2)
        xs = pose.x + distance * c - offs * s
        ys = pose.y + distance * s + offs * c
        rc = self.to_cell(np.stack([xs, ys], axis=1))
        rc = rc[self.inside(rc)]
        self.blocked[rc[:, 0], rc[:, 1]] = True

    def crop_bounds(
        self, margin_cells: int, extra: np.ndarray | None = None
    ) -> tuple[int, int, int, int]:
        """(r0, r1, c0, c1), end-exclusive, of the observed area (plus ``extra`` cells) with a margin."""
        r0, c0, r1, c1 = self.bbox
        if extra is not None and len(extra):
            e = np.asarray(extra).reshape(-1, 2)
            r0, c0 = min(r0, int(e[:, 0].min())), min(c0, int(e[:, 1].min()))
            r1, c1 = max(r1, int(e[:, 0].max())), max(c1, int(e[:, 1].max()))
        if r1 < r0:
            mid = self.n // 2
            r0 = r1 = c0 = c1 = mid
        return (
            max(0, r0 - margin_cells),
            min(self.n, r1 + margin_cells + 1),
            max(0, c0 - margin_cells),
            min(self.n, c1 + margin_cells + 1),
        )
