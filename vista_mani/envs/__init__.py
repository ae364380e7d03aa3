"""Navigation environments. Importing this package registers them with ManiSkill (and gymnasium):

* ``VistaObjectNav-v1`` - RoboTHOR-style object-goal navigation (:mod:`.object_nav`).
"""

from . import camera_agent as _camera_agent  # noqa: F401  (registers the agent)
from .object_nav import VistaObjectNavEnv

__all__ = ["VistaObjectNavEnv"]
