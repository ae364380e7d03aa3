"""Frames and (query text, mask) pairs for the ``learned`` localizer, rendered by the real environment.

``vista-mani data localizer`` writes ``<out>/{train,val}.npz`` and ``<out>/manifest.json`` (default
``runs/localizer_data``); ``vista-mani train localizer`` (:mod:`.localizer_train`) reads them.

Why rendered here: the localizer must work on exactly the images the agent sees (cow preset, 224x224,
the env's SAPIEN renderer and lighting), and the scenes' instance segmentation gives exact masks for free.

Scenes: ``train`` draws only from the 60 train apartments, ``val`` only from the 15 val apartments (never
used for training or tuning). Each apartment is rendered in its base version plus language-task variants
(``~uncommon``, ``~appearance_distractors``, ``~spatial_distractors``, ``~hidden``, ``~hidden_control``
where that split's episodes exist), so uncommon objects, same-category distractors and half-hidden
objects appear. Poses per scene version (agent lattice yaws and horizons):

* episode poses: starts of ObjectNav / language episodes and points along their shortest paths (facing
  along the path; the last metre looks at the target), so frames look like an agent's;
* near-object views: a navigable point 0.4-3.5 m from a target or furniture instance, looking at it
  (sometimes 30 degrees off), so objects appear at many scales and positions;
* random poses (random lattice point, yaw and horizon): mostly target-absent frames.

Pairs per frame (``QTYPES``): every target category / furniture type / uncommon category in view (at
least :data:`MIN_PIXELS` pixels) with one of its nouns and the mask of *all* its instances; the
language descriptions of the scene version's episodes whose instance is in view (mask = that instance
only); and negatives: nouns of categories with no pixel in view, or descriptions of instances not in
view (empty mask). Categories with 1-9 pixels are left out (neither clearly present nor absent).

Storage (``<out>/<split>.npz``): ``rgb`` (N, S, S, 3) uint8 at the model's input size (resized by
:func:`~vista_mani.agents.localizers.learned.resize_rgb`, as at inference), ``seg`` (N, 224, 224)
uint8 instance index + 1 (0 = background), per pair ``pair_frame``, ``pair_text`` (index into
``texts``), ``pair_type``, ``pair_family`` (the text's family, also for negatives) and the instance
list ``pair_inst`` sliced by ``pair_offsets``; masks are ``isin(seg, inst + 1)``. ``manifest.json``
holds the config, counts and SHA-256 hashes. Deterministic for a seed (each scene version has its
own RNG stream).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vista_mani.offline.files import sha256, splits_hash

QTYPES: tuple[str, ...] = ("category", "furniture", "description", "uncommon", "negative")
FAMILIES: tuple[str, ...] = ("category", "furniture", "description", "uncommon")
MIN_PIXELS = 10
"""Pixels (at 224x224) an object needs to count as in view (the env's ``min_target_pixels``)."""
TRAIN_VARIANTS: tuple[str, ...] = (
    "uncommon",
    "appearance_distractors",
    "spatial_distractors",
    "hidden",
)
VAL_ROTATION: tuple[str, ...] = (
    "appearance_distractors",
    "spatial_distractors",
    "hidden",
    "hidden_control",
)
DEFAULT_OUT = "runs/localizer_data"
SIZE = 224


@dataclass(frozen=True)
class DataConfig:
    """What to render. Defaults fit ~10 minutes of rendering on 2 CPU cores (see the module docstring)."""

    out: str = DEFAULT_OUT
    seed: int = 0
    image_size: int = 112
    train_scenes: int = 60
    val_scenes: int = 15
    train_variants: int = 1
    """Language variants rendered per train apartment besides the base one (rotating)."""
    train_frames: int = 32
    """Frames per train scene version."""
    val_frames: int = 16
    descriptions_per_object: int = 2
    negatives_per_frame: int = 3
    workers: int = 1
    preset: str = "cow"


@dataclass(frozen=True)
class SceneJob:
    split: str  # "train" / "val"
    index: int  # job index: seeds the RNG
    scene_id: str  # e.g. "train_003~uncommon"; its language episodes carry its descriptions
    frames: int


# ----------------------------------------------------------------------------- plan
def _lang_split_name(split: str, kind: str) -> str:
    return f"train_{kind}" if split == "train" else kind


def _available_lang_splits() -> set[str]:
    from vista_mani.envs.episodes.io import split_path
    from vista_mani.envs.episodes.schema import LANGOBJECTNAV, LANGOBJECTNAV_SPLITS

    return {s for s in LANGOBJECTNAV_SPLITS if split_path(s, LANGOBJECTNAV).is_file()}


def plan_jobs(split: str, cfg: DataConfig) -> list[SceneJob]:
    """The scene versions of ``split`` and how many frames each gets."""
    from vista_mani.envs.scenes import splits as scene_splits

    have = _available_lang_splits()
    jobs: list[SceneJob] = []
    if split == "train":
        ids = scene_splits.scene_ids("train")[: cfg.train_scenes]
        variants = [v for v in TRAIN_VARIANTS if f"train_{v}" in have]
        for i, sid in enumerate(ids):
            versions: list[str | None] = [None]
            versions += [variants[(i + j) % len(variants)] for j in range(cfg.train_variants)]
            for v in dict.fromkeys(versions):
                jobs.append(_job(split, len(jobs), sid, v, cfg.train_frames))
    elif split == "val":
        ids = scene_splits.scene_ids("val")[: cfg.val_scenes]
        rot = [v for v in VAL_ROTATION if v in have]
        for i, sid in enumerate(ids):
            versions = [None, "uncommon" if "uncommon" in have else None]
            if rot:
                versions.append(rot[i % len(rot)])
            for v in dict.fromkeys(versions):
                jobs.append(_job(split, len(jobs), sid, v, cfg.val_frames))
    else:
        raise ValueError(f"split {split!r}: expected 'train' or 'val'")
    return jobs


def _job(split: str, index: int, sid: str, variant: str | None, frames: int) -> SceneJob:
    return SceneJob(split, index, sid if variant is None else f"{sid}~{variant}", frames)


def _episodes_by_scene(split: str) -> tuple[dict, dict]:
    """ObjectNav / language episodes of the relevant splits grouped by scene id."""
    from vista_mani.envs.episodes.io import load_split
    from vista_mani.envs.episodes.schema import LANGOBJECTNAV

    have = _available_lang_splits()
    nav: dict[str, list[dict]] = {}
    for ep in load_split(split, "objectnav").episodes:
        nav.setdefault(ep["scene"], []).append(ep)
    lang: dict[str, list[dict]] = {}
    kinds = ["appearance", "spatial", *TRAIN_VARIANTS, "hidden_control"]
    for kind in dict.fromkeys(kinds):
        name = _lang_split_name(split, kind)
        if name not in have:
            continue
        for ep in load_split(name, LANGOBJECTNAV).episodes:
            lang.setdefault(ep["scene"], []).append(ep)
    return nav, lang


# ----------------------------------------------------------------------------- rendering
def _poses(state, episodes: list[dict], n: int, rng: np.random.Generator, preset) -> list:
    """``n`` lattice poses: ~25 % episode poses, ~50 % near-object views, ~25 % random."""
    from vista_mani.envs.actions import HORIZON_LIMITS_DEG, AgentPose
    from vista_mani.envs.oracle import view_towards

    geom, scene = state.geom, state.scene
    pts = geom.lattice_points()
    objs = [i for i, inst in enumerate(scene.instances) if inst.kind == "target"]
    furn = [i for i, inst in enumerate(scene.instances) if inst.kind == "furniture"]
    rot, look, cam = preset.rotate_deg, preset.look_deg, preset.camera_height
    horizons = np.arange(HORIZON_LIMITS_DEG[0], HORIZON_LIMITS_DEG[1] + 1, look)
    centers: dict[int, np.ndarray] = {}

    def center(i: int) -> np.ndarray:
        if i not in centers:
            s = geom.target_samples(i)
            centers[i] = 0.5 * (s.min(axis=0) + s.max(axis=0))
        return centers[i]

    def snap_yaw(deg: float) -> float:
        return float((round(deg / rot) * rot) % 360.0)

    def horizon() -> float:
        return float(rng.choice(horizons, p=_horizon_probs(horizons)))

    n_ep = n // 4 if episodes else 0
    n_near = n // 2
    out = []
    for _ in range(n_ep):
        ep = episodes[int(rng.integers(len(episodes)))]
        path = np.array([[p["x"], p["y"]] for p in ep["shortest_path"]], float)
        k = int(rng.integers(-1, len(path)))
        if k < 0 or len(path) < 2:  # the start pose
            p0 = ep["initial_position"]
            out.append(AgentPose(p0["x"], p0["y"], float(ep["initial_orientation"]) % 360.0, 0.0))
            continue
        x, y = path[k]
        tgt = np.asarray(ep["target_position"], float)
        if np.hypot(*(tgt[:2] - path[k])) < 1.0 or k == len(path) - 1:
            yaw, hor = view_towards(tgt, x, y, cam, rot, look)
        else:
            heading = path[min(k + 1, len(path) - 1)] - path[k]
            yaw, hor = snap_yaw(math.degrees(math.atan2(heading[1], heading[0]))), horizon()
        out.append(AgentPose(float(x), float(y), yaw, float(hor)))
    for _ in range(n_near):
        pool = objs if (rng.random() < 0.7 or not furn) else furn
        i = pool[int(rng.integers(len(pool)))]
        c = center(i)
        dist = np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1])
        lo, hi = (0.4, 2.5) if pool is objs else (0.8, 3.5)
        cand = np.flatnonzero((dist > lo) & (dist < hi))
        if cand.size == 0:
            cand = np.argsort(dist)[:5]
        chosen = None
        for j in rng.permutation(cand)[:6]:  # prefer a point that can see the object
            x, y = pts[j]
            if geom.line_of_sight(i, np.array([x, y, cam])):
                chosen = (x, y)
                break
        x, y = chosen if chosen is not None else pts[int(rng.choice(cand))]
        yaw, hor = view_towards(c, x, y, cam, rot, look)
        if rng.random() < 0.35:
            yaw = (yaw + rot * float(rng.choice([-1, 1]))) % 360.0
        out.append(AgentPose(float(x), float(y), float(yaw), float(hor)))
    while len(out) < n:
        x, y = pts[int(rng.integers(len(pts)))]
        out.append(AgentPose(float(x), float(y), snap_yaw(rng.integers(12) * 30.0), horizon()))
    return out


