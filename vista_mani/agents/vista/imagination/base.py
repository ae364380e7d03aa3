"""The Visual Imagination Module's interface, its backend registry and the on-disk image cache.

VISTA imagines the goal twice: ``imagine(caption)`` draws the goal as text alone describes it (the
seed's I_SD), and ``inpaint(observation, mask, caption)`` redraws the masked part of the current view so
that the goal could be there (I_inpaint). Every backend returns uint8 RGB images and is deterministic
for a seed, so a run can be replayed and the cache below is sound.

Backends (``make_imaginer(name, **options)``):

- ``diffusion``: the project's own small text-conditioned pixel-space diffusion model
  (:mod:`.diffusion`), trained on the imagination data; the default, shipped in the repository.
- ``retrieval``: the training goal view whose caption is nearest in MiniLM space (cheap; results that
  used it say ``imagination_backend: retrieval``).
- ``sd15``: Stable Diffusion 1.5 (+ optional LoRA, + the inpainting pipeline) from a local path.
"""

from __future__ import annotations

import hashlib
import importlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


class ImaginationError(ValueError):
    """Unknown backend, bad option, bad input image/mask, or a model path that cannot be loaded."""


class Imaginer:
    """Base class of imagination backends.

    ``size`` is the native output side in pixels (``imagine`` returns (size, size, 3));
    ``inpaint`` always returns an image of the observation's own shape.
    """

    name: str = "base"
    size: int = 64

    def imagine(self, caption: str, seed: int = 0) -> np.ndarray:
        """(size, size, 3) uint8: the goal as ``caption`` describes it."""
        raise NotImplementedError

    def imagine_many(self, captions: list[str], seeds: list[int]) -> list[np.ndarray]:
        """Batched :meth:`imagine`; backends override it when batching is cheaper."""
        return [self.imagine(c, s) for c, s in zip(captions, seeds, strict=True)]

    def inpaint(
        self, observation: np.ndarray, mask: np.ndarray, caption: str, seed: int = 0
    ) -> np.ndarray:
        """(H, W, 3) uint8: ``observation`` with the pixels where ``mask`` is true redrawn."""
        raise NotImplementedError

    def inpaint_many(
        self, observations: np.ndarray, masks: np.ndarray, captions: list[str], seeds: list[int]
    ) -> np.ndarray:
        """Batched :meth:`inpaint` for same-shaped observations; backends override it when
        batching is cheaper."""
        return np.stack(
            [
                self.inpaint(o, m, c, s)
                for o, m, c, s in zip(observations, masks, captions, seeds, strict=True)
            ]
        )

    def describe(self) -> dict[str, Any]:
        """What the results record about this backend (name, weights, settings)."""
        return {"backend": self.name, "size": self.size}


def check_image(image: np.ndarray, what: str = "observation") -> np.ndarray:
    """An (H, W, 3) uint8 array, or an :class:`ImaginationError` naming the problem."""
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ImaginationError(f"{what}: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.dtype != np.uint8:
        raise ImaginationError(f"{what}: expected dtype uint8, got {a.dtype}")
    return a


def check_mask(mask: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A boolean (H, W) mask matching the observation, or an :class:`ImaginationError`."""
    m = np.asarray(mask)
    if m.shape != tuple(shape[:2]):
        raise ImaginationError(f"mask: shape {m.shape} does not match the observation {shape[:2]}")
    return m.astype(bool)


# ----------------------------------------------------------------------------- registry
_REGISTRY: dict[str, str | Callable[..., Imaginer]] = {
    "diffusion": "vista_mani.agents.vista.imagination.diffusion:DiffusionImaginer",
    "retrieval": "vista_mani.agents.vista.imagination.retrieval:RetrievalImaginer",
    "sd15": "vista_mani.agents.vista.imagination.sd15:SD15Imaginer",
}


def register_imaginer(name: str, factory: Callable[..., Imaginer]) -> None:
    """Make a backend available as ``make_imaginer(name)`` (and ``--agent-opt imagination_backend``)."""
    _REGISTRY[name] = factory


def imaginer_names() -> list[str]:
    return sorted(_REGISTRY)


def make_imaginer(name: str, **options: Any) -> Imaginer:
    """Build a backend by name; unknown names and options raise :class:`ImaginationError`."""
    if name not in _REGISTRY:
        raise ImaginationError(f"unknown imagination backend {name!r}; known: {imaginer_names()}")
    factory = _REGISTRY[name]
    if isinstance(factory, str):
        mod, attr = factory.split(":")
        factory = getattr(importlib.import_module(mod), attr)
    try:
        return factory(**options)
    except TypeError as e:
        raise ImaginationError(f"imagination backend {name!r}: bad options {options}: {e}") from e


# ----------------------------------------------------------------------------- cache
class CachedImaginer(Imaginer):
    """Wraps a backend; images are stored as ``.npy`` under ``cache_dir`` keyed by
    (backend description, caption, seed[, observation and mask bytes]), so reruns are cheap."""

    def __init__(self, inner: Imaginer, cache_dir: str | Path):
        self.inner = inner
        self.name = inner.name
        self.size = inner.size
        self.dir = Path(cache_dir)
        self.hits = 0
        self.misses = 0
        self._tag = json.dumps(inner.describe(), sort_keys=True, default=str)

    def _path(self, kind: str, caption: str, seed: int, extra: bytes = b"") -> Path:
        h = hashlib.sha256()
        for part in (
            self._tag.encode(),
            kind.encode(),
            caption.encode(),
            str(seed).encode(),
            extra,
        ):
            h.update(len(part).to_bytes(8, "little"))
            h.update(part)
        d = h.hexdigest()
        return self.dir / d[:2] / f"{d}.npy"

    def _load_or(self, path: Path, make: Callable[[], np.ndarray]) -> np.ndarray:
        if path.is_file():
            self.hits += 1
            return np.load(path)
        self.misses += 1
        img = make()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npy")
        np.save(tmp, img)
        tmp.replace(path)  # atomic: a killed run never leaves a half-written image
        return img

    def imagine(self, caption: str, seed: int = 0) -> np.ndarray:
        return self._load_or(
            self._path("imagine", caption, seed), lambda: self.inner.imagine(caption, seed)
        )

    def inpaint(
        self, observation: np.ndarray, mask: np.ndarray, caption: str, seed: int = 0
    ) -> np.ndarray:
        obs = check_image(observation)
        m = check_mask(mask, obs.shape)
        extra = obs.tobytes() + np.packbits(m).tobytes() + str(obs.shape).encode()
        return self._load_or(
            self._path("inpaint", caption, seed, extra),
            lambda: self.inner.inpaint(obs, m, caption, seed),
        )

    def describe(self) -> dict[str, Any]:
        return self.inner.describe()


def caption_seed(caption: str) -> int:
    """A stable per-caption seed (the same goal text always imagines the same image)."""
    return int.from_bytes(hashlib.sha256(caption.encode()).digest()[:4], "little")
