"""The captioner interface: what VISTA feeds its imagination module.

A captioner turns the goal (and, in dynamic mode, the current view) into one short caption in the style
the imagination data uses, e.g. "a kitchen with a chestnut counter and a red mug".
"""

from __future__ import annotations

import numpy as np


class Captioner:
    """Base class. ``static`` captions come from the goal text alone; ``dynamic`` ones also look at
    the current observation (an (H, W, 3) uint8 RGB image)."""

    name: str = "base"

    def static(self, goal: str) -> str:
        raise NotImplementedError

    def dynamic(self, goal: str, image: np.ndarray) -> str:
        raise NotImplementedError
