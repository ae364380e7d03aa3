"""A goal map that forgets: per-cell log-odds that the goal is there, 3-D goal instances, and the
confirmation and verification rules that the agent's Stop depends on.

Why: keeping the per-cell maximum of the localizer's confidence turns one spurious frame into a
permanent target, and a Stop on one frame's pixels ends the episode at a false alarm. Here evidence
adds up and wears off, a detection becomes a target only when it is seen again in 3-D, and a target
is only stopped at after a close look at it (:meth:`GoalMap.verify`).

Grid: ``cell_size`` 0.1 m (several pixels wide even at 4 m: "seen, nothing detected" rests on more
than one pixel), in the start frame, as :class:`~.mapping.OccupancyMap` (row = y, col = x).

Per frame (:meth:`GoalMap.update`):

- **positive evidence**: pixels with relevance >= ``threshold`` (all of them, small goals are only a
  few pixels) are back-projected; a cell they fall in gains ``hit_logodds`` x their mean relevance x
  ``min(1, fraction / full_fraction)``, ``fraction`` being the detected share of the cell's surface
  pixels this frame (a cell just grazed by a mask edge gains little);
- **negative evidence**: the depth frame is back-projected with ``pixel_stride``; a cell that holds
  positive evidence, whose surface was seen this frame (>= ``min_seen_pixels``, within
  ``miss_range`` of the camera) and whose detected share is below ``absent_fraction``, gains
  ``miss_logodds`` (full up to ``miss_full_range``, fading to nothing at ``miss_range``: a small
  object far away is a few pixels, below what a learned localizer resolves);
- **heights**: a cell is a column, and the goal stands somewhere in it at 0-2 m. Only surface points
  within ``height_tolerance`` of the cell's mean detected height count as "seen where the goal was
  seen". The floor under a table shows between its legs while a mug on top of it is above the view;
  counting those floor points would erase the mug. A false detection on the floor (a rug) has a floor
  height, so the floor seen again there without a detection does erase it. Cells that never held a
  detection get no negative evidence: there is nothing to forget, and absence seen from afar is weak
  evidence against a small object; without a detected height "seen" has no meaning either.

Instances: cells with log-odds >= ``cell_logodds`` (not rejected) are dilated by half the
``merge_radius`` and labelled; each component is a :class:`GoalInstance`, matched to last frame's
instances by shared cells (then by centroid within ``merge_radius``), so ids are stable; components
that merge keep the id of the one that overlaps most and pool the others' history. An instance whose
cells all fall below ``cell_logodds`` is forgotten. A frame *sees* an instance when
>= ``min_instance_pixels`` of its detected points land in the instance's component; viewpoints
(camera position, yaw, tilt) are distinct when they differ by >= ``viewpoint_distance`` or
>= ``viewpoint_angle``. An instance is **confirmed** when seen in >= ``confirm_frames`` frames from
>= ``confirm_viewpoints`` viewpoints, or in >= ``consistent_frames`` frames (the detections of each of
them landed on the same 3-D cells, which is what "consistent in 3-D" means here).

Rejection (:meth:`GoalMap.reject`, or :meth:`GoalMap.note_failed_attempt` after
``max_verify_attempts``): the instance's component is masked; detections there no longer form an
instance and the agent never goes for it again. The one way back ("much stronger evidence than
when it was rejected"): ``resurrect_frames`` *close views* of it (>= ``verify_min_pixels`` within
``stop_distance``, what it failed to show when rejected) from ``resurrect_viewpoints`` viewpoints,
at most ``max_resurrections`` times; it returns as a candidate for the usual rule (its frames and
viewpoints still count). A true goal whose approach views were occluded can be stopped at when the
agent passes close by later; a lookalike seen from afar cannot (but an agent may :meth:`restore`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from scipy import ndimage

from vista_mani.agents.nav.mapping import (
    Pose2D,
    backproject,
    body_to_map,
    cell_to_xy,
    grid_origin,
    xy_to_cell,
)

CANDIDATE, CONFIRMED, REJECTED = "candidate", "confirmed", "rejected"
_EIGHT = np.ones((3, 3), dtype=bool)


class GoalMapError(ValueError):
    """A bad goal-map setting or input (the message names the field or the array and its value)."""


@dataclass(frozen=True)
class GoalMapConfig:
    """Goal-map knobs (metres, degrees, log-odds, pixels); see the module docstring for each rule."""

    cell_size: float = 0.1
    size_m: float = 30.0
    pixel_stride: int = 2
    max_range: float = 8.0
    min_height: float = -0.05
    max_height: float = 2.2
    """Detected / seen points outside [min_height, max_height] are ignored (goals stand at 0-2 m)."""
    hit_logodds: float = 1.0
    full_fraction: float = 0.25
    absent_fraction: float = 0.02
    miss_logodds: float = -0.8
    miss_full_range: float = 2.0
    miss_range: float = 4.0
    min_seen_pixels: int = 8
    height_tolerance: float = 0.3
    logodds_min: float = -1.0
    logodds_max: float = 3.0
    cell_logodds: float = 0.5
    merge_radius: float = 0.35
    min_frame_pixels: int = 1
    """A frame with fewer detected pixels adds no positive evidence (negative evidence still)."""
    min_instance_pixels: int = 1
    confirm_frames: int = 2
    confirm_viewpoints: int = 2
    consistent_frames: int = 4
    viewpoint_distance: float = 0.25
    viewpoint_angle: float = 30.0
    verify_min_pixels: int = 12
    verify_min_share: float = 0.2
    """The close look also needs this detected share of the surface seen in the instance's cells
    (a close goal fills its cells; a blob on a large surface does not)."""
    stop_distance: float = 0.95
    stop_quantile: float = 0.0
    """The close look's distance is this quantile of its detected points' distances (0 = the
    nearest; a mask that bleeds onto the nearer edge of the furniture makes that too near)."""
    max_verify_attempts: int = 6
    resurrect_frames: int = 2
    resurrect_viewpoints: int = 2
    max_resurrections: int = 1

    def __post_init__(self) -> None:
        def bad(name: str, rule: str) -> GoalMapError:
            return GoalMapError(f"GoalMapConfig.{name}={getattr(self, name)!r}: must be {rule}")

        positive = ("cell_size", "size_m", "max_range", "hit_logodds", "full_fraction")
        for name in (*positive, "miss_range", "height_tolerance", "merge_radius"):
            if not getattr(self, name) > 0:
                raise bad(name, "> 0")
        for f in fields(self):
            if f.type == "int" and getattr(self, f.name) < 0:
                raise bad(f.name, ">= 0")
        checks = (
            ("pixel_stride", self.pixel_stride >= 1, ">= 1"),
            ("miss_logodds", self.miss_logodds <= 0, "<= 0"),
            ("miss_full_range", 0 <= self.miss_full_range < self.miss_range, "in [0, miss_range)"),
            ("logodds_min", self.logodds_min <= 0, "<= 0"),
            ("cell_logodds", 0 < self.cell_logodds <= self.logodds_max, "in (0, logodds_max]"),
            ("min_height", self.min_height < self.max_height, "< max_height"),
            ("stop_quantile", 0.0 <= self.stop_quantile <= 1.0, "in [0, 1]"),
        )
        for name, ok, rule in checks:
            if not ok:
                raise bad(name, rule)

    @property
    def n(self) -> int:
        return int(math.ceil(self.size_m / self.cell_size))


@dataclass
class GoalInstance:
    """One 3-D goal hypothesis. ``cells`` (N, 2) are goal-grid (row, col), ``xy`` their centres (m);
    ``centroid`` is (x, y, z) with z the mean detected height; ``viewpoints`` (x, y, yaw, tilt)."""

    id: int
    cells: np.ndarray
    xy: np.ndarray
    centroid: np.ndarray
    peak: float
    first_step: int
    last_seen_step: int = -1
    frames_seen: int = 0
    viewpoints: list[tuple[float, float, float, float]] = field(default_factory=list)
    state: str = CANDIDATE
    verify_attempts: int = 0
    resurrections: int = 0
    close_views_since_reject: int = 0
    viewpoints_since_reject: list[tuple[float, float, float, float]] = field(default_factory=list)

    @property
    def target_height(self) -> float:
        """Height (m) to tilt the camera towards."""
        return float(self.centroid[2])

    def distance(self, pose: Pose2D) -> float:
        """Horizontal distance (m) from ``pose`` to the nearest cell centre."""
        return float(np.min(np.hypot(self.xy[:, 0] - pose.x, self.xy[:, 1] - pose.y)))


@dataclass(frozen=True)
class FrameEvidence:
    """What one frame saw: ``points`` (N, 3) the map points of the detected pixels (in the height
    band and range), ``owner`` (N,) the instance id each landed in (0 = none or rejected),
    ``pixels`` the frame's detected pixels with depth, ``nearest`` the horizontal distance to the
    nearest detected point (inf: none), per-instance counts, distances; ``pixel_rc`` the pixels."""

    points: np.ndarray
    owner: np.ndarray
    pixels: int
    nearest: float
    instance_pixels: dict[int, int]
    instance_nearest: dict[int, float]
    instance_share: dict[int, float]
    pixel_rc: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))


def _gather(keys: np.ndarray, values: np.ndarray, query: np.ndarray, default: float) -> np.ndarray:
    """``values`` at the positions of ``query`` in the sorted unique ``keys``; ``default`` where a
    query is not a key."""
    if len(keys) == 0:
        return np.full(len(query), default, dtype=np.float64)
    pos = np.minimum(np.searchsorted(keys, query), len(keys) - 1)
    return np.where(keys[pos] == query, values[pos], default)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _viewpoint(pose: Pose2D, camera_pose: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, yaw, tilt) of the camera in the map frame; tilt = degrees below level."""
    cam = body_to_map(camera_pose[None, :3, 3], pose)[0]
    forward_z = float(np.clip(camera_pose[2, 2], -1.0, 1.0))
    return (float(cam[0]), float(cam[1]), float(pose.yaw), math.degrees(math.asin(-forward_z)))


