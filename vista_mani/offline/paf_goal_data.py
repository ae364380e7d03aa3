"""Training and measurement samples for the goal-conditioned Perceptual Alignment Filter.

Why these frames: the /1 filter learned from 1,832 imagination-data views looking at a goal; the
agent sees exploration frames, most without its goal. The localizer-v2 frames
(:mod:`.semantic_data`, ``runs/semantic_data``: exploration walks, approaches, random poses, 160x160
with per-pixel classes) are that distribution. One sample = a frame and a goal:

* with probability ``positive_prob`` an object class present in the frame (>= ``min_pixels`` of it;
  class first, uniformly over the 24 object classes, then a frame showing it): target = its mask;
* otherwise an object class absent from the frame (target empty); with probability
  ``hard_negative_prob`` one the shipped localizer falsely detects there
  (:mod:`.paf_hard_negatives`), the cases the agent asks the filter about.

Goal text as the agent gets it (:func:`vista_mani.agents.localizers.base.goal_text` of an ObjectNav
task: "alarm clock", "garbage can", "traffic cone"). Imagined inputs exactly as the agent makes them
(``ImagineAndAlign._imagine``): the shipped ``diffusion`` imaginer with the agent's DDIM steps,
caption = ``TemplateCaptioner.static(goal, category)``, or with probability ``dynamic_prob`` a
dynamic-mode caption "<room> with <furniture> and <goal>" (a random furniture noun of the caption
priors and its room); I_SD = ``imagine(caption, caption_seed(caption) ^ 0)`` (one per caption),
I_inpaint = ``inpaint(view, inpaint_mask((side, side)), caption, caption_seed(caption) + 1)`` where
``view`` is the frame area-resized to the filter's side and rounded to uint8. Batched inpainting
gives the same images as the agent's one-at-a-time calls (per-sample seeds and generators).

Parts: ``train`` and ``holdout`` from ``train.npz`` (every ``holdout_every``-th train apartment is
held out, :func:`.semantic_train.holdout_mask`); ``val`` from ``val.npz`` (measurement only).
Positives of ``holdout`` and ``val`` also get a **swap**: another object class absent from the frame,
its caption (same mode and furniture) and its own I_inpaint, for the swap test.

Written to ``<work>/<part>.npz`` (default ``runs/paf_goal``); inpaintings are cached per chunk under
``<work>/chunks/<key>/`` so a killed build resumes; ``<work>/manifest.json`` holds the config, counts
and the measured seconds per inpainting.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

FORMAT = "vista-mani-paf-goal-data"
PARTS = ("train", "holdout", "val")


@dataclass(frozen=True)
class GoalDataConfig:
    """Defaults: ~2,000 train-side inpaintings, <= 12 minutes on one thread at ~0.3 s each."""

    semantic: str = "runs/semantic_data"
    work: str = "runs/paf_goal"
    seed: int = 0
    train_samples: int = 1700
    holdout_samples: int = 300
    val_samples: int = 400
    positive_prob: float = 0.6
    dynamic_prob: float = 0.5
    hard_negative_prob: float = 0.0
    """Share of the negatives that are localizer false alarms (0: random absent classes only)."""
    hard_candidates: int = 4000
    """Frames of a part scanned for false alarms (seeded subset)."""
    min_pixels: int = 40
    """Pixels of the class at 160x160 that make a frame show it (~5 at the 56x56 map)."""
    holdout_every: int = 10
    image_size: int = 112
    """The filter's input side, where the agent inpaints (``paf.cfg.image_size``)."""
    imagination: str = "diffusion"
    imagine_steps: int = 8
    """DDIM steps: the agent's default ``imagine_steps``."""
    chunk: int = 32
    threads: int = 1


