"""VISTA's perception: the goal detector, imagination and alignment of one step.

- **Goal detector**: the learned localizer's map L_t of the goal (what the goal map integrates).
- **Imagination** (:class:`ImagineAndAlign`): the *final* goal is imagined from the instruction
  (the static caption, e.g. "a kitchen with a counter and a mug"; once per caption and worker,
  an image depends only on caption and seed); its filter
  embedding gives s_t every step, whatever the mode. **Static** mode aligns with that image.
  **Dynamic** mode imagines the *immediate* goal (the furniture the goal is likely near, chosen by
  the agent from the commonsense priors) and inpaints the current view with it every refresh; the
  filter's encoding of (I_SD, I_inpaint) is reused until either changes.
- **Alignment**: the goal-conditioned Perceptual Alignment Filter gives A_t = PAF(O_t, I_SD,
  I_inpaint, goal text) over the view. The agent keeps A_t in its alignment memory and its
  reasoner reads both when it verifies instances and Stops.

Nothing here reads privileged observations.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from vista_mani.agents.api import TaskSpec
from vista_mani.agents.localizers.base import Localizer, make_localizer


class StageTimer:
    """Per-stage wall time (seconds) of one decision, summed over calls, for the trace."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def clear(self) -> None:
        self.seconds = {}

    def add(self, key: str, seconds: float) -> None:
        self.seconds[key] = self.seconds.get(key, 0.0) + seconds

    def run(self, key: str, fn: Callable[..., Any], *args: Any) -> Any:
        t0 = time.perf_counter()
        out = fn(*args)
        self.add(key, time.perf_counter() - t0)
        return out


def as_rgb8(rgb: np.ndarray) -> np.ndarray:
    """The observation's colour image as uint8 (H, W, 3), whether it came as uint8 or as floats."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8:
        rgb = np.clip(rgb * (255 if rgb.max() <= 1.0 else 1), 0, 255).astype(np.uint8)
    return rgb[..., :3]


def describe_attention(amap: np.ndarray, threshold: float) -> str:
    """'the mask highlights the left side of the view (12 % of pixels)'."""
    on = amap >= threshold
    frac = float(on.mean())
    if frac < 0.002:
        return "the mask highlights nothing in view"
    cols = np.flatnonzero(on.any(0))
    rows = np.flatnonzero(on.any(1))
    cx, cy = cols.mean() / amap.shape[1], rows.mean() / amap.shape[0]
    side = "left side" if cx < 0.38 else "right side" if cx > 0.62 else "centre"
    height = "upper" if cy < 0.38 else "lower" if cy > 0.62 else "middle"
    return f"the mask highlights the {height} {side} of the view ({100 * frac:.0f} % of pixels)"


IMAGINED_CACHE = 256
"""Imagined images (32 x 32) a worker keeps across episodes, least recently used dropped."""

AGREEMENT_DILATION = 3
"""Pixels A_t's mask grows by before it is compared with the localizer's detected pixels."""


def filter_agreement(attention: np.ndarray, detected: np.ndarray, threshold: float) -> float:
    """The share of ``detected`` pixels (non-empty) that A_t's mask at ``threshold``, dilated by
    :data:`AGREEMENT_DILATION`, also marks: stage 2's check of a detection against the filter."""
    from scipy import ndimage

    mask = ndimage.binary_dilation(attention >= threshold, iterations=AGREEMENT_DILATION)
    return float(mask[detected].mean())


class VistaPerception(Localizer):
    """The localizer slot of the CoW stack: ``relevance`` is VISTA's verified goal evidence.

    It owns the learned text localizer (L_t, also the captioner's and the commonsense cue's
    landmark detector); ``perceive`` (the policy's, which knows the pose and the scheduler) turns an
    observation into the evidence.
    """

    name = "vista"
    privileged = False

    def __init__(self, perceive: Callable[[dict], np.ndarray], zoom: bool = False):
        self.text = make_localizer("learned", {"zoom": zoom})
        self.threshold = float(self.text.threshold)
        self.perceive = perceive

    def reset(self, goal: str, task: TaskSpec | None = None) -> None:
        super().reset(goal, task)
        self.text.reset(goal, task)

    def relevance(self, observation: dict) -> np.ndarray:
        return self.perceive(observation)