def _horizon_probs(horizons: np.ndarray) -> np.ndarray:
    w = np.array([{0: 4.0, 30: 3.0, 60: 1.0, -30: 1.0}.get(int(h), 0.5) for h in horizons])
    return w / w.sum()


def _nouns() -> tuple[dict, dict]:
    """category -> (family, nouns) for every queryable category."""
    from vista_mani.envs.episodes.language.descriptions import (
        CATEGORY_NOUNS,
        FURNITURE_NOUNS,
        uncommon_nouns,
    )

    fam = {c: ("category", ns) for c, ns in CATEGORY_NOUNS.items()}
    fam.update({c: ("furniture", ns) for c, ns in FURNITURE_NOUNS.items()})
    fam.update({c: ("uncommon", (n,)) for c, n in uncommon_nouns().items()})
    return fam, {c: i for i, c in enumerate(fam)}


def _frame_pairs(
    seg: np.ndarray, scene, descriptions: dict[int, list[str]], cfg: DataConfig, rng
) -> list[tuple[str, str, str, list[int]]]:
    """(text, type, family, instance indices) for one frame (see the module docstring)."""
    fam, _ = _nouns()
    counts = np.bincount(seg.ravel(), minlength=len(scene.instances) + 1)[1:]
    by_cat: dict[str, list[int]] = {}
    for i, inst in enumerate(scene.instances):
        if inst.category in fam and inst.kind in ("target", "furniture"):
            by_cat.setdefault(inst.category, []).append(i)
    pairs, negatives = [], []
    for cat, (family, nouns) in fam.items():
        idx = by_cat.get(cat, [])
        px = int(counts[idx].sum()) if idx else 0
        noun = nouns[int(rng.integers(len(nouns)))]
        if px >= MIN_PIXELS:
            pairs.append((noun, family, family, idx))
        elif px == 0:
            negatives.append((noun, "negative", family, []))
    for i, texts in descriptions.items():
        if counts[i] >= MIN_PIXELS:
            for j in rng.permutation(len(texts))[: cfg.descriptions_per_object]:
                pairs.append((texts[j], "description", "description", [i]))
        elif counts[i] == 0:
            t = texts[int(rng.integers(len(texts)))]
            negatives.append((t, "negative", "description", []))
    for j in rng.permutation(len(negatives))[: cfg.negatives_per_frame]:
        pairs.append(negatives[j])
    return pairs


