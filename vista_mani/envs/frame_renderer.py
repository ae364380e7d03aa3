"""Render a scene at arbitrary lattice poses through the real environment (for training data).

Data generators (the learned localizer's frames, the imagination data) need exactly the images an agent
sees, plus the instance segmentation as exact masks. This drives one privileged ``VistaObjectNav-v1``
env: reset into an episode's scene, teleport the camera, render. It is privileged by construction and
is never given to a policy.
"""

from __future__ import annotations

import os

import numpy as np


class FrameRenderer:
    """One privileged env; frames at arbitrary poses via the env's own teleport + render."""

    def __init__(self, preset: str):
        os.environ.setdefault("LP_NUM_THREADS", "1")
        import gymnasium as gym

        import vista_mani.envs  # noqa: F401  (registers the env)

        self.env = gym.make("VistaObjectNav-v1", preset=preset, privileged=True)
        self.u = self.env.unwrapped

    def load(self, episode: dict):
        """Reset into ``episode``'s scene; returns the env's per-episode state (scene, geometry)."""
        self.env.reset(options={"episode": episode})
        return self.u.episode_states[0]

    def render_frame(self, pose) -> dict[str, np.ndarray]:
        """``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres, ``seg`` (H, W) instance index + 1."""
        self.u.teleport([pose])
        f = self.u.render_frame()
        return {
            "rgb": f["rgb"][0].cpu().numpy(),
            "depth": f["depth"][0].cpu().numpy().astype(np.float32),
            "seg": f["segmentation"][0].cpu().numpy(),
        }

    def render(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """(rgb, seg) only."""
        f = self.render_frame(pose)
        return f["rgb"], f["seg"]

    def close(self) -> None:
        self.env.close()
