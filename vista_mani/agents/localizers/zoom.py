"""A second look at the centre of the frame at twice the resolution, for goals seen from afar.

Why: the localizer sees the 224 px observation area-resized to 112 px and answers on a 56 x 56 grid,
so a mug or an alarm clock across the room is one or two output cells and falls below its class
threshold. The centre of the frame, cropped at half the width and height and fed to the same network
at its native input size, shows that part of the scene at twice the scale: far objects look like the
nearer ones the network was trained on. The two probability maps are combined by their maximum over
the crop, so the zoomed look can only add detections (the goal map's 3-D consistency and the agent's
close-up verification still decide what becomes a target). Cost: one more forward pass per frame.

VISTA has it on (option ``zoom``); ``cow`` has it with ``localizer=learned_zoom``. Chosen on 144
repainted held-out TRAIN episodes (``python -m vista_mani.offline.heldout --per-apartment 12
--episode 4 5 --repaint FILE``; ``runs/h14/rp144_*``): VISTA SR 88.9 -> 91.7, 8 won, 4 lost; its
timeouts after a goal seen from afar went 7 -> 0, its wrong-place stops 8 -> 11. A depth gate
(the zoomed look only at pixels >= 1.5 m, beyond the close look a Stop needs) scored 92.4 there
(wrong-place stops 7, timeouts 3) and tied on 72 fresh held-out episodes (``--episode 6``: 94.4
both); it was not kept (docs/results.md says why).
"""

from __future__ import annotations

import numpy as np

ZOOM_FRACTION = 0.5
"""The crop's side as a share of the frame's: the central half, i.e. a 2x zoom."""


def centre_box(h: int, w: int, fraction: float = ZOOM_FRACTION) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1) of the central crop of an (h, w) frame, ``fraction`` of each side."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"zoom fraction={fraction}: must be in (0, 1]")
    ch, cw = max(1, round(h * fraction)), max(1, round(w * fraction))
    y0, x0 = (h - ch) // 2, (w - cw) // 2
    return y0, y0 + ch, x0, x0 + cw


def merge_zoomed(
    full: np.ndarray, zoomed: np.ndarray, box: tuple[int, int, int, int]
) -> np.ndarray:
    """``full`` (H, W) with the crop's area replaced by the maximum of both looks; ``zoomed`` is the
    crop's map at the crop's resolution."""
    y0, y1, x0, x1 = box
    if zoomed.shape != (y1 - y0, x1 - x0):
        raise ValueError(f"zoomed map {zoomed.shape} does not match the crop {(y1 - y0, x1 - x0)}")
    out = np.array(full, dtype=np.float32, copy=True)
    out[y0:y1, x0:x1] = np.maximum(out[y0:y1, x0:x1], zoomed)
    return out