def _render_jobs(args: tuple[list[SceneJob], DataConfig, bool]) -> list[dict]:
    """Worker: render the given scene versions; one env for all of them."""
    jobs, cfg, progress = args
    import torch

    torch.set_num_threads(1)
    from vista_mani.agents.localizers.learned import resize_rgb
    from vista_mani.envs.presets import get_preset

    preset = get_preset(cfg.preset)
    split = jobs[0].split
    nav, lang = _episodes_by_scene(split)
    from vista_mani.envs.frame_renderer import FrameRenderer

    ren = FrameRenderer(cfg.preset)
    out = []
    it = progress_bar(jobs, f"render {split}", progress)
    try:
        for job in it:
            rng = np.random.default_rng([cfg.seed, 0 if split == "train" else 1, job.index])
            base = job.scene_id.split("~")[0]
            l_eps = lang.get(job.scene_id, [])
            n_eps = nav.get(job.scene_id, []) if "~" not in job.scene_id else []
            eps = n_eps + l_eps
            if not eps:
                raise RuntimeError(f"no episodes for scene {job.scene_id!r} (split {split})")
            state = ren.load(eps[0])
            scene = state.scene
            descriptions: dict[int, list[str]] = {}
            for ep in l_eps:
                i = scene.instance_index(ep["target_instance_id"])
                texts = descriptions.setdefault(i, [])
                texts.extend(
                    t for t in ep.get("descriptions", [ep["description"]]) if t not in texts
                )
            poses = _poses(state, eps, job.frames, rng, preset)
            frames = []
            for pose in poses:
                rgb, seg = ren.render(pose)
                if seg.max() > 255:
                    raise RuntimeError(f"{job.scene_id}: more than 255 instances")
                small = resize_rgb(rgb, cfg.image_size)[0].permute(1, 2, 0)
                frames.append(
                    {
                        "rgb": small.round().clamp(0, 255).to(torch.uint8).numpy(),
                        "seg": seg.astype(np.uint8),
                        "pairs": _frame_pairs(seg, scene, descriptions, cfg, rng),
                        "pose": pose.as_list(),
                    }
                )
            out.append({"job": asdict(job), "base": base, "frames": frames})
    finally:
        ren.close()
    return out


