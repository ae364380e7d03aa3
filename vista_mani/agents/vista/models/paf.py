"""The Perceptual Alignment Filter: where in the current view does the imagined goal appear?

As in the seed: one ResNet-18 encoder shared by the observation O_t, the imagined goal I_SD and the
inpainted view I_inpaint; multi-head attention fuses them (observation tokens query the two imagined
images' tokens); a decoder with skip connections from the observation's early stages upsamples to a
per-pixel map A_t in [0, 1] over O_t. Trained with binary cross-entropy plus soft Dice
(:mod:`.paf_train`).

Choices (stated in docs/models.md): input 112x112 (the cow preset's 224x224 frame, area-resized);
I_SD is upsampled from the imaginer's side to 112; the encoder keeps ResNet-18's first three stages
(stride 16, 7x7 tokens; the fourth stage's 4x4 map is too coarse for a mask and holds 75 % of the
weights); A_t is predicted at 56x56 and upsampled to the caller's size. The observation-only
variant blanks both imagined inputs (zeros); training blanks them with probability
``blank_prob`` so that one network serves both and the comparison is fair.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vista_mani.agents.vista.models.resnet import ResNet18, load_torchvision_weights, normalize
from vista_mani.paths import model_file

DEFAULT_WEIGHTS = model_file("paf.pt")


@dataclass(frozen=True)
class PAFConfig:
    image_size: int = 112
    stages: int = 3
    embed: int = 128
    heads: int = 4
    out_size: int = 56


class PerceptualAlignmentFilter(nn.Module):
    def __init__(self, cfg: PAFConfig = PAFConfig(), resnet_weights: str | None = None):
        super().__init__()
        self.cfg = cfg
        self.encoder = ResNet18(cfg.stages)
        if resnet_weights:
            load_torchvision_weights(self.encoder, resnet_weights)
        ch = self.encoder.out_channels
        E = cfg.embed
        tokens = (cfg.image_size // 2 ** (cfg.stages + 1)) ** 2
        self.proj = nn.Conv2d(ch[-1], E, 1)
        self.pos = nn.Parameter(torch.zeros(1, tokens, E))
        self.modality = nn.Parameter(torch.zeros(3, E))  # observation, imagined, inpainted
        nn.init.normal_(self.pos, std=0.02)
        nn.init.normal_(self.modality, std=0.02)
        self.attn = nn.MultiheadAttention(E, cfg.heads, batch_first=True)
        self.norm1 = nn.LayerNorm(E)
        self.ff = nn.Sequential(nn.Linear(E, 2 * E), nn.GELU(), nn.Linear(2 * E, E))
        self.norm2 = nn.LayerNorm(E)
        dec, skips = [], list(reversed(ch[:-1]))  # e.g. 128 (stride 8), 64 (stride 4)
        c_in = E + ch[-1]
        for s in skips:
            dec.append(_Up(c_in, s, s))
            c_in = s
        self.dec = nn.ModuleList(dec)
        self.head = nn.Sequential(
            nn.Conv2d(c_in, 32, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(32, 1, 1)
        )

    def tokens(self, feat: torch.Tensor, modality: int) -> torch.Tensor:
        t = self.proj(feat).flatten(2).transpose(1, 2)
        return t + self.pos + self.modality[modality]

    def forward(
        self,
        obs: torch.Tensor,
        imagined: torch.Tensor | None = None,
        inpainted: torch.Tensor | None = None,
        return_embeddings: bool = False,
        imagined_features: tuple[torch.Tensor, torch.Tensor] | None = None,
    ):
        """Inputs (B, 3, S, S) in [0, 1]; returns logits (B, 1, out_size, out_size), and with
        ``return_embeddings`` also the unit-norm encoder embeddings of O_t and I_SD (as :meth:`embed`,
        without a second encoder pass). ``imagined_features`` (from :meth:`encode_imagined`) replaces
        ``imagined`` and ``inpainted``: the agent re-encodes them only when the imagination changes."""
        B = obs.shape[0]
        if imagined_features is None:
            if imagined is None or inpainted is None:
                raise ValueError("PAF: give imagined and inpainted images, or imagined_features")
            feats = self.encoder(normalize(torch.cat([obs, imagined, inpainted])))
            f_obs = [f[:B] for f in feats]
            last_sd, last_inp = feats[-1][B : 2 * B], feats[-1][2 * B :]
        else:
            f_obs = self.encoder(normalize(obs))
            last_sd, last_inp = imagined_features
        last = f_obs[-1]
        q = self.tokens(last, 0)
        kv = torch.cat([self.tokens(last_sd, 1), self.tokens(last_inp, 2)], dim=1)
        a, _ = self.attn(q, kv, kv, need_weights=False)
        h = self.norm1(q + a)
        h = self.norm2(h + self.ff(h))
        side = last.shape[-1]
        x = torch.cat([h.transpose(1, 2).reshape(B, -1, side, side), f_obs[-1]], dim=1)
        for up, skip in zip(self.dec, reversed(f_obs[:-1]), strict=True):
            x = up(x, skip)
        logits = self.head(x)
        if logits.shape[-1] != self.cfg.out_size:
            logits = F.interpolate(
                logits, size=self.cfg.out_size, mode="bilinear", align_corners=False
            )
        if return_embeddings:
            return logits, _pool(last), _pool(last_sd)
        return logits

    def encode_imagined(
        self, imagined: torch.Tensor, inpainted: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Last-stage encoder features of I_SD and I_inpaint, for ``forward(imagined_features=...)``."""
        B = imagined.shape[0]
        last = self.encoder(normalize(torch.cat([imagined, inpainted])))[-1]
        return last[:B], last[B:]

    @torch.no_grad()
    def embed(self, images: torch.Tensor) -> torch.Tensor:
        """(B, C) unit-norm global embeddings from the shared encoder (the scheduler's s_t and the
        imagination measurements use their cosine)."""
        return _pool(self.encoder(normalize(images))[-1])


