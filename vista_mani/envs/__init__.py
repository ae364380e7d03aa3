"""Navigation environments. Importing this package registers them with ManiSkill (and gymnasium):

* ``VistaObjectNav-v1`` - RoboTHOR-style object-goal navigation (:mod:`.tasks.object_nav`).
* ``VistaLangObjectNav-v1`` - Pasture-style described-object navigation (:mod:`.tasks.lang_nav`).
* ``VistaR2R-v1`` - Room-to-Room-style route-instruction navigation (:mod:`.tasks.r2r_nav`).
"""

from vista_mani.envs import camera_agent as _camera_agent  # noqa: F401  (registers the agent)
from vista_mani.envs.tasks.lang_nav import VistaLangObjectNavEnv
from vista_mani.envs.tasks.object_nav import VistaObjectNavEnv
from vista_mani.envs.tasks.r2r_nav import VistaR2REnv
from vista_mani.envs.time_limit import use_preset_time_limit

for _env_id in ("VistaObjectNav-v1", "VistaLangObjectNav-v1", "VistaR2R-v1"):
    use_preset_time_limit(_env_id)

__all__ = ["VistaLangObjectNavEnv", "VistaObjectNavEnv", "VistaR2REnv"]
