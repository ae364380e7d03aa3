"""``vista-mani data imagine``: goal views with ground-truth captions, and the Perceptual Alignment
Filter's observations with exact goal masks, rendered by the real environment.

Writes ``<out>/{train,val}.npz`` and ``<out>/manifest.json`` (default ``runs/imagination_data``),
read by ``train imagination`` (:mod:`.diffusion_train`), ``train paf`` (:mod:`.paf_train`) and
``results imagination`` (:mod:`.imagination_measure`).

Why rendered here: no Stable Diffusion fine-tuning set or Grounded-SAM labels exist offline, but the
simulator knows every room, object, colour and pixel. So the captions come from the scene's ground
truth and A_GT is the goal's exact instance mask (this replaces the seed's Grounded-SAM pseudo-labels).

Per scene (``train`` uses only train apartments, ``val`` only val apartments) and per goal:

* **object goals** (every target instance): ``goal_views`` views of it from a navigable lattice point
  0.5-1.3 m away that can see it, looking at it. Caption: ``"a <room> with a <colour> <furniture> and
  a <colour> <object>"``; the furniture is the one the object stands on, else the one with the most
  pixels in the goal view; without furniture in view, ``"a <room> with a <colour> <object>"``.
* **room goals** (every room): one view from inside the room towards its centre; caption ``"a <room>
  with a <colour> <furniture> and a <colour> <furniture>"`` (the two largest furniture in view).
* **observations** for object goals (``obs_views`` each): views from 1.0-3.5 m that can see the goal,
  looking at it with a yaw offset of 0 or +-30 degrees, and one of every ``obs_views`` turned 60-180
  degrees away (mostly an empty mask: the filter must learn to say "not here"). Stored with depth
  (the inpainting mask rule reads it) and the goal's exact mask.

Storage (``<out>/<split>.npz``): ``goal_rgb`` (G, S, S, 3) uint8, ``goal_caption``, ``goal_kind``
("object"/"room"), ``goal_label`` (category or room type), ``goal_room`` (room type), ``goal_scene``,
``goal_instance``; ``obs_rgb`` (N, S, S, 3) uint8, ``obs_depth`` (N, S, S) uint16 millimetres,
``obs_mask`` (N, S, S) bool (goal pixels after an area resize from 224), ``obs_goal`` (index into the
goals), ``obs_pose``. ``manifest.json`` has the config, counts and SHA-256 hashes. Deterministic for
a seed (each scene has its own RNG stream).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vista_mani.offline.files import sha256, splits_hash

DEFAULT_OUT = "runs/imagination_data"
SPLITS = ("train", "val")
GOAL_MIN_PIXELS = 100
"""Pixels (at 224x224) the goal needs in a goal view."""
OBS_MIN_PIXELS = 10


@dataclass(frozen=True)
class ImagineDataConfig:
    """What to render. The defaults render in a few minutes on 2 CPU cores and train on a CPU."""

    out: str = DEFAULT_OUT
    seed: int = 0
    image_size: int = 112
    train_scenes: int = 60
    val_scenes: int = 15
    goal_views: int = 2
    """Views per object goal (train); val always gets one."""
    obs_views: int = 3
    """Observations per object goal."""
    room_goals: bool = True
    workers: int = 1
    preset: str = "cow"


def room_words(room_type: str) -> str:
    return room_type.replace("_", " ")


def object_phrase(inst) -> str:
    """'a red mug', from the instance's ground truth (first noun of its category)."""
    from vista_mani.envs.episodes.language.descriptions import (
        CATEGORY_NOUNS,
        FURNITURE_NOUNS,
        uncommon_nouns,
    )

    nouns = {**{c: n[0] for c, n in CATEGORY_NOUNS.items()}, **uncommon_nouns()}
    nouns.update({c: n[0] for c, n in FURNITURE_NOUNS.items()})
    noun = nouns.get(inst.category, inst.category.lower())
    color = inst.attributes.get("color")
    words = f"{color} {noun}" if color else noun
    return f"{'an' if words[0] in 'aeiou' else 'a'} {words}"


def caption_for(room_type: str, phrases: list[str]) -> str:
    """The caption grammar shared by data and agent: 'a kitchen with a X and a Y'."""
    room = room_words(room_type)
    head = f"{'an' if room[0] in 'aeiou' else 'a'} {room}"
    if not phrases:
        return head
    return f"{head} with " + " and ".join(phrases)


