"""The ``retrieval`` imagination backend: the train goal view whose caption is nearest.

Why: a cheap, honest stand-in for generation (no sampling, ~1 ms). Results that used it record
``imagination_backend: retrieval``, because a retrieved real view is not an imagined one. The index
(:func:`build_index`, written by ``vista-mani train imagination``) holds the train goal views at the
diffusion model's side and their MiniLM caption embeddings. ``inpaint`` pastes the retrieved view,
resized, into the masked region; the unmasked pixels stay exact.
"""

from __future__ import annotations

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

DEFAULT_INDEX = model_file("imagination_retrieval.npz")


def build_index(data: dict[str, np.ndarray], path: str | Path, size: int, embedder) -> int:
    """Write the index from train imagination data; returns its size in bytes."""
    import cv2

    imgs = np.stack(
        [cv2.resize(g, (size, size), interpolation=cv2.INTER_AREA) for g in data["goal_rgb"]]
    )
    caps = data["goal_caption"].tolist()
    emb = embedder(caps).astype(np.float16)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, images=imgs, captions=np.asarray(caps), embeddings=emb)
    tmp.replace(p)
    return p.stat().st_size


class RetrievalImaginer(Imaginer):
    name = "retrieval"

    def __init__(self, index: str | None = None):
        p = Path(index or DEFAULT_INDEX)
        if not p.is_file():
            raise ImaginationError(
                f"retrieval index: {p} does not exist (built by `vista-mani train imagination`)"
            )
        with np.load(p, allow_pickle=False) as z:
            self.images, self.captions = z["images"], z["captions"].tolist()
            self.emb = z["embeddings"].astype(np.float32)
        self.index = str(p)
        self.size = int(self.images.shape[1])
        from vista_mani.agents.localizers.learned import TextEmbedder

        self.embedder = TextEmbedder(dict(zip(self.captions, self.emb, strict=True)))

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "index": Path(self.index).name, "size": self.size}

    def nearest(self, caption: str, seed: int = 0) -> int:
        """Index of the nearest caption; ties (identical captions) are broken by the seed."""
        if not caption.strip():
            raise ImaginationError("caption: empty text")
        sim = self.emb @ self.embedder([caption])[0]
        best = np.flatnonzero(sim >= sim.max() - 1e-6)
        return int(best[seed % len(best)])

    def imagine(self, caption: str, seed: int = 0) -> np.ndarray:
        return self.images[self.nearest(caption, seed)].copy()

    def inpaint(
        self, observation: np.ndarray, mask: np.ndarray, caption: str, seed: int = 0
    ) -> np.ndarray:
        import cv2

        obs = check_image(observation)
        m = check_mask(mask, obs.shape)
        out = obs.copy()
        if not m.any():
            return out
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        patch = cv2.resize(self.imagine(caption, seed), (c1 - c0, r1 - r0), cv2.INTER_LINEAR)
        box = m[r0:r1, c0:c1]
        out[r0:r1, c0:c1][box] = patch[box]
        return out
