"""Shared helpers for the transformers-based localizers (``clip_*``, ``owl``).

Everything here is offline: models and tokenizers load only from a local directory
(``local_files_only=True``), and images are preprocessed with torch alone (torchvision, which the
transformers image processors want, is not available here). transformers is imported lazily, inside
the loaders, so importing :mod:`vista_mani.agents.localizers` stays cheap.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from vista_mani.agents.localizers.base import LocalizerError

#: OpenAI CLIP's normalisation (also OWL-ViT's); used when the checkpoint has no preprocessor config.
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)

#: Default reference (distractor) object names for the softmax of ``clip_ref`` / ``clip_patch``:
#: RoboTHOR's ObjectNav categories plus common furniture and room surfaces. Names that the goal
#: itself mentions are dropped per goal (see :func:`reference_prompts`).
DEFAULT_REFERENCES = (
    "alarm clock",
    "apple",
    "baseball bat",
    "basketball",
    "bowl",
    "garbage can",
    "house plant",
    "laptop",
    "mug",
    "spray bottle",
    "television",
    "vase",
    "chair",
    "table",
    "sofa",
    "bed",
    "door",
    "window",
    "shelf",
    "cabinet",
    "lamp",
    "book",
    "painting",
    "wall",
    "floor",
)
#: Whole prompts added to the references: "no object" alternatives.
EXTRA_REFERENCE_PROMPTS = ("a photo of nothing.", "a photo of a room.")

_MISSING_HINT = (
    "pass a local checkpoint directory with --agent-opt localizer_path=DIR (model hubs are not "
    "reachable, nothing is downloaded)"
)


def prompt(goal: str) -> str:
    """CoW's template ``"a photo of a {goal}."``; a goal that already starts with an article (a full
    description such as "the small red apple on the desk") gets ``"a photo of {goal}."`` instead."""
    g = " ".join(goal.strip().rstrip(".").split())
    if re.match(r"(a|an|the)\s", g, flags=re.IGNORECASE):
        return f"a photo of {g}."
    return f"a photo of a {g}."


def reference_prompts(goal: str, references: str = "") -> list[str]:
    """Distractor prompts for ``goal``: ``references`` (comma-separated names; empty = the defaults)
    minus every name whose words all occur in the goal (so "clock" never competes with "alarm
    clock", nor "desk" with "the apple on the desk"), plus the "nothing" / "room" prompts."""
    names = [n.strip() for n in references.split(",") if n.strip()] if references else []
    names = names or list(DEFAULT_REFERENCES)
    goal_words = set(re.findall(r"[a-z0-9]+", goal.lower()))
    kept = [n for n in names if not set(re.findall(r"[a-z0-9]+", n.lower())) <= goal_words]
    return [prompt(n) for n in kept] + list(EXTRA_REFERENCE_PROMPTS)


def check_model_path(model_path: str | None, name: str, what: str) -> Path:
    """The checkpoint directory as a Path, or LocalizerError saying what is needed / what is wrong."""
    if model_path is None or not str(model_path).strip():
        raise LocalizerError(
            f"localizer {name!r} needs a local {what} checkpoint directory; {_MISSING_HINT}"
        )
    path = Path(model_path).expanduser()
    if not path.is_dir():
        raise LocalizerError(
            f"localizer {name!r}: model path {str(path)!r} is not an existing directory "
            f"(expected a {what} checkpoint; {_MISSING_HINT})"
        )
    return path


def image_stats(path: Path) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(mean, std) from the checkpoint's ``preprocessor_config.json``, else CLIP's defaults."""
    cfg_file = path / "preprocessor_config.json"
    mean, std = CLIP_MEAN, CLIP_STD
    if cfg_file.is_file():
        try:
            cfg = json.loads(cfg_file.read_text())
            mean = tuple(float(v) for v in cfg.get("image_mean", mean))
            std = tuple(float(v) for v in cfg.get("image_std", std))
        except (ValueError, TypeError, OSError) as e:
            raise LocalizerError(f"cannot read {str(cfg_file)!r}: {e}") from e
    return mean, std


def load_model_and_tokenizer(
    model_cls: Any,
    path: Path,
    name: str,
    what: str,
    device: str,
    model_types: tuple[str, ...],
    **model_kwargs: Any,
) -> tuple[Any, Any]:
    """``model_cls.from_pretrained(path)`` (eval, on ``device``, frozen) and its tokenizer.

    The checkpoint's ``model_type`` must be one of ``model_types`` and every weight must come from it:
    transformers would otherwise initialise the missing ones at random and "load" e.g. a CLIP
    checkpoint as OWL-ViT without complaint.
    """
    import torch
    from transformers import AutoTokenizer

    cfg_file = path / "config.json"
    try:
        model_type = json.loads(cfg_file.read_text()).get("model_type")
    except (OSError, ValueError, AttributeError) as e:
        raise LocalizerError(
            f"localizer {name!r}: {str(path)!r} holds no readable config.json (expected a {what} "
            f"checkpoint saved with save_pretrained): {e}"
        ) from e
    if model_type not in model_types:
        raise LocalizerError(
            f"localizer {name!r}: {str(path)!r} is a {model_type!r} checkpoint, expected "
            f"{' or '.join(repr(t) for t in model_types)} ({what})"
        )
    try:
        model, info = model_cls.from_pretrained(
            str(path),
            local_files_only=True,
            output_loading_info=True,
            dtype=torch.float32,  # CPU inference and the gradients of clip_grad want fp32
            **model_kwargs,
        )
        tokenizer = AutoTokenizer.from_pretrained(str(path), local_files_only=True)
        model = model.to(torch.device(device)).eval()
    except Exception as e:  # transformers raises many types (OSError, ValueError, KeyError, ...)
        raise LocalizerError(
            f"localizer {name!r}: could not load a {what} model + tokenizer from {str(path)!r}: "
            f"{type(e).__name__}: {e}"
        ) from e
    missing = sorted(info.get("missing_keys") or [])
    if missing:
        raise LocalizerError(
            f"localizer {name!r}: the checkpoint in {str(path)!r} lacks {len(missing)} weights "
            f"(e.g. {', '.join(missing[:3])}); is it a {what}?"
        )
    model.requires_grad_(False)
    return model, tokenizer


def tokenize(tokenizer: Any, texts: list[str], max_length: int, device: Any) -> dict[str, Any]:
    """Padded, truncated ``input_ids`` / ``attention_mask`` tensors (the end token is kept)."""
    enc = tokenizer(
        texts, padding=True, truncation=True, max_length=max_length, return_tensors="pt"
    )
    return {k: enc[k].to(device) for k in ("input_ids", "attention_mask") if k in enc}


def pixel_values(
    images: list[np.ndarray],
    size: int,
    mean: tuple[float, ...],
    std: tuple[float, ...],
    device: Any,
) -> Any:
    """(N, 3, size, size) normalised float tensor.

    Each uint8 (h, w, 3) image is resized to the square model input *without* cropping (bicubic,
    antialiased, like the processors' resize), so every observation pixel is seen by the model and
    model coordinates map linearly back onto the observation.
    """
    import torch
    import torch.nn.functional as F

    out = []
    for img in images:
        x = torch.from_numpy(np.ascontiguousarray(img[..., :3])).permute(2, 0, 1)[None].float()
        x = x / 255.0
        if x.shape[-2:] != (size, size):
            x = F.interpolate(
                x, size=(size, size), mode="bicubic", align_corners=False, antialias=True
            ).clamp_(0.0, 1.0)
        out.append(x)
    x = torch.cat(out).to(device)
    m = torch.tensor(mean, dtype=x.dtype, device=device).view(1, 3, 1, 1)
    s = torch.tensor(std, dtype=x.dtype, device=device).view(1, 3, 1, 1)
    return (x - m) / s


def check_rgb(observation: dict, name: str) -> np.ndarray:
    """``observation["rgb"]`` as uint8 (H, W, 3), or LocalizerError."""
    rgb = np.asarray(observation.get("rgb") if isinstance(observation, dict) else None)
    if rgb.ndim != 3 or rgb.shape[2] < 3 or rgb.shape[0] < 1 or rgb.shape[1] < 1:
        raise LocalizerError(f"localizer {name!r} needs observation['rgb'] as (H, W, 3) uint8")
    if rgb.dtype != np.uint8:
        rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    return rgb


def grid_edges(n: int, k: int, overlap: float = 0.0) -> list[tuple[int, int]]:
    """``k`` windows [start, end) covering 0..n, consecutive ones sharing ``overlap`` of their width."""
    win = n / (1.0 + (k - 1) * (1.0 - overlap))
    stride = win * (1.0 - overlap)
    edges = []
    for i in range(k):
        a = min(int(round(i * stride)), n - 1)
        b = n if i == k - 1 else max(min(int(round(i * stride + win)), n), a + 1)
        edges.append((a, b))
    return edges
