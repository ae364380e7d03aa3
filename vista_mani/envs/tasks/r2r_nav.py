"""``VistaR2R-v1``: Room-to-Room-style route-instruction navigation in procedural apartments."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from mani_skill.utils.registration import register_env

from vista_mani.envs.actions import STOP
from vista_mani.envs.episodes.schema import (
    R2R,
    R2R_SUCCESS_DISTANCE,
    start_pose,
    validate_r2r_episode,
)
from vista_mani.envs.geometry import SceneGeometry
from vista_mani.envs.presets import Preset
from vista_mani.envs.r2r_goal import goal_geometry, oracle_action
from vista_mani.envs.scenes.spec import SceneSpec
from vista_mani.envs.tasks.object_nav import INFO_KEYS, VistaObjectNavEnv


class R2RState:
    """Per parallel-env bookkeeping for an R2R episode: pose, the goal geometry, the stop flag."""

    target_index = -1  # no target instance

    def __init__(self, episode: dict, scene: SceneSpec, geom: SceneGeometry, preset: Preset):
        self.episode = episode
        self.scene = scene
        self.geom = geom
        self.pose = self.start = start_pose(episode, preset.initial_horizon)
        self.stopped = False
        self.action_success = True
        self.goal = goal_geometry(geom, episode)
        self.goal_position = np.array(episode["goal_position"], dtype=float)

    def distance_to_goal(self) -> float:
        return self.goal.distance(self.geom, self.pose.x, self.pose.y)

    def floor_distance(self) -> float:
        return float(
            math.hypot(self.pose.x - self.goal_position[0], self.pose.y - self.goal_position[1])
        )


@register_env("VistaR2R-v1")
class VistaR2REnv(VistaObjectNavEnv):
    """
    **Task Description:**
    Room-to-Room-style instruction following. A camera agent (0.88 m high, radius 0.18 m) starts in one
    room of a procedurally generated apartment and must follow a natural-language route instruction
    (rooms, doorways, turns, landmarks: "Leave the bedroom and turn left. Walk past the blue sofa and stop
    beside the kitchen counter.") through at least two rooms to a goal 5-20 m away along the floor, then
    issue Stop. The instruction is the episode's ``instruction`` (the first of its three
    ``instructions``); the evaluation runner gives it to the policy in ``TaskSpec.instruction`` and in
    every observation. Actions, motion model, observations and presets are those of
    ``VistaObjectNav-v1``; ``privileged=True`` adds the true pose, the segmentation, an all-False
    ``target_mask`` (there is no target object) and ``oracle_action``: a follower that tracks the
    episode's ``reference_path`` (a travel-time field along its corridor) and stops within 0.5 m of the
    goal.

    **Randomizations:**
    The episode (scene, start on the 0.25 m lattice, start yaw, goal, reference path, instructions) comes
    from the R2R data set of ``split`` (:data:`~vista_mani.envs.episodes.schema.R2R_SPLITS`:
    ``train``, ``val_seen``, ``val_unseen`` (default), ``val_unseen_phrasing`` (val_unseen's routes,
    held-out wording), ``test``, ``mini``; an unknown name fails when the file is loaded, listing the
    available splits); ``reset(options={"episode": ep})`` plays a given episode, otherwise one is
    drawn from the split by the reset seed. The scene is rebuilt only when it changes.

    **Success Conditions:**
    The agent issued Stop and its geodesic distance to the goal point (``info["distance_to_goal"]``:
    fast-marching distance on the navigation grid, inf if unreachable) is < 3.0 m (strict). Any Stop
    ends the episode; the preset's step budget truncates it. ``info`` has the ObjectNav keys;
    ``horizontal_distance`` is the Euclidean floor distance to the goal point, ``target_visible`` and
    ``target_in_view`` are False and ``target_pixels`` 0.
    """

    TASK = R2R
    STATE_CLASS = R2RState

    def __init__(self, *args, split: str = "val_unseen", **kwargs):
        super().__init__(*args, split=split, **kwargs)

    def _episodes_for_reset(self, seed, options: dict, *args, **kwargs) -> list[dict]:
        eps = super()._episodes_for_reset(seed, options, *args, **kwargs)
        for e in eps:
            validate_r2r_episode(e)
        return eps

    def evaluate(self) -> dict[str, Any]:
        self._frame = self._render()
        out: dict[str, list] = {k: [] for k in INFO_KEYS}
        for s in self._states:
            distance = s.distance_to_goal()
            success = s.stopped and distance < R2R_SUCCESS_DISTANCE
            out["success"].append(success)
            out["fail"].append(s.stopped and not success)
            out["stopped"].append(s.stopped)
            out["action_success"].append(s.action_success)
            out["distance_to_goal"].append(distance)
            out["horizontal_distance"].append(s.floor_distance())
            out["target_visible"].append(False)
            out["target_pixels"].append(0)
            out["target_in_view"].append(False)
            out["agent_pose"].append(s.pose.as_list())
        return self._info_tensors(out)

    def _target_mask(self, seg: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(seg, dtype=torch.bool)  # no target object

    def oracle_actions(self, info: dict) -> list[int]:
        """The reference-path follower's next action per env (privileged)."""
        acts = []
        for s, fol in zip(self._states, self._followers, strict=False):
            if s.stopped:
                acts.append(STOP)
                continue
            acts.append(oracle_action(s.geom, fol, s.goal, s.pose))
        return acts

    @property
    def current_instructions(self) -> list[str]:
        """The instruction of each parallel env's episode."""
        return [str(s.episode["instruction"]) for s in self._states]
