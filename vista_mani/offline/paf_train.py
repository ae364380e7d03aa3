"""``vista-mani train paf``: train the Perceptual Alignment Filter on (O_t, I_SD, I_inpaint, A_GT).

Reads ``vista-mani data imagine``'s ``train.npz``; writes the shipped ``data/models/paf.pt`` (fp16,
with its threshold) and the card ``paf.json``; checkpoints and imagined inputs go to ``--work``
(``runs/paf_train``).

The imagined inputs are made once per data split by the chosen imagination backend (default: the
shipped ``diffusion`` model; I_SD per goal caption, I_inpaint per observation with
:func:`~vista_mani.agents.vista.imagination.diffusion.inpaint_mask`) and cached in
``<work>/imagined_<split>_<key>.npz``. Training: Adam 1e-4 (the seed's setting), BCE + soft Dice,
horizontal flips, imagined inputs blanked with probability ``blank_prob``. Every 10th train
apartment is held out; its pixel F1 at the best threshold drives early stopping and picks the
shipped step and the threshold. Checkpoints every evaluation (``--resume``), a wall-clock limit and
``--stop-at`` as in the other trainers.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from vista_mani.agents.vista.imagination.base import caption_seed
from vista_mani.agents.vista.models import paf as P
from vista_mani.offline.train_loop import TrainLoop, start_run

DATA = "runs/imagination_data"


@dataclass(frozen=True)
class TrainConfig:
    data: str = DATA
    out: str = str(P.DEFAULT_WEIGHTS)
    work: str = "runs/paf_train"
    imagination: str = "diffusion"
    seed: int = 0
    steps: int = 1500
    batch: int = 16
    lr: float = 1e-4
    dice_weight: float = 1.0
    blank_prob: float = 0.25
    holdout_every: int = 10
    eval_every: int = 100
    patience: int = 5
    time_limit_min: float = 30.0
    stop_at: int = 0
    threads: int = 2
    resnet_weights: str = ""
    """A torchvision ResNet-18 ``.pth`` to start the encoder from (default: random init)."""


# ----------------------------------------------------------------------------- imagined inputs
def imagined_inputs(
    data: dict[str, np.ndarray], imaginer, work: Path, split: str, progress: bool = True
) -> dict[str, np.ndarray]:
    """``sd`` (G, s, s, 3) per goal and ``inpaint`` (N, S, S, 3) per observation, cached on disk."""
    from vista_mani.agents.vista.imagination.diffusion import inpaint_mask

    key = hashlib.sha256(
        json.dumps(imaginer.describe(), sort_keys=True).encode()
        + data["obs_rgb"][:: max(1, len(data["obs_rgb"]) // 16)].tobytes()
        + "|".join(data["goal_caption"].tolist()).encode()
    ).hexdigest()[:12]
    path = work / f"imagined_{split}_{key}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    caps = data["goal_caption"].tolist()
    uniq = list(dict.fromkeys(caps))
    batch = 32
    it = range(0, len(uniq), batch)
    bar = _bar(len(uniq) + len(data["obs_rgb"]), f"imagine {split} ({imaginer.name})", progress)
    t0 = time.time()
    by_cap: dict[str, np.ndarray] = {}
    for s in it:
        cs = uniq[s : s + batch]
        for c, img in zip(
            cs, imaginer.imagine_many(cs, [caption_seed(c) for c in cs]), strict=True
        ):
            by_cap[c] = img
        bar.update(len(cs))
    t_imagine = (time.time() - t0) / max(1, len(uniq))
    sd = np.stack([by_cap[c] for c in caps])
    obs = data["obs_rgb"]
    m = inpaint_mask(obs.shape[1:3])
    inp = np.empty_like(obs)
    t0 = time.time()
    for s in range(0, len(obs), batch):
        sl = slice(s, s + batch)
        gc = [caps[g] for g in data["obs_goal"][sl]]
        seeds = [caption_seed(c) + 1 for c in gc]
        inp[sl] = imaginer.inpaint_many(obs[sl], np.repeat(m[None], len(gc), 0), gc, seeds)
        bar.update(len(gc))
    bar.close()
    t_inpaint = (time.time() - t0) / max(1, len(obs))
    out = {
        "sd": sd,
        "inpaint": inp,
        "seconds_per_image": np.float64(t_imagine),
        "seconds_per_inpaint": np.float64(t_inpaint),
    }
    work.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **out)
    tmp.replace(path)
    return out


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _bar(total: int, desc: str, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, dynamic_ncols=True)


# ----------------------------------------------------------------------------- batches, metrics
def batch_inputs(data, imag, idx, size: int, out_size: int, rng=None, blank=None):
    """Model inputs and the target for observations ``idx`` (flip/blank when ``rng`` is given)."""
    import torch
    import torch.nn.functional as F

    obs = P.to_input(data["obs_rgb"][idx], size)
    sd = P.to_input(imag["sd"][data["obs_goal"][idx]], size)
    inp = P.to_input(imag["inpaint"][idx], size)
    tgt = torch.from_numpy(data["obs_mask"][idx].astype(np.float32))[:, None]
    tgt = F.interpolate(tgt, size=(out_size, out_size), mode="area")
    if rng is not None:
        flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
        obs[flip], inp[flip], tgt[flip] = obs[flip].flip(-1), inp[flip].flip(-1), tgt[flip].flip(-1)
    if blank is not None:
        b = torch.from_numpy(np.asarray(blank, bool))
        sd[b] = 0.0
        inp[b] = 0.0
    return obs, sd, inp, tgt


def predict(model, data, imag, idx: np.ndarray, blank: bool = False) -> np.ndarray:
    """(N, out, out) float32 probabilities."""
    import torch

    out = []
    model.eval()
    with torch.no_grad():
        for s in range(0, len(idx), 32):
            sl = idx[s : s + 32]
            b = np.full(len(sl), blank) if blank else None
            o, sd, inp, _ = batch_inputs(
                data, imag, sl, model.cfg.image_size, model.cfg.out_size, blank=b
            )
            out.append(torch.sigmoid(model(o, sd, inp))[:, 0].numpy())
    return np.concatenate(out) if out else np.zeros((0,), np.float32)


def targets(data, idx: np.ndarray, out_size: int) -> np.ndarray:
    import torch
    import torch.nn.functional as F

    t = torch.from_numpy(data["obs_mask"][idx].astype(np.float32))[:, None]
    return (F.interpolate(t, size=(out_size, out_size), mode="area")[:, 0] >= 0.5).numpy()


def mask_metrics(prob: np.ndarray, true: np.ndarray, threshold: float) -> dict:
    """Mean IoU and F1 over observations with the goal in view; pixel F1 over all; the share of
    goal-free observations that still mark >= 10 pixels."""
    pred = prob >= threshold
    pos = true.reshape(len(true), -1).any(1)
    inter = (pred & true).reshape(len(true), -1).sum(1)
    union = (pred | true).reshape(len(true), -1).sum(1)
    ps, ts = pred.reshape(len(true), -1).sum(1), true.reshape(len(true), -1).sum(1)
    iou = np.where(union > 0, inter / np.maximum(union, 1), 1.0)
    f1 = np.where(ps + ts > 0, 2 * inter / np.maximum(ps + ts, 1), 1.0)
    tp, fp, fn = int(inter.sum()), int((ps - inter).sum()), int((ts - inter).sum())
    return {
        "threshold": threshold,
        "iou": float(iou[pos].mean()) if pos.any() else float("nan"),
        "f1": float(f1[pos].mean()) if pos.any() else float("nan"),
        "pixel_f1": 2 * tp / max(1, 2 * tp + fp + fn),
        "n_positive": int(pos.sum()),
        "n_negative": int((~pos).sum()),
        "false_alarm_rate": float((ps[~pos] >= 10).mean()) if (~pos).any() else float("nan"),
    }


def best_threshold(prob: np.ndarray, true: np.ndarray) -> tuple[float, float]:
    """The threshold (0.05 grid) with the best pixel F1, and that F1."""
    best = (0.5, -1.0)
    for t in np.arange(0.05, 0.96, 0.05):
        f = mask_metrics(prob, true, float(t))["pixel_f1"]
        if f > best[1]:
            best = (round(float(t), 2), f)
    return best


def holdout_split(data, every: int) -> tuple[np.ndarray, np.ndarray]:
    from vista_mani.offline.diffusion_train import split_holdout

    goal_held = split_holdout(data["goal_scene"], every)
    held = goal_held[data["obs_goal"]]
    return np.flatnonzero(~held), np.flatnonzero(held)


# ----------------------------------------------------------------------------- training
def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> dict:
    import torch

    from vista_mani.agents.vista.imagination.base import make_imaginer
    from vista_mani.offline.imagination_data import load

    rng, work = start_run(cfg)
    data = load(Path(cfg.data) / "train.npz")
    manifest = json.loads((Path(cfg.data) / "manifest.json").read_text())
    imaginer = make_imaginer(cfg.imagination)
    imag = imagined_inputs(data, imaginer, work, "train", progress)
    tr, ho = holdout_split(data, cfg.holdout_every)
    model = P.PerceptualAlignmentFilter(P.PAFConfig(), resnet_weights=cfg.resnet_weights or None)
    mc = model.cfg
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    ho_true = targets(data, ho, mc.out_size)
    loop = TrainLoop(cfg, work, model, opt, rng, higher_is_better=True)
    loop.start("train paf", resume=resume, progress=progress)
    while loop.running:
        model.train()
        idx = tr[rng.integers(0, len(tr), cfg.batch)]
        blank = rng.random(cfg.batch) < cfg.blank_prob
        o, sd, inp, tgt = batch_inputs(data, imag, idx, mc.image_size, mc.out_size, rng, blank)
        loss = P.loss_fn(model(o, sd, inp), tgt, cfg.dice_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if loop.step_done(float(loss.detach()), loss=f"{float(loss.detach()):.3f}"):
            prob = predict(model, data, imag, ho)
            thr, f1 = best_threshold(prob, ho_true)
            m = mask_metrics(prob, ho_true, thr)
            loop.record(f1, holdout_pixel_f1=f1, holdout_iou=m["iou"], threshold=thr)
            print(
                f"\nstep {loop.step}: loss {loop.state['history'][-1]['loss']:.3f} held-out pixel "
                f"F1 {f1:.3f} IoU {m['iou']:.3f} (thr {thr})",
                file=sys.stderr,
            )
    done = loop.finish()
    state = loop.state
    prob = predict(model, data, imag, ho)
    thr, _ = best_threshold(prob, ho_true)
    holdout = mask_metrics(prob, ho_true, thr)
    holdout_blank = mask_metrics(predict(model, data, imag, ho, blank=True), ho_true, thr)
    meta = {"data_hash": manifest.get("hash"), "best_step": state["best_step"]}
    size = P.save_weights(cfg.out, model, thr, meta)
    card = {
        "model": "Perceptual Alignment Filter: shared ResNet-18 (3 stages) encoder, multi-head "
        "attention fusion, skip-connection decoder, BCE + soft Dice",
        "weights": Path(cfg.out).name,
        "weights_bytes": size,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "model_config": asdict(mc),
        "train_config": asdict(cfg),
        "imagination": imaginer.describe(),
        "data": {
            "dir": cfg.data,
            "manifest_hash": manifest.get("hash"),
            "train_observations": int(len(tr)),
            "holdout_observations": int(len(ho)),
        },
        **done,
        "threshold": thr,
        "holdout_train": {"full": holdout, "observation_only": holdout_blank},
    }
    Path(cfg.out).with_suffix(".json").write_text(json.dumps(card, indent=1, default=float))
    print(
        f"weights: {cfg.out} ({size / 1e6:.2f} MB); held-out IoU {holdout['iou']:.3f} "
        f"(observation only {holdout_blank['iou']:.3f}) at threshold {thr}"
    )
    return card


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = TrainConfig()
    p.add_argument("--data", default=d.data, help="`vista-mani data imagine` output folder")
    p.add_argument("--out", default=d.out, help="weights file (default: the shipped one)")
    p.add_argument("--work", default=d.work, help="checkpoint and imagined-input cache folder")
    p.add_argument("--imagination", default=d.imagination, help="imagination backend for I_SD")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--blank-prob", type=float, default=d.blank_prob)
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--patience", type=int, default=d.patience)
    p.add_argument("--time-limit-min", type=float, default=d.time_limit_min, help="0: none")
    p.add_argument("--stop-at", type=int, default=d.stop_at, help="replay a time-limited run")
    p.add_argument("--threads", type=int, default=d.threads)
    p.add_argument("--resnet-weights", default="", help="torchvision resnet18 .pth to start from")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani train paf``."""
    if not 0.0 <= args.blank_prob <= 1.0:
        raise SystemExit(f"--blank-prob: must be in [0, 1], got {args.blank_prob}")
    cfg = replace(
        TrainConfig(),
        data=args.data,
        out=args.out,
        work=args.work,
        imagination=args.imagination,
        seed=args.seed,
        steps=args.steps,
        batch=args.batch,
        lr=args.lr,
        blank_prob=args.blank_prob,
        eval_every=args.eval_every,
        patience=args.patience,
        time_limit_min=args.time_limit_min,
        stop_at=args.stop_at,
        threads=args.threads,
        resnet_weights=args.resnet_weights,
    )
    train(cfg, resume=args.resume, progress=not args.no_progress)
    return 0