class ImagineAndAlign:
    """Imagination (optional) and the Perceptual Alignment Filter over one episode.

    Without an ``imaginer`` the filter sees blank imagined inputs (the ``imagination=false``
    ablation) and there is no s_t. Call :meth:`reset` per episode and :meth:`attend` per step.
    """

    def __init__(
        self,
        paf: Any,
        threshold: float,
        timer: StageTimer,
        imaginer: Any = None,
        captioner: Any = None,
        seed: int = 0,
    ) -> None:
        self.paf = paf
        self.threshold = float(threshold)
        self.timer = timer
        self.imaginer = imaginer
        self.captioner = captioner
        self.seed = int(seed)
        # I_SD per caption and the filter's embedding of each, kept across episodes: an image
        # depends only on (caption, seed), so a worker that meets "a kitchen with a counter" again
        # reuses it (the same image, drawn once per worker instead of once per episode)
        self._imagined: OrderedDict[str, np.ndarray] = OrderedDict()
        self._embedded: dict[str, Any] = {}
        self._cache_owner: tuple[int, int] | None = None  # the models the cache was drawn with
        self.reset()

    @property
    def imagines(self) -> bool:
        return self.imaginer is not None

    def reset(self) -> None:
        owner = (id(self.imaginer), id(self.paf))  # a swapped model invalidates the cache
        if self._cache_owner != owner:
            self._imagined.clear()
            self._embedded.clear()
            self._cache_owner = owner
        self.caption = ""
        self.goal_caption = ""
        self.inpainted: np.ndarray | None = None  # I_inpaint
        self._inpaint_count = 0
        self._features = None  # the filter's encoding of (I_SD, I_inpaint)
        self._features_key: tuple | None = None
        self._goal_embedding = None  # the filter encoder's embedding of the final goal's I_SD
        self._text = None  # the filter's encoding of the goal text
        self._text_goal: str | None = None

    @property
    def imagined(self) -> np.ndarray | None:
        """I_SD of the current caption (None before the first imagination)."""
        return self._imagined.get(self.caption) if self.caption else None

    def _imagine_caption(self, caption: str) -> np.ndarray:
        from vista_mani.agents.vista.imagination.base import caption_seed

        if caption not in self._imagined:
            self._imagined[caption] = self.timer.run(
                "imagine", self.imaginer.imagine, caption, caption_seed(caption) ^ self.seed
            )
            if len(self._imagined) > IMAGINED_CACHE:
                self._embedded.pop(self._imagined.popitem(last=False)[0], None)
        self._imagined.move_to_end(caption)
        return self._imagined[caption]

    def goal_text_features(self, goal: str) -> Any:
        """The filter's encoding of the goal text, once per episode."""
        if self._text_goal != goal:
            import torch

            with torch.no_grad():
                self._text = self.paf.encode_goal(goal)
            self._text_goal = goal
        return self._text

    def attend(
        self,
        rgb: np.ndarray,
        size: tuple[int, int],
        goal: str,
        category: str | None,
        mode: str,
        refresh: bool,
        immediate_caption: str = "",
    ) -> tuple[np.ndarray, float | None]:
        """A_t over the view at ``size``, and s_t (None without imagination).

        ``mode`` and ``refresh`` are the scheduler's: the imagination mode, and whether dynamic
        imagination redraws the view this step; ``immediate_caption`` is dynamic mode's caption
        (the immediate goal; empty: the final goal's).
        """
        import torch

        from vista_mani.agents.vista.models.paf import to_input

        view = to_input(rgb[None], self.paf.cfg.image_size)
        text = self.goal_text_features(goal)
        if self.imagines:
            self._imagine(view, goal, category, mode, refresh, immediate_caption)
        elif self._features is None:
            self._features = self._encode(torch.zeros_like(view), torch.zeros_like(view))
        t0 = time.perf_counter()
        similarity = None
        with torch.no_grad():
            logits, e_obs, _ = self.paf(
                view, goal=text, return_embeddings=True, imagined_features=self._features
            )
            if self._goal_embedding is not None:
                similarity = float((e_obs[0] * self._goal_embedding[0]).sum())
            attention = torch.nn.functional.interpolate(
                torch.sigmoid(logits), size=size, mode="bilinear", align_corners=False
            )
        self.timer.add("filter", time.perf_counter() - t0)
        return attention[0, 0].numpy(), similarity

    def _imagine(
        self,
        view: Any,
        goal: str,
        category: str | None,
        mode: str,
        refresh: bool,
        immediate_caption: str,
    ) -> None:
        from vista_mani.agents.vista.imagination.base import caption_seed
        from vista_mani.agents.vista.imagination.diffusion import inpaint_mask
        from vista_mani.agents.vista.models.paf import to_input

        side = self.paf.cfg.image_size
        if not self.goal_caption:  # the final goal, once per episode (drawn once per caption)
            self.goal_caption = self.captioner.static(goal, category)
            image = self._imagine_caption(self.goal_caption)
            if self.goal_caption not in self._embedded:
                self._embedded[self.goal_caption] = self.timer.run(
                    "filter_encode", self.paf.embed, to_input(image[None], side)
                )
            self._goal_embedding = self._embedded[self.goal_caption]
        caption = self.goal_caption
        if mode == "dynamic" and immediate_caption:
            caption = immediate_caption
        self.caption = caption
        self._imagine_caption(caption)
        if self.inpainted is None or (mode == "dynamic" and refresh):
            small = (view[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
            mask = inpaint_mask((side, side))
            self.inpainted = self.timer.run(
                "inpaint", self.imaginer.inpaint, small, mask, caption, caption_seed(caption) + 1
            )
            self._inpaint_count += 1
        key = (caption, self._inpaint_count)
        if key != self._features_key:  # re-encode the imagined inputs only when they change
            goal_view = to_input(self._imagined[caption][None], side)
            inpainted_view = to_input(self.inpainted[None], side)
            self._features = self.timer.run(
                "filter_encode", self._encode, goal_view, inpainted_view
            )
            self._features_key = key

    def _encode(self, imagined: Any, inpainted: Any) -> Any:
        import torch

        with torch.no_grad():
            return self.paf.encode_imagined(imagined, inpainted)


def direction_peak(amap: np.ndarray, bearing_deg: float, hfov_deg: float = 90.0) -> float:
    """The strongest response of ``amap`` in the image column band a bearing falls in (0 when
    out of view). Why the peak, not the mean: goal maps are sparse (a mug covers < 1 % of the
    view), so a band mean stays near 0 and could never outweigh a metre of path in the reasoner;
    the peak reads as "how sure is the map that the goal lies this way", in [0, 1]."""
    half = hfov_deg / 2
    if abs(bearing_deg) > half:
        return 0.0
    w = amap.shape[1]
    # bearing is CCW-positive (left); image x grows to the right
    x = (0.5 - math.tan(math.radians(bearing_deg)) / (2 * math.tan(math.radians(half)))) * w
    lo, hi = int(max(0, x - w / 8)), int(min(w, x + w / 8))
    return float(amap[:, lo:hi].max()) if hi > lo else 0.0
