"""Train and evaluate the ``learned`` localizer on the frames of :mod:`.localizer_data`.

``vista-mani train localizer`` writes the shipped weights ``data/models/localizer_learned.pt`` and
their card ``localizer_learned.json`` (checkpoint and text-embedding cache in
``runs/localizer_train``); ``vista-mani results localizer`` prints the val metrics of a weights file
and writes nothing.

Training: BCE + soft Dice on the half-resolution logits, Adam with a cosine schedule, a fixed seed.
Every 10th train apartment (all of its versions) is held out; it drives early stopping and tunes the
default threshold (the one maximizing pooled pixel F1 over all held-out pairs, negatives included,
so false alarms count). The val apartments are only used for the final report. A checkpoint (model,
optimizer, RNG, history) is written at every evaluation; ``--resume`` continues from it. The best
held-out model is shipped in fp16 with its threshold and a model card (``localizer_learned.json``:
data manifest hash, steps, time, val IoU per query type, size).

Metrics (:func:`evaluate`): predictions are upsampled to 224x224 exactly as in
:meth:`~vista_mani.agents.localizers.learned.LearnedLocalizer.relevance` and thresholded; per query
type the mean IoU over pairs whose object is in view, and for negatives (object not in view) the
false-positive rate: the fraction of queries with at least :data:`~.localizer_data.MIN_PIXELS`
predicted pixels (an agent would act on those).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from vista_mani.agents.localizers.learned import (
    ModelConfig,
    TextEmbedder,
    TextSegNet,
    default_weights_path,
    load_weights,
    save_weights,
)
from vista_mani.offline import localizer_data as ld
from vista_mani.offline.train_loop import TrainLoop, start_run

BINS = 100
"""Threshold resolution of the evaluation histograms (thresholds k / BINS)."""


@dataclass(frozen=True)
class TrainConfig:
    """Training run settings; defaults train in ~20 minutes on 2 CPU cores."""

    data: str = ld.DEFAULT_OUT
    out: str = str(default_weights_path())
    work: str = "runs/localizer_train"
    seed: int = 0
    steps: int = 1000
    batch_frames: int = 16
    queries_per_frame: int = 4
    lr: float = 2e-3
    warmup: int = 50
    dice_weight: float = 1.0
    negative_weight: float = 1.5
    """Sampling weight of negative pairs relative to each positive query type."""
    holdout_every: int = 10
    eval_every: int = 100
    eval_pairs: int = 800
    """Held-out pairs scored at each periodic evaluation (the final tuning uses all of them)."""
    patience: int = 5
    time_limit_min: float = 25.0
    """Wall-clock budget; 0 means none. A run cut by it is reproduced with ``stop_at``."""
    stop_at: int = 0
    """Stop after this many steps while the schedule still spans ``steps`` (0: run all of them).
    This is how a time-limited run is replayed exactly: same steps, same learning rates."""
    threads: int = 2
    augment: bool = True
    enc_channels: tuple[int, ...] = (16, 32, 64, 128)
    dec_channels: tuple[int, ...] = (64, 48, 24, 16)
    film_hidden: int = 160


# ----------------------------------------------------------------------------- data
class PairData:
    """A split in memory plus the per-frame pair lists and the text embeddings."""

    def __init__(
        self, data: dict[str, np.ndarray], emb: np.ndarray, frames: np.ndarray | None = None
    ):
        self.d = data
        self.emb = torch.from_numpy(emb)
        n = len(data["rgb"])
        self.frames = np.arange(n) if frames is None else np.asarray(frames)
        keep = np.isin(data["pair_frame"], self.frames)
        self.pairs = np.flatnonzero(keep)
        self.by_frame: dict[int, np.ndarray] = {}
        order = self.pairs[np.argsort(data["pair_frame"][self.pairs], kind="stable")]
        fr = data["pair_frame"][order]
        bounds = np.flatnonzero(np.diff(fr)) + 1
        for chunk in np.split(order, bounds):
            if chunk.size:
                self.by_frame[int(data["pair_frame"][chunk[0]])] = chunk
        self.frames = np.array(sorted(self.by_frame), dtype=np.int64)

    def masks(self, pairs: np.ndarray, flip: np.ndarray | None = None) -> np.ndarray:
        """(P, 224, 224) bool ground truth."""
        out = np.stack([ld.pair_mask(self.d, int(p)) for p in pairs])
        if flip is not None and flip.any():
            out[flip] = out[flip][:, :, ::-1]
        return out


def text_embeddings(
    texts: list[str], work: Path, embedder: TextEmbedder | None = None
) -> np.ndarray:
    """MiniLM embeddings of ``texts`` (cached in ``work`` by the hash of the text table)."""
    key = hashlib.sha256("\n".join(texts).encode()).hexdigest()[:16]
    path = work / f"text_emb_{key}.npy"
    if path.is_file():
        return np.load(path)
    emb = (embedder or TextEmbedder())(texts)
    work.mkdir(parents=True, exist_ok=True)
    np.save(path, emb)
    return emb


def holdout_frames(data: dict[str, np.ndarray], every: int) -> np.ndarray:
    """Frames of the held-out train apartments: base index % ``every`` == 0."""
    bases = [s.split("~")[0] for s in data["scenes"].tolist()]
    held = np.array([int(b.rsplit("_", 1)[1]) % every == 0 for b in bases])
    return np.flatnonzero(held[data["frame_scene"]])


def sample_batch(pd: PairData, cfg: TrainConfig, rng: np.random.Generator):
    """B frames, each with up to K pairs drawn with type-balanced weights."""
    types = pd.d["pair_type"]
    tw = getattr(pd, "_type_w", None)
    if tw is None:
        cnt = np.bincount(types[pd.pairs], minlength=len(ld.QTYPES)).astype(float)
        tw = np.where(cnt > 0, 1.0 / np.maximum(cnt, 1), 0.0)
        tw[ld.QTYPES.index("negative")] *= cfg.negative_weight
        pd._type_w = tw
    frames = rng.choice(pd.frames, size=cfg.batch_frames, replace=False)
    pairs, fidx = [], []
    for b, f in enumerate(frames):
        cand = pd.by_frame[int(f)]
        w = tw[types[cand]]
        k = min(cfg.queries_per_frame, cand.size)
        pick = rng.choice(cand, size=k, replace=False, p=w / w.sum())
        pairs.extend(pick.tolist())
        fidx.extend([b] * k)
    return frames, np.asarray(pairs), np.asarray(fidx)


def make_inputs(pd: PairData, frames, pairs, fidx, rng, augment: bool, out_size: int):
    """Images (B, 3, S, S), text (N, 384), frame index (N,), soft targets (N, 1, s, s)."""
    img = torch.from_numpy(pd.d["rgb"][frames]).permute(0, 3, 1, 2).float()
    flip_f = rng.random(len(frames)) < 0.5 if augment else np.zeros(len(frames), bool)
    if flip_f.any():
        img[flip_f] = img[flip_f].flip(-1)
    if augment:  # brightness only: colours are part of the descriptions
        img = (
            img * torch.from_numpy(rng.uniform(0.85, 1.15, (len(frames), 1, 1, 1))).float()
        ).clamp(0, 255)
    m = torch.from_numpy(pd.masks(pairs, flip_f[fidx]).copy()).float()[:, None]
    target = F.adaptive_avg_pool2d(m, out_size)
    return img, pd.emb[pd.d["pair_text"][pairs]], torch.from_numpy(fidx), target


def loss_fn(logits: torch.Tensor, target: torch.Tensor, dice_weight: float) -> torch.Tensor:
    bce = F.binary_cross_entropy_with_logits(logits, target)
    p = torch.sigmoid(logits).flatten(1)
    t = target.flatten(1)
    pos = t.sum(1) > 0
    if dice_weight <= 0 or not pos.any():
        return bce
    inter = (p * t).sum(1)
    dice = 1 - (2 * inter + 1) / (p.sum(1) + t.sum(1) + 1)
    return bce + dice_weight * dice[pos].mean()


# ----------------------------------------------------------------------------- evaluation
@torch.no_grad()
def pair_histograms(
    model: TextSegNet, pd: PairData, pairs: np.ndarray | None = None, progress: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each pair: histograms (BINS) of the predicted probability over its ground-truth positive
    and negative pixels at 224x224; returns (pairs, pos_hist, neg_hist). Thresholding any histogram at
    bin k gives exact TP / FP counts for threshold k / BINS."""
    model.eval()
    pairs = pd.pairs if pairs is None else np.asarray(pairs)
    frames = np.unique(pd.d["pair_frame"][pairs])
    sel = set(pairs.tolist())
    out_pairs, pos_h, neg_h = [], [], []
    it = ld.progress_bar(range(0, len(frames), 16), "evaluate", progress)
    for s in it:
        fb = frames[s : s + 16]
        ps = [p for f in fb for p in pd.by_frame[int(f)] if p in sel]
        fidx = np.searchsorted(fb, pd.d["pair_frame"][ps])
        img = torch.from_numpy(pd.d["rgb"][fb]).permute(0, 3, 1, 2).float()
        logits = model(img, pd.emb[pd.d["pair_text"][ps]], torch.from_numpy(fidx))
        logits = F.interpolate(
            logits, size=(ld.SIZE, ld.SIZE), mode="bilinear", align_corners=False
        )
        prob = torch.sigmoid(logits[:, 0])
        gt = torch.from_numpy(pd.masks(np.asarray(ps)))
        b = (prob * BINS).long().clamp_(0, BINS - 1)
        off = torch.arange(len(ps))[:, None, None] * BINS
        pos_h.append(torch.bincount((b + off)[gt], minlength=len(ps) * BINS).view(-1, BINS))
        neg_h.append(torch.bincount((b + off)[~gt], minlength=len(ps) * BINS).view(-1, BINS))
        out_pairs.extend(ps)
    return np.asarray(out_pairs), torch.cat(pos_h).numpy(), torch.cat(neg_h).numpy()


