"""``vista-mani train paf``: train the goal-conditioned Perceptual Alignment Filter.

A_t = PAF(O_t, I_SD, I_inpaint, goal text) (:mod:`vista_mani.agents.vista.models.paf`, format
``vista_mani.paf/2``). Data (:mod:`.paf_goal_data`): frames of the localizer-v2 data
(``--data runs/semantic_data``), each with a present goal (target = its mask) or an absent one (empty
target), imagined inputs made as the agent makes them, built once and cached under ``--work``
(``runs/paf_goal``, resumable). A ``--data`` folder of ``vista-mani data imagine`` (the /1 filter's
data: views of one goal each) still trains, with the goal label as the text.

Training: Adam with warm-up + cosine (text-encoder parameters at ``text_lr_mult`` times the rate,
they start from scratch), BCE + soft Dice, horizontal flips; imagined inputs blanked with
probability ``blank_prob`` and the text with ``text_blank_prob``, so one network serves the four
variants (full, no imagination, no text, neither); with ``text_aug_prob`` the goal text is dressed
as a description ("the small red mug", an out-of-vocabulary word now and then) so that articles,
colour and size words and UNK learn to leave the map alone. The encoder and fusion start from
``init_weights`` (the /1 filter) where the shapes match. Every ``holdout_every``-th train apartment
is held out: its pixel F1 (full variant, best threshold) drives early stopping and picks the shipped
step and the pixel threshold; val is only measured (:func:`measure`: the four variants, the
absent-goal false alarms and the swap tests, into the card). Checkpoints every evaluation (``--resume``), a wall-clock limit and ``--stop-at``
as in the other trainers.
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
from tqdm import tqdm

from vista_mani.agents.vista.imagination.base import caption_seed
from vista_mani.agents.vista.models import paf as P
from vista_mani.offline.files import portable_path
from vista_mani.offline.train_loop import TrainLoop, start_run

DATA = "runs/semantic_data"
ARTICLES = ("a", "an", "the")


@dataclass(frozen=True)
class TrainConfig:
    data: str = DATA
    """``vista-mani data semantic`` output (or a ``vista-mani data imagine`` folder)."""
    out: str = str(P.DEFAULT_WEIGHTS)
    work: str = "runs/paf_goal"
    imagination: str = "diffusion"
    imagine_steps: int = 8
    train_samples: int = 1700
    holdout_samples: int = 300
    val_samples: int = 400
    hard_negative_prob: float = 0.0
    """Share of the negatives that are the localizer's false alarms (:mod:`.paf_hard_negatives`)."""
    seed: int = 0
    steps: int = 1000
    batch: int = 16
    lr: float = 2e-4
    warmup: int = 100
    text_lr_mult: float = 5.0
    dice_weight: float = 1.0
    blank_prob: float = 0.25
    text_blank_prob: float = 0.15
    text_aug_prob: float = 0.3
    holdout_every: int = 10
    eval_every: int = 100
    patience: int = 5
    time_limit_min: float = 30.0
    stop_at: int = 0
    threads: int = 2
    init_weights: str = ""
    """A PAF weights file (/1 or /2) to start from where the shapes match ('' = none)."""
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
    bar = tqdm(
        total=len(uniq) + len(data["obs_rgb"]),
        desc=f"imagine {split} ({imaginer.name})",
        file=sys.stderr,
        disable=not progress,
    )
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


# ----------------------------------------------------------------------------- goal sets
# A goal set: ``obs`` (N, S, S, 3) uint8, ``mask`` (N, h, w) bool, ``goal`` (N,) str, ``sd``
# (N, s, s, 3) I_SD, ``inpaint`` (N, S, S, 3); holdout / val also ``swap_goal``, ``swap_sd``,
# ``swap_inpaint`` (empty swap_goal = no swap).
def legacy_goal_text(data: dict[str, np.ndarray], goal: int) -> str:
    from vista_mani.offline.paf_goal_data import goal_words

    label = str(data["goal_label"][goal])
    return (
        goal_words(label) if str(data["goal_kind"][goal]) == "object" else " ".join(P.words(label))
    )