def _furniture_by_pixels(seg: np.ndarray, scene) -> list[int]:
    counts = np.bincount(seg.ravel().astype(np.int64), minlength=len(scene.instances) + 1)[1:]
    idx = [i for i, inst in enumerate(scene.instances) if inst.kind == "furniture"]
    idx = [i for i in idx if counts[i] >= GOAL_MIN_PIXELS]
    return sorted(idx, key=lambda i: -counts[i])


def object_caption(scene, i: int, seg: np.ndarray) -> str:
    inst = scene.instances[i]
    room = next(r.type for r in scene.rooms if r.id == inst.room)
    ctx = None
    if inst.support:
        try:
            ctx = scene.instance_index(inst.support)
        except KeyError:
            ctx = None
    if ctx is None:
        furn = _furniture_by_pixels(seg, scene)
        ctx = furn[0] if furn else None
    phrases = ([object_phrase(scene.instances[ctx])] if ctx is not None else []) + [
        object_phrase(inst)
    ]
    return caption_for(room, phrases)


def _resize(img: np.ndarray, size: int, interp: str) -> np.ndarray:
    import cv2

    mode = {"area": cv2.INTER_AREA, "nearest": cv2.INTER_NEAREST}[interp]
    return cv2.resize(img, (size, size), interpolation=mode)


def _mask_small(mask224: np.ndarray, size: int) -> np.ndarray:
    return _resize(mask224.astype(np.float32), size, "area") >= 0.5