# ----------------------------------------------------------------------------- frames
def _npz_member(path: Path, key: str) -> np.ndarray:
    """One array of an uncompressed ``.npz`` as a read-only memmap (the train split is 2 GB)."""
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(f"{key}.npy")
    if info.compress_type != zipfile.ZIP_STORED:
        with np.load(path, allow_pickle=False) as z:
            return z[key]
    with open(path, "rb") as f:
        f.seek(info.header_offset)
        head = f.read(30)
        start = info.header_offset + 30 + int.from_bytes(head[26:28], "little")
        start += int.from_bytes(head[28:30], "little")
        f.seek(start)
        major, _ = np.lib.format.read_magic(f)
        read = (
            np.lib.format.read_array_header_1_0
            if major == 1
            else np.lib.format.read_array_header_2_0
        )
        shape, fortran, dtype = read(f)
        offset = f.tell()
    return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="CF"[fortran])


def load_frames(path: Path) -> dict[str, np.ndarray]:
    """``rgb`` / ``inst`` (memmaps) and the small per-version tables of a semantic-data split."""
    out = {k: _npz_member(path, k) for k in ("rgb", "inst")}
    with np.load(path, allow_pickle=False) as z:
        out.update({k: z[k] for k in ("frame_version", "versions", "v_class")})
    return out


def class_pixels(frames: dict[str, np.ndarray], n_classes: int, block: int = 1000) -> np.ndarray:
    """(N, n_classes) pixels of each class per frame."""
    n = len(frames["inst"])
    out = np.zeros((n, n_classes), np.int64)
    for s in range(0, n, block):
        idx = np.arange(s, min(n, s + block))
        table = frames["v_class"][frames["frame_version"][idx]].astype(np.int64)
        inst = np.asarray(frames["inst"][idx]).reshape(len(idx), -1).astype(np.int64)
        lab = np.take_along_axis(table, inst, 1)
        flat = (np.arange(len(idx))[:, None] * n_classes + lab).ravel()
        out[idx] = np.bincount(flat, minlength=len(idx) * n_classes).reshape(len(idx), -1)
    return out


def class_mask(frames: dict[str, np.ndarray], frame: int, cls: int) -> np.ndarray:
    table = frames["v_class"][frames["frame_version"][frame]]
    return table[np.asarray(frames["inst"][frame]).astype(np.int64)] == cls


# ----------------------------------------------------------------------------- goals, captions
def goal_words(category: str) -> str:
    """The goal text the agent gets for an ObjectNav episode of ``category``."""
    from vista_mani.agents.api import TaskSpec
    from vista_mani.agents.localizers.base import goal_text

    return goal_text(TaskSpec("objectnav", category, None, {}, "paf-goal-data"))


def dynamic_caption(goal: str, furniture: str, priors: dict) -> str:
    """The dynamic-mode caption grammar (``TemplateCaptioner.dynamic``) with one furniture noun."""
    from vista_mani.agents.vista.captions.template import article, with_article

    room = priors["room_of_furniture"].get(furniture, "room")
    return f"{article(room)} with {article(furniture)} and {with_article(goal)}"