def progress_bar(it: Iterable, desc: str, enabled: bool):
    """``it`` with a tqdm bar on stderr when ``enabled`` (the localizer pipeline's bars)."""
    if not enabled:
        return it
    from tqdm import tqdm

    return tqdm(it, desc=desc, file=sys.stderr, dynamic_ncols=True)


# ----------------------------------------------------------------------------- assembly
def render_split(split: str, cfg: DataConfig, progress: bool = True) -> dict[str, np.ndarray]:
    """Render ``split`` ("train" / "val") and pack it into the arrays stored in ``<split>.npz``."""
    jobs = plan_jobs(split, cfg)
    workers = max(1, min(cfg.workers, len(jobs)))
    shards = [jobs[w::workers] for w in range(workers)]
    if workers == 1:
        results = _render_jobs((jobs, cfg, progress))
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
            parts = list(
                ex.map(_render_jobs, [(s, cfg, progress and k == 0) for k, s in enumerate(shards)])
            )
        results = sorted((r for p in parts for r in p), key=lambda r: r["job"]["index"])
    return pack(results)


def pack(results: list[dict]) -> dict[str, np.ndarray]:
    texts: dict[str, int] = {}
    rgb, seg, f_scene, f_pose = [], [], [], []
    scenes: list[str] = []
    p_frame, p_text, p_type, p_family, p_off, p_inst = [], [], [], [], [0], []
    for r in results:
        scenes.append(r["job"]["scene_id"])
        for fr in r["frames"]:
            fi = len(rgb)
            rgb.append(fr["rgb"])
            seg.append(fr["seg"])
            f_scene.append(len(scenes) - 1)
            f_pose.append(fr["pose"])
            for text, qtype, family, inst in fr["pairs"]:
                p_frame.append(fi)
                p_text.append(texts.setdefault(text, len(texts)))
                p_type.append(QTYPES.index(qtype))
                p_family.append(FAMILIES.index(family))
                p_inst.extend(inst)
                p_off.append(len(p_inst))
    return {
        "rgb": np.stack(rgb),
        "seg": np.stack(seg),
        "frame_scene": np.asarray(f_scene, np.int32),
        "frame_pose": np.asarray(f_pose, np.float32),
        "scenes": np.asarray(scenes),
        "texts": np.asarray(list(texts)),
        "pair_frame": np.asarray(p_frame, np.int32),
        "pair_text": np.asarray(p_text, np.int32),
        "pair_type": np.asarray(p_type, np.int8),
        "pair_family": np.asarray(p_family, np.int8),
        "pair_offsets": np.asarray(p_off, np.int64),
        "pair_inst": np.asarray(p_inst, np.int16),
    }


