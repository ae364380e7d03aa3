"""``learned``: the project's closed-set semantic segmenter (localizer v2), trained on the agent's own views.

No pretrained vision weights can be downloaded here, so the localizer is a compact U-Net trained from
scratch on frames rendered from the *train* apartments along the agents' own viewpoint distribution
(exploration walks, goal approaches, close views; :mod:`vista_mani.offline.semantic_data`) with the
scenes' exact instance masks, and with furniture, walls and floors recoloured per instance while
training so that val's held-out palettes are not new (:mod:`vista_mani.offline.semantic_train`).

Why closed-set: the fixed ObjectNav categories, the uncommon objects and the furniture types are
known in advance; one softmax over them scores every class of every pixel in one pass and, unlike a
sentence-embedding query, cannot call a bowl a mug and a mug at once. A Pasture description is
*decomposed* instead of embedded (:mod:`.describe`): the category's mask, then colour and size of each
connected component, then the spatial relations checked in 3-D against the furniture in view.

Calibrated output: each class has its own threshold, tuned on held-out TRAIN apartments; relevance is
the class probability mapped piecewise-linearly so that the class threshold lands at 0.5. An agent
therefore uses one threshold (:attr:`SemanticLocalizer.threshold` = 0.5) whatever the goal is.

Weights (``vista_mani/data/models/localizer_semantic.pt``, fp16) carry the network, the per-class
thresholds and the vocabulary (class nouns, colour prototypes, size references, relation phrases).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vista_mani.agents.localizers.base import Localizer, LocalizerError
from vista_mani.agents.localizers.colors import COLORS_FILE, ColorCalibration
from vista_mani.agents.localizers.describe import (
    DescribeConfig,
    Vocabulary,
    describe_frame,
    parse_description,
)
from vista_mani.agents.localizers.learned import _MEAN, _STD, _cbr, resize_rgb
from vista_mani.agents.localizers.zoom import centre_box, merge_zoomed
from vista_mani.agents.weights_file import loading, read_weights_blob
from vista_mani.paths import model_file

WEIGHTS_FORMAT = "vista-mani-semantic-localizer"
WEIGHTS_VERSION = 1
CALIBRATED_THRESHOLD = 0.5


def default_weights_path() -> Path:
    """The shipped weights (package data)."""
    return model_file("localizer_semantic.pt")


@dataclass(frozen=True)
class ModelConfig:
    """Network shape. ``image_size``: square input side (observations are area-resized to it); the
    logits come out at half that side and are bilinearly upsampled to the observation."""

    num_classes: int = 34
    image_size: int = 160
    enc_channels: tuple[int, ...] = (16, 32, 64, 128)
    dec_channels: tuple[int, ...] = (64, 48, 32, 24)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        return cls(
            **{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in known}
        )


class SemSegNet(nn.Module):
    """U-Net: a stride-2 encoder (S/2 ... S/16) and a skip decoder back to S/2; logits (B, K, S/2, S/2)."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = cfg = config or ModelConfig()
        c1, c2, c3, c4 = cfg.enc_channels
        d4, d3, d2, d1 = cfg.dec_channels
        self.enc = nn.ModuleList(
            [
                nn.Sequential(_cbr(3, c1, stride=2), _cbr(c1, c1)),
                nn.Sequential(_cbr(c1, c2, stride=2), _cbr(c2, c2)),
                nn.Sequential(_cbr(c2, c3, stride=2), _cbr(c3, c3)),
                nn.Sequential(_cbr(c3, c4, stride=2), _cbr(c4, c4), _cbr(c4, c4)),
            ]
        )
        self.dec4 = _cbr(c4, d4)
        self.dec3 = _cbr(d4 + c3, d3)
        self.dec2 = _cbr(d3 + c2, d2)
        self.dec1 = nn.Sequential(_cbr(d2 + c1, d1), _cbr(d1, d1))
        self.head = nn.Conv2d(d1, cfg.num_classes, 1)
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Logits of uint8-range float images (B, 3, S, S)."""
        x = (images / 255.0 - self.mean) / self.std
        feats = []
        for stage in self.enc:
            x = stage(x)
            feats.append(x)
        e1, e2, e3, e4 = feats

        def up(t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
            return F.interpolate(t, size=like.shape[-2:], mode="bilinear", align_corners=False)

        x = self.dec4(e4)
        x = self.dec3(torch.cat([up(x, e3), e3], 1))
        x = self.dec2(torch.cat([up(x, e2), e2], 1))
        x = self.dec1(torch.cat([up(x, e1), e1], 1))
        return self.head(x)


def calibrate(p: np.ndarray, threshold: float) -> np.ndarray:
    """Map probability ``p`` piecewise-linearly so that ``threshold`` -> 0.5 (0 -> 0, 1 -> 1)."""
    t = float(min(max(threshold, 1e-3), 1 - 1e-3))
    p = np.asarray(p, dtype=np.float32)
    return np.where(p < t, 0.5 * p / t, 0.5 + 0.5 * (p - t) / (1 - t)).astype(np.float32)


# ----------------------------------------------------------------------------- weights file
def save_weights(
    path: str | os.PathLike,
    model: SemSegNet,
    thresholds: dict[str, float],
    vocabulary: dict[str, Any],
    meta: dict[str, Any] | None = None,
) -> int:
    """Write fp16 weights, the config, per-class thresholds and the vocabulary; returns bytes."""
    state = {
        k: (v.detach().cpu().half() if v.is_floating_point() else v.detach().cpu())
        for k, v in model.state_dict().items()
    }
    blob = {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "config": {
            k: list(v) if isinstance(v, tuple) else v for k, v in asdict(model.config).items()
        },
        "state_dict": state,
        "thresholds": {k: float(v) for k, v in thresholds.items()},
        "vocabulary": vocabulary,
        "meta": dict(meta or {}),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(blob, tmp)
    os.replace(tmp, path)
    return path.stat().st_size


@dataclass
class LoadedWeights:
    model: SemSegNet
    thresholds: dict[str, float]
    vocabulary: dict[str, Any]
    meta: dict[str, Any]

    @property
    def classes(self) -> list[str]:
        return list(self.vocabulary["classes"])


def load_weights(path: str | os.PathLike, device: str = "cpu") -> LoadedWeights:
    """Load a file written by :func:`save_weights`; LocalizerError names a missing or bad file."""
    blob = read_weights_blob(
        path,
        fmt=WEIGHTS_FORMAT,
        version=WEIGHTS_VERSION,
        what="localizer 'learned'",
        kind="semantic-localizer",
        train_command="vista-mani train semantic",
        error=LocalizerError,
    )
    with loading(path, "localizer 'learned'", LocalizerError):
        model = SemSegNet(ModelConfig.from_dict(blob["config"]))
        model.load_state_dict(
            {k: (v.float() if v.is_floating_point() else v) for k, v in blob["state_dict"].items()}
        )
        vocab = dict(blob["vocabulary"])
        if len(vocab.get("classes", [])) != model.config.num_classes:
            raise ValueError(
                f"vocabulary has {len(vocab.get('classes', []))} classes, the head "
                f"{model.config.num_classes}"
            )
        thresholds = {k: float(v) for k, v in blob["thresholds"].items()}
    model.to(device).eval()
    return LoadedWeights(model, thresholds, vocab, dict(blob.get("meta") or {}))


_SHARED: dict[tuple, LoadedWeights] = {}


def shared_weights(path: str | os.PathLike, device: str = "cpu") -> LoadedWeights:
    """:func:`load_weights`, once per process for a given file: the policies of one worker's
    episode slots (``eval --batch-size N``) then share one model, which
    :meth:`SemanticLocalizer.prefetch` runs once over all their frames. Keyed by the file's path,
    size and modification time, so a rewritten file is loaded afresh."""
    if not os.path.isfile(path):
        return load_weights(path, device)  # raises the LocalizerError that names the file
    st = os.stat(path)
    key = (str(Path(path).resolve()), st.st_size, st.st_mtime_ns, str(device))
    if key not in _SHARED:
        if len(_SHARED) >= 4:  # a few files at most in one process (tests build tiny ones)
            _SHARED.pop(next(iter(_SHARED)))
        _SHARED[key] = load_weights(path, device)
    return _SHARED[key]


def _color_calibration(colors: str | None) -> ColorCalibration | None:
    """``colors``: None = the shipped palettes if present, "none" = the pooled prototypes only,
    else a calibration file (:mod:`.colors`); errors name the file and field."""
    path = model_file(COLORS_FILE) if colors is None else Path(colors)
    if colors == "none" or (colors is None and not path.exists()):
        return None
    try:
        return ColorCalibration.load(path)
    except ValueError as e:
        raise LocalizerError(f"localizer 'learned': {e}") from e


# ----------------------------------------------------------------------------- geometry
def pixel_points(depth: np.ndarray, intrinsics: np.ndarray, camera_pose: np.ndarray) -> np.ndarray:
    """(H, W, 3) body-frame points (x forward, y left, z up from the floor) of every pixel; NaN where
    the depth is 0. Pixel centres at u + 0.5, OpenCV z-depth (as :mod:`..nav.mapping`)."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3:
        d = d[..., 0]
    h, w = d.shape
    K = np.asarray(intrinsics, dtype=np.float32)
    T = np.asarray(camera_pose, dtype=np.float32)
    u = (np.arange(w, dtype=np.float32) + 0.5 - K[0, 2]) / K[0, 0]
    v = (np.arange(h, dtype=np.float32) + 0.5 - K[1, 2]) / K[1, 1]
    cam = np.stack(np.broadcast_arrays(u[None, :] * d, v[:, None] * d, d), axis=-1)
    pts = cam @ T[:3, :3].T + T[:3, 3]
    pts[d <= 0] = np.nan
    return pts


