"""Qwen2-VL as VISTA's dynamic captioner: it looks at the current view and names the room and objects.

VISTA re-captions the scene as it explores so that imagination is conditioned on what the robot
actually sees; this captioner does that with a local Qwen2-VL checkpoint (nothing is downloaded).
The static caption needs no VLM: it is a fixed template over the goal text, so it is free and
deterministic. Decoding is greedy, so a (goal, image) pair always gets the same caption.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
from transformers import Qwen2VLProcessor

from vista_mani.agents.vista.captions.base import Captioner

PROMPT = (
    "You are helping a robot find {goal}. Describe this view in one short phrase in the form "
    "'a <room> with a <object> and a <object>'."
)


class CaptionerError(ValueError):
    """A captioner option or model path that cannot be used."""


class ImageOnlyQwen2VLProcessor(Qwen2VLProcessor):
    """Qwen2-VL's processor without its video sub-processor.

    In transformers 5 the stock processor requires a video processor, and every video processor
    (even ``video_processor=None`` fails the class check) needs torchvision. Captions only need
    images, so dropping the ``video_processor`` argument lets the rest of the real processor (chat
    template, image-token expansion, PIL image processor fallback) run without torchvision; the
    base class only touches the video processor when videos are passed.
    """

    def __init__(
        self,
        image_processor: Any = None,
        tokenizer: Any = None,
        chat_template: str | None = None,
        **kwargs: Any,
    ):
        super().__init__(
            image_processor=image_processor,
            tokenizer=tokenizer,
            chat_template=chat_template,
            **kwargs,
        )


class QwenVLCaptioner(Captioner):
    """Dynamic captions from Qwen2-VL (``Qwen2VLForConditionalGeneration``) at ``path``.

    ``empty_outputs`` counts the views for which the model produced no text; those calls return
    the static caption instead, and the counter makes that fallback visible in results.
    """

    name = "qwen2vl"

    def __init__(
        self,
        path: str | None = None,
        max_new_tokens: int | str = 24,
        device: str | None = None,
    ):
        import torch
        from transformers import Qwen2VLForConditionalGeneration

        if path is None or not str(path).strip():
            raise CaptionerError("qwen2vl: option path (a local Qwen2-VL folder) is required")
        self.path = str(path)
        try:
            self.max_new_tokens = int(max_new_tokens)
        except (TypeError, ValueError) as e:
            raise CaptionerError(f"qwen2vl: option max_new_tokens={max_new_tokens!r}") from e
        if self.max_new_tokens < 1:
            raise CaptionerError(f"qwen2vl: option max_new_tokens={max_new_tokens!r} must be >= 1")
        self.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        if not (Path(self.path) / "config.json").is_file():
            raise CaptionerError(f"qwen2vl: option path={self.path!r}: no config.json there")
        try:
            self.processor = ImageOnlyQwen2VLProcessor.from_pretrained(
                self.path, local_files_only=True
            )
            self.model = Qwen2VLForConditionalGeneration.from_pretrained(
                self.path, local_files_only=True
            )
        except Exception as e:  # transformers raises OSError, ValueError, ... for bad folders
            raise CaptionerError(f"qwen2vl: cannot load option path={self.path!r}: {e}") from e
        self.model.to(self.device).eval()
        self.empty_outputs = 0

    def static(self, goal: str) -> str:
        """``"a room with <goal>"`` (no model needed); the goal keeps its own article, or gets one."""
        from vista_mani.agents.vista.captions.template import with_article

        return f"a room with {with_article(goal)}"

    def dynamic(self, goal: str, image: np.ndarray) -> str:
        import torch
        from PIL import Image

        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise CaptionerError(
                f"qwen2vl: expected an (H, W, 3) uint8 image, got {img.shape} {img.dtype}"
            )
        messages = [
            {
                "role": "user",
                "content": [
                    {"type": "image"},
                    {"type": "text", "text": PROMPT.format(goal=goal)},
                ],
            }
        ]
        text = self.processor.apply_chat_template(
            messages, tokenize=False, add_generation_prompt=True
        )
        inputs = self.processor(text=[text], images=[Image.fromarray(img)], return_tensors="pt").to(
            self.device
        )
        with torch.inference_mode():
            out = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False)
        new_tokens = out[:, inputs["input_ids"].shape[1] :]  # the prompt is echoed first
        caption = self.processor.batch_decode(new_tokens, skip_special_tokens=True)[0]
        caption = re.sub(r"\s+", " ", caption).strip()
        if not caption:
            self.empty_outputs += 1
            return self.static(goal)
        return caption

    def describe(self) -> dict[str, Any]:
        return {
            "captioner": self.name,
            "path": self.path,
            "max_new_tokens": self.max_new_tokens,
            "empty_outputs": self.empty_outputs,
        }
