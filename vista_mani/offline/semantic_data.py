"""Frames and per-pixel class labels for the closed-set ``semantic`` localizer (localizer v2).

``vista-mani data semantic`` writes ``<out>/{train,val}.npz`` and ``<out>/manifest.json`` (default
``runs/semantic_data``); ``vista-mani train semantic`` (:mod:`.semantic_train`) reads them.

Why a second generator: the text-conditioned localizer (:mod:`.localizer_data`) saw 3,840 frames and one
query per decoder pass; a closed-set head learns every class of every pixel of a frame at once, so the
same CPU minutes buy far more supervision. The frames follow the agent's own viewpoint distribution:

* **exploration walks** from episode starts: MoveAhead when the lattice point ahead is navigable, turns
  otherwise and at random, now and then a full spin, camera level (CoW explores at horizon 0) and
  sometimes tilted; every ``walk_every``-th pose is kept;
* **goal approaches and close views** (:func:`vista_mani.offline.localizer_data._poses`): points along
  episodes' shortest paths, views of targets and furniture from 0.4-3.5 m, random lattice poses (most
  without any target: the hard negatives a closed-set head needs, it must say *background* there).

Scene versions: each train apartment in its base version plus ``train_variants`` language variants
(uncommon objects, same-category distractors of another colour or place, half-hidden objects). Style
randomisation happens at training time (:func:`.semantic_train.augment`): furniture, walls and floors
are recoloured per instance from the stored instance map, so val's held-out palettes are not new.

Classes (:func:`classes`): background, the 12 ObjectNav categories, the 12 uncommon categories and the
9 furniture types. The manifest also records the **vocabulary** the localizer ships with (nouns,
colour words with their mean rendered colour on train frames, size words with each class's median
extent, relation phrases), because agents may not import the environment's language tables.

Storage (``<split>.npz``): ``rgb`` (N, S, S, 3) uint8 at the model's input size, ``inst`` (N, S, S)
uint8 instance index + 1 (nearest-resized), ``frame_version`` (N,), ``frame_pose`` (N, 5), and per scene
version ``v_class`` / ``v_kind`` (V, 256) uint8 (class id / 0 structure, 1 furniture, 2 target per
instance + 1) and ``versions`` (scene version ids). ``val`` also keeps what the measurement page needs at
the agent's resolution: ``rgb_full``, ``seg_full``, ``depth`` (float16 m), ``intrinsics``, ``camera_pose``,
and ``v_descriptions`` (JSON per version: instance index -> [Pasture split, description] of the
language episodes).
Deterministic for a seed: each scene version has its own RNG stream.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vista_mani.offline import localizer_data as LD
from vista_mani.offline.files import sha256, splits_hash

DEFAULT_OUT = "runs/semantic_data"
KINDS: tuple[str, ...] = ("structure", "furniture", "target")
FORMAT = "vista-mani-semantic-data"


def class_table() -> tuple[list[str], dict[str, list[str]]]:
    """(classes, nouns per class): background, ObjectNav categories, uncommon categories, furniture."""
    from vista_mani.envs.episodes.language.descriptions import (
        CATEGORY_NOUNS,
        FURNITURE_NOUNS,
        uncommon_nouns,
    )

    nouns: dict[str, list[str]] = {"background": []}
    nouns.update({c: list(ns) for c, ns in CATEGORY_NOUNS.items()})
    nouns.update({c: [n] for c, n in uncommon_nouns().items()})
    nouns.update({c: list(ns) for c, ns in FURNITURE_NOUNS.items()})
    return list(nouns), nouns


def classes() -> list[str]:
    """Class names in head order (index 0 = background)."""
    return class_table()[0]


@dataclass(frozen=True)
class DataConfig:
    """What to render. Defaults: ~20k train frames, ~10 minutes on 2 CPU cores with 2 workers."""

    out: str = DEFAULT_OUT
    seed: int = 0
    image_size: int = 160
    train_scenes: int = 60
    val_scenes: int = 15
    train_variants: int = 2
    train_frames: int = 110
    """Frames per train scene version (``walk_share`` of them from exploration walks)."""
    val_frames: int = 16
    walk_share: float = 0.45
    walk_every: int = 3
    workers: int = 2
    preset: str = "cow"


def plan_jobs(split: str, cfg: DataConfig) -> list[LD.SceneJob]:
    """The scene versions of ``split`` (the text localizer's plan, with this config's counts)."""
    ld = LD.DataConfig(
        train_scenes=cfg.train_scenes,
        val_scenes=cfg.val_scenes,
        train_variants=cfg.train_variants,
        train_frames=cfg.train_frames,
        val_frames=cfg.val_frames,
    )
    return LD.plan_jobs(split, ld)


# ----------------------------------------------------------------------------- poses
def walk_poses(
    geom, episodes: list[dict], n: int, rng: np.random.Generator, preset, every: int = 3
) -> list:
    """``n`` poses kept from exploration-like walks that start at episode starts (module docstring)."""
    from vista_mani.envs.actions import AgentPose

    if n <= 0 or not episodes:
        return []
    step, rot = preset.step_size, preset.rotate_deg
    out: list = []
    while len(out) < n:
        ep = episodes[int(rng.integers(len(episodes)))]
        p0 = ep["initial_position"]
        x, y, yaw = float(p0["x"]), float(p0["y"]), float(ep["initial_orientation"]) % 360.0
        spin = int(rng.integers(0, 12)) if rng.random() < 0.5 else 0
        length = int(rng.integers(30, 90))
        for t in range(length):
            if spin > 0:
                yaw, spin = (yaw + rot) % 360.0, spin - 1
            else:
                nx = x + step * math.cos(math.radians(yaw))
                ny = y + step * math.sin(math.radians(yaw))
                if rng.random() < 0.8 and geom.move_allowed(x, y, nx, ny):
                    x, y = round(nx, 6), round(ny, 6)
                else:
                    yaw = (yaw + rot * float(rng.choice([-1, 1]))) % 360.0
                if rng.random() < 0.03:
                    spin = 12
            if t % every == 0:
                hor = 0.0 if rng.random() < 0.8 else float(rng.choice([30.0, 60.0, -30.0]))
                out.append(AgentPose(x, y, yaw, hor))
                if len(out) >= n:
                    break
    return out


# ----------------------------------------------------------------------------- rendering
def _version_tables(scene, cls_index: dict[str, int]) -> tuple[np.ndarray, np.ndarray]:
    v_class = np.zeros(256, np.uint8)
    v_kind = np.zeros(256, np.uint8)
    if len(scene.instances) > 255:
        raise RuntimeError(f"{scene.id}: more than 255 instances")
    for i, inst in enumerate(scene.instances):
        v_kind[i + 1] = KINDS.index(inst.kind)
        if inst.kind in ("target", "furniture"):
            v_class[i + 1] = cls_index.get(inst.category, 0)
    return v_class, v_kind


def _resize_nearest(a: np.ndarray, size: int) -> np.ndarray:
    h, w = a.shape[:2]
    rows = ((np.arange(size) + 0.5) * h / size).astype(np.int64)
    cols = ((np.arange(size) + 0.5) * w / size).astype(np.int64)
    return a[rows][:, cols]


def _render_jobs(args: tuple[list[LD.SceneJob], DataConfig, bool]) -> list[dict]:
    """Worker: render the given scene versions; one env for all of them."""
    jobs, cfg, progress = args
    import torch

    torch.set_num_threads(1)
    from vista_mani.agents.localizers.learned import resize_rgb
    from vista_mani.envs.frame_renderer import FrameRenderer
    from vista_mani.envs.presets import get_preset

    preset = get_preset(cfg.preset)
    split = jobs[0].split
    full = split == "val"
    cls = classes()
    cls_index = {c: i for i, c in enumerate(cls)}
    nav, lang = LD._episodes_by_scene(split)
    ren = FrameRenderer(cfg.preset)
    out = []
    try:
        for job in LD.progress_bar(jobs, f"render {split}", progress):
            rng = np.random.default_rng([cfg.seed, 7, 0 if split == "train" else 1, job.index])
            l_eps = lang.get(job.scene_id, [])
            n_eps = nav.get(job.scene_id, []) if "~" not in job.scene_id else []
            eps = n_eps + l_eps
            if not eps:
                raise RuntimeError(f"no episodes for scene {job.scene_id!r} (split {split})")
            state = ren.load(eps[0])
            scene = state.scene
            v_class, v_kind = _version_tables(scene, cls_index)
            n_walk = int(round(job.frames * cfg.walk_share))
            poses = walk_poses(state.geom, eps, n_walk, rng, preset, cfg.walk_every)
            poses += LD._poses(state, eps, job.frames - len(poses), rng, preset)
            descriptions: dict[str, list[list[str]]] = {}
            for ep in l_eps:
                i = scene.instance_index(ep["target_instance_id"])
                rows = descriptions.setdefault(str(i), [])
                for t in ep.get("descriptions", [ep["description"]]):
                    if [ep["lang_split"], t] not in rows:
                        rows.append([ep["lang_split"], t])
            attrs = _instance_attributes(scene, state.geom)
            frames = []
            for pose in poses:
                f = ren.render_frame(pose)
                seg = f["seg"]
                small = resize_rgb(f["rgb"], cfg.image_size)[0].permute(1, 2, 0)
                fr = {
                    "rgb": small.round().clamp(0, 255).to(torch.uint8).numpy(),
                    "inst": _resize_nearest(seg, cfg.image_size).astype(np.uint8),
                    "pose": pose.as_list(),
                    "colors": _instance_colours(f["rgb"], seg, attrs),
                }
                if full:
                    fr.update(
                        rgb_full=f["rgb"],
                        seg_full=seg.astype(np.uint8),
                        depth=f["depth"].astype(np.float16),
                        intrinsics=ren.u.render_frame()["intrinsics"][0].cpu().numpy(),
                        camera_pose=ren.u.camera_to_body(pose.horizon),
                    )
                frames.append(fr)
            out.append(
                {
                    "job": asdict(job),
                    "v_class": v_class,
                    "v_kind": v_kind,
                    "descriptions": descriptions,
                    "attributes": attrs,
                    "frames": frames,
                }
            )
    finally:
        ren.close()
    return out


def _instance_attributes(scene, geom) -> dict[int, dict]:
    """Per target instance: category, colour and size words, 3-D extent (m)."""
    out = {}
    for i, inst in enumerate(scene.instances):
        if inst.kind != "target":
            continue
        s = geom.target_samples(i)
        ext = float(np.max(s.max(axis=0) - s.min(axis=0))) if len(s) else float("nan")
        out[i] = {
            "category": inst.category,
            "color": inst.attributes.get("color"),
            "size": inst.attributes.get("size"),
            "extent": ext,
        }
    return out


def _instance_colours(rgb: np.ndarray, seg: np.ndarray, attrs: dict[int, dict]) -> list:
    """(colour word, pixel count, RGB sum) of each coloured target instance with >= 30 pixels."""
    rows = []
    flat = seg.ravel()
    cnt = np.bincount(flat, minlength=256)
    for i, a in attrs.items():
        if a["color"] and cnt[i + 1] >= 30:
            px = rgb.reshape(-1, 3)[flat == i + 1].astype(np.float64)
            rows.append((a["color"], int(len(px)), px.sum(axis=0).tolist()))
    return rows


# ----------------------------------------------------------------------------- assembly
def render_split(split: str, cfg: DataConfig, progress: bool = True) -> tuple[dict, dict]:
    """Render ``split`` and pack it: (arrays for ``<split>.npz``, per-version statistics)."""
    jobs = plan_jobs(split, cfg)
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
        results = sorted((r for p in parts for r in p), key=lambda r: r["job"]["index"])
    return pack(results, full=split == "val"), stats(results)


def pack(results: list[dict], full: bool) -> dict[str, np.ndarray]:
    keys = ["rgb", "inst", "pose"] + (
        ["rgb_full", "seg_full", "depth", "intrinsics", "camera_pose"] if full else []
    )
    cols: dict[str, list] = {k: [] for k in keys}
    f_version = []
    for v, r in enumerate(results):
        for fr in r["frames"]:
            for k in keys:
                cols[k].append(fr[k])
            f_version.append(v)
    data = {("frame_pose" if k == "pose" else k): np.stack(cols[k]) for k in keys}
    data["frame_pose"] = data["frame_pose"].astype(np.float32)
    data["frame_version"] = np.asarray(f_version, np.int32)
    data["versions"] = np.asarray([r["job"]["scene_id"] for r in results])
    data["v_class"] = np.stack([r["v_class"] for r in results])
    data["v_kind"] = np.stack([r["v_kind"] for r in results])
    data["v_descriptions"] = np.asarray([json.dumps(r["descriptions"]) for r in results])
    data["v_attributes"] = np.asarray(
        [json.dumps({str(k): v for k, v in r["attributes"].items()}) for r in results]
    )
    return data


def stats(results: list[dict]) -> dict:
    """Mean rendered colour per colour word and median extent per (class, size word)."""
    col: dict[str, list[float]] = {}
    ext: dict[str, list[float]] = {}
    for r in results:
        for fr in r["frames"]:
            for word, n, s in fr["colors"]:
                acc = col.setdefault(word, [0.0, 0.0, 0.0, 0.0])
                acc[0] += n
                for j in range(3):
                    acc[1 + j] += s[j]
        for a in r["attributes"].values():
            if math.isfinite(a["extent"]):
                ext.setdefault(a["category"], []).append(a["extent"])
                if a["size"]:
                    ext.setdefault(f"{a['category']}|{a['size']}", []).append(a["extent"])
    return {
        "colors": {w: [round(v / a[0], 1) for v in a[1:]] for w, a in sorted(col.items())},
        "color_pixels": {w: int(a[0]) for w, a in sorted(col.items())},
        "extents": {k: round(float(np.median(v)), 3) for k, v in sorted(ext.items())},
    }


def vocabulary(train_stats: dict) -> dict:
    """What the localizer ships to parse descriptions without the environment's tables."""
    from vista_mani.envs.episodes.language.descriptions import (
        RELATION_PHRASES,
        ROOM_NOUNS,
        SIZE_WORDS,
    )

    cls, nouns = class_table()
    ext = train_stats["extents"]
    return {
        "classes": cls,
        "nouns": nouns,
        "colors": train_stats["colors"],
        "sizes": {k: list(v) for k, v in SIZE_WORDS.items()},
        "size_reference": {c: ext[c] for c in cls if c in ext},
        "relations": {k: list(v) for k, v in RELATION_PHRASES.items()},
        "rooms": {k: list(v) for k, v in ROOM_NOUNS.items()},
    }


