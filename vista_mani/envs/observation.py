"""The flat per-env observation a policy sees, from the env's ManiSkill-layout observation.

The envs return ManiSkill's layout (``sensor_data/nav_cam/{rgb, depth, segmentation}``,
``sensor_param/nav_cam/{intrinsic_cv, ...}``, ``agent``, ``extra``) so that ManiSkill's wrappers work;
policies keep seeing one flat dict per episode. :func:`policy_observation` converts either layout
(the older flat one too), batched torch tensors straight from the env or numpy arrays from
``CPUGymWrapper`` (which drops the batch dimension and turns 1-element arrays into Python scalars),
with values bit-identical to the flat observation the envs returned before (depth: the int16
millimetres divided by 1000 in float32, as the env did). Pure numpy (no simulator import): runners
import it without SAPIEN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from vista_mani.envs.actions import AgentPose

NAV_CAMERA = "nav_cam"
"""The uid of the navigation camera in ``sensor_data`` / ``sensor_param``."""
DEPTH_SCALE = 1000.0
"""``sensor_data`` depth is int16 millimetres (ManiSkill's native format); policies get metres."""


def _is_tensor(v: Any) -> bool:
    return hasattr(v, "detach") and hasattr(v, "cpu")


def _np(v: Any) -> Any:
    """A torch tensor as a numpy array (on the CPU); anything else unchanged."""
    return v.detach().cpu().numpy() if _is_tensor(v) else v


def _ndim(v: Any) -> int:
    """Dimensions without copying a (GPU) tensor to the host."""
    return len(v.shape) if hasattr(v, "shape") else np.ndim(v)


def _pick(v: Any, index: int, batched: bool) -> Any:
    """Env ``index``'s value; a tensor is indexed before its copy to the host, so each env of a
    GPU batch copies its own slice, not the whole batch."""
    if not batched:
        return _np(v)
    return _np(v[index]) if _is_tensor(v) else np.asarray(v)[index]


def _scalar(v: Any, index: int, batched: bool, kind: type) -> Any:
    x = _pick(v, index, batched)
    return kind(np.asarray(x).reshape(()).item())


def _depth_metres(depth: Any, index: int, batched: bool) -> np.ndarray:
    if hasattr(depth, "detach"):  # torch: divide where the env did, bit for bit
        d = depth[index] if batched else depth
        if d.dtype.is_floating_point:
            raise ValueError(f"sensor_data/{NAV_CAMERA}/depth: expected int16 mm, got {d.dtype}")
        return (d[..., 0].float() / DEPTH_SCALE).cpu().numpy()
    d = np.asarray(_pick(depth, index, batched))
    if d.dtype.kind == "f":
        raise ValueError(f"sensor_data/{NAV_CAMERA}/depth: expected int16 mm, got {d.dtype}")
    return d[..., 0].astype(np.float32) / np.float32(DEPTH_SCALE)


def _from_maniskill(obs: Mapping, index: int) -> dict[str, Any]:
    cam = obs["sensor_data"][NAV_CAMERA]
    param = obs["sensor_param"][NAV_CAMERA]
    extra = obs.get("extra", {})
    batched = _ndim(cam["rgb"]) == 4
    out: dict[str, Any] = {
        "rgb": np.asarray(_pick(cam["rgb"], index, batched)),
        "depth": _depth_metres(cam["depth"], index, batched),
        "intrinsics": np.asarray(_pick(param["intrinsic_cv"], index, batched), dtype=np.float32),
        "camera_pose": np.asarray(_pick(extra["camera_pose"], index, batched)).reshape(4, 4),
        "horizon": _scalar(extra["horizon"], index, batched, float),
    }
    if "gps_compass" in extra:
        out["gps_compass"] = np.asarray(_pick(extra["gps_compass"], index, batched), np.float32)
    if "last_action_success" in extra:
        out["last_action_success"] = _scalar(extra["last_action_success"], index, batched, bool)
    if "segmentation" in cam:
        seg = np.asarray(_pick(cam["segmentation"], index, batched))
        out["segmentation"] = seg[..., 0].astype(np.int32)
    if "target_mask" in cam:
        out["target_mask"] = np.asarray(_pick(cam["target_mask"], index, batched))[..., 0]
    if "agent_pose" in extra:
        out["agent_pose"] = np.asarray(_pick(extra["agent_pose"], index, batched))
    if "oracle_action" in extra:
        out["oracle_action"] = _scalar(extra["oracle_action"], index, batched, int)
    return out


def _from_flat(obs: Mapping, index: int) -> dict[str, Any]:
    batched = _ndim(obs["rgb"]) == 4
    out: dict[str, Any] = {}
    for k, v in obs.items():
        if k in ("horizon",):
            out[k] = _scalar(v, index, batched, float)
        elif k == "oracle_action":
            out[k] = _scalar(v, index, batched, int)
        elif k == "last_action_success":
            out[k] = _scalar(v, index, batched, bool)
        else:
            x = _pick(v, index, batched)
            out[k] = x if isinstance(x, (str, int, float, bool)) else np.asarray(x)
    return out


def policy_observation(obs: Mapping, index: int = 0) -> dict[str, Any]:
    """Env ``index``'s flat observation: ``rgb`` uint8 (H, W, 3), ``depth`` float32 (H, W) metres
    (0 = nothing in range), ``intrinsics`` float32 (3, 3), ``camera_pose`` float32 (4, 4) camera
    (OpenCV) -> body, ``horizon`` float (deg, + = down); ``gps_compass`` float32 [x, y, heading_rad]
    and ``last_action_success`` bool when the env gives them; privileged envs add ``segmentation``
    int32 (H, W) instance index + 1, ``target_mask`` bool (H, W), ``agent_pose`` float32
    [x, y, z, yaw_deg, horizon_deg] and ``oracle_action`` int. ``obs`` is the ManiSkill layout
    (detected by ``sensor_data``) or the older flat dict; batched (leading num_envs dim) or not.
    Other keys of a flat dict pass through."""
    if "sensor_data" in obs:
        return _from_maniskill(obs, index)
    return _from_flat(obs, index)


def gps_compass(start: AgentPose, pose: AgentPose) -> np.ndarray:
    """Habitat's GPS + compass: the agent's floor position and heading relative to its start pose,
    in the start's frame (x forward, y left; heading in radians, + = turned left, in [-pi, pi))."""
    x0, y0, yaw0 = start.x, start.y, start.yaw
    x, y, yaw = pose.x, pose.y, pose.yaw
    c, s = math.cos(math.radians(yaw0)), math.sin(math.radians(yaw0))
    dx, dy = x - x0, y - y0
    heading = (math.radians(yaw - yaw0) + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([c * dx + s * dy, -s * dx + c * dy, heading], dtype=np.float32)