def plan(
    part: str,
    cfg: GoalDataConfig,
    pixels: np.ndarray,
    pool: np.ndarray,
    classes: list[str],
    false_alarms: np.ndarray | None = None,
):
    """The samples of ``part``: frame, class, goal text, caption (and the swap for holdout/val).
    ``false_alarms``: (M, 2) rows (k, j) of :func:`.paf_hard_negatives.mine_false_alarms`, drawn
    for a negative with probability ``cfg.hard_negative_prob`` (``hard`` marks them)."""
    from vista_mani.agents.vista.captions.template import TemplateCaptioner

    cap = TemplateCaptioner()
    furniture = sorted(cap.priors["room_of_furniture"])
    n = {"train": cfg.train_samples, "holdout": cfg.holdout_samples, "val": cfg.val_samples}[part]
    rng = np.random.default_rng([cfg.seed, 11, PARTS.index(part)])
    obj = np.arange(1, len(classes))
    present = pixels[pool][:, obj] >= cfg.min_pixels
    absent = pixels[pool][:, obj] == 0
    showable = np.flatnonzero(present.any(0))
    rows: list[dict] = []
    for _ in range(n):
        positive, hard = bool(rng.random() < cfg.positive_prob), False
        if positive:
            j = int(rng.choice(showable))
            k = int(rng.choice(np.flatnonzero(present[:, j])))
        elif (
            cfg.hard_negative_prob > 0
            and false_alarms is not None
            and len(false_alarms)
            and rng.random() < cfg.hard_negative_prob
        ):
            k, j = (int(v) for v in false_alarms[rng.integers(len(false_alarms))])
            hard = True
        else:
            k = int(rng.integers(len(pool)))
            j = int(rng.choice(np.flatnonzero(absent[k])))
        furn = str(rng.choice(furniture)) if rng.random() < cfg.dynamic_prob else ""

        def caption(c: int, furn: str = furn) -> str:
            goal = goal_words(classes[c])
            return dynamic_caption(goal, furn, cap.priors) if furn else cap.static(goal, classes[c])

        c = int(obj[j])
        row = {"frame": int(pool[k]), "cls": c, "positive": positive, "furniture": furn}
        row["hard"] = hard
        row.update(goal=goal_words(classes[c]), caption=caption(c), swap_cls=-1)
        row.update(swap_goal="", swap_caption="")
        if positive and part != "train":
            others = [int(obj[i]) for i in np.flatnonzero(absent[k]) if obj[i] != c]
            s = int(rng.choice(others))
            row.update(swap_cls=s, swap_goal=goal_words(classes[s]), swap_caption=caption(s))
        rows.append(row)
    return rows