def legacy_goal_sets(cfg: TrainConfig, progress: bool) -> tuple[dict, dict, dict]:
    """(train, holdout, manifest) goal sets from ``vista-mani data imagine``'s ``train.npz``."""
    from vista_mani.agents.vista.imagination.base import make_imaginer
    from vista_mani.offline.imagination_data import load

    data = load(Path(cfg.data) / "train.npz")
    manifest = json.loads((Path(cfg.data) / "manifest.json").read_text())
    imaginer = make_imaginer(cfg.imagination)
    imag = imagined_inputs(data, imaginer, Path(cfg.work), "train", progress)
    texts = [legacy_goal_text(data, g) for g in range(len(data["goal_caption"]))]
    tr, ho = holdout_split(data, cfg.holdout_every)
    info = {"hash": manifest.get("hash"), "imagination": imaginer.describe(), "vocab_extra": []}
    return legacy_subset(data, imag, tr, texts), legacy_subset(data, imag, ho, texts), info


def goal_sets(cfg: TrainConfig, parts: tuple[str, ...], progress: bool) -> tuple[list, dict]:
    """The goal sets of ``parts`` (built when missing) and the data provenance."""
    from vista_mani.offline import paf_goal_data as G

    gcfg = G.GoalDataConfig(
        semantic=cfg.data,
        work=cfg.work,
        seed=cfg.seed,
        train_samples=cfg.train_samples,
        holdout_samples=cfg.holdout_samples,
        val_samples=cfg.val_samples,
        hard_negative_prob=cfg.hard_negative_prob,
        holdout_every=cfg.holdout_every,
        imagination=cfg.imagination,
        imagine_steps=cfg.imagine_steps,
        threads=cfg.threads,
    )
    m = G.build(gcfg, parts, progress)
    vocab = json.loads((Path(cfg.data) / "manifest.json").read_text()).get("vocabulary", {})
    extra = [w for c in vocab.get("colors", {}) for w in P.words(c)]
    extra += [w for ws in vocab.get("sizes", {}).values() for s in ws for w in P.words(s)]
    info = {
        "hash": m.get("semantic_manifest_hash"),
        "goal_data_key": m["key"],
        "imagination": m["imagination"],
        "parts": m["parts"],
        "seconds_per_image": m.get("seconds_per_image"),
        "vocab_extra": sorted(set(extra)),
    }
    return [G.load(cfg.work, p) for p in parts], info


def is_semantic_data(folder: str | Path) -> bool:
    from vista_mani.offline.semantic_data import FORMAT

    m = Path(folder) / "manifest.json"
    return m.is_file() and json.loads(m.read_text()).get("format") == FORMAT


def build_vocab(goals: list[str], extra: list[str]) -> list[str]:
    """Training goal words, then articles and description words (colours, sizes); never "unk"."""
    ws = [w for g in goals for w in P.words(g)] + list(ARTICLES) + list(extra)
    return [w for w in dict.fromkeys(ws) if w != "unk"]


def dress(goal: str, extra: list[str], rng: np.random.Generator) -> str:
    """A description-like variant of ``goal`` (the module docstring's text augmentation)."""
    parts = [str(rng.choice(ARTICLES[1:]))]
    if extra and rng.random() < 0.5:
        parts.append(str(rng.choice(extra)))
    if rng.random() < 0.2:
        parts.append("unk")  # any out-of-vocabulary word: the UNK id
    return " ".join(parts + [goal])


def goal_batch(model, gs: dict, idx, rng=None, blank=None, swap: str = ""):
    """(obs, sd, inpaint, target) tensors for samples ``idx``: flipped when ``rng`` is given,
    imagined inputs zeroed where ``blank``; ``swap`` "imagination" / "both" takes the swap's."""
    import torch
    import torch.nn.functional as F

    size, out = model.cfg.image_size, model.cfg.out_size
    obs = P.to_input(gs["obs"][idx], size)
    pre = "swap_" if swap in ("imagination", "both") else ""
    sd = P.to_input(gs[pre + "sd"][idx], size)
    inp = P.to_input(gs[pre + "inpaint"][idx], size)
    tgt = torch.from_numpy(gs["mask"][idx].astype(np.float32))[:, None]
    tgt = F.interpolate(tgt, size=(out, out), mode="area")
    if rng is not None:
        flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
        obs[flip], inp[flip], tgt[flip] = obs[flip].flip(-1), inp[flip].flip(-1), tgt[flip].flip(-1)
    if blank is not None:
        b = torch.from_numpy(np.asarray(blank, bool))
        sd[b] = 0.0
        inp[b] = 0.0
    return obs, sd, inp, tgt


