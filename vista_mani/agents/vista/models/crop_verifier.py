"""The crop verifier: is the localizer's detection really the goal category? (stage 2's close look)

Why a second model: the semantic localizer sees the frame at 112x112 and decides per pixel at 56x56,
so a mug 0.7 m away is a few of its cells. On held-out train apartments most of VISTA's wrong-place
stops were the localizer calling another target category the goal at that range (an apple a bowl,
a vase a laptop), with the goal class the arg-max of nearly every detected pixel, so no threshold,
repeated view or filter agreement could tell them apart. The verifier looks at the detection's own
crop at the observation's full resolution: a square around the detected component (``margin`` x its
larger side, at least ``min_side`` pixels), resized to ``size`` x ``size``, with the component's mask
as a fourth channel, and the goal category as an embedding. It answers p(the detection is the goal).

Two backends share :class:`Verifier`'s one method, :meth:`Verifier.score`:

* ``learned`` (embedded default): :class:`CropVerifierNet`, a small CNN trained from scratch on
  crops of the localizer's own detections along CoW's trajectories in train apartments (the held-out
  ones excluded), labelled from the ground-truth segmentation (:mod:`vista_mani.offline.verifier_data`,
  :mod:`vista_mani.offline.verifier_train`). fp16 weights in ``data/models/crop_verifier.pt``.
* ``clip`` (a real pretrained model from a local directory): zero-shot CLIP over the crop, the goal
  noun against the other categories and room surfaces (:class:`ClipVerifier`).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage
from torch import nn

from vista_mani.agents.weights_file import loading, read_weights_blob
from vista_mani.paths import model_file

WEIGHTS_FORMAT = "vista-mani-crop-verifier"
WEIGHTS_VERSION = 1
_MEAN, _STD = 0.45, 0.25


class VerifierError(RuntimeError):
    """A verifier that cannot be built or asked (names the file or the category)."""


def default_weights_path() -> Path:
    return model_file("crop_verifier.pt")


@dataclass(frozen=True)
class CropConfig:
    """How a detection becomes the verifier's input (the trainer's data use the same)."""

    size: int = 48
    margin: float = 1.6
    pad: int = 8
    min_pixels: int = 8

    @classmethod
    def from_dict(cls, d: dict) -> CropConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def components(mask: np.ndarray, min_pixels: int) -> list[tuple[tuple[slice, slice], np.ndarray]]:
    """(bounding slices, component mask within them) of each 4-connected component of ``mask``
    with at least ``min_pixels`` pixels, largest first."""
    lab, _ = ndimage.label(np.asarray(mask, bool))
    out = []
    for j, sl in enumerate(ndimage.find_objects(lab), 1):
        if sl is None:
            continue
        m = lab[sl] == j
        if int(m.sum()) >= min_pixels:
            out.append((sl, m))
    out.sort(key=lambda c: -int(c[1].sum()))
    return out


def crop(rgb: np.ndarray, sl: tuple[slice, slice], comp: np.ndarray, cfg: CropConfig) -> np.ndarray:
    """(size, size, 4) uint8: the square around one component (``sl``, its mask ``comp`` as
    :func:`components` gives them) of an (H, W, 3) frame: RGB + the component's mask."""
    import cv2

    h, w = np.asarray(rgb).shape[:2]
    r0, r1, c0, c1 = sl[0].start, sl[0].stop, sl[1].start, sl[1].stop
    cy, cx = (r0 + r1) / 2, (c0 + c1) / 2
    side = max(r1 - r0, c1 - c0) * cfg.margin + cfg.pad
    y0, y1 = int(max(0, cy - side / 2)), int(min(h, cy + side / 2))
    x0, x1 = int(max(0, cx - side / 2)), int(min(w, cx + side / 2))
    sub = np.ascontiguousarray(np.asarray(rgb)[y0:y1, x0:x1, :3])
    m = np.zeros((h, w), np.uint8)
    m[sl] = comp.astype(np.uint8) * 255
    size = (cfg.size, cfg.size)
    img = cv2.resize(sub.astype(np.uint8), size, interpolation=cv2.INTER_AREA)
    mk = cv2.resize(m[y0:y1, x0:x1], size, interpolation=cv2.INTER_AREA)
    return np.concatenate([img, mk[..., None]], axis=-1)


