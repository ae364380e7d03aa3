"""Frozen evaluation presets (SPEC §3). A result is only comparable with results of the same preset."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace


@dataclass(frozen=True)
class Preset:
    """Camera, horizon and budget settings of one published protocol. ``vfov_deg`` is vertical FOV."""

    name: str
    width: int
    height: int
    vfov_deg: float
    max_steps: int
    initial_horizon: float
    step_size: float = 0.25
    rotate_deg: float = 30.0
    look_deg: float = 30.0
    camera_height: float = 0.88
    agent_radius: float = 0.18
    success_distance: float = 1.0
    description: str = ""

    @property
    def hfov_deg(self) -> float:
        v = math.radians(self.vfov_deg)
        return math.degrees(2 * math.atan(math.tan(v / 2) * self.width / self.height))

    def with_resolution(self, width: int | None, height: int | None) -> Preset:
        """Same protocol at another resolution: keeps the aspect ratio's horizontal FOV semantics."""
        if width is None and height is None:
            return self
        w = int(width if width is not None else self.width)
        h = int(height if height is not None else self.height)
        if w <= 0 or h <= 0:
            raise ValueError(f"resolution: width and height must be > 0, got {w}x{h}")
        return replace(self, width=w, height=h)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hfov_deg"] = round(self.hfov_deg, 4)
        return d


PRESETS: dict[str, Preset] = {
    "cow": Preset(
        name="cow",
        width=224,
        height=224,
        vfov_deg=90.0,
        max_steps=250,
        initial_horizon=0.0,
        description="CoWs/Pasture protocol: 90 deg FOV square image (CoW used 672x672; default here "
        "224x224), 250 steps, initial horizon 0",
    ),
    "challenge": Preset(
        name="challenge",
        width=640,
        height=480,
        vfov_deg=63.45,
        max_steps=500,
        initial_horizon=30.0,
        description="RoboTHOR 2021 challenge: 640x480, 79 deg horizontal FOV, 500 steps, "
        "initial horizon 30 deg (looking down)",
    ),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"preset {name!r} is not one of {sorted(PRESETS)}") from None
