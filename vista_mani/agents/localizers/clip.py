"""CoW's CLIP localizers (Gadre et al., "CoWs on Pasture", CVPR 2023): ``clip_ref``, ``clip_patch``,
``clip_grad``.

All three load a transformers ``CLIPModel`` + tokenizer from a local directory (option
``model_path``, e.g. a ``save_pretrained`` copy of ``openai/clip-vit-base-patch32``; the agent's
``--agent-opt localizer_path=DIR``) and score the goal prompt ``"a photo of a {goal}."``
(:func:`~.hf_util.prompt`). The observation is resized to the model's square input without cropping,
so every pixel gets a relevance. Similarities are cosine similarities times the model's own logit
scale (100 for OpenAI CLIP, the constant CoW uses).

The default thresholds are CoW's RoboTHOR values for ViT-B/32 where the map is computed exactly as in
CoW, else an untuned guess: nothing could be tuned here (no real weights are available offline), so
tune ``threshold`` on a train split before trusting a number.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vista_mani.agents.localizers import hf_util
from vista_mani.agents.localizers.base import Localizer, LocalizerError

_WHAT = "CLIP (e.g. a save_pretrained copy of openai/clip-vit-base-patch32)"
_DIRECTIONS = (
    "in the top left",
    "in the top center",
    "in the top right",
    "in the center left",
    "in the center",
    "in the center right",
    "in the bottom left",
    "in the bottom center",
    "in the bottom right",
)


class _ClipLocalizer(Localizer):
    """Loading, text / image embedding and the logit scale shared by the CLIP localizers."""

    def __init__(self, model_path: str | None, device: str, eager_attention: bool = False) -> None:
        import torch
        from transformers import CLIPModel

        path = hf_util.check_model_path(model_path, self.name, _WHAT)
        kwargs: dict[str, Any] = {"attn_implementation": "eager"} if eager_attention else {}
        self.model, self.tokenizer = hf_util.load_model_and_tokenizer(
            CLIPModel, path, self.name, _WHAT, device, ("clip",), **kwargs
        )
        self.model_path = str(path)
        self.device = torch.device(device)
        self.mean, self.std = hf_util.image_stats(path)
        self.image_size = int(self.model.config.vision_config.image_size)
        self.max_text_len = int(self.model.config.text_config.max_position_embeddings)
        self.logit_scale = float(self.model.logit_scale.detach().exp().clamp(max=100.0))
        self.goal: str | None = None

    def _text(self, prompts: list[str]) -> Any:
        """(N, D) unit-norm text embeddings."""
        import torch

        with torch.inference_mode():
            enc = hf_util.tokenize(self.tokenizer, prompts, self.max_text_len, self.device)
            pooled = self.model.text_model(**enc).pooler_output
            emb = self.model.text_projection(pooled)
        return emb / emb.norm(dim=-1, keepdim=True)

    def _image_embeds(self, pixels: Any) -> Any:
        """(N, D) unit-norm image embeddings (gradients flow if the caller enables them)."""
        emb = self.model.visual_projection(
            self.model.vision_model(pixel_values=pixels).pooler_output
        )
        return emb / emb.norm(dim=-1, keepdim=True)

    def _pixels(self, images: list[np.ndarray]) -> Any:
        return hf_util.pixel_values(images, self.image_size, self.mean, self.std, self.device)

    def _rgb(self, observation: dict) -> np.ndarray:
        if self.goal is None:
            raise LocalizerError(f"localizer {self.name!r}: call reset(goal) before relevance()")
        return hf_util.check_rgb(observation, self.name)


def _finish(rel: np.ndarray) -> np.ndarray:
    return np.clip(np.nan_to_num(rel, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0).astype(np.float32)


class ClipRefLocalizer(_ClipLocalizer):
    """CoW "CLIP-Ref.": whole-image CLIP scores against referring expressions and reference prompts.

    One image embedding of the whole observation, two softmaxes (temperature = the logit scale):

    - presence ``p``: over [goal prompt] + reference prompts (other everyday object names plus
      "a photo of nothing." / "a photo of a room."; :func:`~.hf_util.reference_prompts`), ``p`` =
      the goal's probability. It says whether the goal is in view at all.
    - location ``d`` (CoW's referring expressions): over the nine prompts
      ``"a photo of a {goal} in the top left."`` ... ``"... in the bottom right."``; CoW's CLIP-Ref
      map is ``d`` on a 3 x 3 grid (nearest-upsampled), thresholded at 0.25 for ViT-B/32.

    Map (``spatial=True``, default): cell ``i`` of the 3 x 3 grid gets ``p * d_i / max(d)``, i.e. the
    most likely cell carries the presence probability and the others proportionally less, so an
    image without the goal stays low everywhere (``d`` alone always sums to 1).
    ``spatial=False``: the uniform map ``p``. ``gate=False`` drops ``p``: exactly CoW's map ``d``
    (set ``threshold`` to 0.25 then, as CoW does).

    Options: ``model_path``, ``device``, ``spatial: bool = True``, ``gate: bool = True``,
    ``references: str = ""`` (comma-separated object names replacing the default list).
    Default ``threshold`` 0.5 ("the goal beats all references together"), untuned; 0.25 when
    ``gate=False``.
    """

    name = "clip_ref"
    threshold = 0.5

    def __init__(
        self,
        model_path: str | None = None,
        device: str = "cpu",
        spatial: bool = True,
        gate: bool = True,
        references: str = "",
    ) -> None:
        if not spatial and not gate:
            raise LocalizerError("localizer 'clip_ref': spatial=False needs gate=True")
        super().__init__(model_path, device)
        self.spatial, self.gate, self.references = bool(spatial), bool(gate), references
        if not self.gate:
            self.threshold = 0.25

    def reset(self, goal: str, task: Any = None) -> None:
        super().reset(goal, task)
        body = hf_util.prompt(goal)[:-1]  # without the final period
        self._cls = self._text(
            [hf_util.prompt(goal), *hf_util.reference_prompts(goal, self.references)]
        )
        self._dirs = self._text([f"{body} {d}." for d in _DIRECTIONS])

    def cell_scores(self, observation: dict) -> np.ndarray:
        """(3, 3) cell values before upsampling (see the class docstring)."""
        import torch

        rgb = self._rgb(observation)
        with torch.inference_mode():
            img = self._image_embeds(self._pixels([rgb]))[0]
            p = (self.logit_scale * (self._cls @ img)).softmax(-1)[0]
            cells = torch.full((9,), float(p), device=img.device)
            if self.spatial:
                d = (self.logit_scale * (self._dirs @ img)).softmax(-1)
                cells = (p if self.gate else 1.0) * d / d.max()
        return cells.reshape(3, 3).float().cpu().numpy()

    def relevance(self, observation: dict) -> np.ndarray:
        h, w = self._rgb(observation).shape[:2]
        cells = self.cell_scores(observation)
        rows = np.minimum(np.arange(h) * 3 // h, 2)
        cols = np.minimum(np.arange(w) * 3 // w, 2)
        return _finish(cells[rows[:, None], cols[None, :]])


class ClipPatchLocalizer(_ClipLocalizer):
    """CoW "CLIP-Patch": CLIP-score a ``grid`` x ``grid`` set of image windows, one CLIP image each.

    The observation is cut into ``grid`` x ``grid`` windows (consecutive windows share ``overlap`` of
    their width; 0 = CoW's non-overlapping 3 x 3 tiles), each window is resized to the model input
    and embedded, and gets a score by a softmax (temperature = the logit scale):

    - ``normalize="prompts"`` (default): over [goal prompt] + reference prompts (as in ``clip_ref``),
      score = the goal's probability. An absolute "is the goal in this window" that stays low when
      the goal is nowhere in view.
    - ``normalize="patches"``: CoW's own: over the windows, of each window's goal logit (the map sums
      to 1 over windows, so some window is always the most likely); CoW thresholds it at 0.875 for
      ViT-B/32.

    Each pixel gets the mean score of the windows that contain it (with ``overlap=0`` that is CoW's
    nearest upsampling).

    Options: ``model_path``, ``device``, ``grid: int = 3``, ``overlap: float = 0.0`` (in [0, 1)),
    ``normalize: str = "prompts"``, ``references: str = ""``, ``batch_size: int = 16`` (windows per
    forward pass). Default ``threshold`` 0.5 for ``prompts`` (untuned), 0.875 for ``patches`` (CoW).
    """

    name = "clip_patch"
    threshold = 0.5

    def __init__(
        self,
        model_path: str | None = None,
        device: str = "cpu",
        grid: int = 3,
        overlap: float = 0.0,
        normalize: str = "prompts",
        references: str = "",
        batch_size: int = 16,
    ) -> None:
        if grid < 1:
            raise LocalizerError(f"localizer 'clip_patch': grid must be >= 1, got {grid}")
        if not 0.0 <= overlap < 1.0:
            raise LocalizerError(
                f"localizer 'clip_patch': overlap must be in [0, 1), got {overlap}"
            )
        if normalize not in ("prompts", "patches"):
            raise LocalizerError(
                f"localizer 'clip_patch': normalize must be 'prompts' or 'patches', got {normalize!r}"
            )
        super().__init__(model_path, device)
        self.grid, self.overlap, self.normalize = int(grid), float(overlap), normalize
        self.references, self.batch_size = references, max(1, int(batch_size))
        if normalize == "patches":
            self.threshold = 0.875

    def reset(self, goal: str, task: Any = None) -> None:
        super().reset(goal, task)
        prompts = [hf_util.prompt(goal)]
        if self.normalize == "prompts":
            prompts += hf_util.reference_prompts(goal, self.references)
        self._txt = self._text(prompts)

    def windows(self, h: int, w: int) -> list[tuple[int, int, int, int]]:
        """(y0, y1, x0, x1) of every window, row-major."""
        ys = hf_util.grid_edges(h, self.grid, self.overlap)
        xs = hf_util.grid_edges(w, self.grid, self.overlap)
        return [(y0, y1, x0, x1) for y0, y1 in ys for x0, x1 in xs]

    def window_scores(self, observation: dict) -> np.ndarray:
        """One score per window (order of :meth:`windows`)."""
        import torch

        rgb = self._rgb(observation)
        crops = [rgb[y0:y1, x0:x1] for y0, y1, x0, x1 in self.windows(*rgb.shape[:2])]
        with torch.inference_mode():
            embs = [
                self._image_embeds(self._pixels(crops[i : i + self.batch_size]))
                for i in range(0, len(crops), self.batch_size)
            ]
            logits = self.logit_scale * (torch.cat(embs) @ self._txt.T)  # (windows, prompts)
            if self.normalize == "prompts":
                scores = logits.softmax(-1)[:, 0]
            else:
                scores = logits[:, 0].softmax(0)
        return scores.float().cpu().numpy()

    def relevance(self, observation: dict) -> np.ndarray:
        h, w = self._rgb(observation).shape[:2]
        acc = np.zeros((h, w), np.float64)
        cnt = np.zeros((h, w), np.float64)
        for s, (y0, y1, x0, x1) in zip(
            self.window_scores(observation), self.windows(h, w), strict=True
        ):
            acc[y0:y1, x0:x1] += s
            cnt[y0:y1, x0:x1] += 1.0
        return _finish(acc / np.maximum(cnt, 1.0))


class ClipGradLocalizer(_ClipLocalizer):
    """CoW "CLIP-Grad.": Chefer et al. (ICCV 2021) gradient-weighted attention relevance of a ViT CLIP.

    The goal logit ``s = logit_scale * cos(image, "a photo of a {goal}.")`` is back-propagated to the
    attention probabilities ``A_b`` (heads x tokens x tokens) of the last ``layers`` vision blocks;
    with ``R = I`` and, block by block, ``R <- R + mean_heads(clamp(dS/dA_b * A_b, min=0)) @ R``,
    the relevance of patch ``j`` is ``R[CLS, j]``. The patch grid is bilinearly upsampled to the
    observation. CoW uses the last block only (``layers=1`` for ViT-B/32 and B/16).

    Normalisation to [0, 1]: ``normalize="scale"`` (default, CoW's): ``clamp(scale * R, 0, 1)`` with
    CoW's ``scale=10``, an absolute scale, so a view without the goal stays low; ``"minmax"``:
    ``(R - min) / (max - min)`` per image (always reaches 1 somewhere, a constant map gives 0).

    Options: ``model_path``, ``device``, ``layers: int = 1`` (0 = all blocks), ``scale: float = 10.0``,
    ``normalize: str = "scale"``. Default ``threshold`` 0.625 (CoW's ViT-B/32 RoboTHOR value; 0.375
    for B/16), 0.5 for ``minmax`` (untuned). Needs a ViT CLIP; attention is run eagerly.
    """

    name = "clip_grad"
    threshold = 0.625

    def __init__(
        self,
        model_path: str | None = None,
        device: str = "cpu",
        layers: int = 1,
        scale: float = 10.0,
        normalize: str = "scale",
    ) -> None:
        if layers < 0:
            raise LocalizerError(f"localizer 'clip_grad': layers must be >= 0, got {layers}")
        if normalize not in ("scale", "minmax"):
            raise LocalizerError(
                f"localizer 'clip_grad': normalize must be 'scale' or 'minmax', got {normalize!r}"
            )
        super().__init__(model_path, device, eager_attention=True)
        n_blocks = int(self.model.config.vision_config.num_hidden_layers)
        self.layers = n_blocks if layers == 0 else min(int(layers), n_blocks)
        self.scale, self.normalize = float(scale), normalize
        if normalize == "minmax":
            self.threshold = 0.5

    def reset(self, goal: str, task: Any = None) -> None:
        super().reset(goal, task)
        self._txt = self._text([hf_util.prompt(goal)])[0]

    def patch_relevance(self, observation: dict) -> np.ndarray:
        """(g, g) raw Chefer relevance ``R[CLS, patches]`` (before normalisation)."""
        import torch

        rgb = self._rgb(observation)
        with torch.inference_mode(False), torch.enable_grad():
            pixels = self._pixels([rgb]).clone().requires_grad_(True)
            out = self.model.vision_model(pixel_values=pixels, output_attentions=True)
            attns = out.attentions
            if not attns or attns[-1] is None:
                raise LocalizerError(
                    f"localizer {self.name!r}: the vision model returned no attention maps"
                )
            emb = self.model.visual_projection(out.pooler_output)
            emb = emb / emb.norm(dim=-1, keepdim=True)
            score = self.logit_scale * (emb[0] @ self._txt.clone())
            used = list(attns[-self.layers :])
            grads = torch.autograd.grad(score, used)
        n = used[0].shape[-1]
        rel = torch.eye(n, dtype=torch.float32, device=pixels.device)
        for a, g in zip(used, grads, strict=True):
            cam = (g.detach()[0] * a.detach()[0]).clamp(min=0).mean(0).float()
            rel = rel + cam @ rel
        side = int(round((n - 1) ** 0.5))
        if side * side != n - 1:
            raise LocalizerError(
                f"localizer {self.name!r}: {n - 1} image tokens are not a square grid"
            )
        return rel[0, 1:].reshape(side, side).cpu().numpy()

    def relevance(self, observation: dict) -> np.ndarray:
        import torch
        import torch.nn.functional as F

        h, w = self._rgb(observation).shape[:2]
        rel = torch.from_numpy(self.patch_relevance(observation))
        if self.normalize == "scale":
            rel = (rel * self.scale).clamp(0.0, 1.0)
        else:
            lo, hi = rel.min(), rel.max()
            rel = (rel - lo) / (hi - lo) if float(hi - lo) > 1e-12 else torch.zeros_like(rel)
        up = F.interpolate(rel[None, None], size=(h, w), mode="bilinear", align_corners=False)
        return _finish(up[0, 0].numpy())
