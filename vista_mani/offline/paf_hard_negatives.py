"""The localizer's false alarms on train frames: hard negatives for the alignment filter.

Why: the agent consults the filter where the localizer has already fired (stage 2 of the reasoner
checks a detection before approach and Stop), so what the filter must learn is to tell the
localizer's true detections from its false ones. Random goal-absent frames (the filter's other
negatives) rarely look like the goal; on 1,500 held-out train frames the filter trained on them
alone ranks its agreement with a true detection above that with a false alarm only 57 % of the
time (AUC 0.575; 1,767 true detections, 515 false alarms; ``python -m
vista_mani.offline.paf_verification``).

A false alarm = (frame, object class) where the shipped localizer v2 (the agent's own, calibrated
output >= 0.5) marks at least ``min_detect`` pixels of the class and the frame has no pixel of it.
Candidates are a seeded random subset of the part's frames, so mining is deterministic and cheap
(one batched localizer pass over a few thousand frames).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

MIN_DETECT = 8
"""Detected pixels of a 160x160 frame that make a detection (the agent's 12 at 224x224)."""


def localizer_sha(path: str | Path | None = None) -> str:
    """The first 12 hex digits of the localizer weights' sha256 (part of the data key)."""
    from vista_mani.agents.localizers.semantic import default_weights_path

    p = Path(path) if path else default_weights_path()
    return hashlib.sha256(p.read_bytes()).hexdigest()[:12]


def detected_masks(rgb: np.ndarray, classes: np.ndarray, weights: str | Path | None = None):
    """(B, len(classes), H, W) bool: the localizer's calibrated output >= 0.5 at the frames'
    resolution, as the agent thresholds it."""
    import torch
    import torch.nn.functional as F

    from vista_mani.agents.localizers.learned import resize_rgb
    from vista_mani.agents.localizers.semantic import (
        CALIBRATED_THRESHOLD,
        calibrate,
        default_weights_path,
        shared_weights,
    )

    lw = shared_weights(Path(weights) if weights else default_weights_path())
    h, w = rgb.shape[1:3]
    with torch.inference_mode():
        probs = torch.softmax(lw.model(resize_rgb(rgb, lw.model.config.image_size)), 1)
        up = F.interpolate(probs[:, list(classes)], size=(h, w), mode="bilinear").numpy()
    out = np.zeros(up.shape, bool)
    for j, c in enumerate(classes):
        out[:, j] = (
            calibrate(up[:, j], lw.thresholds.get(lw.classes[c], 0.5)) >= CALIBRATED_THRESHOLD
        )
    return out


def detections(rgb: np.ndarray, classes: np.ndarray, weights: str | Path | None = None):
    """(B, len(classes)) detected pixels per frame and class (:func:`detected_masks`)."""
    return detected_masks(rgb, classes, weights).reshape(len(rgb), len(classes), -1).sum(-1)


def mine_false_alarms(
    rgb: np.ndarray,
    pixels: np.ndarray,
    pool: np.ndarray,
    obj: np.ndarray,
    candidates: int,
    rng: np.random.Generator,
    min_detect: int = MIN_DETECT,
    batch: int = 64,
) -> np.ndarray:
    """(M, 2) rows (k, j): frame ``pool[k]`` shows none of class ``obj[j]`` and the localizer
    detects it there. ``rgb`` indexes like ``pixels`` (all frames of the split; a memmap is fine);
    ``candidates`` frames of ``pool`` are drawn with ``rng`` and scanned in order."""
    ks = np.sort(rng.choice(len(pool), size=min(candidates, len(pool)), replace=False))
    rows = []
    for s in range(0, len(ks), batch):
        kb = ks[s : s + batch]
        det = detections(np.asarray(rgb[pool[kb]]), obj)
        absent = pixels[pool[kb]][:, obj] == 0
        for k, j in zip(*np.nonzero((det >= min_detect) & absent), strict=True):
            rows.append((int(kb[k]), int(j)))
    return np.array(rows, np.int64).reshape(-1, 2)