@dataclass(frozen=True)
class NetConfig:
    channels: tuple[int, ...] = (16, 32, 64, 96)
    classes: tuple[str, ...] = ()

    @classmethod
    def from_dict(cls, d: dict) -> NetConfig:
        return cls(channels=tuple(d["channels"]), classes=tuple(d["classes"]))


class CropVerifierNet(nn.Module):
    """Conv blocks (two 3x3 conv + BN + ReLU, max-pool between) over RGB + mask, global mean, the
    class embedding concatenated, an MLP to one logit."""

    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.cfg = cfg
        ch = (4, *cfg.channels)
        self.blocks = nn.ModuleList(
            nn.Sequential(
                nn.Conv2d(ch[i], ch[i + 1], 3, padding=1),
                nn.BatchNorm2d(ch[i + 1]),
                nn.ReLU(inplace=True),
                nn.Conv2d(ch[i + 1], ch[i + 1], 3, padding=1),
                nn.BatchNorm2d(ch[i + 1]),
                nn.ReLU(inplace=True),
            )
            for i in range(len(cfg.channels))
        )
        self.embed = nn.Embedding(len(cfg.classes), ch[-1])
        self.head = nn.Sequential(
            nn.Linear(2 * ch[-1], 128), nn.ReLU(inplace=True), nn.Linear(128, 1)
        )

    def forward(self, x: torch.Tensor, cls: torch.Tensor) -> torch.Tensor:
        for i, block in enumerate(self.blocks):
            x = block(x)
            if i < len(self.blocks) - 1:
                x = F.max_pool2d(x, 2)
        return self.head(torch.cat([x.mean((2, 3)), self.embed(cls)], 1))[:, 0]


def to_input(crops: np.ndarray) -> torch.Tensor:
    """(N, S, S, 4) uint8 -> the normalised (N, 4, S, S) float tensor."""
    t = torch.from_numpy(np.ascontiguousarray(crops)).float().permute(0, 3, 1, 2) / 255.0
    t[:, :3] = (t[:, :3] - _MEAN) / _STD
    return t


class Verifier:
    """p(a detection is the goal category). ``knows(category)``: can it judge that category."""

    name = "verifier"
    crop_config = CropConfig()

    def knows(self, category: str) -> bool:
        raise NotImplementedError

    def score_crops(self, crops: np.ndarray, category: str) -> np.ndarray:
        raise NotImplementedError

    def score(
        self, rgb: np.ndarray, mask: np.ndarray, category: str, prefer: np.ndarray | None = None
    ) -> float | None:
        """The verifier's probability for one detected component of ``mask``: the one holding most
        of the ``prefer`` pixels ((N, 2) rows and columns: the instance being verified), else the
        largest (None when no component is large enough or the category is unknown). Why: a frame
        may show a lookalike beside the goal, and the component scored must be the one stopped at."""
        if not self.knows(category):
            return None
        comps = components(mask, self.crop_config.min_pixels)
        if not comps:
            return None
        pick = 0
        if prefer is not None and len(prefer):
            own = np.zeros(np.shape(mask), dtype=bool)
            own[prefer[:, 0], prefer[:, 1]] = True
            held = [int(np.count_nonzero(own[sl][comp])) for sl, comp in comps]
            pick = int(np.argmax(held)) if max(held) > 0 else 0
        sl, comp = comps[pick]
        x = crop(rgb, sl, comp, self.crop_config)[None]
        return float(self.score_crops(x, category)[0])


