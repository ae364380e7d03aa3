"""The Perceptual Alignment Filter: where in the current view is the goal?

A_t = PAF(O_t, I_SD, I_inpaint, goal text). As in the seed: one ResNet-18 encoder shared by the
observation O_t, the imagined goal I_SD and the inpainted view I_inpaint; multi-head attention fuses
them (observation tokens query the imagined images' tokens); a decoder with skip connections from
the observation's early stages upsamples to a per-pixel map A_t in [0, 1] over O_t. Trained with
binary cross-entropy plus soft Dice (``vista_mani/offline/paf_train.py``).

Goal text (format ``vista_mani.paf/2``). Why: a 32x32 imagination alone barely says *which* object
is wanted (swapping it for another goal's moved the /1 filter's map by < 1 % of pixels). A small
text encoder (mean of word embeddings over a fixed vocabulary that ships in the weights file,
unknown words -> UNK, then a linear map) gives a goal vector g that enters twice: as one extra
key/value token of the attention, and as FiLM (scale, shift) on the fused tokens. A learned
"no text" vector stands in for ``goal=None`` (the text ablation). The agent encodes g once per
episode (:meth:`PerceptualAlignmentFilter.encode_goal`).

Choices (stated in docs/models.md): input 112x112 (the cow preset's 224x224 frame, area-resized);
I_SD is upsampled from the imaginer's side to 112; the encoder keeps ResNet-18's first three stages
(stride 16, 7x7 tokens; the fourth stage's 4x4 map is too coarse for a mask and holds 75 % of the
weights); A_t is predicted at 56x56 and upsampled to the caller's size. The observation-only
variant blanks both imagined inputs (zeros), the no-text variant passes ``goal=None``; training
blanks each with its own probability so that one network serves all four and the comparison is fair.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vista_mani.agents.vista.models.resnet import ResNet18, load_torchvision_weights, normalize
from vista_mani.paths import model_file

DEFAULT_WEIGHTS = model_file("paf.pt")
FORMAT = "vista_mani.paf/2"
UNK = 0
"""Word id of every word outside the vocabulary (vocabulary words are 1..V)."""


@dataclass(frozen=True)
class PAFConfig:
    image_size: int = 112
    stages: int = 3
    embed: int = 128
    heads: int = 4
    out_size: int = 56
    word_dim: int = 64


def words(text: str) -> list[str]:
    """Lower-case word tokens ("The Alarm-Clock" -> ["the", "alarm", "clock"])."""
    return re.findall(r"[a-z]+", text.lower())


class PerceptualAlignmentFilter(nn.Module):
    """``vocab``: the words the text encoder knows (ids 1..V in this order; anything else is UNK)."""

    def __init__(
        self,
        cfg: PAFConfig = PAFConfig(),
        resnet_weights: str | None = None,
        vocab: Sequence[str] = (),
    ):
        super().__init__()
        self.cfg = cfg
        self.vocab: tuple[str, ...] = tuple(dict.fromkeys(vocab))
        self.word_ids = {w: i + 1 for i, w in enumerate(self.vocab)}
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
        # goal text: word embeddings -> mean -> linear = g; g -> one key/value token, and FiLM
        self.word_emb = nn.Embedding(len(self.vocab) + 1, cfg.word_dim)
        nn.init.normal_(self.word_emb.weight, std=0.1)
        self.text_proj = nn.Linear(cfg.word_dim, E)
        self.no_text = nn.Parameter(torch.zeros(1, E))
        self.goal_kv = nn.Linear(E, E)
        self.film = nn.Linear(E, 2 * E)
        nn.init.zeros_(self.film.weight)  # starts as the text-free filter (identity FiLM)
        nn.init.zeros_(self.film.bias)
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

    def word_id(self, word: str) -> int:
        return self.word_ids.get(word, UNK)

    def encode_goals(self, texts: Sequence[str | None]) -> torch.Tensor:
        """(B, E) goal vectors; ``None`` (or a text without any word) gives the no-text vector."""
        E = self.cfg.embed
        out = self.no_text.expand(len(texts), E)
        ids = [[self.word_id(w) for w in words(t)] if t is not None else [] for t in texts]
        has = [i for i, t in enumerate(ids) if t]
        if not has:
            return out
        n = max(len(ids[i]) for i in has)
        tok = torch.tensor([ids[i] + [UNK] * (n - len(ids[i])) for i in has])
        valid = torch.tensor([[1.0] * len(ids[i]) + [0.0] * (n - len(ids[i])) for i in has])
        mean = (self.word_emb(tok) * valid[..., None]).sum(1) / valid.sum(1, keepdim=True)
        g = self.text_proj(mean)
        return out.index_put((torch.tensor(has),), g)

    def encode_goal(self, text: str | None) -> torch.Tensor:
        """(1, E) goal vector of one goal text (``None``: the no-text vector), for ``forward(goal=)``;
        the agent computes it once per episode."""
        return self.encode_goals([text])

    def forward(
        self,
        obs: torch.Tensor,
        imagined: torch.Tensor | None = None,
        inpainted: torch.Tensor | None = None,
        goal: torch.Tensor | None = None,
        return_embeddings: bool = False,
        imagined_features: tuple[torch.Tensor, torch.Tensor] | None = None,
    ):
        """Inputs (B, 3, S, S) in [0, 1]; ``goal`` (1 or B, E) from :meth:`encode_goal` /
        :meth:`encode_goals` (``None``: no text). Returns logits (B, 1, out_size, out_size), and with
        ``return_embeddings`` also the unit-norm encoder embeddings of O_t and I_SD (as :meth:`embed`,
        without a second encoder pass). ``imagined_features`` (from :meth:`encode_imagined`) replaces
        ``imagined`` and ``inpainted``: the agent re-encodes them only when the imagination changes."""
        B = obs.shape[0]
        g = self.no_text if goal is None else goal
        if g.dim() != 2 or g.shape[0] not in (1, B) or g.shape[1] != self.cfg.embed:
            raise ValueError(
                f"PAF: goal must be (1 or {B}, {self.cfg.embed}) from encode_goal, got "
                f"{tuple(g.shape)}"
            )
        g = g.expand(B, -1)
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
        goal_tok = self.goal_kv(g)[:, None]
        kv = torch.cat([goal_tok, self.tokens(last_sd, 1), self.tokens(last_inp, 2)], dim=1)
        a, _ = self.attn(q, kv, kv, need_weights=False)
        h = self.norm1(q + a)
        h = self.norm2(h + self.ff(h))
        scale, shift = self.film(g)[:, None].chunk(2, dim=-1)
        h = h * (1 + scale) + shift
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
    """fp16 state, config, vocabulary, threshold and ``meta`` in one file; returns its bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    blob = {
        "format": FORMAT,
        "config": asdict(model.cfg),
        "vocab": list(model.vocab),
        "state": sd,
        "threshold": threshold,
        "meta": meta,
    }
    tmp = path.with_suffix(".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)
    return path.stat().st_size


def load_weights(path: str | Path = DEFAULT_WEIGHTS) -> tuple[PerceptualAlignmentFilter, float]:
    """(model in eval mode, pixel threshold); a missing, foreign or /1 file raises ValueError."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"PAF weights: {p} does not exist (train them: `vista-mani train paf`)")
    blob = torch.load(p, map_location="cpu", weights_only=False)
    fmt = blob.get("format") if isinstance(blob, dict) else None
    if fmt == "vista_mani.paf/1":
        raise ValueError(
            f"PAF weights: {p} is format vista_mani.paf/1 (a filter without goal text); this "
            f"version reads {FORMAT}: retrain with `vista-mani train paf`"
        )
    if fmt != FORMAT:
        raise ValueError(f"PAF weights: {p} is not a vista_mani PAF checkpoint ({FORMAT})")
    model = PerceptualAlignmentFilter(PAFConfig(**blob["config"]), vocab=blob["vocab"])
    model.load_state_dict(
        {k: v.float() if v.is_floating_point() else v for k, v in blob["state"].items()}
    )
    model.eval()
    return model, float(blob["threshold"])