def goal_predict(
    model, gs: dict, idx: np.ndarray, imagination: bool = True, text: bool = True, swap: str = ""
) -> np.ndarray:
    """(N, out, out) probabilities; ``imagination`` / ``text`` False blank that input, ``swap``
    "imagination", "text" or "both" uses the swap goal's."""
    import torch

    out = []
    model.eval()
    key = "swap_goal" if swap in ("text", "both") else "goal"
    with torch.no_grad():
        for s in range(0, len(idx), 32):
            sl = idx[s : s + 32]
            blank = None if imagination else np.ones(len(sl), bool)
            o, sd, inp, _ = goal_batch(model, gs, sl, blank=blank, swap=swap)
            g = model.encode_goals([str(t) if text else None for t in gs[key][sl]])
            out.append(torch.sigmoid(model(o, sd, inp, goal=g))[:, 0].numpy())
    return np.concatenate(out) if out else np.zeros((0,), np.float32)


def goal_targets(gs: dict, idx: np.ndarray, out_size: int) -> np.ndarray:
    return down_mask(gs["mask"][idx], out_size)


# ----------------------------------------------------------------------------- /1-style helpers
def legacy_subset(data: dict, imag: dict, idx: np.ndarray, texts: list[str] | None = None) -> dict:
    """A goal set of imagination-data observations ``idx`` (text: the goal label as words)."""
    g = data["obs_goal"][idx]
    if texts is None:
        texts = [legacy_goal_text(data, i) for i in range(len(data["goal_caption"]))]
    return {
        "obs": data["obs_rgb"][idx],
        "mask": data["obs_mask"][idx],
        "goal": np.array([texts[i] for i in g]),
        "sd": imag["sd"][g],
        "inpaint": imag["inpaint"][idx],
    }


def predict(model, data, imag, idx: np.ndarray, blank: bool = False) -> np.ndarray:
    """(N, out, out) probabilities on imagination-data observations; ``blank``: observation only
    (imagined inputs and text blanked)."""
    gs = legacy_subset(data, imag, np.asarray(idx))
    return goal_predict(model, gs, np.arange(len(idx)), not blank, not blank)


def targets(data, idx: np.ndarray, out_size: int) -> np.ndarray:
    return down_mask(data["obs_mask"][idx], out_size)


def down_mask(mask: np.ndarray, out_size: int) -> np.ndarray:
    """Boolean masks area-resized to ``out_size`` (a pixel is the goal when >= half of it is)."""
    import torch
    import torch.nn.functional as F

    t = torch.from_numpy(mask.astype(np.float32))[:, None]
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


def swap_metrics(p_true: np.ndarray, p_swap: np.ndarray, true: np.ndarray, thr: float) -> dict:
    """Same frames, another goal: the share of above-threshold pixels (in either map) that change,
    per frame and pooled; IoU against the true goal's mask before and after; and the share of
    swapped maps that still mark >= 10 pixels (the swap goal is absent from every frame)."""
    n = len(true)
    a, b = (p_true >= thr).reshape(n, -1), (p_swap >= thr).reshape(n, -1)
    t = true.reshape(n, -1)
    union, xor = (a | b).sum(1), (a ^ b).sum(1)

    def iou(p: np.ndarray) -> float:
        return float(np.mean((p & t).sum(1) / np.maximum(1, (p | t).sum(1)))) if n else float("nan")

    return {
        "n": int(n),
        "changed_share": float(np.mean(np.where(union > 0, xor / np.maximum(1, union), 0.0))),
        "changed_share_pooled": float(xor.sum() / max(1, union.sum())),
        "iou_before": iou(a),
        "iou_after": iou(b),
        "swap_fires": float((b.sum(1) >= 10).mean()) if n else float("nan"),
    }


VARIANTS = {
    "full": (True, True),
    "no_imagination": (False, True),
    "no_text": (True, False),
    "neither": (False, False),
}
"""Variant -> (imagined inputs given, goal text given)."""


def measure(model, gs: dict, thr: float) -> dict:
    """The four variants' mask metrics, and the swap tests where the set has swaps."""
    idx = np.arange(len(gs["obs"]))
    true = goal_targets(gs, idx, model.cfg.out_size)
    probs = {k: goal_predict(model, gs, idx, im, tx) for k, (im, tx) in VARIANTS.items()}
    out: dict = {k: mask_metrics(p, true, thr) for k, p in probs.items()}
    if "swap_goal" in gs:
        sw = np.flatnonzero(gs["swap_goal"] != "")
        out["swap"] = {
            kind: swap_metrics(
                probs["full"][sw], goal_predict(model, gs, sw, swap=kind), true[sw], thr
            )
            for kind in ("both", "imagination", "text")
        }
    return out