def _at(hist: np.ndarray, k: int) -> np.ndarray:
    """Pixels with probability >= k / BINS, per pair."""
    return hist[:, k:].sum(1)


def best_threshold(pos_h: np.ndarray, neg_h: np.ndarray) -> tuple[float, float]:
    """The threshold maximizing pooled pixel F1 over all pairs, and that F1."""
    tp = np.cumsum(pos_h.sum(0)[::-1])[::-1]  # tp[k] = positives with prob >= k / BINS
    fp = np.cumsum(neg_h.sum(0)[::-1])[::-1]
    fn = pos_h.sum() - tp
    f1 = 2 * tp / np.maximum(2 * tp + fp + fn, 1)
    k = int(np.argmax(f1[1:]) + 1)
    return k / BINS, float(f1[k])


def metrics(
    pd: PairData, pairs: np.ndarray, pos_h: np.ndarray, neg_h: np.ndarray, threshold: float
) -> dict:
    """Mean IoU per positive query type, negatives' false-positive rate, pooled F1 at ``threshold``."""
    k = int(round(threshold * BINS))
    tp, fp = _at(pos_h, k), _at(neg_h, k)
    fn = pos_h.sum(1) - tp
    iou = tp / np.maximum(tp + fp + fn, 1)
    types = pd.d["pair_type"][pairs]
    fam = pd.d["pair_family"][pairs]
    out: dict = {"threshold": threshold}
    for i, t in enumerate(ld.QTYPES[:-1]):
        m = types == i
        out[t] = {"iou": float(iou[m].mean()) if m.any() else float("nan"), "n": int(m.sum())}
    neg = types == ld.QTYPES.index("negative")
    fired = fp >= ld.MIN_PIXELS
    out["negative"] = {
        "fpr": float(fired[neg].mean()) if neg.any() else float("nan"),
        "n": int(neg.sum()),
        "by_family": {
            f: float(fired[neg & (fam == j)].mean()) if (neg & (fam == j)).any() else float("nan")
            for j, f in enumerate(ld.FAMILIES)
        },
    }
    pos = ~neg
    out["mean_iou"] = float(iou[pos].mean()) if pos.any() else float("nan")
    out["pixel_f1"] = float(2 * tp.sum() / max(2 * tp.sum() + fp.sum() + fn.sum(), 1))
    return out


