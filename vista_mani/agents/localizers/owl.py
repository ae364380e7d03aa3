"""CoW's OWL-ViT localizer (Minderer et al., ECCV 2022): text-conditioned open-vocabulary detection."""

from __future__ import annotations

from typing import Any

import numpy as np

from vista_mani.agents.localizers import hf_util
from vista_mani.agents.localizers.base import Localizer, LocalizerError

_WHAT = "OWL-ViT (e.g. a save_pretrained copy of google/owlvit-base-patch32)"


class OwlLocalizer(Localizer):
    """Relevance = per-pixel max of OWL-ViT detection scores over the predicted boxes.

    ``OwlViTForObjectDetection`` (loaded from the local ``model_path``) gets the observation resized
    to its square input without cropping (as OWL-ViT's own processor does) and the single query
    ``"a photo of a {goal}."``. Every image patch predicts one box (centre/size relative to the
    image, hence to the observation, since nothing is cropped) with score ``sigmoid(logit)``. A
    pixel's relevance is the highest score among the boxes containing it (boxes are taken as
    [floor(x0), ceil(x1)) x [floor(y0), ceil(y1)) in observation pixels); pixels in no box get 0.
    Boxes scoring below ``min_score`` are ignored.

    Thresholding this map at ``t`` gives exactly CoW's OWL map (the union of the boxes scoring at
    least ``t``); the default ``threshold`` 0.125 is CoW's RoboTHOR value for OWL-ViT B/32 and B/16
    (not re-tuned here: no real weights are available offline).

    Options: ``model_path``, ``device`` ("cpu"), ``min_score: float = 0.0``.
    """

    name = "owl"
    threshold = 0.125

    def __init__(
        self, model_path: str | None = None, device: str = "cpu", min_score: float = 0.0
    ) -> None:
        import torch
        from transformers import OwlViTForObjectDetection

        path = hf_util.check_model_path(model_path, self.name, _WHAT)
        self.model, self.tokenizer = hf_util.load_model_and_tokenizer(
            OwlViTForObjectDetection, path, self.name, _WHAT, device, ("owlvit",)
        )
        self.model_path = str(path)
        self.device = torch.device(device)
        self.mean, self.std = hf_util.image_stats(path)
        self.image_size = int(self.model.config.vision_config.image_size)
        self.max_text_len = int(self.model.config.text_config.max_position_embeddings)
        self.min_score = float(min_score)
        self.goal: str | None = None

    def reset(self, goal: str, task: Any = None) -> None:
        super().reset(goal, task)
        self._query = hf_util.tokenize(
            self.tokenizer, [hf_util.prompt(goal)], self.max_text_len, self.device
        )

    def detect(self, observation: dict) -> tuple[np.ndarray, np.ndarray]:
        """(scores (N,), boxes (N, 4) as x0, y0, x1, y1 in observation pixels), one per patch."""
        import torch

        if self.goal is None:
            raise LocalizerError(f"localizer {self.name!r}: call reset(goal) before relevance()")
        rgb = hf_util.check_rgb(observation, self.name)
        h, w = rgb.shape[:2]
        pixels = hf_util.pixel_values([rgb], self.image_size, self.mean, self.std, self.device)
        with torch.inference_mode():
            out = self.model(pixel_values=pixels, **self._query)
            scores = out.logits[0, :, 0].float().sigmoid().cpu().numpy()
            cx, cy, bw, bh = out.pred_boxes[0].float().cpu().numpy().T
        boxes = np.stack(
            [(cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h], 1
        )
        return scores, boxes

    def relevance(self, observation: dict) -> np.ndarray:
        scores, boxes = self.detect(observation)
        h, w = hf_util.check_rgb(observation, self.name).shape[:2]
        rel = np.zeros((h, w), np.float32)
        for i in np.argsort(scores, kind="stable"):  # ascending: higher scores overwrite = max
            s = float(scores[i])
            if not np.isfinite(s) or s < self.min_score or not np.all(np.isfinite(boxes[i])):
                continue
            x0, y0, x1, y1 = boxes[i]
            c0, c1 = max(int(np.floor(x0)), 0), min(int(np.ceil(x1)), w)
            r0, r1 = max(int(np.floor(y0)), 0), min(int(np.ceil(y1)), h)
            if c1 > c0 and r1 > r0:
                rel[r0:r1, c0:c1] = s
        return np.clip(rel, 0.0, 1.0).astype(np.float32)