def forward_ms(model, repeats: int = 30) -> float:
    """Median ms of one per-step forward (batch 1, cached imagined features, goal vector) on one
    torch thread."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    s = model.cfg.image_size
    x = torch.rand(1, 3, s, s)
    model.eval()
    times = []
    with torch.no_grad():
        feats, g = model.encode_imagined(x, x), model.encode_goal("alarm clock")
        for i in range(repeats + 3):
            t0 = time.perf_counter()
            model(x, goal=g, return_embeddings=True, imagined_features=feats)
            if i >= 3:
                times.append(1000 * (time.perf_counter() - t0))
    torch.set_num_threads(threads)
    return round(float(np.median(times)), 1)


def init_from(model, path: str | Path) -> int:
    """Copy the tensors of a PAF weights file whose names and shapes match (text parameters only
    from a file with the same vocabulary); returns how many."""
    import torch

    blob = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(blob, dict) or not str(blob.get("format", "")).startswith("vista_mani.paf/"):
        raise ValueError(f"--init-weights: {path} is not a vista_mani PAF weights file")
    same_vocab = tuple(blob.get("vocab", ())) == model.vocab
    own = model.state_dict()
    take = {
        k: v.float() if v.is_floating_point() else v
        for k, v in blob["state"].items()
        if k in own and own[k].shape == v.shape and (same_vocab or not k.startswith("word_emb"))
    }
    own.update(take)
    model.load_state_dict(own)
    return len(take)


TEXT_PARAMS = ("word_emb", "text_proj", "no_text", "goal_kv", "film")


# ----------------------------------------------------------------------------- training
def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> dict:
    import torch

    rng, work = start_run(cfg)
    semantic = is_semantic_data(cfg.data)
    if semantic:
        (tr, ho), info = goal_sets(cfg, ("train", "holdout"), progress)
    else:
        tr, ho, info = legacy_goal_sets(cfg, progress)
    extra = info["vocab_extra"]
    vocab = build_vocab(tr["goal"].tolist(), extra)
    model = P.PerceptualAlignmentFilter(
        P.PAFConfig(), resnet_weights=cfg.resnet_weights or None, vocab=vocab
    )
    n_init = init_from(model, cfg.init_weights) if cfg.init_weights else 0
    mc = model.cfg
    text = [p for n, p in model.named_parameters() if n.split(".")[0] in TEXT_PARAMS]
    rest = [p for n, p in model.named_parameters() if n.split(".")[0] not in TEXT_PARAMS]
    opt = torch.optim.Adam(
        [{"params": rest, "lr_mult": 1.0}, {"params": text, "lr_mult": cfg.text_lr_mult}],
        lr=cfg.lr,
    )
    ho_idx = np.arange(len(ho["obs"]))
    ho_true = goal_targets(ho, ho_idx, mc.out_size)
    loop = TrainLoop(cfg, work, model, opt, rng, higher_is_better=True)
    loop.start("train paf", resume=resume, progress=progress)
    while loop.running:
        model.train()
        for g in opt.param_groups:
            g["lr"] = loop.lr_at(loop.step) * g["lr_mult"]
        idx = rng.integers(0, len(tr["obs"]), cfg.batch)
        blank = rng.random(cfg.batch) < cfg.blank_prob
        o, sd, inp, tgt = goal_batch(model, tr, idx, rng, blank)
        texts: list[str | None] = []
        for t in tr["goal"][idx].tolist():
            r_blank, r_aug = rng.random(2)
            aug = dress(t, extra, rng) if r_aug < cfg.text_aug_prob else t
            texts.append(None if r_blank < cfg.text_blank_prob else aug)
        loss = P.loss_fn(model(o, sd, inp, goal=model.encode_goals(texts)), tgt, cfg.dice_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if loop.step_done(float(loss.detach()), loss=f"{float(loss.detach()):.3f}"):
            prob = goal_predict(model, ho, ho_idx)
            thr, f1 = best_threshold(prob, ho_true)
            m = mask_metrics(prob, ho_true, thr)
            fpr = m["false_alarm_rate"]
            loop.record(
                f1, holdout_pixel_f1=f1, holdout_iou=m["iou"], absent_fpr=fpr, threshold=thr
            )
            print(
                f"\nstep {loop.step}: loss {loop.state['history'][-1]['loss']:.3f} held-out pixel "
                f"F1 {f1:.3f} IoU {m['iou']:.3f} absent FPR {fpr:.3f} (thr {thr})",
                file=sys.stderr,
            )
    done = loop.finish()
    thr, _ = best_threshold(goal_predict(model, ho, ho_idx), ho_true)
    holdout = measure(model, ho, thr)
    val = measure(model, goal_sets(cfg, ("val",), progress)[0][0], thr) if semantic else None
    ms = forward_ms(model)
    meta = {"data_hash": info["hash"], "best_step": loop.state["best_step"]}
    size = P.save_weights(cfg.out, model, thr, meta)
    init = {"file": cfg.init_weights, "tensors": n_init}
    if cfg.init_weights:
        init["sha256"] = hashlib.sha256(Path(cfg.init_weights).read_bytes()).hexdigest()
    card = {
        "model": "Perceptual Alignment Filter, goal-conditioned: shared ResNet-18 (3 stages) "
        "encoder, multi-head attention fusion with a goal-text token and FiLM, skip-connection "
        "decoder, BCE + soft Dice",
        "format": 2,
        "weights": Path(cfg.out).name,
        "weights_bytes": size,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "model_config": asdict(mc),
        "vocabulary_size": len(model.vocab),
        "vocabulary": list(model.vocab),
        "train_config": {**asdict(cfg), "out": portable_path(cfg.out)},
        "init": init,
        "imagination": info["imagination"],
        "data": {
            "dir": cfg.data,
            "manifest_hash": info["hash"],
            **{k: info[k] for k in ("goal_data_key", "parts", "seconds_per_image") if k in info},
            "train_samples": int(len(tr["obs"])),
            "holdout_samples": int(len(ho["obs"])),
        },
        **done,
        "threshold": thr,
        "holdout_train": {"full": holdout["full"], "observation_only": holdout["neither"]},
        "measurements": {"holdout_train": holdout, "val": val},
        "forward_ms_1_thread": ms,
        "reproduce": reproduce_command(cfg, done),
    }
    Path(cfg.out).with_suffix(".json").write_text(json.dumps(card, indent=1, default=float))
    print(
        f"weights: {cfg.out} ({size / 1e6:.2f} MB); held-out IoU {holdout['full']['iou']:.3f} "
        f"(no imagination {holdout['no_imagination']['iou']:.3f}, no text "
        f"{holdout['no_text']['iou']:.3f}) at threshold {thr}; forward {ms} ms"
    )
    return card


def reproduce_command(cfg: TrainConfig, done: dict) -> str:
    stop = f" --stop-at {done['steps']}" if "time limit" in done["stop"] else ""
    init = f" --init-weights {cfg.init_weights}" if cfg.init_weights else ""
    hard = f" --hard-negative-prob {cfg.hard_negative_prob}" if cfg.hard_negative_prob else ""
    return (
        f"vista-mani train paf --steps {cfg.steps} --threads {cfg.threads} --time-limit-min 0"
        f"{hard}{stop}{init}"
    )


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = TrainConfig()
    p.add_argument("--data", default=d.data, help="`vista-mani data semantic` output folder")
    p.add_argument("--out", default=d.out, help="weights file (default: the shipped one)")
    p.add_argument("--work", default=d.work, help="goal-data cache and checkpoint folder")
    p.add_argument("--imagination", default=d.imagination, help="imagination backend")
    p.add_argument("--imagine-steps", type=int, default=d.imagine_steps, help="DDIM steps")
    p.add_argument("--train-samples", type=int, default=d.train_samples)
    p.add_argument("--holdout-samples", type=int, default=d.holdout_samples)
    p.add_argument("--val-samples", type=int, default=d.val_samples)
    p.add_argument("--hard-negative-prob", type=float, default=d.hard_negative_prob)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--blank-prob", type=float, default=d.blank_prob)
    p.add_argument("--text-blank-prob", type=float, default=d.text_blank_prob)
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--patience", type=int, default=d.patience)
    p.add_argument("--time-limit-min", type=float, default=d.time_limit_min, help="0: none")
    p.add_argument("--stop-at", type=int, default=d.stop_at, help="replay a time-limited run")
    p.add_argument("--threads", type=int, default=d.threads)
    p.add_argument("--init-weights", default="", help="PAF weights to start from (/1 or /2)")
    p.add_argument("--resnet-weights", default="", help="torchvision resnet18 .pth to start from")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani train paf``."""
    for name in ("blank_prob", "text_blank_prob", "hard_negative_prob"):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:
            raise SystemExit(f"--{name.replace('_', '-')}: must be in [0, 1], got {v}")
    cfg = replace(
        TrainConfig(),
        **{k: getattr(args, k) for k in TrainConfig.__dataclass_fields__ if hasattr(args, k)},
    )
    train(cfg, resume=args.resume, progress=not args.no_progress)
    return 0
