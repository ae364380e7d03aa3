"""Scene geometry without a renderer: occupancy, navigability, geodesics, visibility (open3d).

Everything is derived from a :class:`~vista_mani.envs.scenes.spec.SceneSpec`:

* an open3d ``RaycastingScene`` over every instance's triangles (line of sight, depth-free visibility);
* an occupancy grid (``GRID_RES`` = 5 cm) made by casting vertical rays from above (2x2 rays per cell,
  ceilings ignored):
  a cell is occupied when the first hit is above ``FLOOR_EPS`` (furniture, walls, objects on the floor)
  or when nothing is hit (outside the apartment);
* the navigable mask: free cells farther than the agent radius from any occupied cell (Euclidean
  distance transform, scipy);
* geodesic distance fields to a goal region by fast marching (scikit-fmm) restricted to the navigable
  component; cells of other components are ``inf``.

The success region of an object-goal episode (:meth:`SceneGeometry.goal_region`) is the set of navigable
cells whose horizontal distance to the target's surface is below the success distance and from which an
unoccluded ray reaches the target from the camera height. The agent's start lattice is 0.25 m.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d
import skfmm
from scipy import ndimage
from scipy.spatial import cKDTree

from vista_mani.envs.episodes.schema import OBJECTNAV_SUCCESS_DISTANCE
from vista_mani.envs.presets import AGENT_RADIUS, CAMERA_HEIGHT
from vista_mani.envs.scenes.assets import meshes
from vista_mani.envs.scenes.spec import Instance, SceneSpec

MIN_TARGET_PIXELS_224 = 10
"""A target is "in view" with at least this many segmentation pixels at 224x224 (scaled by image area)."""
GRID_RES = 0.05
LATTICE = 0.25
FLOOR_EPS = 0.03
MARGIN = 0.5
SURFACE_SAMPLES_PER_M2 = 40000.0


def min_target_pixels(width: int, height: int) -> int:
    return max(1, int(math.ceil(MIN_TARGET_PIXELS_224 * width * height / (224.0 * 224.0))))


@dataclass(frozen=True)
class GridFrame:
    """Maps world (x, y) to grid (row, col): row = y, col = x."""

    origin: tuple[float, float]
    res: float
    shape: tuple[int, int]

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        col = np.floor((xy[..., 0] - self.origin[0]) / self.res).astype(int)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.res).astype(int)
        return np.stack([row, col], axis=-1)

    def to_world(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc, dtype=float)
        x = self.origin[0] + (rc[..., 1] + 0.5) * self.res
        y = self.origin[1] + (rc[..., 0] + 0.5) * self.res
        return np.stack([x, y], axis=-1)

    def inside(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc)
        return (
            (rc[..., 0] >= 0)
            & (rc[..., 0] < self.shape[0])
            & (rc[..., 1] >= 0)
            & (rc[..., 1] < self.shape[1])
        )


def sample_surface(
    vertices: np.ndarray, triangles: np.ndarray, density: float, seed: int = 0
) -> np.ndarray:
    """Deterministic area-weighted surface samples (plus the vertices) of a triangle mesh."""
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    n = int(min(200000, max(200, area.sum() * density)))
    rng = np.random.default_rng(seed)
    tri = (
        rng.choice(len(triangles), size=n, p=area / area.sum())
        if area.sum() > 0
        else np.zeros(0, int)
    )
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    pts = a[tri] + u[:, None] * (b[tri] - a[tri]) + v[:, None] * (c[tri] - a[tri])
    return np.concatenate([vertices, pts], axis=0)


class SceneGeometry:
    """Geometric queries on one scene. Build once per scene; all queries are pure and deterministic."""

    def __init__(
        self,
        scene: SceneSpec,
        agent_radius: float = AGENT_RADIUS,
        camera_height: float = CAMERA_HEIGHT,
    ):
        self.scene = scene
        self.agent_radius = float(agent_radius)
        self.camera_height = float(camera_height)
        self.raycast = o3d.t.geometry.RaycastingScene()
        # the occupancy rays come from above, so they must not see ceilings
        self._floor_plan = o3d.t.geometry.RaycastingScene()
        self.geom_to_instance: dict[int, int] = {}
        self._tri: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for idx, inst in enumerate(scene.instances):
            v, f = meshes.instance_triangles(inst)
            v = np.ascontiguousarray(v, dtype=np.float32)
            f = np.ascontiguousarray(f, dtype=np.uint32)
            gid = self.raycast.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f))
            if inst.category != "ceiling":
                self._floor_plan.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f))
            self.geom_to_instance[int(gid)] = idx
            self._tri[idx] = (v.astype(np.float64), f.astype(np.int64))
        self._gid_lut = np.full(max(self.geom_to_instance) + 2, -1, dtype=np.int64)
        for gid, idx in self.geom_to_instance.items():
            self._gid_lut[gid] = idx
        x0, y0, x1, y1 = scene.bounds
        origin = (x0 - MARGIN, y0 - MARGIN)
        shape = (
            int(math.ceil((y1 - y0 + 2 * MARGIN) / GRID_RES)),
            int(math.ceil((x1 - x0 + 2 * MARGIN) / GRID_RES)),
        )
        self.frame = GridFrame(origin, GRID_RES, shape)
        self.occupied = self._occupancy()
        clearance = ndimage.distance_transform_edt(~self.occupied) * GRID_RES
        self.clearance = clearance
        self.navigable = clearance > self.agent_radius
        self.components, _ = ndimage.label(self.navigable, structure=np.ones((3, 3)))
        """8-connected components of the navigable cells (label 0 = not navigable)."""
        self._samples: dict[int, np.ndarray] = {}
        self.goal_fields: dict[tuple[int, float, float], np.ndarray] = {}
        self._trees: dict[int, cKDTree] = {}

    # --------------------------------------------------------------- occupancy
    def _occupancy(self) -> np.ndarray:
        h, w = self.frame.shape
        rows, cols = np.mgrid[0:h, 0:w]
        occ = np.zeros((h, w), dtype=bool)
        top = self.scene.wall_height + 1.0
        for dr, dc in ((0.25, 0.25), (0.25, 0.75), (0.75, 0.25), (0.75, 0.75)):
            x = self.frame.origin[0] + (cols + dc) * GRID_RES
            y = self.frame.origin[1] + (rows + dr) * GRID_RES
            rays = np.zeros((h * w, 6), dtype=np.float32)
            rays[:, 0], rays[:, 1], rays[:, 2] = x.ravel(), y.ravel(), top
            rays[:, 5] = -1.0
            hit = self._floor_plan.cast_rays(o3d.core.Tensor(rays))
            t = hit["t_hit"].numpy()
            z = top - t
            occ |= ((~np.isfinite(t)) | (z > FLOOR_EPS)).reshape(h, w)
        return occ

    # ------------------------------------------------------------------ cells
    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        r, c = self.frame.to_cell(np.array([x, y]))
        return int(r), int(c)

    def is_navigable(self, x: float, y: float) -> bool:
        rc = self.frame.to_cell(np.array([x, y]))
        if not self.frame.inside(rc):
            return False
        return bool(self.navigable[rc[0], rc[1]])

    def navigable_at(self, xy: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`is_navigable` for points of shape (..., 2)."""
        rc = self.frame.to_cell(xy)
        ok = self.frame.inside(rc)
        out = np.zeros(ok.shape, dtype=bool)
        out[ok] = self.navigable[rc[ok][:, 0], rc[ok][:, 1]]
        return out

    def moves_allowed(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """Straight moves start (N, 2) -> end (N, 2) are allowed when every point along them is navigable.

        Points are checked every <= 1.25 cm (a quarter grid cell), so a move can never cross an inflated wall.
        """
        start = np.asarray(start, dtype=float).reshape(-1, 2)
        end = np.asarray(end, dtype=float).reshape(-1, 2)
        # the sample count depends only on the (rounded) longest move, so a move gets the same answer
        # whatever else is checked with it
        length = round(float(np.max(np.linalg.norm(end - start, axis=1), initial=0.0)), 6)
        n = max(2, int(math.ceil(length / (GRID_RES * 0.25))) + 1)
        t = np.linspace(0.0, 1.0, n)[None, :, None]
        pts = start[:, None, :] + t * (end - start)[:, None, :]
        return self.navigable_at(pts).all(axis=1)

    def move_allowed(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        return bool(self.moves_allowed(np.array([[x0, y0]]), np.array([[x1, y1]]))[0])

    def lookup_many(self, field: np.ndarray, xy: np.ndarray) -> np.ndarray:
        rc = self.frame.to_cell(xy)
        ok = self.frame.inside(rc)
        out = np.full(ok.shape, np.inf)
        out[ok] = field[rc[ok][:, 0], rc[ok][:, 1]]
        return out

    def lattice_points(self) -> np.ndarray:
        """Navigable points of the 0.25 m lattice (aligned to world multiples of 0.25 m), (N, 2)."""
        x0, y0, x1, y1 = self.scene.bounds
        xs = np.arange(math.ceil(x0 / LATTICE), math.floor(x1 / LATTICE) + 1) * LATTICE
        ys = np.arange(math.ceil(y0 / LATTICE), math.floor(y1 / LATTICE) + 1) * LATTICE
        gx, gy = np.meshgrid(xs, ys)
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
        rc = self.frame.to_cell(pts)
        ok = self.frame.inside(rc)
        ok[ok] = self.navigable[rc[ok, 0], rc[ok, 1]]
        return pts[ok]

    # ----------------------------------------------------------- target shape
    def target_samples(self, instance_index: int) -> np.ndarray:
        """Surface samples of an instance (world), cached; used for distances and visibility."""
        if instance_index not in self._samples:
            v, f = self._tri[instance_index]
            self._samples[instance_index] = sample_surface(
                v, f, SURFACE_SAMPLES_PER_M2, seed=instance_index
            )
        return self._samples[instance_index]

    def _kdtree(self, instance_index: int) -> cKDTree:
        if instance_index not in self._trees:
            self._trees[instance_index] = cKDTree(self.target_samples(instance_index)[:, :2])
        return self._trees[instance_index]

    def horizontal_distance(self, instance_index: int, x: float, y: float) -> float:
        """Distance in the floor plane from the vertical axis through (x, y) to the instance surface."""
        d, _ = self._kdtree(instance_index).query([x, y])
        return float(d)

    def horizontal_distance_field(
        self, instance_index: int, max_distance: float = 1.5
    ) -> np.ndarray:
        """Horizontal distance from every cell centre to the instance (exact up to ``max_distance``)."""
        p = self.target_samples(instance_index)
        mask = np.zeros(self.frame.shape, dtype=bool)
        rc = self.frame.to_cell(p[:, :2])
        ok = self.frame.inside(rc)
        mask[rc[ok, 0], rc[ok, 1]] = True
        coarse = ndimage.distance_transform_edt(~mask) * GRID_RES
        out = np.full(self.frame.shape, np.inf)
        rows, cols = np.nonzero(coarse < max_distance + GRID_RES)
        xy = self.frame.to_world(np.stack([rows, cols], axis=1))
        d, _ = self._kdtree(instance_index).query(xy)
        out[rows, cols] = d
        return out

    # ------------------------------------------------------------- visibility
    def first_hits(self, origins: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Instance index first hit by each ray origin->point (-1 for none) and the hit distance."""
        d = points - origins
        rays = np.concatenate([origins, d], axis=1).astype(np.float32)
        hit = self.raycast.cast_rays(o3d.core.Tensor(rays))
        gid = hit["geometry_ids"].numpy().astype(np.int64)
        gid = np.where(gid >= len(self._gid_lut), len(self._gid_lut) - 1, gid)
        inst = self._gid_lut[gid]
        return inst, hit["t_hit"].numpy()

    def visible_points(self, instance_index: int, eye: np.ndarray, max_points: int = 256) -> int:
        """How many of (a fixed subset of) the instance's surface samples an eye at ``eye`` sees."""
        p = self.target_samples(instance_index)
        if len(p) > max_points:
            p = p[np.linspace(0, len(p) - 1, max_points).astype(int)]
        origins = np.repeat(np.asarray(eye, dtype=float)[None], len(p), axis=0)
        inst, t = self.first_hits(origins, p)
        # t is in units of the direction length (the direction is not normalised): 1.0 = the point
        return int(np.sum((inst == instance_index) & (t > 0.98)))

    def line_of_sight(self, instance_index: int, eye: np.ndarray) -> bool:
        return self.visible_points(instance_index, eye) > 0

    # ---------------------------------------------------------- goal regions
    def goal_region(
        self,
        instance_index: int,
        success_distance: float = OBJECTNAV_SUCCESS_DISTANCE,
        margin: float = 0.0,
    ) -> np.ndarray:
        """Navigable cells within ``success_distance - margin`` (strict) that see the target."""
        near = self.navigable & (
            self.horizontal_distance_field(instance_index) < success_distance - margin
        )
        rows, cols = np.nonzero(near)
        region = np.zeros_like(near)
        if len(rows) == 0:
            return region
        xy = self.frame.to_world(np.stack([rows, cols], axis=1))
        p = self.target_samples(instance_index)
        if len(p) > 64:
            p = p[np.linspace(0, len(p) - 1, 64).astype(int)]
        eyes = np.concatenate([xy, np.full((len(xy), 1), self.camera_height)], axis=1)
        seen = np.zeros(len(xy), dtype=bool)
        chunk = max(1, 200000 // len(p))
        for s in range(0, len(xy), chunk):
            e = eyes[s : s + chunk]
            origins = np.repeat(e, len(p), axis=0)
            pts = np.tile(p, (len(e), 1))
            inst, t = self.first_hits(origins, pts)
            ok = ((inst == instance_index) & (t > 0.98)).reshape(len(e), len(p))
            seen[s : s + chunk] = ok.sum(axis=1) >= 2
        region[rows[seen], cols[seen]] = True
        return region

    def distance_field(self, goal: np.ndarray, speed: np.ndarray | None = None) -> np.ndarray:
        """Geodesic distance (m) from every navigable cell to the goal cells; inf where unreachable.

        With ``speed`` (grid-shaped, > 0) it is the fast-marching travel time instead, which shapes paths
        (e.g. away from walls) while staying 0 on the goal.
        """
        out = np.full(self.frame.shape, np.inf)
        goal = goal & self.navigable
        if not goal.any():
            return out
        comps = np.unique(self.components[goal])
        reach = np.isin(self.components, comps[comps > 0])
        phi = np.ma.MaskedArray(np.where(goal, -1.0, 1.0), mask=~reach)
        if speed is None:
            d = skfmm.distance(phi, dx=GRID_RES)
        else:
            d = skfmm.travel_time(phi, speed, dx=GRID_RES)
        dd = np.ma.filled(d, np.inf).astype(float)
        dd = np.where(goal, 0.0, np.maximum(dd, 0.0))
        out[reach] = dd[reach]
        return out

    def lookup(self, field: np.ndarray, x: float, y: float) -> float:
        rc = self.frame.to_cell(np.array([x, y]))
        if not self.frame.inside(rc):
            return math.inf
        return float(field[rc[0], rc[1]])

    def shortest_path(
        self, field: np.ndarray, x: float, y: float, spacing: float = LATTICE
    ) -> np.ndarray:
        """Path (N, 2) from (x, y) down the distance field to the goal, resampled every ``spacing``."""
        start = self.cell_of(x, y)
        if not np.isfinite(field[start]):
            raise ValueError(f"shortest_path: ({x:.2f}, {y:.2f}) cannot reach the goal")
        # Dijkstra-free descent: follow the steepest 8-neighbour decrease of the FMM field.
        path = [start]
        cur = start
        h, w = field.shape
        seen = {cur}
        while field[cur] > 0:
            best, best_v = None, field[cur]
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    if dr == dc == 0:
                        continue
                    r, c = cur[0] + dr, cur[1] + dc
                    if 0 <= r < h and 0 <= c < w and (r, c) not in seen:
                        v = field[r, c]
                        if v < best_v:
                            best, best_v = (r, c), v
            if best is None:
                best = _dijkstra_step(field, cur, seen)
                if best is None:
                    break
            cur = best
            seen.add(cur)
            path.append(cur)
        pts = self.frame.to_world(np.array(path))
        pts[0] = (x, y)
        return resample_polyline(pts, spacing)


def _dijkstra_step(field: np.ndarray, cur: tuple[int, int], seen: set) -> tuple[int, int] | None:
    """Escape a numerical plateau: the nearest unvisited finite cell with a lower value."""
    h, w = field.shape
    heap = [(0.0, cur)]
    visited = {cur}
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if field[r, c] < field[cur] and (r, c) not in seen:
            return (r, c)
        if d > 1.0:
            return None
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = r + dr, c + dc
                if (
                    0 <= nr < h
                    and 0 <= nc < w
                    and (nr, nc) not in visited
                    and np.isfinite(field[nr, nc])
                ):
                    visited.add((nr, nc))
                    heapq.heappush(heap, (d + math.hypot(dr, dc) * GRID_RES, (nr, nc)))
    return None


def resample_polyline(pts: np.ndarray, spacing: float) -> np.ndarray:
    """Points along a polyline every ``spacing`` metres, first and last kept."""
    if len(pts) < 2:
        return pts.copy()
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return pts[:1].copy()
    n = max(2, int(math.ceil(s[-1] / spacing)) + 1)
    q = np.linspace(0.0, s[-1], n)
    x = np.interp(q, s, pts[:, 0])
    y = np.interp(q, s, pts[:, 1])
    return np.stack([x, y], axis=1)


def disc_mask(geom: SceneGeometry, x: float, y: float, radius: float) -> np.ndarray:
    """Navigable grid cells whose centres lie within ``radius`` of (x, y); the cell of (x, y) itself
    when none does and it is navigable."""
    h, w = geom.frame.shape
    rows, cols = np.mgrid[0:h, 0:w]
    xy = geom.frame.to_world(np.stack([rows, cols], axis=-1))
    d = np.hypot(xy[..., 0] - x, xy[..., 1] - y)
    mask = (d <= radius) & geom.navigable
    if not mask.any():
        r, c = geom.cell_of(x, y)
        if geom.frame.inside(np.array([r, c])) and geom.navigable[r, c]:
            mask[r, c] = True
    return mask


def target_index(scene: SceneSpec, inst: Instance | str) -> int:
    return scene.instance_index(inst if isinstance(inst, str) else inst.id)


@lru_cache(maxsize=8)
def scene_geometry(
    scene_json: str, agent_radius: float = AGENT_RADIUS, camera_height: float = CAMERA_HEIGHT
) -> SceneGeometry:
    """Cached :class:`SceneGeometry` keyed by the scene's JSON (so an edited scene never hits the cache)."""
    return SceneGeometry(SceneSpec.from_json(scene_json), agent_radius, camera_height)


def camera_rotation(yaw_deg: float, horizon_deg: float) -> np.ndarray:
    """World-from-camera rotation, camera axes OpenCV style (x right, y down, z forward)."""
    yaw, h = math.radians(yaw_deg), math.radians(horizon_deg)
    fwd = np.array([math.cos(yaw) * math.cos(h), math.sin(yaw) * math.cos(h), -math.sin(h)])
    left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    up = np.cross(fwd, left)
    return np.stack([-left, -up, fwd], axis=1)


def points_in_view(
    points: np.ndarray,
    eye: np.ndarray,
    yaw_deg: float,
    horizon_deg: float,
    width: int,
    height: int,
    vfov_deg: float,
) -> np.ndarray:
    """Boolean mask of the world points that project inside a pinhole camera's image."""
    r = camera_rotation(yaw_deg, horizon_deg)
    pc = (points - eye) @ r
    f = (height / 2.0) / math.tan(math.radians(vfov_deg) / 2.0)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = f * pc[:, 0] / z + width / 2.0
        v = f * pc[:, 1] / z + height / 2.0
    return (z > 0.05) & (u >= 0) & (u < width) & (v >= 0) & (v < height)


def goal_field(
    geom: SceneGeometry, target_index: int, success_distance: float, margin: float = 0.0
) -> np.ndarray:
    """Geodesic distance field to an instance's success region (``margin`` makes it stricter).

    Cached on the geometry object itself, so a field can never outlive or cross the scene it belongs to.
    """
    key = (target_index, success_distance, margin)
    if key not in geom.goal_fields:
        region = geom.goal_region(target_index, success_distance, margin)
        geom.goal_fields[key] = geom.distance_field(region)
    return geom.goal_fields[key]


def geometric_target_pixels(
    geom: SceneGeometry,
    instance_index: int,
    x: float,
    y: float,
    yaw_deg: float,
    horizon_deg: float,
    width: int,
    height: int,
    vfov_deg: float,
    scale: float = 0.5,
) -> int:
    """Target pixels the camera would see, by ray casting a pinhole image (``scale`` x the resolution).

    Ray casting the same triangles the renderer draws gives (up to sampling) the instance segmentation's
    pixel count without a renderer, so the data set generator can apply the success test's
    ">= N target pixels" rule itself.
    """
    w, h = max(1, int(round(width * scale))), max(1, int(round(height * scale)))
    f = (h / 2.0) / math.tan(math.radians(vfov_deg) / 2.0)
    intr = o3d.core.Tensor(
        np.array([[f, 0, w / 2.0], [0, f, h / 2.0], [0, 0, 1]], dtype=np.float64)
    )
    r = camera_rotation(yaw_deg, horizon_deg)
    eye = np.array([x, y, geom.camera_height])
    extr = np.eye(4)
    extr[:3, :3] = r.T
    extr[:3, 3] = -r.T @ eye
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(intr, o3d.core.Tensor(extr), w, h)
    gid = geom.raycast.cast_rays(rays)["geometry_ids"].numpy().astype(np.int64).ravel()
    gid = np.where(gid >= len(geom._gid_lut), len(geom._gid_lut) - 1, gid)
    hits = int(np.sum(geom._gid_lut[gid] == instance_index))
    return int(round(hits * (width * height) / float(w * h)))