def _scene_goals(job: tuple[str, int, str], cfg: ImagineDataConfig, ren, episode) -> dict:
    """Render one scene's goals and observations (see the module docstring)."""
    from vista_mani.envs.actions import HORIZON_LIMITS_DEG, AgentPose
    from vista_mani.envs.oracle import view_towards
    from vista_mani.envs.presets import get_preset

    split, index, scene_id = job
    preset = get_preset(cfg.preset)
    rng = np.random.default_rng([cfg.seed, SPLITS.index(split), index])
    state = ren.load(episode)
    geom, scene = state.geom, state.scene
    pts = geom.lattice_points()
    cam, rot, look = preset.camera_height, preset.rotate_deg, preset.look_deg
    size = cfg.image_size
    goals, obs = [], []

    def views_of(i: int, lo: float, hi: float, n: int, tries: int = 8):
        samples = geom.target_samples(i)
        c = 0.5 * (samples.min(axis=0) + samples.max(axis=0))
        dist = np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1])
        cand = np.flatnonzero((dist > lo) & (dist < hi))
        out = []
        for j in rng.permutation(cand)[: tries * n]:
            x, y = pts[j]
            if not geom.line_of_sight(i, np.array([x, y, cam])):
                continue
            yaw, hor = view_towards(c, x, y, cam, rot, look)
            out.append(AgentPose(float(x), float(y), float(yaw), float(hor)))
            if len(out) == n:
                break
        return out

    n_goal_views = cfg.goal_views if split == "train" else 1
    for i, inst in enumerate(scene.instances):
        if inst.kind != "target":
            continue
        room = next(r.type for r in scene.rooms if r.id == inst.room)
        gi_first = len(goals)
        for pose in views_of(i, 0.5, 1.3, n_goal_views * 3):
            if len(goals) - gi_first >= n_goal_views:
                break
            f = ren.render_frame(pose)
            if int((f["seg"] == i + 1).sum()) < GOAL_MIN_PIXELS:
                continue
            goals.append(
                {
                    "rgb": _resize(f["rgb"], size, "area"),
                    "caption": object_caption(scene, i, f["seg"]),
                    "kind": "object",
                    "label": inst.category,
                    "room": room,
                    "instance": inst.id,
                }
            )
        if len(goals) == gi_first:
            continue  # no usable goal view: the object is left out (counted in the manifest)
        gi = gi_first
        for k, pose in enumerate(views_of(i, 1.0, 3.5, cfg.obs_views)):
            away = k == cfg.obs_views - 1
            if away:
                turn = float(rng.choice([60, 90, 120, 180, -60, -90, -120]))
                pose = AgentPose(pose.x, pose.y, (pose.yaw + turn) % 360.0, pose.horizon)
            elif rng.random() < 0.5:
                off = rot * float(rng.choice([-1, 1]))
                pose = AgentPose(pose.x, pose.y, (pose.yaw + off) % 360.0, pose.horizon)
            f = ren.render_frame(pose)
            m = f["seg"] == i + 1
            if int(m.sum()) < OBS_MIN_PIXELS:
                m[:] = False
            depth_mm = np.clip(_resize(f["depth"], size, "nearest") * 1000.0, 0, 65535)
            obs.append(
                {
                    "rgb": _resize(f["rgb"], size, "area"),
                    "depth": depth_mm.astype(np.uint16),
                    "mask": _mask_small(m, size),
                    "goal": gi,
                    "pose": pose.as_list(),
                }
            )
    if cfg.room_goals:
        for room in scene.rooms:
            x0, y0, x1, y1 = room.bounds
            inside = np.flatnonzero(
                (pts[:, 0] > x0 + 0.3)
                & (pts[:, 0] < x1 - 0.3)
                & (pts[:, 1] > y0 + 0.3)
                & (pts[:, 1] < y1 - 0.3)
            )
            if inside.size == 0:
                continue
            c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            far = inside[np.argsort(-np.hypot(*(pts[inside] - c).T))[: max(1, inside.size // 4)]]
            x, y = pts[int(rng.choice(far))]
            yaw = (round(math.degrees(math.atan2(c[1] - y, c[0] - x)) / rot) * rot) % 360.0
            hor = float(min(HORIZON_LIMITS_DEG[1], look))
            f = ren.render_frame(AgentPose(float(x), float(y), float(yaw), hor))
            furn = _furniture_by_pixels(f["seg"], scene)[:2]
            goals.append(
                {
                    "rgb": _resize(f["rgb"], size, "area"),
                    "caption": caption_for(
                        room.type, [object_phrase(scene.instances[j]) for j in furn]
                    ),
                    "kind": "room",
                    "label": room.type,
                    "room": room.type,
                    "instance": room.id,
                }
            )
    return {"scene": scene_id, "goals": goals, "obs": obs}


def _render_jobs(args) -> list[dict]:
    jobs, cfg, progress = args
    import torch

    torch.set_num_threads(1)
    from vista_mani.envs.episodes.io import load_split
    from vista_mani.envs.frame_renderer import FrameRenderer

    first: dict[str, dict] = {}
    for ep in load_split(jobs[0][0], "objectnav").episodes:
        first.setdefault(ep["scene"], ep)
    ren = FrameRenderer(cfg.preset)
    out = []
    try:
        it = jobs
        if progress:
            from tqdm import tqdm

            it = tqdm(jobs, desc=f"render {jobs[0][0]}", file=sys.stderr, dynamic_ncols=True)
        for job in it:
            if job[2] not in first:
                raise RuntimeError(f"no ObjectNav episode for scene {job[2]!r} in split {job[0]!r}")
            out.append(_scene_goals(job, cfg, ren, first[job[2]]))
    finally:
        ren.close()
    return out


def render_split(
    split: str, cfg: ImagineDataConfig, progress: bool = True
) -> dict[str, np.ndarray]:
    """Render ``split`` and pack it into the arrays stored in ``<split>.npz``."""
    from vista_mani.envs.scenes import splits as scene_splits

    n = cfg.train_scenes if split == "train" else cfg.val_scenes
    ids = scene_splits.scene_ids(split)[:n]
    jobs = [(split, k, sid) for k, sid in enumerate(ids)]
    workers = max(1, min(cfg.workers, len(jobs)))
    if workers == 1:
        results = _render_jobs((jobs, cfg, progress))
    else:
        import multiprocessing as mp

        shards = [jobs[w::workers] for w in range(workers)]
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
            parts = list(
                ex.map(_render_jobs, [(s, cfg, progress and k == 0) for k, s in enumerate(shards)])
            )
        order = {sid: k for k, sid in enumerate(ids)}
        results = sorted((r for p in parts for r in p), key=lambda r: order[r["scene"]])
    return pack(results, cfg.image_size)


def pack(results: list[dict], size: int) -> dict[str, np.ndarray]:
    g_rgb, g_cap, g_kind, g_label, g_room, g_scene, g_inst = [], [], [], [], [], [], []
    o_rgb, o_depth, o_mask, o_goal, o_pose = [], [], [], [], []
    for r in results:
        base = len(g_rgb)
        for g in r["goals"]:
            g_rgb.append(g["rgb"])
            g_cap.append(g["caption"])
            g_kind.append(g["kind"])
            g_label.append(g["label"])
            g_room.append(g["room"])
            g_scene.append(r["scene"])
            g_inst.append(g["instance"])
        for o in r["obs"]:
            o_rgb.append(o["rgb"])
            o_depth.append(o["depth"])
            o_mask.append(o["mask"])
            o_goal.append(base + o["goal"])
            o_pose.append(o["pose"])
    if not g_rgb or not o_rgb:
        raise RuntimeError("imagination data: no goal views or observations were rendered")
    return {
        "goal_rgb": np.stack(g_rgb).astype(np.uint8),
        "goal_caption": np.asarray(g_cap),
        "goal_kind": np.asarray(g_kind),
        "goal_label": np.asarray(g_label),
        "goal_room": np.asarray(g_room),
        "goal_scene": np.asarray(g_scene),
        "goal_instance": np.asarray(g_inst),
        "obs_rgb": np.stack(o_rgb).astype(np.uint8),
        "obs_depth": np.stack(o_depth),
        "obs_mask": np.stack(o_mask),
        "obs_goal": np.asarray(o_goal, np.int32),
        "obs_pose": np.asarray(o_pose, np.float32),
    }


def load(path: str | Path) -> dict[str, np.ndarray]:
    """Load ``<split>.npz`` (a dict of arrays); a missing file names the command that makes it."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no imagination data; run `vista-mani data imagine` first")
    with np.load(p, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def counts(data: dict[str, np.ndarray]) -> dict:
    kinds = data["goal_kind"]
    return {
        "goals": int(len(kinds)),
        "object_goals": int((kinds == "object").sum()),
        "room_goals": int((kinds == "room").sum()),
        "observations": int(len(data["obs_rgb"])),
        "observations_with_goal": int(
            data["obs_mask"].reshape(len(data["obs_mask"]), -1).any(1).sum()
        ),
        "captions": int(len(set(data["goal_caption"].tolist()))),
        "scenes": int(len(set(data["goal_scene"].tolist()))),
    }


def generate(cfg: ImagineDataConfig, splits=SPLITS, progress: bool = True) -> dict:
    """Render the splits, write ``<out>/<split>.npz`` and update ``<out>/manifest.json``."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    mpath = out / "manifest.json"
    content = {k: v for k, v in asdict(cfg).items() if k not in ("out", "workers")}
    for split in splits:
        t0 = time.time()
        data = render_split(split, cfg, progress)
        path = out / f"{split}.npz"
        tmp = out / f"{split}.tmp.npz"
        np.savez_compressed(tmp, **data)
        tmp.replace(path)  # nothing half-written under the real name
        manifest = json.loads(mpath.read_text()) if mpath.exists() else {}
        if manifest.get("config") not in (None, content):
            manifest = {}
        manifest["config"] = content
        manifest.setdefault("splits", {})[split] = {
            **counts(data),
            "file": path.name,
            "bytes": path.stat().st_size,
            "sha256": sha256(path),
            "seconds": round(time.time() - t0, 1),
            "scene_ids": sorted(set(data["goal_scene"].tolist())),
        }
        manifest["hash"] = splits_hash(manifest["splits"])
        mpath.write_text(json.dumps(manifest, indent=1))
    return json.loads(mpath.read_text())


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = ImagineDataConfig()
    p.add_argument("--out", default=d.out, help=f"output folder (default {d.out})")
    p.add_argument("--splits", nargs="+", default=list(SPLITS), choices=list(SPLITS))
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--image-size", type=int, default=d.image_size, help="stored image side")
    p.add_argument("--train-scenes", type=int, default=d.train_scenes)
    p.add_argument("--val-scenes", type=int, default=d.val_scenes)
    p.add_argument("--goal-views", type=int, default=d.goal_views, help="per object goal (train)")
    p.add_argument("--obs-views", type=int, default=d.obs_views, help="per object goal")
    p.add_argument("--no-room-goals", action="store_true")
    p.add_argument("--workers", type=int, default=d.workers, help="rendering processes")
    p.add_argument("--preset", default=d.preset)
    p.add_argument("--no-progress", action="store_true")
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani data imagine``: render goal views + captions and the filter's observations."""
    for name in ("image_size", "train_scenes", "val_scenes", "goal_views", "obs_views", "workers"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')}: must be >= 1, got {getattr(args, name)}")
    cfg = ImagineDataConfig(
        out=args.out,
        seed=args.seed,
        image_size=args.image_size,
        train_scenes=args.train_scenes,
        val_scenes=args.val_scenes,
        goal_views=args.goal_views,
        obs_views=args.obs_views,
        room_goals=not args.no_room_goals,
        workers=args.workers,
        preset=args.preset,
    )
    m = generate(cfg, args.splits, progress=not args.no_progress)
    for split in args.splits:
        s = m["splits"][split]
        print(
            f"{split}: {s['goals']} goals ({s['object_goals']} objects, {s['room_goals']} rooms), "
            f"{s['observations']} observations ({s['observations_with_goal']} with the goal in view), "
            f"{s['bytes'] / 1e6:.1f} MB, {s['seconds']} s"
        )
    print(f"manifest: {Path(cfg.out) / 'manifest.json'} (hash {m['hash']})")
    return 0
