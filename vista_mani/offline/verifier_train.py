"""``vista-mani train verifier``: train the crop verifier (stage 2's close look) on its crops.

Writes ``data/models/crop_verifier.pt`` (fp16) with its card ``crop_verifier.json`` (config, data
hashes, training history, the held-out measurements). Data: ``vista-mani data verifier`` folders,
``--data`` (one or more) from the train apartments and ``--heldout-data`` (one or more) from the
held-out train apartments (:mod:`.verifier_data`), plain and ``--repaint``-ed. ``--resume``
continues ``<work>/checkpoint.pt`` bit-exactly.

Training: BCE with the positives down-weighted to the negatives' total (false alarms are the rarer,
costlier class), AdamW with the shared warm-up + cosine schedule (:class:`.train_loop.TrainLoop`),
horizontal flips, a per-channel gain/offset jitter of the RGB, and in a ``recolour`` share of the
crops a random colour transform of everything outside the detection (:func:`recolour_background`:
val/test apartments have unseen palettes around the same target palettes). The share is chosen on
train only, by cross-style runs (``--unseen-styles``: train styles left out of training, measured
apart), whose cards ``--selection-cards`` copies into the shipped card. Selection on TRAIN only: every
``eval_every`` steps the AUC on the held-out apartments' crops of *stop-like* detections (>=
``stop_pixels`` pixels, the size of a close look) drives early stopping and picks the shipped step.
Printed at the end: that AUC and the localizer's own (its mean class probability has no place here:
the data keep only the component, so the baseline is the component's pixel count).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from vista_mani.agents.vista.models import crop_verifier as cv
from vista_mani.offline.paf_verification import auc
from vista_mani.offline.train_loop import TrainLoop, start_run
from vista_mani.offline.verifier_data import as_folders, load_many


@dataclass(frozen=True)
class TrainConfig:
    """Training run settings (defaults: about 10 minutes on 1 CPU thread)."""

    data: tuple[str, ...] = ("runs/verifier_data/train",)
    heldout_data: tuple[str, ...] = ("runs/verifier_data/heldout",)
    out: str = str(cv.default_weights_path())
    work: str = "runs/verifier_train"
    seed: int = 0
    steps: int = 2000
    batch: int = 64
    lr: float = 2e-3
    warmup: int = 100
    weight_decay: float = 1e-4
    eval_every: int = 200
    patience: int = 4
    time_limit_min: float = 30.0
    stop_at: int = 0
    threads: int = 1
    jitter: float = 0.1
    stop_pixels: int = 20
    recolour: float = 0.5
    channels: tuple[int, ...] = cv.NetConfig().channels
    unseen_styles: tuple[str, ...] = ()
    selection_cards: tuple[str, ...] = ()


def predict(
    model: cv.CropVerifierNet, x: np.ndarray, c: np.ndarray, batch: int = 512
) -> np.ndarray:
    model.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(x), batch):
            logit = model(cv.to_input(x[i : i + batch]), torch.from_numpy(c[i : i + batch]).long())
            out.append(torch.sigmoid(logit).numpy())
    model.train()
    return np.concatenate(out) if out else np.zeros(0)


def measure(model, held: dict, stop_pixels: int) -> dict:
    """AUCs on all held-out crops and on stop-like ones, with the pixel-count baseline, and the
    share of true / false stop-like detections each threshold keeps."""
    p = predict(model, held["x"], held["c"].astype(np.int64))
    y, big = held["y"], held["pixels"] >= stop_pixels
    keep = {
        f"{t:.1f}": {
            "true_kept": float((p[big & y] >= t).mean()) if (big & y).any() else float("nan"),
            "false_kept": float((p[big & ~y] >= t).mean()) if (big & ~y).any() else float("nan"),
        }
        for t in (0.1, 0.2, 0.3, 0.5, 0.7)
    }
    return {
        "auc_all": auc(p[y], p[~y]),
        "auc_stop_like": auc(p[big & y], p[big & ~y]),
        "pixels_auc_stop_like": auc(held["pixels"][big & y], held["pixels"][big & ~y]),
        "n_all": int(len(y)),
        "n_stop_like": {"true": int((big & y).sum()), "false": int((big & ~y).sum())},
        "kept_at_threshold": keep,
    }


def recolour_background(x: np.ndarray, rng: np.random.Generator, share: float) -> np.ndarray:
    """Unseen-palette augmentation of (N, S, S, 4) uint8 crops (a new array).

    Val and test apartments keep the targets' category palettes but furnish and paint their
    surroundings in colours no train style uses (:mod:`vista_mani.envs.scenes.styles`). So in a
    ``share`` of the crops every pixel outside the detection's mask (channel 3) gets one random
    colour transform: a permuted, gained channel mix plus an offset. The object keeps its colours.
    """
    if share <= 0:
        return x
    out = x.copy()
    for k in np.flatnonzero(rng.random(len(x)) < share):
        mix = np.eye(3)[rng.permutation(3)] * rng.uniform(0.6, 1.4, (3, 1))
        mix = mix + rng.normal(0.0, 0.15, (3, 3))
        bg = out[k, ..., 3] == 0
        rgb = out[k, ..., :3][bg].astype(np.float32) @ mix.T.astype(np.float32)
        out[k, ..., :3][bg] = np.clip(rgb + rng.uniform(-40, 40, 3), 0, 255).astype(np.uint8)
    return out


def split_by_style(data: dict, names: list[str], styles: tuple[str, ...]) -> tuple[dict, dict]:
    """(crops of apartments in other styles, crops of apartments in ``styles``): a cross-style
    check on train apartments, the proxy for val's unseen palettes. ``names``: the episode ids
    that ``data["episode"]`` indexes (:func:`.verifier_data.load_many`)."""
    from vista_mani.envs.scenes.catalog import get_scene

    style = {}
    for n in names:
        apt = n[: len("train_000")]
        if apt not in style:
            style[apt] = get_scene(apt).style
    inside = np.array([style[names[e][: len("train_000")]] in styles for e in data["episode"]])
    pick = lambda m: {k: v[m] for k, v in data.items()}  # noqa: E731
    return pick(~inside), pick(inside)


def selection_entry(path: str) -> dict:
    """What a cross-style run (``--unseen-styles``) says of its ``recolour`` share, for the shipped
    card: the share is chosen on these train-only numbers."""
    try:
        card = json.loads(Path(path).read_text())
        u = card["metrics_unseen_styles"]
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"{path}: not a cross-style verifier card ({e!r})") from e
    keep = u["kept_at_threshold"]["0.2"]
    return {
        "card": str(path),
        "recolour": card["train_config"].get("recolour", 0.0),
        "unseen_styles": u["styles"],
        "auc_stop_like": u["auc_stop_like"],
        "auc_all": u["auc_all"],
        "true_kept_0.2": keep["true_kept"],
        "false_kept_0.2": keep["false_kept"],
        "heldout_auc_stop_like": card["metrics_heldout"]["auc_stop_like"],
    }


def data_parts(data: dict, names: list[str], folders: tuple[str, ...]) -> list[dict]:
    """Per training folder: its crop count and whether its apartments were repainted or
    reshaped."""
    out = []
    for k, f in enumerate(folders):
        inside = data["folder"] == k
        eps = np.unique(data["episode"][inside])
        out.append(
            {
                "folder": f,
                "n": int(inside.sum()),
                "repaint": bool(any(names[e].endswith("~repaint") for e in eps)),
                "reshape": bool(any(names[e].endswith("~reshape") for e in eps)),
            }
        )
    return out


def data_commands(folders: tuple[str, ...]) -> dict[str, str]:
    """Folder -> the ``vista-mani data verifier`` line its manifest records (folders made before
    manifests kept it are left out)."""
    out = {}
    for f in folders:
        try:
            out[f] = str(json.loads((Path(f) / "manifest.json").read_text())["command"])
        except (OSError, ValueError, KeyError):
            continue
    return out


def file_hash(folders: str | tuple | list) -> str:
    h = hashlib.sha256()
    for folder in as_folders(folders):
        for f in sorted(Path(folder).glob("chunk_*.npz")):
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> dict:
    from vista_mani.envs.scenes.spec import TARGET_CATEGORIES

    rng, work = start_run(cfg)
    cfg = replace(cfg, data=as_folders(cfg.data), heldout_data=as_folders(cfg.heldout_data))
    (data, names), (held, _) = load_many(cfg.data), load_many(cfg.heldout_data)
    unseen = None
    if cfg.unseen_styles:
        data, unseen = split_by_style(data, names, tuple(cfg.unseen_styles))
    net = cv.NetConfig(channels=tuple(cfg.channels), classes=tuple(TARGET_CATEGORIES))
    model = cv.CropVerifierNet(net)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    loop = TrainLoop(cfg, work, model, opt, rng, higher_is_better=True)
    loop.start("verifier", resume=resume, progress=progress)
    y = data["y"]
    pos_weight = torch.tensor(float((~y).sum()) / max(1.0, float(y.sum())))
    while loop.running:
        loop.set_lr()
        i = rng.integers(0, len(y), cfg.batch)
        x = cv.to_input(recolour_background(data["x"][i], rng, cfg.recolour))
        if rng.random() < 0.5:
            x = x.flip(3)
        g = torch.from_numpy(rng.normal(0, cfg.jitter, (len(i), 3, 2))).float()
        x[:, :3] = x[:, :3] * (1 + g[..., :1, None]) + g[..., 1:, None]
        logit = model(x, torch.from_numpy(data["c"][i].astype(np.int64)))
        target = torch.from_numpy(y[i].astype(np.float32))
        loss = F.binary_cross_entropy_with_logits(logit, target, pos_weight=pos_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if loop.step_done(loss.item()):
            m = measure(model, held, cfg.stop_pixels)
            if loop.record(m["auc_stop_like"], auc_stop_like=m["auc_stop_like"]):
                break
    fields = loop.finish()
    m = measure(model, held, cfg.stop_pixels)
    out, train_hash = Path(cfg.out), file_hash(cfg.data)
    card = {
        "model": "crop verifier (VISTA stage 2's close look), "
        "vista_mani.agents.vista.models.crop_verifier",
        "weights": str(out),
        "train_config": asdict(cfg),
        "data": {
            "manifest_hash": train_hash,
            "train": {"folders": list(cfg.data), "sha256_16": train_hash, "n": int(len(y))},
            "parts": data_parts(data, names, cfg.data),
            "commands": data_commands((*cfg.data, *cfg.heldout_data)),
            "heldout": {
                "folders": list(cfg.heldout_data),
                "sha256_16": file_hash(cfg.heldout_data),
                "n": int(len(held["y"])),
            },
        },
        "parameters": int(sum(p.numel() for p in model.parameters())),
        **fields,
        "metrics_heldout": m,
    }
    if cfg.selection_cards:
        card["recolour_selection"] = [selection_entry(c) for c in cfg.selection_cards]
    if unseen is not None:
        card["metrics_unseen_styles"] = {"styles": list(cfg.unseen_styles)} | measure(
            model, unseen, cfg.stop_pixels
        )
    cv.save_weights(model, cv.CropConfig(), out, card)
    card["weights_bytes"] = out.stat().st_size
    out.with_suffix(".json").write_text(json.dumps(card, indent=1))
    return card


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    for name in ("data", "heldout_data"):
        p.add_argument(
            "--" + name.replace("_", "-"),
            nargs="+",
            default=list(getattr(d, name)),
            help="one or more `vista-mani data verifier` folders",
        )
    for name in ("out", "work"):
        p.add_argument("--" + name.replace("_", "-"), default=getattr(d, name))
    for name in ("steps", "seed", "eval_every", "stop_at", "threads"):
        p.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(d, name))
    p.add_argument("--time-limit-min", type=float, default=d.time_limit_min)
    p.add_argument(
        "--recolour",
        type=float,
        default=d.recolour,
        help="share of crops whose background is recoloured",
    )
    p.add_argument(
        "--channels",
        type=int,
        nargs="+",
        default=list(d.channels),
        help="the conv blocks' widths (the shipped card's are the default)",
    )
    p.add_argument(
        "--unseen-styles",
        nargs="*",
        default=list(d.unseen_styles),
        help="train styles left out of training and measured apart (cross-style check)",
    )
    p.add_argument(
        "--selection-cards",
        nargs="*",
        default=[],
        help="cross-style cards whose numbers chose --recolour (copied into the card)",
    )
    p.add_argument("--resume", action="store_true", help="continue <work>/checkpoint.pt")


def cli(args: argparse.Namespace) -> int:
    cfg = replace(
        TrainConfig(),
        **{
            k: getattr(args, k)
            for k in ("out", "work", "steps", "seed", "eval_every")
            + ("stop_at", "threads", "time_limit_min", "recolour")
        },
        data=tuple(args.data),
        channels=tuple(args.channels),
        heldout_data=tuple(args.heldout_data),
        unseen_styles=tuple(args.unseen_styles),
        selection_cards=tuple(args.selection_cards),
    )
    try:
        card = train(cfg, resume=args.resume)
    except (FileNotFoundError, ValueError) as e:
        print(f"vista-mani train verifier: {e}", file=sys.stderr)
        return 2
    m = card["metrics_heldout"]
    print(
        f"wrote {cfg.out}: held-out AUC {m['auc_all']:.3f} (all), {m['auc_stop_like']:.3f} "
        f"(stop-like; pixel count alone {m['pixels_auc_stop_like']:.3f})"
    )
    if "metrics_unseen_styles" in card:
        u = card["metrics_unseen_styles"]
        print(
            f"unseen styles {u['styles']}: AUC {u['auc_all']:.3f} (all), {u['auc_stop_like']:.3f} (stop-like)"
        )
    return 0