load_data = LD.load_data
"""Load ``<split>.npz`` into memory (the text localizer's loader: same npz layout rules)."""


def labels(data: dict[str, np.ndarray], frames: np.ndarray | None = None) -> np.ndarray:
    """(N, S, S) uint8 class ids of the stored instance maps."""
    idx = np.arange(len(data["inst"])) if frames is None else np.asarray(frames)
    table = data["v_class"][data["frame_version"][idx]]  # (N, 256)
    return (
        np.take_along_axis(table, data["inst"][idx].reshape(len(idx), -1).astype(np.int64), 1)
        .reshape(data["inst"][idx].shape)
        .astype(np.uint8)
    )


def content_config(cfg: DataConfig) -> dict:
    d = asdict(cfg)
    d.pop("out")
    d.pop("workers")
    return d


def generate(
    cfg: DataConfig, splits: Iterable[str] = ("train", "val"), progress: bool = True
) -> dict:
    """Render the splits, write ``<out>/<split>.npz`` and ``<out>/manifest.json``; returns the manifest."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    mpath = out / "manifest.json"
    for split in splits:
        t0 = time.time()
        data, st = render_split(split, cfg, progress)
        path = out / f"{split}.npz"
        tmp = out / f"{split}.tmp.npz"
        np.savez(tmp, **data)
        tmp.replace(path)
        manifest = json.loads(mpath.read_text()) if mpath.exists() else {}
        if manifest.get("config") not in (None, content_config(cfg)):
            manifest = {}
        manifest.update({"format": FORMAT, "config": content_config(cfg), "classes": classes()})
        manifest.setdefault("splits", {})[split] = {
            "frames": int(len(data["rgb"])),
            "scene_versions": int(len(data["versions"])),
            "file": path.name,
            "bytes": path.stat().st_size,
            "sha256": sha256(path),
            "seconds": round(time.time() - t0, 1),
            "class_pixels": np.bincount(labels(data).ravel(), minlength=len(classes())).tolist(),
        }
        if split == "train":
            manifest["vocabulary"] = vocabulary(st)
            manifest["train_stats"] = st
        manifest["hash"] = splits_hash(manifest["splits"])
        mpath.write_text(json.dumps(manifest, indent=1))
    return json.loads(mpath.read_text())


# ----------------------------------------------------------------------------- CLI
def add_data_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = DataConfig()
    parser.add_argument("--out", default=d.out, help=f"output folder (default {d.out})")
    parser.add_argument("--splits", nargs="+", default=["train", "val"], choices=["train", "val"])
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--image-size", type=int, default=d.image_size, help="model input side")
    parser.add_argument("--train-scenes", type=int, default=d.train_scenes)
    parser.add_argument("--val-scenes", type=int, default=d.val_scenes)
    parser.add_argument("--train-variants", type=int, default=d.train_variants)
    parser.add_argument("--train-frames", type=int, default=d.train_frames, help="per version")
    parser.add_argument("--val-frames", type=int, default=d.val_frames, help="per version")
    parser.add_argument("--workers", type=int, default=d.workers, help="rendering processes")
    parser.add_argument("--preset", default=d.preset)
    parser.add_argument("--no-progress", action="store_true")
    return parser


def data_cli(args: argparse.Namespace) -> int:
    """``vista-mani data semantic``: render train/val frames with class labels, print the counts."""
    cfg = DataConfig(
        out=args.out,
        seed=args.seed,
        image_size=args.image_size,
        train_scenes=args.train_scenes,
        val_scenes=args.val_scenes,
        train_variants=args.train_variants,
        train_frames=args.train_frames,
        val_frames=args.val_frames,
        workers=args.workers,
        preset=args.preset,
    )
    m = generate(cfg, args.splits, progress=not args.no_progress)
    for split in args.splits:
        s = m["splits"][split]
        print(
            f"{split}: {s['frames']} frames in {s['scene_versions']} scene versions, "
            f"{s['bytes'] / 1e6:.1f} MB, {s['seconds']} s"
        )
    print(f"manifest: {Path(cfg.out) / 'manifest.json'} (hash {m['hash']})")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = add_data_arguments(argparse.ArgumentParser(description=data_cli.__doc__))
    return data_cli(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