def format_table(m: dict, title: str) -> str:
    rows = [f"{title} (threshold {m['threshold']:.2f})", f"{'query type':<14}{'n':>7}  metric"]
    for t in ld.QTYPES[:-1]:
        rows.append(f"{t:<14}{m[t]['n']:>7}  IoU {m[t]['iou']:.3f}")
    neg = m["negative"]
    fams = ", ".join(f"{f} {v:.3f}" for f, v in neg["by_family"].items())
    rows.append(f"{'negative':<14}{neg['n']:>7}  FPR {neg['fpr']:.3f}  ({fams})")
    rows.append(
        f"{'all positives':<14}{'':>7}  IoU {m['mean_iou']:.3f}  pixel F1 {m['pixel_f1']:.3f}"
    )
    return "\n".join(rows)


def inference_ms(weights: str, repeats: int = 30) -> dict:
    """Median wall time of relevance() (one goal) and relevance_many() (9 furniture nouns) at 224."""
    from vista_mani.agents.localizers.learned import LearnedLocalizer
    from vista_mani.envs.episodes.language.descriptions import FURNITURE_NOUNS

    loc = LearnedLocalizer(weights=weights)
    loc.reset("mug")
    obs = {"rgb": np.random.default_rng(0).integers(0, 255, (224, 224, 3), dtype=np.uint8)}
    nouns = [ns[0] for ns in FURNITURE_NOUNS.values()]
    res = {}
    for name, fn in (
        ("relevance_ms", lambda: loc.relevance(obs)),
        ("relevance_many_9_ms", lambda: loc.relevance_many(obs, nouns)),
    ):
        for _ in range(3):
            fn()
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        res[name] = round(1000 * float(np.median(ts)), 2)
    res["torch_threads"] = torch.get_num_threads()
    return res


