"""``VistaObjectNav-v1``: RoboTHOR-style object-goal navigation in procedural apartments."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils.common import to_numpy as common_np
from mani_skill.utils.registration import register_env

from vista_mani.envs import conventions as conv
from vista_mani.envs.actions import ACTIONS, MOVE_AHEAD, STOP, AgentPose, action_index
from vista_mani.envs.camera_agent import CAMERA_LINK, JOINTS, VistaCameraAgent
from vista_mani.envs.episodes.io import EpisodeSet, load_split
from vista_mani.envs.episodes.schema import OBJECTNAV, start_pose, validate_episode
from vista_mani.envs.geometry import SceneGeometry, goal_field, min_target_pixels, scene_geometry
from vista_mani.envs.observation import DEPTH_SCALE, NAV_CAMERA, gps_compass
from vista_mani.envs.oracle import FollowerGoal, ShortestPathFollower, follower_goal
from vista_mani.envs.presets import Preset, get_preset
from vista_mani.envs.scene_builder import build_scene_actors
from vista_mani.envs.scenes.catalog import get_scene
from vista_mani.envs.scenes.spec import SceneSpec

INFO_KEYS: tuple[str, ...] = (
    "success",
    "fail",
    "stopped",
    "action_success",
    "distance_to_goal",
    "horizontal_distance",
    "target_visible",
    "target_pixels",
    "target_in_view",
    "agent_pose",
)
"""Per-step ``info`` keys every navigation task reports (the runner relies on them)."""
FLOAT_INFO_KEYS: tuple[str, ...] = ("agent_pose", "distance_to_goal", "horizontal_distance")
"""The ``info`` keys given as float32 tensors."""


class ObjectNavState:
    """Per parallel-env bookkeeping: pose, goal fields, the stop flag."""

    def __init__(self, episode: dict, scene: SceneSpec, geom: SceneGeometry, preset: Preset):
        self.episode = episode
        self.scene = scene
        self.geom = geom
        self.target_index = scene.instance_index(episode["target_instance_id"])
        self.pose = self.start = start_pose(episode, preset.initial_horizon)
        self.stopped = False
        self.action_success = True
        self.goal_field = goal_field(geom, self.target_index, preset.success_distance)
        tgt = scene.instances[self.target_index]
        samples = geom.target_samples(self.target_index)
        self.target_center = 0.5 * (samples.min(axis=0) + samples.max(axis=0))
        self.target_position = np.array(tgt.position, dtype=float)
        self._follower_goal: FollowerGoal | None = None

    def follower_goal(self, preset: Preset) -> FollowerGoal:
        if self._follower_goal is None:
            pos = self.episode["initial_position"]
            self._follower_goal = follower_goal(
                self.geom,
                self.target_index,
                preset.success_distance,
                float(pos["x"]),
                float(pos["y"]),
            )
        return self._follower_goal


def _fresh(d: dict) -> dict:
    """A copy of a nested dict of tensors that shares no tensor with ``d``."""
    return {k: _fresh(v) if isinstance(v, dict) else v.clone() for k, v in d.items()}


def sapien_cuda_available() -> bool:
    """Whether SAPIEN finds a CUDA device (for GPU simulation and rendering), whatever torch's
    build: a CPU-only torch on a GPU machine must not force the lavapipe CPU renderer."""
    try:
        sapien.Device("cuda")
    except RuntimeError:
        return False
    return True


@register_env("VistaObjectNav-v1")
class VistaObjectNavEnv(BaseEnv):
    """
    **Task Description:**
    A camera agent (0.88 m high, radius 0.18 m) must find an instance of a target category (one of the 12
    RoboTHOR categories) in a procedurally generated 1-4 room apartment and issue Stop next to it. Actions
    are RoboTHOR's: MoveAhead 0.25 m, RotateLeft/RotateRight 30 deg, LookUp/LookDown 30 deg (horizon in
    [-30, 60]), Stop. Motion is exact (teleport); a blocked MoveAhead does not move the agent and sets
    ``info["action_success"] = False``.

    **Observations** (ManiSkill's layout, batched tensors with a leading ``num_envs`` dimension;
    :func:`vista_mani.envs.observation.policy_observation` turns them into the flat dict policies
    see): ``sensor_data/nav_cam``: ``rgb`` uint8 (N, H, W, 3), ``depth`` int16 (N, H, W, 1)
    millimetres (0 = nothing in range); ``sensor_param/nav_cam``: ``intrinsic_cv``,
    ``extrinsic_cv``, ``cam2world_gl``; ``agent``: ``qpos`` / ``qvel`` of the camera agent's joints
    (x, y, yaw, tilt: the true pose, as ManiSkill's proprioception always is); ``extra``:
    ``horizon`` float32 (N,) degrees (+ = down), ``camera_pose`` float32 (N, 16) the row-major 4x4
    camera (OpenCV) -> body transform, ``gps_compass`` float32 (N, 3) [x, y, heading_rad] relative
    to the start pose in its frame (x forward, y left; habitat's sensor), ``last_action_success``
    bool (N,). ``privileged=True`` adds ``sensor_data/nav_cam/segmentation`` int16 (N, H, W, 1)
    (instance index + 1, 0 = background; not SAPIEN's actor ids) and ``target_mask`` bool
    (N, H, W, 1), and ``extra/agent_pose`` float32 (N, 5) [x, y, z, yaw_deg, horizon_deg] and
    ``extra/oracle_action`` int64 (N,) (the shortest-path follower's action). Strings are no
    tensors: the goal is in :attr:`current_episodes` (``object_type``; the language tasks add
    ``current_descriptions`` / ``current_instructions``). ``render_mode="rgb_array"`` shows a
    top-down view around the agent (:mod:`vista_mani.envs.conventions`).

    **Randomizations:**
    The episode (scene, target instance, start position on the 0.25 m lattice and yaw) comes from the
    episode data set of ``split``; ``reset(options={"episode": ep})`` plays a given episode, otherwise one
    is drawn from the split by the reset seed. The scene is rebuilt (reconfigured) only when it changes.
    A partial reset (``options["env_idx"]``, batched GPU envs) resets only the named sub-envs, each in
    the apartment it has (ManiSkill cannot rebuild one sub-scene).

    **Success Conditions:**
    The agent issued Stop, the horizontal distance from its vertical axis to the target's surface is
    < 1.0 m, and the target is visible: at least ``min_target_pixels`` target pixels in the final frame's
    segmentation (10 at 224x224, scaled with image area) and an unoccluded ray from the camera to the
    target (open3d). Any Stop ends the episode; the preset's step budget truncates it.
    """

    SUPPORTED_ROBOTS = ["vista_camera_agent"]
    SUPPORTED_OBS_MODES = ["rgb+depth+segmentation"]
    SUPPORTED_REWARD_MODES = ["sparse", "none"]
    agent: VistaCameraAgent

    TASK = OBJECTNAV
    STATE_CLASS = ObjectNavState
    """Per-episode bookkeeping (goal fields, pose); task subclasses swap in their own."""
    CAMERA_UID = NAV_CAMERA
    CAMERA_NEAR = 0.05
    CAMERA_FAR = 20.0
    AMBIENT_LIGHT = (0.45, 0.45, 0.45)
    DIRECTIONAL_LIGHTS: tuple[
        tuple[tuple[float, float, float], tuple[float, float, float]], ...
    ] = (
        ((0.3, 0.5, -1.0), (1.6, 1.55, 1.45)),
        ((-0.4, -0.2, -1.0), (0.6, 0.6, 0.65)),
    )
    """(direction, colour) of each directional light."""
    CONSTRUCTION_SEED = 2022
    """``BaseEnv.__init__`` builds a scene before the first ``reset()`` names an episode; the episode
    it shows is drawn with this seed, so constructing an env is deterministic (the first real reset
    replaces it)."""
    PARALLEL_SEED_STRIDE = 7919
    """Parallel env ``i`` draws its episode with ``seed + i * PARALLEL_SEED_STRIDE`` (a prime), so the
    envs of one batched reset play different episodes for one seed."""

    def __init__(
        self,
        *args,
        preset: str = "cow",
        split: str = "train",
        privileged: bool = False,
        width: int | None = None,
        height: int | None = None,
        robot_uids: str = "vista_camera_agent",
        control_mode: str | None = "discrete",
        episodes: list[dict] | None = None,
        **kwargs,
    ):
        self.preset = get_preset(preset).with_resolution(width, height)
        self.split = split
        self.privileged = bool(privileged)
        self.discrete = control_mode in (None, "discrete")
        self._episode_set = (
            None
            if episodes is None
            else EpisodeSet(split, self.TASK, list(episodes), "custom", "<kwargs>")
        )
        self._pending: dict[int, dict] | None = None
        """The episodes the running reset gives, by sub-env index."""
        self._loaded_scene_ids: list[str] | None = None
        self._states: list[ObjectNavState] = []
        self._frame: dict[str, torch.Tensor] | None = None
        self._seg_luts: list[torch.Tensor] = []
        self._intrinsics: torch.Tensor | None = None
        self.min_target_pixels = min_target_pixels(self.preset.width, self.preset.height)
        kwargs.setdefault("obs_mode", "rgb+depth+segmentation")
        cuda = sapien_cuda_available()
        n = int(kwargs.get("num_envs", 1) or 1)
        if n > 1 and not cuda and kwargs.get("sim_backend") in (None, "auto", "gpu", "physx_cuda"):
            raise ValueError(
                f"num_envs={n} needs a CUDA GPU (ManiSkill batches sub-scenes on its GPU "
                "simulation, physx_cuda) and SAPIEN finds none here; use num_envs=1, or parallel "
                "processes (vista-mani eval --workers N)"
            )
        if kwargs.get("render_backend") is None:  # SAPIEN's own view (a CPU torch build has none)
            kwargs["render_backend"] = "gpu" if cuda else "cpu"
        kwargs.setdefault("reward_mode", "sparse")
        super().__init__(
            *args,
            robot_uids=robot_uids,
            control_mode=None if self.discrete else control_mode,
            **kwargs,
        )
        if self.discrete:
            self.single_action_space = gym.spaces.Discrete(len(ACTIONS))
            self._orig_single_action_space = self.single_action_space
            self.action_space = (
                self.single_action_space
                if self.num_envs == 1
                else gym.spaces.MultiDiscrete([len(ACTIONS)] * self.num_envs)
            )

    # ------------------------------------------------------------ sensors
    @property
    def _default_sensor_configs(self):
        p = self.preset
        return [
            CameraConfig(
                self.CAMERA_UID,
                pose=sapien.Pose(),
                width=p.width,
                height=p.height,
                fov=math.radians(p.vfov_deg),
                near=self.CAMERA_NEAR,
                far=self.CAMERA_FAR,
                mount=self.agent.robot.links_map[CAMERA_LINK],
                shader_pack="minimal",
            )
        ]

    @property
    def _default_human_render_camera_configs(self):
        return CameraConfig(
            conv.RENDER_CAMERA_UID,
            pose=sapien.Pose(conv.render_camera_matrix()),
            width=conv.RENDER_SIZE,
            height=conv.RENDER_SIZE,
            fov=conv.render_camera_fov(),
            near=conv.RENDER_HEIGHT - conv.RENDER_CLIP_Z,
            far=conv.RENDER_HEIGHT + 1.0,
            mount=self.agent.robot.links_map["y_link"],
            shader_pack="minimal",
        )

    def render_rgb_array(self, camera_name: str | None = None):
        """The human render camera's top-down view, the agent drawn as a heading triangle."""
        img = super().render_rgb_array(camera_name)
        if img is None or camera_name not in (None, conv.RENDER_CAMERA_UID):
            return img
        if len(self._human_render_cameras) != 1:  # several views tiled: no single centre
            return img
        yaws = [s.pose.yaw for s in self._states]
        out = conv.draw_agent_marker(common_np(img), yaws)
        return torch.as_tensor(out, device=img.device) if isinstance(img, torch.Tensor) else out

    # ------------------------------------------------------------ episodes
    @property
    def episode_set(self) -> EpisodeSet:
        if self._episode_set is None:
            self._episode_set = load_split(self.split, task=self.TASK)
        return self._episode_set

    def _episodes_for_reset(
        self, seed, options: dict, env_idx: list[int] | None = None, keep_scenes: bool = False
    ) -> list[dict]:
        """One episode per sub-env of ``env_idx`` (all by default): ``options["episode"]`` or drawn
        by the seed; ``keep_scenes`` (a partial reset) draws each in its sub-env's loaded scene."""
        idx = list(range(self.num_envs)) if env_idx is None else env_idx
        ep = options.get("episode")
        if ep is not None:
            eps = list(ep) if isinstance(ep, (list, tuple)) else [ep]
        else:
            scenes = [self._loaded_scene_ids[i] for i in idx] if keep_scenes else None
            eps = conv.draw_episodes(
                self.episode_set.episodes,
                seed,
                idx,
                self.PARALLEL_SEED_STRIDE,
                scenes,
                self.num_envs,
            )
        if len(eps) != len(idx):
            raise ValueError(
                f"reset: options['episode'] has {len(eps)} episodes for {len(idx)} envs"
            )
        for e in eps:
            validate_episode(e)
        return eps

    def reset(self, seed=None, options=None):
        options = dict(options or {})
        conv.check_seed(seed, self.num_envs)
        idx = conv.reset_indices(options.get("env_idx"), self.num_envs)
        partial = sorted(idx) != list(range(self.num_envs))
        eps = self._episodes_for_reset(seed, options, idx, keep_scenes=partial)
        if partial:
            conv.check_partial_scenes(eps, idx, self._loaded_scene_ids)
        self._pending = dict(zip(idx, eps, strict=True))
        if not partial and [self._pending[i]["scene"] for i in range(self.num_envs)] != (
            self._loaded_scene_ids
        ):
            options["reconfigure"] = True
        options.pop("episode", None)
        if seed is not None and not np.iterable(seed):
            # seeds self.np_random, as gymnasium's contract expects
            gym.Env.reset(self, seed=int(seed))
        return super().reset(seed=seed, options=options)

    # ------------------------------------------------------------ lifecycle
    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())

    def _construction_episodes(self) -> dict[int, dict]:
        """``BaseEnv.__init__`` resets before our ``reset()`` ran: a fixed draw (deterministic)."""
        return dict(enumerate(self._episodes_for_reset(self.CONSTRUCTION_SEED, {})))

    def _load_scene(self, options: dict):
        if self._pending is None:
            self._pending = self._construction_episodes()
        eps = [self._pending[i] for i in range(self.num_envs)]  # a reconfigure resets all
        self._scenes = [get_scene(e["scene"]) for e in eps]
        self._seg_luts = build_scene_actors(self.scene, self._scenes)
        self._intrinsics = None
        self._loaded_scene_ids = [e["scene"] for e in eps]
        self._states, self._followers = [], []

    def _load_lighting(self, options: dict):
        self.scene.set_ambient_light(list(self.AMBIENT_LIGHT))
        for direction, color in self.DIRECTIONAL_LIGHTS:
            self.scene.add_directional_light(list(direction), list(color))

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        """New episodes for the sub-envs of ``env_idx`` only; the others keep theirs."""
        if self._pending is None:
            self._pending = self._construction_episodes()
        idx = conv.reset_indices(env_idx, self.num_envs)
        if len(self._states) != self.num_envs and sorted(idx) != list(range(self.num_envs)):
            raise RuntimeError(f"reset: partial reset {idx} of envs that never had episodes")
        states, followers = [], []
        for i in idx:
            scene = self._scenes[i]
            geom = scene_geometry(
                scene.to_json(), self.preset.agent_radius, self.preset.camera_height
            )
            states.append(self.STATE_CLASS(self._pending[i], scene, geom, self.preset))
            fol = ShortestPathFollower(
                geom,
                step_size=self.preset.step_size,
                rotate_deg=self.preset.rotate_deg,
                look_deg=self.preset.look_deg,
            )
            fol.reset()
            followers.append(fol)
        n = self.num_envs
        self._states = conv.replace_at(self._states or [None] * n, idx, states)
        self._followers = conv.replace_at(self._followers or [None] * n, idx, followers)
        self._teleport(None if sorted(idx) == list(range(n)) else idx)
        self._pending = None

    # ------------------------------------------------------------------- step
    def _teleport(self, env_idx: list[int] | None = None):
        """Set the agents' joints to their poses: all sub-envs, or only ``env_idx`` on a partial
        reset, where ManiSkill's GPU setters write just the rows of the scene's reset mask, in
        ascending sub-env order (``Articulation.qpos``'s setter), so they take only those rows."""
        rows = range(len(self._states)) if env_idx is None else sorted(env_idx)
        q = torch.tensor(
            [
                [s.pose.x, s.pose.y, math.radians(s.pose.yaw), math.radians(s.pose.horizon)]
                for s in (self._states[i] for i in rows)
            ],
            dtype=torch.float32,
            device=self.device,
        )
        self._frame = None  # rendered before the move
        self.agent.robot.set_qpos(q)
        if not self.discrete:  # the continuous controller must not pull the mast back
            self.agent.robot.set_qvel(torch.zeros_like(q))
            self.agent.controller.reset()
        if self.gpu_sim_enabled:
            self.scene._gpu_apply_all()
            self.scene.px.gpu_update_articulation_kinematics()
            self.scene._gpu_fetch_all()

    def _parse_actions(self, action) -> list[int]:
        if isinstance(action, torch.Tensor):
            action = action.detach().cpu().numpy()
        arr = np.asarray(action).reshape(-1)
        if arr.size != self.num_envs:
            raise ValueError(
                f"step: expected {self.num_envs} action(s), got {arr.size}: {action!r}"
            )
        return [action_index(a.item() if hasattr(a, "item") else a) for a in arr]

    def _step_action(self, action):
        if not self.discrete:
            return super()._step_action(action)
        acts = self._parse_actions(action)
        for s, a in zip(self._states, acts, strict=False):
            if s.stopped:
                s.action_success = False
                continue
            new = self.preset.next_pose(s.pose, a)
            if a == MOVE_AHEAD:
                ok = s.geom.move_allowed(s.pose.x, s.pose.y, new.x, new.y)
                s.action_success = ok
                if ok:
                    s.pose = new
            elif a == STOP:
                s.stopped = True
                s.action_success = True
            else:
                s.action_success = new != s.pose
                s.pose = new
        self._teleport()
        return torch.as_tensor(acts, device=self.device)

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        truncated = self._elapsed_steps >= self.preset.max_steps
        return obs, reward, terminated, truncated, info

    # ---------------------------------------------------------------- evaluate
    def _render(self) -> dict[str, torch.Tensor]:
        """The nav camera's raw frame now: ``rgb``, ``depth`` (int16 mm, (N, H, W, 1)) and
        ``segmentation`` (N, H, W) int32 instance index + 1 (0 = background)."""
        data = self._get_obs_sensor_data()[self.CAMERA_UID]
        seg_raw = data["segmentation"][..., 0].long()
        if len(self._seg_luts) == 1:
            lut = self._seg_luts[0]
            seg = lut[seg_raw.clamp(0, len(lut) - 1)]
        else:
            seg = torch.stack(
                [lut[seg_raw[i].clamp(0, len(lut) - 1)] for i, lut in enumerate(self._seg_luts)]
            )
        return {"rgb": data["rgb"], "depth": data["depth"], "segmentation": seg.int()}

    def render_frame(self) -> dict[str, torch.Tensor]:
        """The camera's frame now, per parallel env: ``rgb``, ``depth`` (m), ``segmentation``
        (instance index + 1, 0 = background) and ``intrinsics``."""
        f = self._render()
        if self._intrinsics is None:  # fixed per reconfiguration
            self._intrinsics = self.get_sensor_params()[self.CAMERA_UID]["intrinsic_cv"].float()
        return {
            "rgb": f["rgb"],
            "depth": f["depth"][..., 0].float() / DEPTH_SCALE,
            "segmentation": f["segmentation"],
            "intrinsics": self._intrinsics,
        }

    def evaluate(self) -> dict[str, Any]:
        self._frame = self._render()
        out = {k: [] for k in INFO_KEYS}
        # every sub-env's target pixel count in one device -> host copy (not one sync per env)
        counts = self._target_mask(self._frame["segmentation"]).sum((1, 2)).tolist()
        for s, pixels in zip(self._states, counts, strict=True):
            in_view = pixels >= self.min_target_pixels
            hd = s.geom.horizontal_distance(s.target_index, s.pose.x, s.pose.y)
            visible = in_view and s.geom.line_of_sight(s.target_index, self._eye(s))
            success = s.stopped and hd < self.preset.success_distance and visible
            out["success"].append(success)
            out["fail"].append(s.stopped and not success)
            out["stopped"].append(s.stopped)
            out["action_success"].append(s.action_success)
            out["distance_to_goal"].append(s.geom.lookup(s.goal_field, s.pose.x, s.pose.y))
            out["horizontal_distance"].append(hd)
            out["target_visible"].append(visible)
            out["target_pixels"].append(pixels)
            out["target_in_view"].append(in_view)
            out["agent_pose"].append(s.pose.as_list())
        return self._info_tensors(out)

    def _info_tensors(self, out: dict[str, list]) -> dict[str, torch.Tensor]:
        """Per-env ``info`` lists as tensors on the env's device (:data:`FLOAT_INFO_KEYS` as float32)."""
        info = {k: torch.tensor(v, device=self.device) for k, v in out.items()}
        for k in FLOAT_INFO_KEYS:
            info[k] = info[k].float()
        return info

    def _eye(self, s: ObjectNavState) -> np.ndarray:
        return np.array([s.pose.x, s.pose.y, self.preset.camera_height])

    # -------------------------------------------------------------- observe
    def camera_to_body(self, horizon_deg: float) -> np.ndarray:
        """OpenCV camera frame (x right, y down, z forward) -> body frame (x fwd, y left, z up)."""
        h = math.radians(horizon_deg)
        fwd = np.array([math.cos(h), 0.0, -math.sin(h)])
        down = np.array([math.sin(h), 0.0, math.cos(h)]) * -1.0
        right = np.array([0.0, -1.0, 0.0])
        m = np.eye(4, dtype=np.float32)
        m[:3, 0], m[:3, 1], m[:3, 2] = right, down, fwd
        m[:3, 3] = (0.0, 0.0, self.preset.camera_height)
        return m

    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        """``extra``: horizon, camera pose, GPS + compass, last action's success; privileged: the
        true pose and the follower's action. Each (N,) or (N, d), so ManiSkill can flatten it."""
        dev, st = self.device, self._states
        extra = {
            "horizon": torch.tensor([s.pose.horizon for s in st], dtype=torch.float32, device=dev),
            "camera_pose": torch.tensor(
                np.stack([self.camera_to_body(s.pose.horizon).reshape(16) for s in st]), device=dev
            ),
            "gps_compass": torch.tensor(
                np.stack([gps_compass(s.start, s.pose) for s in st]), device=dev
            ),
            "last_action_success": torch.tensor([bool(s.action_success) for s in st], device=dev),
        }
        if self.privileged:
            extra["agent_pose"] = info["agent_pose"].clone()
            extra["oracle_action"] = torch.tensor(
                self.oracle_actions(info), dtype=torch.int64, device=dev
            )
        return extra

    def _target_mask(self, seg: torch.Tensor) -> torch.Tensor:
        """(N, H, W) bool: the pixels of each sub-env's target instance."""
        tgt = torch.tensor([s.target_index + 1 for s in self._states], device=seg.device)
        return seg == tgt[:, None, None]

    def _get_obs_with_sensor_data(self, info: dict, apply_texture_transforms: bool = True) -> dict:
        """ManiSkill's layout, the camera data from the frame :meth:`evaluate` rendered (fresh
        tensors every call: callers keep what they are given, gymnasium's contract)."""
        if self._frame is None:  # moved since (teleport): render now
            self._frame = self._render()
        f = self._frame
        cam = {"rgb": f["rgb"].clone(), "depth": f["depth"].clone()}
        if self.privileged:
            seg = f["segmentation"]
            cam["segmentation"] = seg.to(torch.int16)[..., None]
            cam["target_mask"] = self._target_mask(seg)[..., None]
        return {
            "agent": _fresh(self._get_obs_agent()),  # ManiSkill caches some of these tensors
            "extra": self._get_obs_extra(info),
            "sensor_param": _fresh(self.get_sensor_params()),
            "sensor_data": {self.CAMERA_UID: cam},
        }

    def oracle_actions(self, info: dict) -> list[int]:
        """The shortest-path follower's next action per env (privileged)."""
        acts = []
        # compared on the tensors (float32, as per element before), then one copy to the host
        seen = (
            info["target_visible"] & (info["horizontal_distance"] < self.preset.success_distance)
        ).tolist()
        for s, fol, visible in zip(self._states, self._followers, seen, strict=False):
            if s.stopped:
                acts.append(STOP)
                continue
            acts.append(fol.act(s.follower_goal(self.preset), s.pose, visible))
        return acts

    # --------------------------------------------------------------- public
    @property
    def current_episodes(self) -> list[dict]:
        return [s.episode for s in self._states]

    @property
    def episode_states(self) -> list[ObjectNavState]:
        """Each parallel env's episode bookkeeping (privileged: true pose, scene, geometry)."""
        return self._states

    def teleport(self, poses: list[AgentPose]) -> None:
        """Put each parallel env's agent at ``poses`` (privileged, for data generators and tests; not
        a step: no action is taken and no step is counted)."""
        for s, pose in zip(self._states, poses, strict=True):
            s.pose = pose
        self._teleport()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return JOINTS
