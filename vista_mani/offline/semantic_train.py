"""Train the closed-set ``learned`` localizer (v2) on the frames of :mod:`.semantic_data`.

``vista-mani train semantic`` writes the shipped weights ``data/models/localizer_semantic.pt`` and its
card ``localizer_semantic.json`` (checkpoint in ``runs/semantic_train``; ``--resume`` continues a run,
so training can be spread over several sessions).

Training: cross-entropy (class weights from pixel frequencies, so small objects count) + soft Dice over
the object classes present, on the half-resolution logits; a 2x2 block of the label map keeps an
object pixel over background when it is downsampled, so a 3-pixel mug still supervises. Adam with the
shared warm-up + cosine schedule (:class:`.train_loop.TrainLoop`). **Style randomisation**: every
furniture, wall, floor and ceiling instance gets its own random colour gain per sample (targets keep
their category palettes, as the scenes do), plus global brightness and a horizontal flip.

Held-out TRAIN apartments: every ``holdout_every``-th train apartment (all its versions). They drive
early stopping (mean object-class IoU) and choose each class's threshold (:func:`choose_thresholds`):
the one with the best pixel F1 among those whose absent-object false-positive rate (frames without
the class in which >= 10 pixels fire) is <= ``max_absent_fpr``; when none qualifies, the one with the
lowest rate. Val is never used here.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from vista_mani.agents.localizers.semantic import (
    ModelConfig,
    SemSegNet,
    default_weights_path,
    save_weights,
)
from vista_mani.offline import semantic_data as sd
from vista_mani.offline.files import portable_path
from vista_mani.offline.train_loop import TrainLoop, start_run

THRESHOLDS = np.round(np.arange(0.05, 0.96, 0.025), 3)
MIN_PIXELS = 10
"""Pixels at 224x224 that make a detection (the env's ``min_target_pixels``)."""


@dataclass(frozen=True)
class TrainConfig:
    """Training run settings (defaults: ~35 minutes on 2 CPU cores)."""

    data: str = sd.DEFAULT_OUT
    out: str = str(default_weights_path())
    work: str = "runs/semantic_train"
    seed: int = 0
    steps: int = 6000
    batch: int = 16
    lr: float = 2e-3
    warmup: int = 100
    dice_weight: float = 0.5
    object_frame_weight: float = 3.0
    """Sampling weight of frames that show an object (target or uncommon) vs frames that do not."""
    holdout_every: int = 10
    eval_every: int = 250
    eval_frames: int = 400
    patience: int = 6
    time_limit_min: float = 35.0
    stop_at: int = 0
    threads: int = 2
    augment: bool = True
    max_absent_fpr: float = 0.05
    enc_channels: tuple[int, ...] = (16, 32, 64, 128)
    dec_channels: tuple[int, ...] = (64, 48, 32, 24)


# ----------------------------------------------------------------------------- data
def holdout_mask(data: dict[str, np.ndarray], every: int) -> np.ndarray:
    """Frames of every ``every``-th train apartment (sorted ids), all of its versions."""
    bases = sorted({v.split("~")[0] for v in data["versions"].tolist()})
    held = {b for i, b in enumerate(bases) if i % every == 0}
    v_held = np.array([v.split("~")[0] in held for v in data["versions"].tolist()])
    return v_held[data["frame_version"]]


def n_objects(classes: list[str]) -> int:
    """Classes 1..n are objects (ObjectNav + uncommon); the rest of the head is furniture."""
    return classes.index("table") - 1 if "table" in classes else len(classes) - 1


def downsample_labels(lab: torch.Tensor, n_obj: int) -> torch.Tensor:
    """(B, S, S) -> (B, S/2, S/2): an object pixel in a 2x2 block wins over the rest."""
    b, s, _ = lab.shape
    blocks = (
        lab.reshape(b, s // 2, 2, s // 2, 2).permute(0, 1, 3, 2, 4).reshape(b, s // 2, s // 2, 4)
    )
    is_obj = (blocks >= 1) & (blocks <= n_obj)
    obj = torch.where(is_obj, blocks, torch.zeros_like(blocks)).amax(-1)
    return torch.where(obj > 0, obj, blocks[..., 0])


def augment(
    rgb: torch.Tensor, inst: torch.Tensor, kinds: torch.Tensor, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Style randomisation (module docstring). rgb (B, S, S, 3) float, inst (B, S, S) long,
    kinds (B, 256) long; returns (rgb, flip flags)."""
    b = rgb.shape[0]
    gains = torch.from_numpy(rng.uniform(0.55, 1.45, (b, 256, 3)).astype(np.float32))
    gains = torch.where((kinds == 2)[..., None], torch.ones_like(gains), gains)
    per_px = torch.gather(gains, 1, inst.reshape(b, -1, 1).expand(-1, -1, 3)).reshape(rgb.shape)
    light = torch.from_numpy(rng.uniform(0.75, 1.25, (b, 1, 1, 1)).astype(np.float32))
    out = (rgb * per_px * light).clamp(0, 255)
    flip = torch.from_numpy(rng.random(b) < 0.5)
    return out, flip


def class_weights(pixels: np.ndarray) -> torch.Tensor:
    """CE weights (freq / median)^-0.5, clipped to [0.2, 10]; absent classes get 1."""
    f = pixels / max(1, pixels.sum())
    med = np.median(f[f > 0])
    w = np.where(f > 0, np.clip((f / med) ** -0.5, 0.2, 10.0), 1.0)
    return torch.tensor(w, dtype=torch.float32)


def loss_fn(
    logits: torch.Tensor, target: torch.Tensor, weights: torch.Tensor, n_obj: int, dice_w: float
) -> torch.Tensor:
    ce = F.cross_entropy(logits, target, weight=weights)
    if dice_w <= 0:
        return ce
    probs = torch.softmax(logits, 1)
    present = torch.unique(target)
    present = present[(present >= 1) & (present <= n_obj)]
    if len(present) == 0:
        return ce
    p = probs[:, present]
    t = (target[:, None] == present[None, :, None, None]).float()
    inter = (p * t).sum((0, 2, 3))
    dice = 1 - (2 * inter + 1) / (p.sum((0, 2, 3)) + t.sum((0, 2, 3)) + 1)
    return ce + dice_w * dice.mean()


# ----------------------------------------------------------------------------- evaluation
@torch.no_grad()
def predict(model: SemSegNet, rgb: np.ndarray, out_size: int | None = None, batch: int = 32):
    """Softmax probabilities (N, K, s, s) of uint8 frames (N, S, S, 3), upsampled to ``out_size``."""
    model.eval()
    for i in range(0, len(rgb), batch):
        x = torch.from_numpy(rgb[i : i + batch]).permute(0, 3, 1, 2).float()
        logits = model(x)
        if out_size is not None:
            logits = F.interpolate(logits, size=(out_size, out_size), mode="bilinear")
        yield i, torch.softmax(logits, 1)


def quick_iou(model: SemSegNet, rgb: np.ndarray, lab: np.ndarray, n_obj: int) -> float:
    """Mean IoU over object classes present (argmax at half resolution): the early-stopping metric."""
    inter = np.zeros(n_obj + 1)
    union = np.zeros(n_obj + 1)
    for i, probs in predict(model, rgb):
        pred = probs.argmax(1)
        t = downsample_labels(torch.from_numpy(lab[i : i + len(pred)]).long(), n_obj)
        for c in range(1, n_obj + 1):
            pc, tc = pred == c, t == c
            inter[c] += float((pc & tc).sum())
            union[c] += float((pc | tc).sum())
    ok = union[1:] > 0
    return float(np.mean(inter[1:][ok] / union[1:][ok])) if ok.any() else 0.0


def threshold_stats(model: SemSegNet, rgb: np.ndarray, lab_full: np.ndarray, classes: list[str]):
    """Per class and threshold, at the agent's 224x224: TP / FP / FN pixels and absent-frame firings.

    One pass of histograms: each probability falls in the bin of the highest threshold it reaches,
    so reverse cumulative sums give the counts at every threshold at once."""
    k, nt = len(classes), len(THRESHOLDS)
    tp, fp, fn = np.zeros((k, nt)), np.zeros((k, nt)), np.zeros((k, nt))
    fired, absent = np.zeros((k, nt)), np.zeros(k)
    edges = torch.tensor(THRESHOLDS, dtype=torch.float32)
    size = lab_full.shape[-1]
    for i, probs in predict(model, rgb, out_size=size, batch=8):
        t = torch.from_numpy(lab_full[i : i + len(probs)]).long()
        b = len(probs)
        # bin j + 1 = reaches THRESHOLDS[j] but not THRESHOLDS[j + 1]; bin 0 = below all
        bins = torch.bucketize(probs[:, 1:].contiguous(), edges, right=True)  # (B, K-1, s, s)
        for c in range(1, k):
            bc, gt = bins[:, c - 1], t == c
            pos = torch.bincount(bc[gt], minlength=nt + 1).numpy()[1:]
            neg = torch.bincount(bc[~gt], minlength=nt + 1).numpy()[1:]
            at_pos = np.cumsum(pos[::-1])[::-1]  # pixels >= THRESHOLDS[j]
            tp[c] += at_pos
            fn[c] += pos.sum() + float((bc[gt] == 0).sum()) - at_pos
            fp[c] += np.cumsum(neg[::-1])[::-1]
            a = ~gt.reshape(b, -1).any(1)
            absent[c] += float(a.sum())
            if a.any():
                fb = bc[a].reshape(int(a.sum()), -1)
                off = torch.arange(len(fb))[:, None] * (nt + 1)
                h = torch.bincount((fb + off).ravel(), minlength=len(fb) * (nt + 1))
                h = h.reshape(len(fb), nt + 1)[:, 1:].numpy()
                per_thr = np.cumsum(h[:, ::-1], axis=1)[:, ::-1]
                fired[c] += (per_thr >= MIN_PIXELS).sum(0)
    return {"tp": tp, "fp": fp, "fn": fn, "fired": fired, "absent": absent}


def choose_thresholds(st: dict, classes: list[str], max_fpr: float) -> tuple[dict, dict]:
    """Per-class threshold (module docstring) and the held-out metrics at it."""
    out, report = {}, {}
    for c in range(1, len(classes)):
        tp, fp, fn = st["tp"][c], st["fp"][c], st["fn"][c]
        if tp[0] + fn[0] == 0:
            continue
        f1 = 2 * tp / np.maximum(1, 2 * tp + fp + fn)
        fpr = st["fired"][c] / max(1.0, st["absent"][c])
        ok = fpr <= max_fpr
        j = int(np.argmax(np.where(ok, f1, -1))) if ok.any() else int(np.argmin(fpr))
        out[classes[c]] = float(THRESHOLDS[j])
        report[classes[c]] = {
            "threshold": float(THRESHOLDS[j]),
            "iou": float(tp[j] / max(1, tp[j] + fp[j] + fn[j])),
            "precision": float(tp[j] / max(1, tp[j] + fp[j])),
            "recall": float(tp[j] / max(1, tp[j] + fn[j])),
            "absent_fpr": float(fpr[j]),
        }
    return out, report


def full_labels(data: dict, frames: np.ndarray, size: int) -> np.ndarray:
    """Class labels at ``size`` (nearest from the stored instance maps, or from ``seg_full``)."""
    if "seg_full" in data and data["seg_full"].shape[-1] == size:
        table = data["v_class"][data["frame_version"][frames]]
        seg = data["seg_full"][frames].reshape(len(frames), -1).astype(np.int64)
        return np.take_along_axis(table, seg, 1).reshape(len(frames), size, size)
    lab = sd.labels(data, frames)
    return sd._resize_nearest(lab.transpose(1, 2, 0), size).transpose(2, 0, 1)


# ----------------------------------------------------------------------------- training
def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> dict:
    """Train, choose per-class thresholds on held-out train apartments, ship weights and card."""
    rng, work = start_run(cfg)
    data_dir = Path(cfg.data)
    manifest = json.loads((data_dir / "manifest.json").read_text())
    data = sd.load_data(data_dir / "train.npz")
    classes = list(manifest["classes"])
    n_obj = n_objects(classes)
    lab = sd.labels(data)
    held = holdout_mask(data, cfg.holdout_every)
    tr, ho = np.flatnonzero(~held), np.flatnonzero(held)
    has_obj = ((lab >= 1) & (lab <= n_obj)).reshape(len(lab), -1).any(1)
    w = np.where(has_obj[tr], cfg.object_frame_weight, 1.0)
    w = w / w.sum()
    cw = class_weights(np.bincount(lab[tr].ravel(), minlength=len(classes)).astype(np.float64))
    mcfg = ModelConfig(
        num_classes=len(classes),
        image_size=int(data["rgb"].shape[1]),
        enc_channels=tuple(cfg.enc_channels),
        dec_channels=tuple(cfg.dec_channels),
    )
    model = SemSegNet(mcfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    ho_eval = np.sort(rng.permutation(ho)[: cfg.eval_frames])
    kinds_all = torch.from_numpy(data["v_kind"].astype(np.int64))
    loop = TrainLoop(cfg, work, model, opt, rng, higher_is_better=True)
    loop.start("train semantic", resume=resume, progress=progress)
    while loop.running:
        model.train()
        idx = np.sort(rng.choice(tr, size=cfg.batch, p=w))
        rgb = torch.from_numpy(data["rgb"][idx]).float()
        target = torch.from_numpy(lab[idx]).long()
        if cfg.augment:
            inst = torch.from_numpy(data["inst"][idx].astype(np.int64))
            rgb, flip = augment(rgb, inst, kinds_all[data["frame_version"][idx]], rng)
            rgb[flip] = rgb[flip].flip(2)
            target[flip] = target[flip].flip(2)
        loop.set_lr()
        logits = model(rgb.permute(0, 3, 1, 2))
        loss = loss_fn(logits, downsample_labels(target, n_obj), cw, n_obj, cfg.dice_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if loop.step_done(float(loss.detach()), loss=f"{np.mean(loop.losses[-50:]):.3f}"):
            iou = quick_iou(model, data["rgb"][ho_eval], lab[ho_eval], n_obj)
            loop.record(iou, holdout_iou=iou)
            print(f"\nstep {loop.step}: held-out object IoU {iou:.3f}", file=sys.stderr)
    done = loop.finish()
    lab_full = full_labels(data, ho, 224)
    st = threshold_stats(model, data["rgb"][ho], lab_full, classes)
    thresholds, holdout = choose_thresholds(st, classes, cfg.max_absent_fpr)
    meta = {"data_hash": manifest.get("hash"), **{k: done[k] for k in ("steps", "best_step")}}
    size = save_weights(cfg.out, model, thresholds, manifest["vocabulary"], meta)
    card = {
        "model": "semantic localizer v2: closed-set U-Net over the agent's views (34 classes)",
        "weights": portable_path(cfg.out),
        "weights_bytes": size,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "model_config": asdict(mcfg),
        "train_config": {**asdict(cfg), "out": portable_path(cfg.out)},
        "data": {
            "dir": str(cfg.data),
            "manifest_hash": manifest.get("hash"),
            "train_frames": int(len(tr)),
            "holdout_frames": int(len(ho)),
        },
        **done,
        "thresholds": thresholds,
        "holdout_train": holdout,
    }
    Path(cfg.out).with_suffix(".json").write_text(json.dumps(card, indent=1, default=float))
    obj = [c for c in classes[1 : n_obj + 1] if c in holdout]
    print(
        f"weights {cfg.out} ({size / 1e6:.2f} MB); held-out train: mean object IoU "
        f"{np.mean([holdout[c]['iou'] for c in obj]):.3f}, mean absent FPR "
        f"{np.mean([holdout[c]['absent_fpr'] for c in obj]):.3f}"
    )
    return card


# ----------------------------------------------------------------------------- CLI
def add_train_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = TrainConfig()
    parser.add_argument("--data", default=d.data)
    parser.add_argument("--out", default=d.out, help="weights file (card written beside it)")
    parser.add_argument("--work", default=d.work, help="checkpoint folder")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--steps", type=int, default=d.steps)
    parser.add_argument("--batch", type=int, default=d.batch)
    parser.add_argument("--lr", type=float, default=d.lr)
    parser.add_argument("--eval-every", type=int, default=d.eval_every)
    parser.add_argument(
        "--patience",
        type=int,
        default=d.patience,
        help="early stop after this many evaluations without a held-out gain (raise it when a "
        "--resume with more --steps restarts the cosine schedule: the IoU dips first)",
    )
    parser.add_argument("--time-limit-min", type=float, default=d.time_limit_min)
    parser.add_argument("--stop-at", type=int, default=d.stop_at)
    parser.add_argument("--threads", type=int, default=d.threads)
    parser.add_argument("--resume", action="store_true", help="continue <work>/checkpoint.pt")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def train_cli(args: argparse.Namespace) -> int:
    """``vista-mani train semantic``: train localizer v2 and write its shipped weights + card."""
    cfg = TrainConfig(
        data=args.data,
        out=args.out,
        work=args.work,
        seed=args.seed,
        steps=args.steps,
        batch=args.batch,
        lr=args.lr,
        eval_every=args.eval_every,
        patience=args.patience,
        time_limit_min=args.time_limit_min,
        stop_at=args.stop_at,
        threads=args.threads,
    )
    train(cfg, resume=args.resume, progress=not args.no_progress)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = add_train_arguments(argparse.ArgumentParser(description=train_cli.__doc__))
    return train_cli(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