# ----------------------------------------------------------------------------- build
def data_key(cfg: GoalDataConfig, imaginer_desc: dict, manifest_hash: str) -> str:
    d = asdict(cfg)
    for k in ("work", "semantic", "chunk", "threads"):
        d.pop(k)
    if not d["hard_negative_prob"]:  # the key of data built before hard negatives existed
        d.pop("hard_negative_prob"), d.pop("hard_candidates")
    else:
        from vista_mani.offline.paf_hard_negatives import localizer_sha

        d["localizer"] = localizer_sha()  # the false alarms are this localizer's
    blob = json.dumps([d, imaginer_desc, manifest_hash], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def _views(rgb: np.ndarray, side: int) -> np.ndarray:
    """The agent's ``small`` view: area-resized to ``side``, rounded to uint8."""
    from vista_mani.agents.vista.models.paf import to_input

    x = to_input(np.asarray(rgb), side)
    return (x.permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8)


def build(cfg: GoalDataConfig, parts=PARTS, progress: bool = True) -> dict:
    """Write ``<work>/<part>.npz`` for ``parts`` (skipping those already built for this key) and
    ``<work>/imagined_sd.npz``; returns the manifest."""
    import torch

    from vista_mani.agents.vista.imagination.base import caption_seed, make_imaginer
    from vista_mani.agents.vista.imagination.diffusion import inpaint_mask
    from vista_mani.offline.semantic_train import holdout_mask

    torch.set_num_threads(cfg.threads)
    sem, work = Path(cfg.semantic), Path(cfg.work)
    sem_manifest = json.loads((sem / "manifest.json").read_text())
    classes = list(sem_manifest["classes"])
    n_obj = classes.index("table") - 1 if "table" in classes else len(classes) - 1
    imaginer = make_imaginer(cfg.imagination, steps=cfg.imagine_steps)
    key = data_key(cfg, imaginer.describe(), str(sem_manifest.get("hash")))
    mpath = work / "manifest.json"
    manifest = json.loads(mpath.read_text()) if mpath.is_file() else {}
    if manifest.get("key") != key:
        manifest = {"format": FORMAT, "key": key, "config": asdict(cfg), "parts": {}}
    manifest.update(
        imagination=imaginer.describe(),
        semantic_manifest_hash=sem_manifest.get("hash"),
        classes=classes[: n_obj + 1],
    )
    chunks = work / "chunks" / key
    chunks.mkdir(parents=True, exist_ok=True)
    side = cfg.image_size
    mask = inpaint_mask((side, side))
    for part in parts:
        out = work / f"{part}.npz"
        if out.is_file() and manifest["parts"].get(part, {}).get("key") == key:
            continue
        split = "val" if part == "val" else "train"
        frames = load_frames(sem / f"{split}.npz")
        pix_path = work / f"class_pixels_{split}_{sem_manifest.get('hash')}.npy"
        if pix_path.is_file():
            pixels = np.load(pix_path)
        else:
            pixels = class_pixels(frames, len(classes))
            np.save(pix_path, pixels)
        pixels = pixels[:, : n_obj + 1]
        if split == "val":
            pool = np.arange(len(pixels))
        else:
            held = holdout_mask(frames, cfg.holdout_every)
            pool = np.flatnonzero(held if part == "holdout" else ~held)
        alarms = None
        if cfg.hard_negative_prob > 0:
            from vista_mani.offline.paf_hard_negatives import mine_false_alarms

            rng = np.random.default_rng([cfg.seed, 13, PARTS.index(part)])
            obj = np.arange(1, n_obj + 1)
            alarms = mine_false_alarms(frames["rgb"], pixels, pool, obj, cfg.hard_candidates, rng)
        rows = plan(part, cfg, pixels, pool, classes[: n_obj + 1], alarms)
        fidx = np.array([r["frame"] for r in rows])
        views = np.concatenate(
            [_views(frames["rgb"][fidx[s : s + 256]], side) for s in range(0, len(fidx), 256)]
        )
        jobs = [("inpaint", i, r["caption"]) for i, r in enumerate(rows)]
        jobs += [
            ("swap_inpaint", i, r["swap_caption"]) for i, r in enumerate(rows) if r["swap_goal"]
        ]
        res = {"inpaint": np.zeros_like(views), "swap_inpaint": np.zeros_like(views)}
        t0, n_made = time.time(), 0
        bar = tqdm(total=len(jobs), desc=f"inpaint {part}", file=sys.stderr, disable=not progress)
        for c0 in range(0, len(jobs), cfg.chunk):
            job = jobs[c0 : c0 + cfg.chunk]
            cpath = chunks / f"{part}_{c0 // cfg.chunk:04d}.npy"
            if cpath.is_file():
                imgs = np.load(cpath)
            else:
                caps = [c for _, _, c in job]
                imgs = imaginer.inpaint_many(
                    views[[i for _, i, _ in job]],
                    np.repeat(mask[None], len(job), 0),
                    caps,
                    [caption_seed(c) + 1 for c in caps],
                )
                np.save(cpath.with_suffix(".tmp.npy"), imgs)
                cpath.with_suffix(".tmp.npy").replace(cpath)
                n_made += len(job)
            for (field, i, _), img in zip(job, imgs, strict=True):
                res[field][i] = img
            bar.update(len(job))
        bar.close()
        seconds = time.time() - t0
        arrays = {
            "obs": views,
            "mask": np.stack([class_mask(frames, r["frame"], r["cls"]) for r in rows]),
            "inpaint": res["inpaint"],
            "scene": np.array(
                [str(frames["versions"][frames["frame_version"][f]]).split("~")[0] for f in fidx]
            ),
        }
        for k in ("frame", "cls", "positive", "hard", "goal", "caption", "furniture"):
            arrays[k] = np.array([r[k] for r in rows])
        if part != "train":
            arrays["swap_inpaint"] = res["swap_inpaint"]
            for k in ("swap_cls", "swap_goal", "swap_caption"):
                arrays[k] = np.array([r[k] for r in rows])
        tmp = work / f"{part}.tmp.npz"
        np.savez(tmp, **arrays)
        tmp.replace(out)
        manifest["parts"][part] = {
            "key": key,
            "samples": len(rows),
            "positives": int(arrays["positive"].sum()),
            "hard_negatives": int(arrays["hard"].sum()),
            "false_alarms_found": None if alarms is None else len(alarms),
            "dynamic_captions": int((arrays["furniture"] != "").sum()),
            "frames": int(len(set(fidx.tolist()))),
            "apartments": int(len(set(arrays["scene"].tolist()))),
            "inpaintings": len(jobs),
            "inpaint_seconds": round(seconds, 1),
            "seconds_per_inpaint": round(seconds / n_made, 3) if n_made else None,
        }
        mpath.write_text(json.dumps(manifest, indent=1))
    _imagine_all(work, imaginer, manifest, key, parts)
    mpath.write_text(json.dumps(manifest, indent=1))
    return manifest


def _imagine_all(work: Path, imaginer, manifest: dict, key: str, parts) -> None:
    """I_SD for every caption of the built parts, one per caption, in ``imagined_sd.npz``."""
    from vista_mani.agents.vista.imagination.base import caption_seed

    caps: list[str] = []
    for part in PARTS:
        if (work / f"{part}.npz").is_file() and part in manifest["parts"]:
            with np.load(work / f"{part}.npz", allow_pickle=False) as z:
                caps += z["caption"].tolist() + (
                    z["swap_caption"].tolist() if part != "train" else []
                )
    caps = sorted({c for c in caps if c})
    path = work / "imagined_sd.npz"
    have: dict[str, np.ndarray] = {}
    if path.is_file() and manifest.get("sd_key") == key:
        with np.load(path, allow_pickle=False) as z:
            have = dict(zip(z["captions"].tolist(), z["sd"], strict=True))
    todo = [c for c in caps if c not in have]
    t0 = time.time()
    for s in range(0, len(todo), 32):
        cs = todo[s : s + 32]
        for c, img in zip(
            cs, imaginer.imagine_many(cs, [caption_seed(c) ^ 0 for c in cs]), strict=True
        ):
            have[c] = img
    if todo:
        manifest["seconds_per_image"] = round((time.time() - t0) / len(todo), 3)
    names = sorted(have)
    np.savez(
        work / "imagined_sd.tmp.npz",
        captions=np.array(names),
        sd=np.stack([have[c] for c in names]),
    )
    (work / "imagined_sd.tmp.npz").replace(path)
    manifest.update(sd_key=key, captions=len(names))


def load(work: str | Path, part: str) -> dict[str, np.ndarray]:
    """``<work>/<part>.npz`` with ``sd`` (N, s, s, 3): each sample's I_SD (and ``swap_sd``)."""
    work = Path(work)
    with np.load(work / f"{part}.npz", allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    with np.load(work / "imagined_sd.npz", allow_pickle=False) as z:
        by = {c: i for i, c in enumerate(z["captions"].tolist())}
        sd = z["sd"]
    d["sd"] = sd[[by[c] for c in d["caption"].tolist()]]
    if "swap_caption" in d:
        d["swap_sd"] = np.stack(
            [sd[by[c]] if c else np.zeros_like(sd[0]) for c in d["swap_caption"].tolist()]
        )
    return d


# ----------------------------------------------------------------------------- CLI
def main(argv: list[str] | None = None) -> int:
    d = GoalDataConfig()
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--semantic", default=d.semantic)
    p.add_argument("--work", default=d.work)
    p.add_argument("--parts", nargs="+", default=list(PARTS), choices=PARTS)
    p.add_argument("--train-samples", type=int, default=d.train_samples)
    p.add_argument("--holdout-samples", type=int, default=d.holdout_samples)
    p.add_argument("--val-samples", type=int, default=d.val_samples)
    p.add_argument("--hard-negative-prob", type=float, default=d.hard_negative_prob)
    p.add_argument("--threads", type=int, default=d.threads)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    cfg = GoalDataConfig(
        semantic=a.semantic,
        work=a.work,
        train_samples=a.train_samples,
        holdout_samples=a.holdout_samples,
        val_samples=a.val_samples,
        hard_negative_prob=a.hard_negative_prob,
        threads=a.threads,
    )
    m = build(cfg, a.parts, not a.no_progress)
    print(json.dumps(m["parts"], indent=1), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