def pair_mask(data: dict[str, np.ndarray], p: int) -> np.ndarray:
    """(224, 224) bool ground-truth mask of pair ``p``."""
    o = data["pair_offsets"]
    inst = data["pair_inst"][o[p] : o[p + 1]].astype(np.int64) + 1
    seg = data["seg"][data["pair_frame"][p]]
    return np.isin(seg, inst) if inst.size else np.zeros(seg.shape, bool)


def subset_frames(data: dict[str, np.ndarray], frames) -> dict[str, np.ndarray]:
    """The given frames with their pairs (re-indexed; the text table is kept whole)."""
    frames = np.asarray(frames, np.int64)
    remap = np.full(len(data["rgb"]), -1, np.int64)
    remap[frames] = np.arange(len(frames))
    pairs = np.flatnonzero(remap[data["pair_frame"]] >= 0)
    pairs = pairs[np.argsort(remap[data["pair_frame"][pairs]], kind="stable")]
    o = data["pair_offsets"]
    inst = [data["pair_inst"][o[p] : o[p + 1]] for p in pairs]
    out = dict(data)
    for k in ("rgb", "seg", "frame_scene", "frame_pose"):
        out[k] = data[k][frames]
    out["pair_frame"] = remap[data["pair_frame"][pairs]].astype(np.int32)
    for k in ("pair_text", "pair_type", "pair_family"):
        out[k] = data[k][pairs]
    out["pair_offsets"] = np.concatenate([[0], np.cumsum([len(i) for i in inst])]).astype(np.int64)
    out["pair_inst"] = np.concatenate(inst).astype(np.int16) if inst else np.zeros(0, np.int16)
    return out


