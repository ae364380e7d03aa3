"""Scene lookup: procedural scenes by id, plus user-registered custom scenes (tests, hand-made layouts)."""

from __future__ import annotations

from vista_mani.envs.scenes.gen.generate import generate_scene
from vista_mani.envs.scenes.spec import SceneSpec

_CUSTOM: dict[str, SceneSpec] = {}


def register_scene(spec: SceneSpec) -> None:
    """Make ``spec`` resolvable by its ``scene_id`` (overrides a procedural scene of the same id)."""
    _CUSTOM[spec.scene_id] = spec


def get_scene(scene_id: str) -> SceneSpec:
    """A registered custom scene, a language-task variant (``"val_003~hidden"``) or a procedural scene."""
    if scene_id in _CUSTOM:
        return _CUSTOM[scene_id]
    if "~" in scene_id:
        from vista_mani.envs.scenes.variants import variant_scene

        return variant_scene(scene_id)
    return generate_scene(scene_id)