def _pool(feat: torch.Tensor) -> torch.Tensor:
    return F.normalize(feat.mean(dim=(2, 3)), dim=1)


class _Up(nn.Module):
    def __init__(self, c_in: int, c_skip: int, c_out: int):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(c_in + c_skip, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.conv(torch.cat([x, skip], dim=1))


def loss_fn(logits: torch.Tensor, target: torch.Tensor, dice_weight: float = 1.0) -> torch.Tensor:
    """Binary cross-entropy over every image + soft Dice over the images whose target is not empty.

    Why Dice only there: a per-image Dice on an empty target is minimised by driving the whole map
    to 0, and with a third of the observations goal-free and goals a few pixels large that pull
    collapsed the filter to an all-zero map in the first training run. BCE alone still penalises
    every false alarm on the goal-free views."""
    bce = F.binary_cross_entropy_with_logits(logits, target)
    p = torch.sigmoid(logits).flatten(1)
    t = target.flatten(1)
    pos = t.sum(1) > 0
    if not bool(pos.any()):
        return bce
    p, t = p[pos], t[pos]
    dice = 1 - (2 * (p * t).sum(1) + 1.0) / (p.sum(1) + t.sum(1) + 1.0)
    return bce + dice_weight * dice.mean()


def to_input(images: np.ndarray, size: int) -> torch.Tensor:
    """uint8 (B, H, W, 3) -> (B, 3, size, size) float in [0, 1] (area down / bilinear up)."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0
    if x.shape[-1] > size:
        return F.interpolate(x, size=(size, size), mode="area")
    if x.shape[-1] < size:
        return F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
    return x


# ----------------------------------------------------------------------------- weights
def save_weights(path: str | Path, model: PerceptualAlignmentFilter, threshold: float, meta: dict):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    blob = {
        "format": "vista_mani.paf/1",
        "config": asdict(model.cfg),
        "state": sd,
        "threshold": threshold,
        "meta": meta,
    }
    tmp = path.with_suffix(".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)
    return path.stat().st_size


def load_weights(path: str | Path = DEFAULT_WEIGHTS) -> tuple[PerceptualAlignmentFilter, float]:
    """(model in eval mode, pixel threshold); a missing or foreign file raises ValueError."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"PAF weights: {p} does not exist (train them: `vista-mani train paf`)")
    blob = torch.load(p, map_location="cpu", weights_only=False)
    if not isinstance(blob, dict) or blob.get("format") != "vista_mani.paf/1":
        raise ValueError(f"PAF weights: {p} is not a vista_mani PAF checkpoint")
    model = PerceptualAlignmentFilter(PAFConfig(**blob["config"]))
    model.load_state_dict(
        {k: v.float() if v.is_floating_point() else v for k, v in blob["state"].items()}
    )
    model.eval()
    return model, float(blob["threshold"])