def load_data(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Load ``<split>.npz`` into memory (a dict of arrays)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def counts(data: dict[str, np.ndarray]) -> dict:
    c = {t: int((data["pair_type"] == i).sum()) for i, t in enumerate(QTYPES)}
    return {
        "frames": int(len(data["rgb"])),
        "scene_versions": int(len(data["scenes"])),
        "texts": int(len(data["texts"])),
        "pairs": int(len(data["pair_frame"])),
        "pairs_by_type": c,
    }


def generate(
    cfg: DataConfig, splits: Iterable[str] = ("train", "val"), progress: bool = True
) -> dict:
    """Render the splits, write ``<out>/<split>.npz`` and ``<out>/manifest.json``; returns the manifest."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    manifest: dict = {}
    for split in splits:
        t0 = time.time()
        data = render_split(split, cfg, progress)
        path = out / f"{split}.npz"
        np.savez_compressed(path, **data)
        manifest = record_split(out, split, data, cfg, time.time() - t0)
    return manifest


def content_config(cfg: DataConfig) -> dict:
    """The config fields that change the data (not where it goes or how many processes render it)."""
    d = asdict(cfg)
    d.pop("out")
    d.pop("workers")
    return d


def record_split(
    out: Path, split: str, data: dict[str, np.ndarray], cfg: DataConfig, seconds: float
) -> dict:
    """Add ``<out>/<split>.npz``'s counts and hash to the manifest (re-read just before writing, so
    two processes rendering different splits into one folder do not drop each other's entry)."""
    path = Path(out) / f"{split}.npz"
    mpath = Path(out) / "manifest.json"
    manifest = json.loads(mpath.read_text()) if mpath.exists() else {}
    content = content_config(cfg)
    if manifest.get("config") not in (None, content):
        manifest = {}  # another config: the old splits are no longer comparable
    manifest.update({"config": content, "min_pixels": MIN_PIXELS, "qtypes": list(QTYPES)})
    manifest.setdefault("splits", {})[split] = {
        **counts(data),
        "file": path.name,
        "bytes": path.stat().st_size,
        "sha256": sha256(path),
        "seconds": round(seconds, 1),
        "scenes": sorted({s.split("~")[0] for s in data["scenes"].tolist()}),
        "scene_versions_list": data["scenes"].tolist(),
    }
    manifest["hash"] = splits_hash(manifest["splits"])
    mpath.write_text(json.dumps(manifest, indent=1))
    return manifest


# ----------------------------------------------------------------------------- CLI
def add_data_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = DataConfig()
    parser.add_argument("--out", default=d.out, help=f"output folder (default {d.out})")
    parser.add_argument("--splits", nargs="+", default=["train", "val"], choices=["train", "val"])
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--image-size", type=int, default=d.image_size, help="stored RGB side")
    parser.add_argument("--train-scenes", type=int, default=d.train_scenes)
    parser.add_argument("--val-scenes", type=int, default=d.val_scenes)
    parser.add_argument("--train-variants", type=int, default=d.train_variants)
    parser.add_argument(
        "--train-frames", type=int, default=d.train_frames, help="per scene version"
    )
    parser.add_argument("--val-frames", type=int, default=d.val_frames, help="per scene version")
    parser.add_argument("--descriptions-per-object", type=int, default=d.descriptions_per_object)
    parser.add_argument("--negatives-per-frame", type=int, default=d.negatives_per_frame)
    parser.add_argument("--workers", type=int, default=d.workers, help="rendering processes")
    parser.add_argument("--preset", default=d.preset)
    parser.add_argument("--no-progress", action="store_true")
    return parser


def data_cli(args: argparse.Namespace) -> int:
    """``vista-mani data localizer``: render the train/val frames and print the counts."""
    cfg = DataConfig(
        out=args.out,
        seed=args.seed,
        image_size=args.image_size,
        train_scenes=args.train_scenes,
        val_scenes=args.val_scenes,
        train_variants=args.train_variants,
        train_frames=args.train_frames,
        val_frames=args.val_frames,
        descriptions_per_object=args.descriptions_per_object,
        negatives_per_frame=args.negatives_per_frame,
        workers=args.workers,
        preset=args.preset,
    )
    m = generate(cfg, args.splits, progress=not args.no_progress)
    for split in args.splits:
        s = m["splits"][split]
        print(
            f"{split}: {s['frames']} frames, {s['pairs']} pairs {s['pairs_by_type']}, "
            f"{s['bytes'] / 1e6:.1f} MB, {s['seconds']} s"
        )
    print(f"manifest: {Path(cfg.out) / 'manifest.json'} (hash {m['hash']})")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = add_data_arguments(argparse.ArgumentParser(description=data_cli.__doc__))
    return data_cli(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
