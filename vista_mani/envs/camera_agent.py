"""A massless camera "robot": prismatic x, prismatic y, continuous yaw and a revolute camera tilt.

SPEC §2: ManiSkill's ``robot_uids="none"`` lacks an action space and breaks RecordEpisode /
ManiSkillVectorEnv, so the navigation agent is a tiny articulation generated as URDF. The discrete tasks
*teleport* it (set qpos) each step, which gives exact, deterministic motion; the ``pd_joint_pos``
controller stays available for continuous use. The body has no visual or collision shapes, so it never
shows in its own camera and never touches the scene.
"""

from __future__ import annotations

import os
from pathlib import Path

from mani_skill.agents.base_agent import BaseAgent
from mani_skill.agents.controllers import PDJointPosControllerConfig
from mani_skill.agents.registration import register_agent

from vista_mani.envs.presets import CAMERA_HEIGHT

JOINTS = ("x_joint", "y_joint", "yaw_joint", "tilt_joint")
CAMERA_LINK = "camera_link"
_URDF_TEMPLATE = """<?xml version="1.0"?>
<robot name="vista_camera_agent">
  <link name="root"><inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="x_link"><inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="y_link"><inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="body_link"><inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="camera_link"><inertial><mass value="0.1"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="x_joint" type="prismatic"><parent link="root"/><child link="x_link"/>
    <axis xyz="1 0 0"/><limit lower="-100" upper="100" effort="1000" velocity="100"/></joint>
  <joint name="y_joint" type="prismatic"><parent link="x_link"/><child link="y_link"/>
    <axis xyz="0 1 0"/><limit lower="-100" upper="100" effort="1000" velocity="100"/></joint>
  <joint name="yaw_joint" type="continuous"><parent link="y_link"/><child link="body_link"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="tilt_joint" type="revolute"><parent link="body_link"/><child link="camera_link"/>
    <origin xyz="0 0 {camera_height}"/><axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="1000" velocity="100"/></joint>
</robot>
"""


def cache_dir() -> Path:
    root = Path(os.environ.get("VISTA_MANI_CACHE", Path.home() / ".cache" / "vista_mani"))
    root.mkdir(parents=True, exist_ok=True)
    return root


def write_urdf(camera_height: float) -> str:
    """Write (once) the URDF for a camera at ``camera_height`` metres and return its path."""
    path = cache_dir() / f"camera_agent_h{camera_height:.4f}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(_URDF_TEMPLATE.format(camera_height=camera_height))
        os.replace(tmp, path)
    return str(path)


@register_agent()
class VistaCameraAgent(BaseAgent):
    """Camera on a pan/tilt mast at :data:`~vista_mani.envs.presets.CAMERA_HEIGHT` (0.88 m, RoboTHOR's
    LoCoBot camera height)."""

    uid = "vista_camera_agent"
    urdf_path = write_urdf(CAMERA_HEIGHT)
    fix_root_link = True
    disable_self_collisions = True

    @property
    def _controller_configs(self):
        return dict(
            pd_joint_pos=PDJointPosControllerConfig(
                list(JOINTS),
                lower=None,
                upper=None,
                stiffness=1e4,
                damping=1e3,
                normalize_action=False,
            )
        )
