"""What ``--video`` shows of a VISTA step: the imagined and inpainted images, A_t, and the text."""

from __future__ import annotations

import numpy as np


def overlay_panels(
    alignment, attention: np.ndarray | None, attention_text: str, caption: str, trace: list[dict]
) -> tuple[list[tuple[str, np.ndarray]], list[str]]:
    """The last decision's images (I_SD, I_inpaint, A_t) and seven lines of text (a fixed layout,
    so every video frame has one size; before the first step the panels are blank)."""
    blank = np.zeros((32, 32, 3), np.uint8)
    imagined = alignment.imagined if alignment is not None else None
    inpainted = alignment.inpainted if alignment is not None else None
    panels: list[tuple[str, np.ndarray]] = [
        ("I_SD", imagined if imagined is not None else blank),
        ("I_inpaint", inpainted if inpainted is not None else blank),
        ("A_t", attention if attention is not None else blank),
    ]
    r = trace[-1] if trace else {}
    lines = [
        f"mode {r.get('mode')} u={r.get('u')} s={r.get('s')} | {r.get('agent_mode')}",
        f"caption: {caption}" if caption else "caption: -",
        attention_text,
    ]
    if r.get("reasoning"):
        lines += [ln for ln in r["reasoning"].splitlines()]
    return panels, (lines + [""] * 7)[:7]