# ----------------------------------------------------------------------------- training
def _vocabulary() -> list[str]:
    from vista_mani.agents.api import TaskSpec
    from vista_mani.agents.localizers.base import goal_text
    from vista_mani.envs.episodes.language.descriptions import (
        CATEGORY_NOUNS,
        FURNITURE_NOUNS,
        uncommon_nouns,
    )
    from vista_mani.envs.scenes.spec import TARGET_CATEGORIES

    words = {n for ns in CATEGORY_NOUNS.values() for n in ns}
    words |= {n for ns in FURNITURE_NOUNS.values() for n in ns}
    words |= set(uncommon_nouns().values())
    for c in TARGET_CATEGORIES:  # exactly what the agent's goal_text() gives
        words.add(goal_text(TaskSpec("objectnav", c, None, {}, "")))
    return sorted(words)


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> dict:
    """Train, tune the threshold on the held-out train apartments, evaluate on val, ship the weights."""

    rng, work = start_run(cfg)
    data_dir = Path(cfg.data)
    manifest = json.loads((data_dir / "manifest.json").read_text())
    raw = ld.load_data(data_dir / "train.npz")
    embedder = TextEmbedder()
    emb = text_embeddings(raw["texts"].tolist(), work, embedder)
    held = holdout_frames(raw, cfg.holdout_every)
    train_frames = np.setdiff1d(np.arange(len(raw["rgb"])), held)
    tr, ho = PairData(raw, emb, train_frames), PairData(raw, emb, held)
    image_size = int(raw["rgb"].shape[1])
    mcfg = ModelConfig(
        image_size=image_size,
        enc_channels=tuple(cfg.enc_channels),
        dec_channels=tuple(cfg.dec_channels),
        film_hidden=cfg.film_hidden,
    )
    model = TextSegNet(mcfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    out_size = image_size // 2
    ho_eval = np.sort(rng.permutation(ho.pairs)[: cfg.eval_pairs])
    loop = TrainLoop(cfg, work, model, opt, rng, higher_is_better=True)
    loop.start("train", resume=resume, progress=progress)
    while loop.running:
        model.train()
        frames, pairs, fidx = sample_batch(tr, cfg, rng)
        img, txt, fi, target = make_inputs(tr, frames, pairs, fidx, rng, cfg.augment, out_size)
        loop.set_lr()
        loss = loss_fn(model(img, txt, fi), target, cfg.dice_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        due = loop.step_done(
            float(loss.detach()),
            loss=f"{np.mean(loop.losses[-50:] or [float(loss.detach())]):.3f}",
            best=f"{loop.state['best']:.3f}",
        )
        if due:
            ps, ph, nh = pair_histograms(model, ho, ho_eval)
            thr, f1 = best_threshold(ph, nh)
            m = metrics(ho, ps, ph, nh, thr)
            loop.record(
                f1,
                holdout_f1=f1,
                threshold=thr,
                holdout_iou=m["mean_iou"],
                fpr=m["negative"]["fpr"],
            )
            print(
                f"\nstep {loop.step}: loss {loop.state['history'][-1]['loss']:.3f} holdout F1 "
                f"{f1:.3f} IoU {m['mean_iou']:.3f} FPR {m['negative']['fpr']:.3f} (thr {thr:.2f})",
                file=sys.stderr,
            )
    done = loop.finish()
    state, stop, train_seconds = loop.state, done["stop"], 60 * done["train_minutes"]
    # threshold: all held-out train pairs
    ps, ph, nh = pair_histograms(model, ho, progress=progress)
    thr, f1 = best_threshold(ph, nh)
    holdout = metrics(ho, ps, ph, nh, thr)
    vocab = _vocabulary()
    vocab_emb = embedder(vocab)
    cache = dict(zip(vocab, vocab_emb, strict=True))
    meta = {
        "data_hash": manifest.get("hash"),
        "best_step": state["best_step"],
        "trained_steps": state["step"],
    }
    size = save_weights(cfg.out, model, thr, meta, cache)
    report = {
        "model": "learned localizer: FiLM-conditioned U-Net over frozen MiniLM (all-MiniLM-L6-v2) embeddings",
        "weights": str(cfg.out),
        "weights_bytes": size,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "model_config": asdict(mcfg),
        "train_config": asdict(cfg),
        "data": {
            "dir": str(cfg.data),
            "manifest_hash": manifest.get("hash"),
            "train": manifest["splits"].get("train", {}).get("pairs_by_type"),
            "train_frames": int(len(train_frames)),
            "holdout_frames": int(len(held)),
        },
        "steps": state["step"],
        "best_step": state["best_step"],
        "stop": stop,
        "train_minutes": round(train_seconds / 60, 2),
        "threshold": thr,
        "holdout_train": holdout,
        "history": state["history"],
    }
    if (data_dir / "val.npz").is_file():
        report["val"] = evaluate(cfg.out, data_dir, work, progress=progress, threshold=thr)
        report["data"]["val_hash"] = manifest["splits"].get("val", {}).get("sha256")
    report["inference"] = inference_ms(cfg.out)
    card = Path(cfg.out).with_suffix(".json")
    card.write_text(json.dumps(report, indent=1, default=float))
    print(format_table(holdout, "held-out TRAIN apartments"))
    if "val" in report:
        print(format_table(report["val"], "VAL apartments"))
    print(
        f"weights: {cfg.out} ({size / 1e6:.2f} MB), card: {card}, inference {report['inference']}"
    )
    return report


def evaluate(
    weights: str | os.PathLike,
    data_dir: str | os.PathLike,
    work: str | os.PathLike = "runs/localizer_train",
    split: str = "val",
    progress: bool = True,
    threshold: float | None = None,
    threads: int | None = None,
) -> dict:
    """Metrics of a weights file on ``<data_dir>/<split>.npz`` at its stored (or a given) threshold."""
    if threads:
        torch.set_num_threads(threads)
    lw = load_weights(weights)
    data = ld.load_data(Path(data_dir) / f"{split}.npz")
    emb = text_embeddings(data["texts"].tolist(), Path(work), TextEmbedder(lw.text_cache))
    pd = PairData(data, emb)
    ps, ph, nh = pair_histograms(lw.model, pd, progress=progress)
    thr = lw.threshold if threshold is None else threshold
    m = metrics(pd, ps, ph, nh, thr)
    m["best_threshold_here"], m["best_f1_here"] = best_threshold(ph, nh)  # for reference only
    m["split"], m["frames"] = split, int(len(pd.frames))
    return m


# ----------------------------------------------------------------------------- CLI
def add_train_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = TrainConfig()
    parser.add_argument(
        "--data", default=d.data, help=f"data folder from `data localizer` ({d.data})"
    )
    parser.add_argument(
        "--out", default=d.out, help="weights file to write (default: the shipped one)"
    )
    parser.add_argument("--work", default=d.work, help="checkpoint and embedding cache folder")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--steps", type=int, default=d.steps)
    parser.add_argument("--batch-frames", type=int, default=d.batch_frames)
    parser.add_argument("--queries-per-frame", type=int, default=d.queries_per_frame)
    parser.add_argument("--lr", type=float, default=d.lr)
    parser.add_argument("--eval-every", type=int, default=d.eval_every)
    parser.add_argument("--patience", type=int, default=d.patience)
    parser.add_argument(
        "--time-limit-min", type=float, default=d.time_limit_min, help="0: no time limit"
    )
    parser.add_argument(
        "--stop-at",
        type=int,
        default=d.stop_at,
        help="stop after N steps with the schedule of --steps (replays a time-limited run)",
    )
    parser.add_argument("--threads", type=int, default=d.threads)
    parser.add_argument("--no-augment", action="store_true")
    parser.add_argument("--resume", action="store_true", help="continue from <work>/checkpoint.pt")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def train_cli(args: argparse.Namespace) -> int:
    """``vista-mani train localizer``: train, tune, evaluate on val and write the weights + card."""
    cfg = replace(
        TrainConfig(),
        data=args.data,
        out=args.out,
        work=args.work,
        seed=args.seed,
        steps=args.steps,
        batch_frames=args.batch_frames,
        queries_per_frame=args.queries_per_frame,
        lr=args.lr,
        eval_every=args.eval_every,
        patience=args.patience,
        time_limit_min=args.time_limit_min,
        stop_at=args.stop_at,
        threads=args.threads,
        augment=not args.no_augment,
    )
    train(cfg, resume=args.resume, progress=not args.no_progress)
    return 0


def add_evaluate_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--weights", default=str(default_weights_path()))
    parser.add_argument("--data", default=ld.DEFAULT_OUT)
    parser.add_argument("--split", default="val", choices=["val", "train"])
    parser.add_argument("--work", default=TrainConfig().work, help="embedding cache folder")
    parser.add_argument("--threshold", type=float, default=None, help="default: the stored one")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest here)")
    parser.add_argument("--timing", action="store_true", help="also time relevance() at 224x224")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def evaluate_cli(args: argparse.Namespace) -> int:
    """``vista-mani results localizer``: mask IoU per query type on the val frames."""
    m = evaluate(
        args.weights,
        args.data,
        args.work,
        args.split,
        not args.no_progress,
        args.threshold,
        args.threads,
    )
    print(format_table(m, f"{args.split.upper()} frames ({m['frames']})"))
    if args.timing:
        print(json.dumps(inference_ms(args.weights)))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "evaluate":
        return evaluate_cli(add_evaluate_arguments(argparse.ArgumentParser()).parse_args(argv[1:]))
    return train_cli(add_train_arguments(argparse.ArgumentParser()).parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