# ----------------------------------------------------------------------------- localizer
class SemanticLocalizer(Localizer):
    """The closed-set localizer (see the module docstring).

    Options: ``weights`` (path; default the shipped ``localizer_semantic.pt``), ``threshold`` (None =
    0.5 on the calibrated output, i.e. each class's tuned threshold), ``describe`` (decompose
    descriptions into category + attributes + relations; false = the category mask alone),
    ``device``, ``colors`` (per-category colour palettes: None = the shipped
    ``localizer_colors.json``, "none" = pooled prototypes only, or a file of ``vista-mani train
    colors``), ``zoom`` (also look at the frame's centre at twice the resolution, :mod:`.zoom`; the
    goal category of :meth:`relevance` only).
    """

    name = "learned"
    privileged = False

    def __init__(
        self,
        weights: str | None = None,
        threshold: float | None = None,
        describe: bool = True,
        device: str = "cpu",
        colors: str | None = None,
        zoom: bool = False,
    ) -> None:
        self.zoom = bool(zoom)
        path = Path(weights) if weights else default_weights_path()
        loaded = shared_weights(path, device)
        self.weights_path = str(path)
        self.model = loaded.model
        self.meta = loaded.meta
        self.classes = loaded.classes
        self.class_thresholds = loaded.thresholds
        self.vocabulary = loaded.vocabulary
        self.device = torch.device(device)
        self.image_size = self.model.config.image_size
        self.threshold = float(CALIBRATED_THRESHOLD if threshold is None else threshold)
        self.use_describe = bool(describe)
        self.color_calibration = cal = _color_calibration(colors)
        extra = {"category_colors": cal.palettes} if cal is not None else {}
        self._vocab = Vocabulary.from_dict({**self.vocabulary, **extra})
        self._color_margin = cal.margin if cal is not None else DescribeConfig().color_margin
        self.goal: str | None = None
        self.goal_class: int | None = None
        self.query = None
        self.last_components: list = []
        self._cache: tuple[np.ndarray, torch.Tensor] | None = None
        self._zoom_cache: tuple[np.ndarray, torch.Tensor] | None = None

    # -------------------------------------------------------------- queries
    def class_of(self, text: str) -> int | None:
        """The class index a noun phrase names (the description parser's longest noun match)."""
        cat = parse_description(text, self._vocab).category
        return self.classes.index(cat) if cat in self.classes else None

    def reset(self, goal: str, task=None) -> None:
        super().reset(goal, task)
        hint = getattr(task, "target_category", None)
        if hint is not None and hint not in self.classes:
            hint = None  # a category this head does not know: the text alone decides
        self.query = parse_description(goal, self._vocab, category_hint=hint)
        cat = self.query.category
        self.goal_class = self.classes.index(cat) if cat in self.classes else None
        self.last_components = []

    # -------------------------------------------------------------- inference
    def probabilities(self, rgb: np.ndarray) -> torch.Tensor:
        """(K, S/2, S/2) softmax class probabilities of one frame. The last frame's are kept (with a
        reference to the frame itself, so the identity test cannot alias a freed array): the goal,
        the furniture nouns of the commonsense scorer and the captioner share one forward pass, and
        so do the queries of a measurement."""
        if self._cache is not None and self._cache[0] is rgb:
            return self._cache[1]
        with torch.inference_mode():
            x = resize_rgb(rgb, self.image_size).to(self.device)
            probs = torch.softmax(self.model(x)[0], dim=0)
        self._cache = (rgb, probs)
        return probs

    def zoomed_probabilities(self, rgb: np.ndarray) -> torch.Tensor:
        """(K, S/2, S/2) probabilities of the frame's central crop (:func:`.zoom.centre_box`), kept
        for the last frame like :meth:`probabilities`."""
        if self._zoom_cache is not None and self._zoom_cache[0] is rgb:
            return self._zoom_cache[1]
        y0, y1, x0, x1 = centre_box(*rgb.shape[:2])
        with torch.inference_mode():
            crop = np.ascontiguousarray(rgb[y0:y1, x0:x1])
            x = resize_rgb(crop, self.image_size).to(self.device)
            probs = torch.softmax(self.model(x)[0], dim=0)
        self._zoom_cache = (rgb, probs)
        return probs

    def _zoomed_class_map(self, rgb: np.ndarray, class_id: int, full: np.ndarray) -> np.ndarray:
        box = centre_box(*rgb.shape[:2])
        sel = self.zoomed_probabilities(rgb)[[class_id]][None]
        size = (box[1] - box[0], box[3] - box[2])
        up = F.interpolate(sel, size=size, mode="bilinear", align_corners=False)[0, 0]
        return merge_zoomed(full, up.cpu().numpy().astype(np.float32), box)

    @classmethod
    def prefetch(cls, localizers: Sequence[Localizer], observations: Sequence[dict]) -> None:
        """One forward pass over the frames of all ``localizers`` that share a model (and frame
        size); each keeps its frame's probabilities as :meth:`probabilities` would. A batched pass
        equals the one-by-one passes up to float rounding (about 1e-7 on the probabilities)."""
        groups: dict[tuple, list[tuple[SemanticLocalizer, np.ndarray]]] = {}
        for loc, obs in zip(localizers, observations, strict=True):
            if not isinstance(loc, SemanticLocalizer) or loc.goal_class is None:
                continue
            rgb = loc._rgb(obs)
            if loc._cache is not None and loc._cache[0] is rgb:
                continue
            key = (id(loc.model), str(loc.device), rgb.shape)
            groups.setdefault(key, []).append((loc, rgb))
        for members in groups.values():
            first = members[0][0]
            with torch.inference_mode():
                x = resize_rgb(np.stack([rgb for _, rgb in members]), first.image_size)
                probs = torch.softmax(first.model(x.to(first.device)), dim=1)
            for (loc, rgb), p in zip(members, probs, strict=True):
                loc._cache = (rgb, p)

    def class_maps(self, rgb: np.ndarray, class_ids: Sequence[int]) -> np.ndarray:
        """(len(class_ids), H, W) probabilities at the frame's resolution."""
        h, w = rgb.shape[:2]
        probs = self.probabilities(rgb)
        sel = probs[list(class_ids)][None]
        up = F.interpolate(sel, size=(h, w), mode="bilinear", align_corners=False)[0]
        return up.cpu().numpy().astype(np.float32)

    def _rgb(self, observation: dict) -> np.ndarray:
        rgb = np.asarray(observation.get("rgb") if isinstance(observation, dict) else None)
        if rgb.ndim != 3 or rgb.shape[2] < 3 or rgb.shape[0] < 1 or rgb.shape[1] < 1:
            raise LocalizerError("localizer 'learned' needs observation['rgb'] as (H, W, 3) uint8")
        return rgb

    def relevance(self, observation: dict) -> np.ndarray:
        if self.query is None:
            raise LocalizerError("localizer 'learned': call reset(goal) before relevance()")
        rgb = self._rgb(observation)
        if self.goal_class is None:  # nothing in the vocabulary: no evidence rather than a guess
            return np.zeros(rgb.shape[:2], np.float32)
        name = self.classes[self.goal_class]
        p = self.class_maps(rgb, [self.goal_class])[0]
        if self.zoom:
            p = self._zoomed_class_map(rgb, self.goal_class, p)
        needs = self.use_describe and (self.query.color or self.query.size or self.query.relations)
        if needs and "depth" in observation and "intrinsics" in observation:
            p = self._described(p, rgb, observation)
        return calibrate(p, self.class_thresholds.get(name, 0.5))

    def _described(self, p: np.ndarray, rgb: np.ndarray, observation: dict) -> np.ndarray:
        """The category map with each connected component weighted by its attribute and relation
        checks (:func:`.describe.describe_frame`; components keep their breakdown in
        :attr:`last_components`). The class's own threshold marks a component's confident part."""
        if rgb.dtype != np.uint8:
            rgb = np.clip(rgb, 0, 255).astype(np.uint8)
        pts = pixel_points(
            observation["depth"], observation["intrinsics"], observation["camera_pose"]
        )
        probs = self.class_maps(rgb, range(len(self.classes)))
        thr = self.class_thresholds.get(self.classes[self.goal_class], 0.5)
        out = describe_frame(
            self.query,
            probs,
            self.classes,
            rgb,
            pts,
            self._vocab,
            DescribeConfig(prob_threshold=thr, color_margin=self._color_margin),
        )
        self.last_components = list(out.components)
        return np.asarray(out.relevance, dtype=np.float32)

    def relevance_many(self, observation: dict, texts: Sequence[str]) -> np.ndarray:
        """(K, H, W) calibrated relevance of each noun phrase in ``texts`` (zeros for unknown ones)."""
        rgb = self._rgb(observation)
        out = np.zeros((len(texts),) + rgb.shape[:2], np.float32)
        ids = [self.class_of(t) for t in texts]
        known = [i for i, c in enumerate(ids) if c is not None]
        if known:
            maps = self.class_maps(rgb, [ids[i] for i in known])
            for j, i in enumerate(known):
                name = self.classes[ids[i]]
                out[i] = calibrate(maps[j], self.class_thresholds.get(name, 0.5))
        return out


class ZoomedSemanticLocalizer(SemanticLocalizer):
    """``learned_zoom``: :class:`SemanticLocalizer` with ``zoom`` on (for agents that take a
    localizer by name, e.g. ``cow --agent-opt localizer=learned_zoom``)."""

    def __init__(self, weights: str | None = None, **options: Any) -> None:
        super().__init__(weights, **{"zoom": True, **options})