class LearnedVerifier(Verifier):
    """The embedded :class:`CropVerifierNet` (see the module docstring)."""

    name = "learned"

    def __init__(self, weights: str | os.PathLike | None = None, device: str = "cpu"):
        path = Path(weights) if weights else default_weights_path()
        blob = read_weights_blob(
            path,
            fmt=WEIGHTS_FORMAT,
            version=WEIGHTS_VERSION,
            what="crop verifier 'learned'",
            kind="crop-verifier",
            train_command="vista-mani train verifier",
            error=VerifierError,
        )
        with loading(path, "crop verifier 'learned'", VerifierError):
            self.net_config = NetConfig.from_dict(blob["net"])
            self.crop_config = CropConfig.from_dict(blob["crop"])
            self.model = CropVerifierNet(self.net_config)
            self.model.load_state_dict({k: v.float() for k, v in blob["state"].items()})
        self.model.eval().to(device)
        self.device = torch.device(device)
        self.path = str(path)
        self.classes = self.net_config.classes

    def knows(self, category: str) -> bool:
        return category in self.classes

    def score_crops(self, crops: np.ndarray, category: str) -> np.ndarray:
        if not self.knows(category):
            raise VerifierError(
                f"crop verifier 'learned' ({self.path}): unknown category {category!r}"
            )
        cls = torch.full((len(crops),), self.classes.index(category), dtype=torch.long)
        with torch.inference_mode():
            logit = self.model(to_input(crops).to(self.device), cls.to(self.device))
        return torch.sigmoid(logit).cpu().numpy().astype(np.float64)


def save_weights(
    model: CropVerifierNet, crop_cfg: CropConfig, path: str | os.PathLike, card: dict
) -> None:
    """fp16 state, the net and crop configs and the card (the trainer's provenance)."""
    blob = {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "net": {"channels": list(model.cfg.channels), "classes": list(model.cfg.classes)},
        "crop": asdict(crop_cfg),
        "state": {
            k: v.detach().half() if v.is_floating_point() else v
            for k, v in model.state_dict().items()
        },
        "card": card,
    }
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    torch.save(blob, path)


class ClipVerifier(Verifier):
    """Zero-shot CLIP from a local checkpoint: softmax of "a photo of a {goal}" against the other
    categories and room surfaces (:data:`..localizers.hf_util.DEFAULT_REFERENCES`) over the crop."""

    name = "clip"

    def __init__(self, model_path: str | None, device: str = "cpu"):
        from vista_mani.agents.localizers.clip import ClipRefLocalizer

        self._clip = ClipRefLocalizer(model_path, device)
        self.crop_config = CropConfig(size=self._clip.image_size)
        self._prompts: dict[str, torch.Tensor] = {}

    def knows(self, category: str) -> bool:
        return bool(category)

    def _text(self, category: str) -> torch.Tensor:
        if category not in self._prompts:
            from vista_mani.agents.localizers.base import category_words
            from vista_mani.agents.localizers.hf_util import DEFAULT_REFERENCES

            goal = category_words(category)
            others = [r for r in DEFAULT_REFERENCES if r != goal]
            self._prompts[category] = self._clip._text(
                [f"a photo of a {n}." for n in [goal, *others]]
            )
        return self._prompts[category]

    def score_crops(self, crops: np.ndarray, category: str) -> np.ndarray:
        text = self._text(category)
        images = [np.ascontiguousarray(c[..., :3]) for c in crops]
        with torch.inference_mode():
            img = self._clip._image_embeds(self._clip._pixels(images))
            p = torch.softmax(self._clip.logit_scale * img @ text.T, dim=-1)[:, 0]
        return p.cpu().numpy().astype(np.float64)


def make_verifier(name: str, path: str | None = None, device: str = "cpu") -> Verifier:
    """``learned`` (``path`` = weights, default the shipped file) or ``clip`` (``path`` = a local
    CLIP checkpoint directory)."""
    if name == "learned":
        return LearnedVerifier(path, device)
    if name == "clip":
        return ClipVerifier(path, device)
    raise VerifierError(f"unknown verifier {name!r}; known: learned, clip")
