"""The ``diffusion`` imagination backend: a small text-conditioned pixel-space diffusion model.

Why this model: Stable Diffusion cannot be downloaded here, and VISTA needs *some* generative
imagination that runs on a CPU out of the box. This is the same kind of model at toy-free but small
scale: a diffusers ``UNet2DConditionModel`` in pixel space (32x32 RGB by default) with cross-attention
on MiniLM embeddings, trained to predict the clean image (``prediction_type``; epsilon and v are
options) and sampled with DDIM plus classifier-free guidance. Training: :mod:`.diffusion_train`.

Text conditioning: a caption in the imagination grammar ("a kitchen with an oak counter and a red
mug") becomes up to :data:`MAX_TOKENS` context vectors: the MiniLM embedding of the whole caption and
of each of its phrases ("a kitchen", "an oak counter", "a red mug"), so colour and noun stay bound
inside one vector. Other text is split the same way on " with " and " and ".

Inpainting (``inpaint``) uses the same model, RePaint-style without resampling: at every DDIM step
the known pixels are replaced by the observation noised to that step, so only the masked region is
generated; the result is upsampled and composited into the full-resolution observation, whose
unmasked pixels stay exact. Which region VISTA masks is :func:`inpaint_mask`'s documented rule.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vista_mani.agents.vista.imagination.base import (
    ImaginationError,
    Imaginer,
    check_image,
    check_mask,
)
from vista_mani.paths import model_file

MAX_TOKENS = 4
TEXT_DIM = 384
DEFAULT_WEIGHTS = model_file("imagination_diffusion.pt")


@dataclass(frozen=True)
class DiffusionConfig:
    """Architecture of the UNet (stored with the weights)."""

    image_size: int = 32
    block_out_channels: tuple[int, ...] = (64, 128, 192)
    layers_per_block: int = 1
    attention_head_dim: int = 16
    train_timesteps: int = 1000
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "sample"
    """What the UNet predicts: "sample" (x0; the default: on a CPU budget of a few hundred steps
    it gives clean, if smooth, images where epsilon prediction still leaves visible noise),
    "epsilon" or "v_prediction"."""


def build_unet(cfg: DiffusionConfig):
    from diffusers import UNet2DConditionModel

    n = len(cfg.block_out_channels)
    down = ("DownBlock2D",) + ("CrossAttnDownBlock2D",) * (n - 1)
    up = ("CrossAttnUpBlock2D",) * (n - 1) + ("UpBlock2D",)
    return UNet2DConditionModel(
        sample_size=cfg.image_size,
        in_channels=3,
        out_channels=3,
        block_out_channels=tuple(cfg.block_out_channels),
        down_block_types=down,
        up_block_types=up,
        layers_per_block=cfg.layers_per_block,
        cross_attention_dim=TEXT_DIM,
        attention_head_dim=cfg.attention_head_dim,
        norm_num_groups=16,
    )


def train_scheduler(cfg: DiffusionConfig):
    from diffusers import DDPMScheduler

    return DDPMScheduler(
        num_train_timesteps=cfg.train_timesteps,
        beta_schedule=cfg.beta_schedule,
        prediction_type=cfg.prediction_type,
    )


def sample_scheduler(cfg: DiffusionConfig):
    from diffusers import DDIMScheduler

    return DDIMScheduler(
        num_train_timesteps=cfg.train_timesteps,
        beta_schedule=cfg.beta_schedule,
        clip_sample=True,
        set_alpha_to_one=True,
        prediction_type=cfg.prediction_type,
    )


# ----------------------------------------------------------------------------- text
def caption_phrases(caption: str) -> list[str]:
    """The caption followed by its phrases (split on ' with ' and ' and '), at most MAX_TOKENS."""
    text = " ".join(caption.strip().split())
    if not text:
        raise ImaginationError("caption: empty text")
    parts = [p.strip(" ,.") for p in re.split(r"\s+with\s+|\s+and\s+|,", text) if p.strip(" ,.")]
    out = [text] + [p for p in parts if p != text]
    return out[:MAX_TOKENS]


def encode_captions(captions: list[str], embedder) -> tuple[np.ndarray, np.ndarray]:
    """(B, MAX_TOKENS, 384) context vectors and (B, MAX_TOKENS) bool validity."""
    phrases = [caption_phrases(c) for c in captions]
    emb = embedder(sorted({p for ps in phrases for p in ps}))
    index = {p: i for i, p in enumerate(sorted({p for ps in phrases for p in ps}))}
    ctx = np.zeros((len(captions), MAX_TOKENS, TEXT_DIM), np.float32)
    valid = np.zeros((len(captions), MAX_TOKENS), bool)
    for b, ps in enumerate(phrases):
        for k, p in enumerate(ps):
            ctx[b, k] = emb[index[p]]
            valid[b, k] = True
    return ctx, valid


# ----------------------------------------------------------------------------- sampling
def to_unit(images: np.ndarray, size: int):
    """uint8 (B, H, W, 3) -> float tensor (B, 3, size, size) in [-1, 1] (area resize)."""
    import torch
    import torch.nn.functional as F

    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 127.5 - 1.0
    if x.shape[-1] != size or x.shape[-2] != size:
        x = F.interpolate(x, size=(size, size), mode="area")
    return x


def to_uint8(x) -> np.ndarray:
    """float tensor (B, 3, H, W) in [-1, 1] -> uint8 (B, H, W, 3)."""
    a = ((x.clamp(-1, 1) + 1.0) * 127.5).round().byte().permute(0, 2, 3, 1)
    return a.cpu().numpy()


class TracedUNet:
    """The UNet's forward as one TorchScript trace per input shape.

    Why: at 32x32 on a CPU, diffusers' per-call Python work is 20-35 % of a UNet pass; a trace runs
    the same kernels (bit-identical outputs: the timestep and the context are trace inputs, and the
    tests compare every output with the module's) without it. Tracing a new shape takes about a
    second, once per imaginer."""

    def __init__(self, unet):
        self.unet = unet
        self._traces: dict[tuple, Any] = {}

    def __call__(self, x, t, context, mask):
        import warnings

        import torch

        key = (tuple(x.shape), tuple(context.shape), tuple(mask.shape), t.dtype)
        traced = self._traces.get(key)
        if traced is None:
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # TracerWarnings: branches on fixed shapes
                traced = torch.jit.trace(_forward_class()(self.unet), (x, t, context, mask))
            self._traces[key] = traced
        return traced(x, t, context, mask)


@functools.cache
def _forward_class():
    """``torch.nn.Module`` around the UNet's call, so that a trace sees plain tensors in and out
    (defined on first use: this module imports torch lazily)."""
    import torch

    class UNetForward(torch.nn.Module):
        def __init__(self, unet):
            super().__init__()
            self.unet = unet

        def forward(self, x, t, context, mask):
            out = self.unet(x, t, encoder_hidden_states=context, encoder_attention_mask=mask)
            return out.sample

    return UNetForward


def sample(
    unet,
    cfg: DiffusionConfig,
    ctx: np.ndarray,
    valid: np.ndarray,
    seeds: list[int],
    steps: int = 20,
    guidance: float = 3.0,
    known=None,
    known_mask=None,
):
    """DDIM with classifier-free guidance; with ``known`` (B,3,S,S) and ``known_mask`` (B,1,S,S,
    1 = keep), the kept pixels are re-imposed at every step (inpainting). Returns (B,3,S,S) in [-1,1].
    ``unet``: the diffusers module or its :class:`TracedUNet` (the same numbers, faster)."""
    import torch

    sched = sample_scheduler(cfg)
    sched.set_timesteps(steps)
    B, S = len(seeds), cfg.image_size
    gens = [torch.Generator().manual_seed(int(s)) for s in seeds]
    x = torch.stack([torch.randn(3, S, S, generator=g) for g in gens])
    noise_known = torch.stack([torch.randn(3, S, S, generator=g) for g in gens])
    c = torch.from_numpy(ctx)
    m = torch.from_numpy(valid)
    c_all = torch.cat([torch.zeros_like(c), c])  # unconditional first
    m_all = torch.cat([torch.ones_like(m), m]).float()
    m_all[:B, 1:] = 0.0  # the null context: one zero token
    alphas = sched.alphas_cumprod
    with torch.no_grad():
        for t in sched.timesteps:
            if known is not None:
                a = alphas[t]
                kt = a.sqrt() * known + (1 - a).sqrt() * noise_known
                x = known_mask * kt + (1 - known_mask) * x
            if isinstance(unet, TracedUNet):
                eps = unet(torch.cat([x, x]), t, c_all, m_all)
            else:
                eps = unet(
                    torch.cat([x, x]), t, encoder_hidden_states=c_all, encoder_attention_mask=m_all
                ).sample
            e_u, e_c = eps.chunk(
                2
            )  # the model output (x0, epsilon or v): guidance is linear in all
            x = sched.step(e_u + guidance * (e_c - e_u), t, x).prev_sample
    if known is not None:
        x = known_mask * known + (1 - known_mask) * x
    return x


def inpaint_mask(shape: tuple[int, int]) -> np.ndarray:
    """The part of the current view VISTA redraws: the region straight ahead, columns 25-75 % and
    rows 30-90 % of the image. Why: that is where the agent goes next and where a goal it is heading
    for would appear, while the image border keeps the room's real context for the filter."""
    h, w = shape
    m = np.zeros((h, w), bool)
    m[int(0.30 * h) : int(0.90 * h), int(0.25 * w) : int(0.75 * w)] = True
    return m


# ----------------------------------------------------------------------------- weights
def save_weights(path: str | Path, unet, cfg: DiffusionConfig, meta: dict) -> int:
    """fp16 state dict + config + meta; returns the file size in bytes."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: v.detach().half() for k, v in unet.state_dict().items()}
    tmp = path.with_suffix(".tmp")
    torch.save(
        {"format": "vista_mani.diffusion/1", "config": asdict(cfg), "state": sd, "meta": meta}, tmp
    )
    tmp.replace(path)
    return path.stat().st_size


def load_weights(path: str | Path):
    """(unet in eval mode, config, meta); a missing or foreign file raises ImaginationError."""
    import torch

    p = Path(path)
    if not p.is_file():
        raise ImaginationError(
            f"diffusion weights: {p} does not exist (train them: `vista-mani train imagination`)"
        )
    try:
        blob = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - report any unreadable file the same way
        raise ImaginationError(f"diffusion weights: cannot read {p}: {e}") from e
    if not isinstance(blob, dict) or blob.get("format") != "vista_mani.diffusion/1":
        raise ImaginationError(f"diffusion weights: {p} is not a vista_mani diffusion checkpoint")
    c = dict(blob["config"])
    c["block_out_channels"] = tuple(c["block_out_channels"])
    c.setdefault("prediction_type", "epsilon")  # checkpoints from before the option
    cfg = DiffusionConfig(**c)
    unet = build_unet(cfg)
    unet.load_state_dict({k: v.float() for k, v in blob["state"].items()})
    unet.eval()
    return unet, cfg, blob.get("meta", {})


# ----------------------------------------------------------------------------- backend
class DiffusionImaginer(Imaginer):
    """``imagination_backend=diffusion``: the shipped small diffusion model (or ``weights=PATH``)."""

    name = "diffusion"

    def __init__(
        self,
        weights: str | None = None,
        steps: int | str = 20,
        guidance: float | str = 3.0,
        threads: int | str | None = None,
    ):
        import torch

        if threads is not None:
            torch.set_num_threads(int(threads))
        self.weights = str(weights or DEFAULT_WEIGHTS)
        self.unet, self.cfg, self.meta = load_weights(self.weights)
        self.denoiser = TracedUNet(self.unet)
        self.size = self.cfg.image_size
        self.steps, self.guidance = int(steps), float(guidance)
        if self.steps < 1:
            raise ImaginationError(f"diffusion: steps must be >= 1, got {self.steps}")
        from vista_mani.agents.localizers.learned import TextEmbedder

        self.embedder = TextEmbedder()

    def describe(self) -> dict[str, Any]:
        return {
            "backend": self.name,
            "weights": Path(self.weights).name,
            "size": self.size,
            "steps": self.steps,
            "guidance": self.guidance,
        }

    def imagine_many(self, captions: list[str], seeds: list[int]) -> list[np.ndarray]:
        ctx, valid = encode_captions(captions, self.embedder)
        x = sample(self.denoiser, self.cfg, ctx, valid, seeds, self.steps, self.guidance)
        return list(to_uint8(x))

    def imagine(self, caption: str, seed: int = 0) -> np.ndarray:
        return self.imagine_many([caption], [seed])[0]

    def inpaint_many(
        self, observations: np.ndarray, masks: np.ndarray, captions: list[str], seeds: list[int]
    ) -> np.ndarray:
        """Batched :meth:`inpaint` for same-shaped observations (the training data path)."""
        import torch
        import torch.nn.functional as F

        obs = np.asarray(observations)
        H, W = obs.shape[1:3]
        S = self.size
        known = to_unit(obs, S)
        m_full = torch.from_numpy(np.asarray(masks, np.float32))[:, None]
        m_small = (F.interpolate(m_full, size=(S, S), mode="area") > 0.0).float()
        ctx, valid = encode_captions(captions, self.embedder)
        x = sample(
            self.denoiser,
            self.cfg,
            ctx,
            valid,
            seeds,
            self.steps,
            self.guidance,
            known,
            1 - m_small,
        )
        res = to_uint8(F.interpolate(x, size=(H, W), mode="bilinear", align_corners=False))
        keep = ~np.asarray(masks, bool)
        res[keep] = obs[keep]  # the unmasked pixels stay exact
        return res

    def inpaint(
        self, observation: np.ndarray, mask: np.ndarray, caption: str, seed: int = 0
    ) -> np.ndarray:
        obs = check_image(observation)
        m = check_mask(mask, obs.shape)
        return self.inpaint_many(obs[None], m[None], [caption], [seed])[0]


def read_card(weights: str | Path = DEFAULT_WEIGHTS) -> dict:
    """The model card next to the weights (``.json``), or {} when absent."""
    p = Path(weights).with_suffix(".json")
    return json.loads(p.read_text()) if p.is_file() else {}
