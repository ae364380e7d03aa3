"""Frozen evaluation presets (SPEC §3). A result is only comparable with results of the same preset."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from vista_mani.envs.actions import AgentPose, next_pose
from vista_mani.envs.episodes.schema import OBJECTNAV_SUCCESS_DISTANCE

CAMERA_HEIGHT = 0.88
"""The camera's height above the floor (m): RoboTHOR's LoCoBot camera."""
AGENT_RADIUS = 0.18
"""The agent's radius (m) for collisions and navigability."""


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
    camera_height: float = CAMERA_HEIGHT
    agent_radius: float = AGENT_RADIUS
    success_distance: float = OBJECTNAV_SUCCESS_DISTANCE
    description: str = ""

    @property
    def hfov_deg(self) -> float:
        v = math.radians(self.vfov_deg)
        return math.degrees(2 * math.atan(math.tan(v / 2) * self.width / self.height))

    def next_pose(self, pose: AgentPose, action: int) -> AgentPose:
        """The pose ``action`` tries to reach with this preset's step and turn sizes (collision
        checking is the caller's job, see :func:`vista_mani.envs.actions.next_pose`)."""
        return next_pose(
            pose,
            action,
            step_size=self.step_size,
            rotate_deg=self.rotate_deg,
            look_deg=self.look_deg,
        )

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
