"""Stable Diffusion 1.5 as VISTA's imagination backend (``make_imaginer("sd15", path=...)``).

VISTA's seed imagines goals with Stable Diffusion plus a LoRA fine-tune; this backend lets users who
have the real SD 1.5 weights (and optionally an inpainting model and a LoRA adapter) on disk run that
setting instead of the project's small in-repo diffusion model. Nothing is downloaded: every path is
loaded with ``local_files_only=True``. Options may arrive as strings from the command line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from vista_mani.agents.vista.imagination.base import (
    ImaginationError,
    Imaginer,
    check_image,
    check_mask,
)

_BATCH = 8  # prompts per pipeline call in imagine_many (bounded so large lists do not OOM)
_DTYPES = {
    "float16": "float16",
    "fp16": "float16",
    "half": "float16",
    "bfloat16": "bfloat16",
    "bf16": "bfloat16",
    "float32": "float32",
    "fp32": "float32",
    "float": "float32",
}


def _opt_path(value: Any) -> str | None:
    """``None``, ``""`` and ``"none"`` mean "not given" (the command line cannot pass ``None``)."""
    if value is None or str(value).strip().lower() in ("", "none", "null", "false"):
        return None
    return str(value)


def _opt_number(name: str, value: Any, kind: type) -> Any:
    try:
        out = kind(float(value)) if kind is int else kind(value)
    except (TypeError, ValueError) as e:
        raise ImaginationError(f"sd15: option {name}={value!r} is not a number") from e
    if kind is int and float(value) != out:
        raise ImaginationError(f"sd15: option {name}={value!r} must be an integer")
    return out


def _to_uint8(images: np.ndarray) -> np.ndarray:
    """Pipeline ``output_type="np"`` floats in [0, 1] -> uint8."""
    return (np.clip(images, 0.0, 1.0) * 255.0).round().astype(np.uint8)


class SD15Imaginer(Imaginer):
    """Text-to-image and inpainting with diffusers' Stable Diffusion pipelines, seeded per call."""

    name = "sd15"

    def __init__(
        self,
        path: str | None = None,
        inpaint_path: str | None = None,
        lora: str | None = None,
        steps: int | str = 25,
        guidance: float | str = 7.5,
        size: int | str = 512,
        device: str | None = None,
        dtype: str | None = None,
    ):
        import torch
        from diffusers import StableDiffusionInpaintPipeline, StableDiffusionPipeline

        self.path = _opt_path(path)
        if self.path is None:
            raise ImaginationError(
                "sd15: option path (a local Stable Diffusion 1.5 folder) is required"
            )
        self.inpaint_path = _opt_path(inpaint_path)
        self.lora = _opt_path(lora)
        self.steps = _opt_number("steps", steps, int)
        self.guidance = _opt_number("guidance", guidance, float)
        self.size = _opt_number("size", size, int)
        if self.steps < 1:
            raise ImaginationError(f"sd15: option steps={steps!r} must be >= 1")
        if self.size < 8 or self.size % 8:
            raise ImaginationError(f"sd15: option size={size!r} must be a positive multiple of 8")
        self.device = _opt_path(device) or ("cuda" if torch.cuda.is_available() else "cpu")
        if dtype is None or _opt_path(dtype) is None:
            dtype_name = "float16" if self.device.startswith("cuda") else "float32"
        elif str(dtype).lower().removeprefix("torch.") in _DTYPES:
            dtype_name = _DTYPES[str(dtype).lower().removeprefix("torch.")]
        else:
            raise ImaginationError(f"sd15: option dtype={dtype!r}; known: {sorted(_DTYPES)}")
        self.dtype = getattr(torch, dtype_name)

        if self.lora is not None and not Path(self.lora).exists():
            raise ImaginationError(f"sd15: option lora={self.lora!r}: no such file or folder")
        self.pipe = self._load(StableDiffusionPipeline, "path", self.path)
        self._load_lora(self.pipe, "path")
        if self.inpaint_path is not None:
            self.inpaint_pipe = self._load(
                StableDiffusionInpaintPipeline, "inpaint_path", self.inpaint_path
            )
            self._load_lora(self.inpaint_pipe, "inpaint_path")  # same fine-tune for both images
        else:
            # Shares the (LoRA-adapted) modules, so no extra memory; diffusers blends latents
            # with the mask when the UNet has the plain 4 input channels.
            self.inpaint_pipe = StableDiffusionInpaintPipeline(
                **self.pipe.components,
                requires_safety_checker=self.pipe.config.get("requires_safety_checker", False),
            )
        for p in (self.pipe, self.inpaint_pipe):
            p.to(self.device)
            p.set_progress_bar_config(disable=True)

    def _load(self, cls: type, option: str, path: str) -> Any:
        """``cls.from_pretrained(path)``; keeps a safety checker that is on disk, disables it if not."""
        folder = Path(path)
        if not (folder / "model_index.json").is_file():
            raise ImaginationError(
                f"sd15: option {option}={path!r}: not a diffusers pipeline folder (no model_index.json)"
            )
        kwargs: dict[str, Any] = {}
        if not (folder / "safety_checker").is_dir():
            kwargs.update(safety_checker=None, requires_safety_checker=False)
        try:
            return cls.from_pretrained(path, local_files_only=True, dtype=self.dtype, **kwargs)
        # diffusers raises OSError, ValueError, KeyError, ... for a bad folder
        except Exception as e:
            raise ImaginationError(f"sd15: cannot load option {option}={path!r}: {e}") from e

    def _load_lora(self, pipe: Any, onto: str) -> None:
        if self.lora is None:
            return
        try:
            pipe.load_lora_weights(self.lora)
        except Exception as e:  # diffusers/peft raise many types for a bad adapter
            raise ImaginationError(
                f"sd15: cannot load option lora={self.lora!r} onto the {onto} model: {e}"
            ) from e

    def _generator(self, seed: int) -> Any:
        import torch

        return torch.Generator(self.device).manual_seed(int(seed))

    def imagine(self, caption: str, seed: int = 0) -> np.ndarray:
        return self.imagine_many([caption], [seed])[0]

    def imagine_many(self, captions: list[str], seeds: list[int]) -> list[np.ndarray]:
        if len(captions) != len(seeds):
            raise ImaginationError(f"sd15: {len(captions)} captions but {len(seeds)} seeds")
        out: list[np.ndarray] = []
        for i in range(0, len(captions), _BATCH):
            images = self.pipe(
                prompt=list(captions[i : i + _BATCH]),
                num_inference_steps=self.steps,
                guidance_scale=self.guidance,
                height=self.size,
                width=self.size,
                generator=[self._generator(s) for s in seeds[i : i + _BATCH]],
                output_type="np",
            ).images
            out.extend(_to_uint8(images))
        return out

    def inpaint(
        self, observation: np.ndarray, mask: np.ndarray, caption: str, seed: int = 0
    ) -> np.ndarray:
        obs = check_image(observation)
        m = check_mask(mask, obs.shape)
        if not m.any():
            return obs.copy()
        h, w = obs.shape[:2]
        side = (self.size, self.size)
        image = Image.fromarray(obs).resize(side, Image.BICUBIC)
        mask_image = Image.fromarray(m.astype(np.uint8) * 255).resize(side, Image.NEAREST)
        result = self.inpaint_pipe(
            prompt=caption,
            image=image,
            mask_image=mask_image,
            num_inference_steps=self.steps,
            guidance_scale=self.guidance,
            height=self.size,
            width=self.size,
            generator=self._generator(seed),
            output_type="np",
        ).images[0]
        redrawn = np.asarray(Image.fromarray(_to_uint8(result)).resize((w, h), Image.BICUBIC))
        return np.where(m[..., None], redrawn, obs)  # unmasked pixels stay exactly as observed

    def describe(self) -> dict[str, Any]:
        return {
            "backend": self.name,
            "path": self.path,
            "lora": self.lora,
            "inpaint_path": self.inpaint_path or "from text-to-image components",
            "steps": self.steps,
            "guidance": self.guidance,
            "size": self.size,
            "dtype": str(self.dtype).removeprefix("torch."),  # fp16 and fp32 images differ
        }