class GoalMap:
    """Log-odds goal grid plus tracked :class:`GoalInstance` s (see the module docstring)."""

    def __init__(self, config: GoalMapConfig | None = None) -> None:
        self.config = config or GoalMapConfig()
        n = self.config.n
        self.n = n
        cs = self.config.cell_size
        self.origin = grid_origin(n, cs)
        self.logodds = np.zeros((n, n), dtype=np.float32)
        self._hsum = np.zeros(n * n, dtype=np.float64)  # detected heights per cell (flat)
        self._hn = np.zeros(n * n, dtype=np.int64)
        self._owner = np.zeros((n, n), dtype=np.int32)  # active instance id per component cell
        self._rejected_owner = np.zeros((n, n), dtype=np.int32)
        self._instances: dict[int, GoalInstance] = {}
        self._rejected: dict[int, GoalInstance] = {}
        self._regions: dict[int, np.ndarray] = {}  # id -> component cells (rows, cols) arrays
        self._next_id = 1
        self._bbox = np.array([n, n, -1, -1])  # r0, c0, r1, c1 (inclusive) of the evidence

    # ------------------------------------------------------------- coordinates
    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Metres (..., 2) -> goal-grid (row, col) (..., 2); may lie outside the grid."""
        return xy_to_cell(xy, self.origin, self.config.cell_size)

    def to_xy(self, rc: np.ndarray) -> np.ndarray:
        """Goal-grid (row, col) (..., 2) -> metres of the cell centre (..., 2)."""
        return cell_to_xy(rc, self.origin, self.config.cell_size)

    def _flat(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index of each point (N,), -1 outside the grid."""
        rc = self.to_cell(xy)
        ok = (rc[:, 0] >= 0) & (rc[:, 0] < self.n) & (rc[:, 1] >= 0) & (rc[:, 1] < self.n)
        return np.where(ok, rc[:, 0] * self.n + rc[:, 1], -1)

    # ------------------------------------------------------------------ queries
    @property
    def instances(self) -> list[GoalInstance]:
        """Candidate and confirmed instances, by id."""
        return [self._instances[i] for i in sorted(self._instances)]

    def instance(self, instance_id: int) -> GoalInstance | None:
        """The instance with this id (also a rejected one), or None when it was forgotten."""
        return self._instances.get(instance_id) or self._rejected.get(instance_id)

    def _ordered(self, state: str, pose: Pose2D | None) -> list[GoalInstance]:
        sel = [i for i in self._instances.values() if i.state == state]

        def key(i: GoalInstance) -> tuple[float, float, int]:
            d = i.distance(pose) if pose is not None else 0.0
            return (-round(i.peak, 1), round(d, 2), i.id)

        return sorted(sel, key=key)

    def targets(self, pose: Pose2D | None = None) -> list[GoalInstance]:
        """Confirmed instances: strongest first (log-odds to 0.1), then nearest, then id."""
        return self._ordered(CONFIRMED, pose)

    def candidates(self, pose: Pose2D | None = None) -> list[GoalInstance]:
        """Unconfirmed instances, in the order of :meth:`targets`."""
        return self._ordered(CANDIDATE, pose)

    def verify(self, instance_id: int, evidence: FrameEvidence, pose: Pose2D) -> bool:
        """The close look: the instance is confirmed, this frame has >= ``verify_min_pixels`` of
        its detected pixels, covering >= ``verify_min_share`` of the surface seen in its cells, and
        their ``stop_quantile`` distance (0: the nearest) is < ``stop_distance`` from ``pose``."""
        inst = self._instances.get(instance_id)
        if inst is None or inst.state != CONFIRMED:
            return False
        sel = evidence.owner == instance_id
        if int(np.count_nonzero(sel)) < self.config.verify_min_pixels:
            return False
        if evidence.instance_share.get(instance_id, 0.0) < self.config.verify_min_share:
            return False
        pts = evidence.points[sel]
        d = np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y)
        return float(np.quantile(d, self.config.stop_quantile)) < self.config.stop_distance

    # -------------------------------------------------------------- decisions
    def reject(self, instance_id: int) -> None:
        """Mask the instance's component for good (see the module docstring for the way back)."""
        inst = self._instances.pop(instance_id, None)
        if inst is None:
            if instance_id in self._rejected:
                return
            raise GoalMapError(f"GoalMap.reject: no active instance with id {instance_id}")
        inst.state = REJECTED
        inst.close_views_since_reject = 0
        inst.viewpoints_since_reject = []
        rr, cc = self._regions.pop(instance_id)
        self._owner[rr, cc] = 0
        self._rejected_owner[rr, cc] = instance_id
        self._rejected[instance_id] = inst

    def note_failed_attempt(self, instance_id: int) -> bool:
        """A close look at the instance did not verify it; True when that rejected it (after
        ``max_verify_attempts`` failures)."""
        inst = self._instances.get(instance_id)
        if inst is None:
            return instance_id in self._rejected
        inst.verify_attempts += 1
        if inst.verify_attempts >= self.config.max_verify_attempts:
            self.reject(instance_id)
            return True
        return False

    # ------------------------------------------------------------------ update
    def update(
        self,
        relevance: np.ndarray,
        depth: np.ndarray,
        intrinsics: np.ndarray,
        camera_pose: np.ndarray,
        pose: Pose2D,
        threshold: float,
        step: int,
    ) -> FrameEvidence:
        """Add one frame (see the module docstring) and return what it saw."""
        cfg = self.config
        depth = np.asarray(depth, dtype=np.float32)
        if depth.ndim == 3:
            depth = depth[..., 0]
        rel = np.asarray(relevance, dtype=np.float32)
        if rel.shape != depth.shape:
            raise GoalMapError(
                f"GoalMap.update: relevance shape {rel.shape} != depth shape {depth.shape}"
            )
        T = np.asarray(camera_pose, dtype=np.float64)
        vp = _viewpoint(pose, T)
        cam = np.array(vp[:2])
        detected = (rel >= threshold) & (depth > 0)
        n_pixels = int(np.count_nonzero(detected))
        pts, conf, pix = np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2), np.int64)
        if n_pixels >= max(1, cfg.min_frame_pixels):
            body, pix = backproject(depth, intrinsics, T, stride=1, mask=detected)
            pts = body_to_map(body, pose)
            conf = rel[pix[:, 0], pix[:, 1]].astype(np.float64)
            keep = self._in_band(pts, cam)
            pts, conf, pix = pts[keep], conf[keep], pix[keep]
        body, _ = backproject(depth, intrinsics, T, stride=cfg.pixel_stride)
        seen = body_to_map(body, pose)
        seen = seen[self._in_band(seen, cam)]
        self._integrate(pts, conf, seen, cam)
        self._count_rejected_hits(pts, pose, vp)
        label_of = self._track(step)
        return self._evidence(pts, label_of, n_pixels, pose, vp, step, pix)

    def _in_band(self, pts: np.ndarray, cam: np.ndarray) -> np.ndarray:
        cfg = self.config
        rng, z = np.hypot(pts[:, 0] - cam[0], pts[:, 1] - cam[1]), pts[:, 2]
        return (z >= cfg.min_height) & (z <= cfg.max_height) & (rng <= cfg.max_range)

    def _integrate(self, pts: np.ndarray, conf: np.ndarray, seen: np.ndarray, cam: np.ndarray):
        """The positive and negative log-odds updates of one frame."""
        cfg = self.config
        L = self.logodds.reshape(-1)
        d_idx = self._flat(pts[:, :2]) if len(pts) else np.zeros(0, np.int64)
        ok = d_idx >= 0
        d_cells, d_inv = np.unique(d_idx[ok], return_inverse=True)
        d_n = np.bincount(d_inv, minlength=len(d_cells)).astype(np.float64)
        d_z = np.bincount(d_inv, pts[ok, 2], minlength=len(d_cells))
        d_conf = np.bincount(d_inv, conf[ok], minlength=len(d_cells))
        # seen points near their cell's reference height: the stored mean detected height, else
        # (a cell first detected now) this frame's
        s_idx = self._flat(seen[:, :2])
        ok = s_idx >= 0
        s_idx, sz = s_idx[ok], seen[ok, 2]
        stored = self._hn[s_idx] > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            ref = np.where(stored, self._hsum[s_idx] / np.maximum(self._hn[s_idx], 1), np.nan)
            ref = np.where(stored, ref, _gather(d_cells, d_z / d_n, s_idx, np.nan))
        near = np.abs(sz - ref) <= cfg.height_tolerance  # False where no reference (NaN)
        s_cells, s_cnt = np.unique(s_idx[near], return_counts=True)
        s_pix = s_cnt * cfg.pixel_stride**2
        self._seen = (s_cells, s_pix, d_idx)
        # positive: detected cells with a large enough share of their seen surface
        frac = d_n / np.maximum(d_n, _gather(s_cells, s_pix, d_cells, 0))
        hit = frac >= cfg.absent_fraction
        hc = d_cells[hit]
        w = (d_conf[hit] / d_n[hit]) * np.minimum(1.0, frac[hit] / cfg.full_fraction)
        L[hc] = np.minimum(cfg.logodds_max, L[hc] + cfg.hit_logodds * w)
        self._hsum[hc] += d_z[hit]
        self._hn[hc] += d_n[hit].astype(np.int64)
        self._grow_bbox(hc)
        # negative: seen at the detected height, (almost) nothing detected, positive evidence so far
        miss = (s_pix >= cfg.min_seen_pixels) & (L[s_cells] > 0) & ~np.isin(s_cells, hc)
        mc = s_cells[miss]
        if len(mc):
            cxy = self.to_xy(np.stack([mc // self.n, mc % self.n], axis=1))
            r = np.hypot(cxy[:, 0] - cam[0], cxy[:, 1] - cam[1])
            span = cfg.miss_range - cfg.miss_full_range
            wm = np.clip((cfg.miss_range - r) / span, 0.0, 1.0)
            L[mc] = np.maximum(cfg.logodds_min, L[mc] + cfg.miss_logodds * wm)

    def _grow_bbox(self, flat: np.ndarray) -> None:
        if len(flat):
            rc = np.stack([flat // self.n, flat % self.n], axis=1)
            self._bbox[:2] = np.minimum(self._bbox[:2], rc.min(axis=0))
            self._bbox[2:] = np.maximum(self._bbox[2:], rc.max(axis=0))

    def _count_rejected_hits(self, pts: np.ndarray, pose: Pose2D, vp: tuple[float, ...]):
        """Close views of rejected instances; enough of them bring one back (module docstring)."""
        if not self._rejected or len(pts) == 0:
            return
        cfg = self.config
        idx = self._flat(pts[:, :2])
        owner = np.where(idx >= 0, self._rejected_owner.reshape(-1)[np.maximum(idx, 0)], 0)
        dist = np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y)
        for rid in np.unique(owner[owner > 0]).tolist():
            sel = owner == rid
            near = dist[sel].min() < cfg.stop_distance
            if np.count_nonzero(sel) < cfg.verify_min_pixels or not near:
                continue
            inst = self._rejected[rid]
            inst.close_views_since_reject += 1
            if self._distinct(vp, inst.viewpoints_since_reject):
                inst.viewpoints_since_reject.append(vp)
            if (
                inst.resurrections < cfg.max_resurrections
                and inst.close_views_since_reject >= cfg.resurrect_frames
                and len(inst.viewpoints_since_reject) >= cfg.resurrect_viewpoints
            ):
                self.restore(rid, CANDIDATE)
                inst.resurrections += 1

    def restore(self, instance_id: int, state: str = CONFIRMED) -> None:
        """Bring a rejected instance back as ``state`` (a resurrection, or an agent's last resort)."""
        inst = self._instances[instance_id] = self._rejected.pop(instance_id)  # KeyError: none
        self._owner[self._rejected_owner == instance_id] = instance_id  # the next match keeps it
        self._rejected_owner[self._rejected_owner == instance_id] = 0
        inst.state, inst.verify_attempts = state, 0

    def _distinct(self, vp: tuple[float, ...], seen: list[tuple[float, ...]]) -> bool:
        cfg = self.config
        tol = 1e-6
        return all(
            math.hypot(vp[0] - o[0], vp[1] - o[1]) >= cfg.viewpoint_distance - tol
            or _angle_diff(vp[2], o[2]) >= cfg.viewpoint_angle - tol
            or abs(vp[3] - o[3]) >= cfg.viewpoint_angle - tol
            for o in seen
        )

    def _track(self, step: int) -> np.ndarray:
        """Cluster the confident cells into components and match them to the instances.

        Returns the instance id of every component cell (0 elsewhere) over the evidence crop, whose
        top-left cell is ``self._label_crop`` (None when nothing is confident).
        """
        cfg = self.config
        self._label_crop = None
        b = self._bbox  # empty before any evidence: then so is the crop
        k = max(1, int(math.ceil(cfg.merge_radius / (2 * cfg.cell_size))))
        r0, c0 = max(0, b[0] - k - 1), max(0, b[1] - k - 1)
        r1, c1 = min(self.n, b[2] + k + 2), min(self.n, b[3] + k + 2)
        crop = (slice(r0, r1), slice(c0, c1))
        rejected = self._rejected_owner[crop] > 0
        core = (self.logodds[crop] >= cfg.cell_logodds) & ~rejected
        if not np.any(core):
            self._forget(set(self._instances))
            self._owner[crop] = 0
            return np.zeros((0, 0), np.int32)
        grown = ndimage.binary_dilation(core, structure=_EIGHT, iterations=k) & ~rejected
        labels, n_lab = ndimage.label(grown, structure=_EIGHT)
        prev = self._owner[crop]
        comps = ndimage.find_objects(labels)
        clusters = []
        for lab in range(1, n_lab + 1):
            sl = comps[lab - 1]
            sub = labels[sl] == lab
            rr, cc = np.nonzero(sub & core[sl])
            if len(rr) == 0:
                continue
            gr, gc = rr + sl[0].start, cc + sl[1].start
            ov = prev[gr, gc]
            clusters.append((lab, sl, sub, gr, gc, ov[ov > 0]))
        taken: dict[int, int] = {}  # previous id -> label
        assign: dict[int, int] = {}  # label -> id
        for lab, _, _, gr, gc, ov in sorted(clusters, key=lambda c: (-len(c[3]), c[0])):
            ids, cnt = np.unique(ov, return_counts=True) if len(ov) else ([], [])
            order = sorted(zip(ids, cnt, strict=True), key=lambda t: (-t[1], t[0]))
            pick = next((int(i) for i, _ in order if int(i) not in taken), None)
            if pick is None:
                xy = self.to_xy(np.stack([gr + r0, gc + c0], axis=1)).mean(axis=0)
                pick = self._nearest_free(xy, taken)
            if pick is None:
                pick = self._next_id
                self._next_id += 1
            taken[pick] = lab
            assign[lab] = pick
        # instances that merged into another component pool their history into its instance
        for lab, _, _, _, _, ov in clusters:
            for other in np.unique(ov).tolist() if len(ov) else []:
                if other not in taken and other in self._instances:
                    self._merge(self._instances.pop(other), assign[lab])
                    taken[other] = lab
        self._forget(set(self._instances) - set(assign.values()))
        ids = np.zeros_like(labels)
        self._owner[crop] = 0
        for lab, sl, sub, gr, gc, _ in clusters:
            iid = assign[lab]
            ids[sl][sub] = iid
            self._refresh(iid, gr + r0, gc + c0, step)
            rr, cc = np.nonzero(sub)
            self._regions[iid] = (rr + sl[0].start + r0, cc + sl[1].start + c0)
        self._owner[crop] = ids
        self._label_crop = (r0, c0)
        return ids

    def _nearest_free(self, xy: np.ndarray, taken: dict[int, int]) -> int | None:
        """The untaken previous instance nearest ``xy`` whose centroid is within ``merge_radius``."""
        best = None
        for iid in sorted(self._instances):
            if iid in taken:
                continue
            d = math.hypot(*(self._instances[iid].centroid[:2] - xy))
            if d <= self.config.merge_radius and (best is None or d < best[0]):
                best = (d, iid)
        return None if best is None else best[1]

    def _merge(self, src: GoalInstance, dst_id: int) -> None:
        dst = self._instances[dst_id]  # a merge target always overlapped a previous instance
        dst.frames_seen = max(dst.frames_seen, src.frames_seen)
        for vp in src.viewpoints:
            if self._distinct(vp, dst.viewpoints):
                dst.viewpoints.append(vp)
        dst.verify_attempts = max(dst.verify_attempts, src.verify_attempts)
        dst.first_step = min(dst.first_step, src.first_step)
        if src.state == CONFIRMED:
            dst.state = CONFIRMED

    def _forget(self, ids: set[int]) -> None:
        for iid in ids:
            self._instances.pop(iid, None)
            self._regions.pop(iid, None)

    def _refresh(self, iid: int, rr: np.ndarray, cc: np.ndarray, step: int) -> None:
        """Geometry of an instance from its current core cells."""
        cells = np.stack([rr, cc], axis=1)
        xy = self.to_xy(cells)
        flat = rr * self.n + cc
        w = self._hn[flat].astype(np.float64)
        wsum = max(float(w.sum()), 1.0)
        cxy = (xy * w[:, None]).sum(axis=0) / wsum if w.sum() > 0 else xy.mean(axis=0)
        centroid = np.array([cxy[0], cxy[1], float(self._hsum[flat].sum() / wsum)])
        peak = float(self.logodds[rr, cc].max())
        inst = self._instances.setdefault(iid, GoalInstance(iid, cells, xy, centroid, peak, step))
        inst.cells, inst.xy, inst.peak, inst.centroid = cells, xy, peak, centroid

    def _evidence(self, pts, ids, n_pixels, pose, vp, step, pix) -> FrameEvidence:
        """Per-instance counts of this frame's detected points; frames seen, viewpoints, states."""
        cfg = self.config
        owner = np.zeros(len(pts), dtype=np.int64)
        if len(pts) and self._label_crop is not None:
            rc = self.to_cell(pts[:, :2]) - np.array(self._label_crop)
            ok = (rc[:, 0] >= 0) & (rc[:, 0] < ids.shape[0]) & (rc[:, 1] >= 0)
            ok &= rc[:, 1] < ids.shape[1]
            owner[ok] = ids[rc[ok, 0], rc[ok, 1]]
        dist = np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y) if len(pts) else np.zeros(0)
        counts: dict[int, int] = {}
        nearest: dict[int, float] = {}
        share: dict[int, float] = {}
        s_cells, s_pix, d_idx = self._seen
        for iid in np.unique(owner[owner > 0]).tolist():
            sel = owner == iid
            counts[iid] = int(np.count_nonzero(sel))
            nearest[iid] = float(dist[sel].min())
            inst = self._instances[iid]
            core = inst.cells[:, 0] * self.n + inst.cells[:, 1]
            det = int(np.count_nonzero(np.isin(d_idx, core)))
            share[iid] = det / max(float(_gather(s_cells, s_pix, core, 0).sum()), det, 1)
            if counts[iid] < max(1, cfg.min_instance_pixels):
                continue
            inst.frames_seen += 1
            inst.last_seen_step = step
            if self._distinct(vp, inst.viewpoints):
                inst.viewpoints.append(vp)
            views = len(inst.viewpoints) >= cfg.confirm_viewpoints
            need = (
                min(cfg.confirm_frames, cfg.consistent_frames) if views else cfg.consistent_frames
            )
            if inst.frames_seen >= need:
                inst.state = CONFIRMED if inst.state == CANDIDATE else inst.state
        nearest_all = float(dist.min()) if len(dist) else math.inf
        return FrameEvidence(pts, owner, n_pixels, nearest_all, counts, nearest, share, pix)
