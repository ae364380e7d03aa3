"""``vista-mani train imagination``: train the ``diffusion`` imaginer on the imagination data.

Reads ``vista-mani data imagine``'s ``train.npz``; writes the shipped ``data/models/
imagination_diffusion.pt`` (fp16) and its card ``imagination_diffusion.json``, and beside them the
``retrieval`` backend's ``imagination_retrieval.npz`` and the captioner's ``caption_priors.json``;
checkpoints and the caption-embedding cache go to ``--work`` (``runs/imagination_train``).

DDPM objective (x0 prediction by default, ``--prediction-type``) on the train goal views (resized to
the model's side, random horizontal flips: the captions name no sides), 10 % caption dropout for
classifier-free guidance, Adam with warm-up and a cosine schedule, a fixed seed. Every 10th train
apartment is held out; its denoising loss at fixed (timestep, noise) pairs drives early stopping and
the choice of the shipped step. Checkpoints every evaluation (``--resume`` continues bit-exactly), a
wall-clock limit, and ``--stop-at`` to replay a time-limited run.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from vista_mani.agents.vista.imagination import diffusion as D
from vista_mani.offline.train_loop import TrainLoop, start_run

DATA = "runs/imagination_data"


@dataclass(frozen=True)
class TrainConfig:
    data: str = DATA
    out: str = str(D.DEFAULT_WEIGHTS)
    work: str = "runs/imagination_train"
    seed: int = 0
    steps: int = 4000
    batch: int = 16
    lr: float = 5e-4
    warmup: int = 100
    cond_dropout: float = 0.1
    holdout_every: int = 10
    eval_every: int = 250
    patience: int = 6
    time_limit_min: float = 30.0
    """0 means none."""
    stop_at: int = 0
    """Stop after this many steps with the schedule of ``steps`` (replays a time-limited run)."""
    threads: int = 2
    image_size: int = 32
    block_out_channels: tuple[int, ...] = (32, 64, 96)
    prediction_type: str = "sample"


def split_holdout(scenes: np.ndarray, every: int) -> np.ndarray:
    """Boolean per goal: True if its apartment is held out (every ``every``-th train apartment)."""
    order = {s: k for k, s in enumerate(dict.fromkeys(scenes.tolist()))}
    return np.array([order[s] % every == every - 1 for s in scenes.tolist()])


def _embed_all(captions: list[str], work: Path):
    """Context vectors for every caption, cached in ``work`` (MiniLM is deterministic)."""
    from vista_mani.agents.localizers.learned import TextEmbedder

    cache = work / "caption_context.npz"
    if cache.is_file():
        z = np.load(cache, allow_pickle=False)
        if z["captions"].tolist() == captions:
            return z["ctx"], z["valid"]
    ctx, valid = D.encode_captions(captions, TextEmbedder())
    np.savez(cache, captions=np.asarray(captions), ctx=ctx, valid=valid)
    return ctx, valid


def target_of(sched, x0, noise, t):
    """What the UNet must output for its ``prediction_type``."""
    kind = sched.config.prediction_type
    if kind == "epsilon":
        return noise
    if kind == "sample":
        return x0
    return sched.get_velocity(x0, noise, t)


def holdout_loss(unet, sched, x0, ctx, valid, seed: int) -> float:
    """Mean MSE of the model output on the held-out goals at fixed timesteps and noise."""
    import torch

    g = torch.Generator().manual_seed(seed + 7)
    t = torch.randint(0, sched.config.num_train_timesteps, (len(x0),), generator=g)
    noise = torch.randn(x0.shape, generator=g)
    losses = []
    unet.eval()
    with torch.no_grad():
        for s in range(0, len(x0), 64):
            sl = slice(s, s + 64)
            xt = sched.add_noise(x0[sl], noise[sl], t[sl])
            eps = unet(
                xt,
                t[sl],
                encoder_hidden_states=torch.from_numpy(ctx[sl]),
                encoder_attention_mask=torch.from_numpy(valid[sl]).float(),
            ).sample
            tgt = target_of(sched, x0[sl], noise[sl], t[sl])
            losses.append(((eps - tgt) ** 2).mean(dim=(1, 2, 3)))
    unet.train()
    return float(torch.cat(losses).mean())


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> dict:
    """Train, keep the best held-out step, write the weights and the card; returns the card."""
    import torch

    from vista_mani.offline.imagination_data import load

    rng, work = start_run(cfg)
    data = load(Path(cfg.data) / "train.npz")
    manifest = json.loads((Path(cfg.data) / "manifest.json").read_text())
    captions = data["goal_caption"].tolist()
    ctx, valid = _embed_all(captions, work)
    held = split_holdout(data["goal_scene"], cfg.holdout_every)
    x_all = D.to_unit(data["goal_rgb"], cfg.image_size)
    tr, ho = np.flatnonzero(~held), np.flatnonzero(held)
    mcfg = D.DiffusionConfig(
        image_size=cfg.image_size,
        block_out_channels=tuple(cfg.block_out_channels),
        prediction_type=cfg.prediction_type,
    )
    unet = D.build_unet(mcfg)
    sched = D.train_scheduler(mcfg)
    opt = torch.optim.Adam(unet.parameters(), lr=cfg.lr)
    loop = TrainLoop(cfg, work, unet, opt, rng, higher_is_better=False)
    loop.start("train imagination", resume=resume, progress=progress)
    num_timesteps = sched.config.num_train_timesteps
    while loop.running:
        idx = tr[rng.integers(0, len(tr), cfg.batch)]
        x0 = x_all[idx].clone()
        flip = torch.from_numpy(rng.random(cfg.batch) < 0.5)
        x0[flip] = x0[flip].flip(-1)
        c = torch.from_numpy(ctx[idx].copy())
        m = torch.from_numpy(valid[idx].copy()).float()
        drop = torch.from_numpy(rng.random(cfg.batch) < cfg.cond_dropout)
        c[drop] = 0.0
        m[drop] = 0.0
        m[drop, 0] = 1.0  # the null context: one zero token (as in sampling)
        t = torch.from_numpy(rng.integers(0, num_timesteps, cfg.batch))
        noise = torch.from_numpy(rng.standard_normal(x0.shape).astype(np.float32))
        xt = sched.add_noise(x0, noise, t)
        loop.set_lr()
        out = unet(xt, t, encoder_hidden_states=c, encoder_attention_mask=m).sample
        loss = ((out - target_of(sched, x0, noise, t)) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(unet.parameters(), 1.0)
        opt.step()
        if loop.step_done(float(loss.detach()), loss=f"{float(loss.detach()):.4f}"):
            hl = holdout_loss(unet, sched, x_all[ho], ctx[ho], valid[ho], cfg.seed)
            loop.record(hl, holdout_loss=hl)
            st = loop.state
            print(
                f"\nstep {st['step']}: loss {st['history'][-1]['loss']:.4f} "
                f"held-out {hl:.4f} (best {st['best']:.4f} @ {st['best_step']})",
                file=sys.stderr,
            )
    done = loop.finish()
    state = loop.state
    meta = {"data_hash": manifest.get("hash"), "best_step": state["best_step"]}
    size = D.save_weights(cfg.out, unet, mcfg, meta)
    card = {
        "model": "text-conditioned pixel-space diffusion (diffusers UNet2DConditionModel + DDIM, "
        "MiniLM phrase embeddings)",
        "weights": Path(cfg.out).name,
        "weights_bytes": size,
        "parameters": int(sum(p.numel() for p in unet.parameters())),
        "model_config": asdict(mcfg),
        "train_config": asdict(cfg),
        "data": {
            "dir": cfg.data,
            "manifest_hash": manifest.get("hash"),
            "train_goals": int(len(tr)),
            "holdout_goals": int(len(ho)),
        },
        **done,
        "best_holdout_loss": state["best"],
    }
    card["side_files"] = write_side_files(data, cfg)
    Path(cfg.out).with_suffix(".json").write_text(json.dumps(card, indent=1))
    print(f"weights: {cfg.out} ({size / 1e6:.2f} MB), best held-out loss {state['best']:.4f}")
    return card


def write_side_files(data: dict[str, np.ndarray], cfg: TrainConfig) -> dict:
    """The ``retrieval`` backend's index and the captioner's priors, from the same train data and
    written next to the weights (``imagination_retrieval.npz``, ``caption_priors.json``)."""
    from vista_mani.agents.localizers.learned import TextEmbedder
    from vista_mani.agents.vista.captions.template import build_priors
    from vista_mani.agents.vista.imagination.retrieval import build_index

    folder = Path(cfg.out).parent
    index = folder / "imagination_retrieval.npz"
    n_index = build_index(data, index, cfg.image_size, TextEmbedder())
    priors = build_priors(
        data["goal_caption"].tolist(), data["goal_label"].tolist(), data["goal_kind"].tolist()
    )
    ppath = folder / "caption_priors.json"
    ppath.write_text(json.dumps(priors, indent=1))
    return {"retrieval_index": index.name, "retrieval_bytes": n_index, "caption_priors": ppath.name}


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = TrainConfig()
    p.add_argument("--data", default=d.data, help="`vista-mani data imagine` output folder")
    p.add_argument("--out", default=d.out, help="weights file (default: the shipped one)")
    p.add_argument("--work", default=d.work, help="checkpoint and embedding cache folder")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--patience", type=int, default=d.patience)
    p.add_argument("--time-limit-min", type=float, default=d.time_limit_min, help="0: none")
    p.add_argument("--stop-at", type=int, default=d.stop_at, help="replay a time-limited run")
    p.add_argument("--threads", type=int, default=d.threads)
    p.add_argument("--image-size", type=int, default=d.image_size)
    p.add_argument("--channels", type=int, nargs="+", default=list(d.block_out_channels))
    p.add_argument(
        "--prediction-type",
        default=d.prediction_type,
        choices=["sample", "epsilon", "v_prediction"],
    )
    p.add_argument("--resume", action="store_true", help="continue from <work>/checkpoint.pt")
    p.add_argument("--no-progress", action="store_true")
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani train imagination``."""
    if args.image_size % 2 ** (len(args.channels) - 1):
        raise SystemExit(
            f"--image-size {args.image_size} must be divisible by 2**{len(args.channels) - 1}"
        )
    cfg = replace(
        TrainConfig(),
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
        image_size=args.image_size,
        block_out_channels=tuple(args.channels),
        prediction_type=args.prediction_type,
    )
    train(cfg, resume=args.resume, progress=not args.no_progress)
    return 0
