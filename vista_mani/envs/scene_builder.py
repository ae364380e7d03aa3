"""Turn :class:`SceneSpec` instances into SAPIEN actors (one static, visual-only actor per instance).

Motion is teleported and collisions are answered by :mod:`.geometry`, so actors carry no collision
shapes: that keeps reconfiguration cheap. Returns, per parallel env, a lookup table from SAPIEN's
per-scene segmentation id to ``instance index + 1`` (0 = background/agent), built from
``actor.per_scene_id`` because the built-in id map is ambiguous across per-env scenes (SPEC §2).
"""

from __future__ import annotations

import sapien
import torch

from vista_mani.envs.scenes.assets import meshes
from vista_mani.envs.scenes.spec import Part, SceneSpec

_MATERIAL_PARAMS = {
    "matte": (0.9, 0.0),
    "plastic": (0.45, 0.0),
    "metal": (0.3, 0.8),
    "wood": (0.7, 0.0),
    "glass": (0.1, 0.0),
    "fabric": (1.0, 0.0),
    "ceramic": (0.25, 0.0),
}
# SAPIEN cylinders run along +x; scene parts run along local +z: rotate -90 deg about y.
_X_TO_Z = sapien.Pose(q=[0.7071067811865476, 0.0, -0.7071067811865476, 0.0])


def render_material(part: Part) -> sapien.render.RenderMaterial:
    rough, metal = _MATERIAL_PARAMS.get(part.material, (0.8, 0.0))
    mat = sapien.render.RenderMaterial()
    mat.base_color = list(part.color)
    mat.roughness = rough
    mat.metallic = metal
    return mat


def add_part(builder, part: Part) -> None:
    pose = sapien.Pose(p=list(part.pos), q=list(part.quat))
    path = meshes.part_visual_file(part)
    if path is not None:
        builder.add_visual_from_file(path, pose=pose, scale=(1.0, 1.0, 1.0))
        return
    mat = render_material(part)
    if part.shape == "box":
        builder.add_box_visual(pose=pose, half_size=[s / 2.0 for s in part.size], material=mat)
    elif part.shape == "cylinder":
        r, length = part.size
        builder.add_cylinder_visual(
            pose=pose * _X_TO_Z, radius=r, half_length=length / 2.0, material=mat
        )
    elif part.shape == "sphere":
        builder.add_sphere_visual(pose=pose, radius=part.size[0], material=mat)
    else:  # pragma: no cover - meshes.part_visual_file handles every mesh part
        raise ValueError(f"part shape {part.shape!r} needs a visual file")


def build_scene_actors(ms_scene, scenes: list[SceneSpec]) -> list[torch.Tensor]:
    """Build every instance of ``scenes[i]`` into sub-scene ``i``; return the segmentation LUTs."""
    per_env: list[list[tuple[object, int]]] = []
    for env_i, spec in enumerate(scenes):
        built = []
        for idx, inst in enumerate(spec.instances):
            b = ms_scene.create_actor_builder()
            for part in inst.parts:
                add_part(b, part)
            m = inst.matrix()
            b.initial_pose = sapien.Pose(m)
            if len(scenes) > 1:
                b.set_scene_idxs([env_i])
            actor = b.build_static(name=f"env{env_i}-{inst.id}")
            built.append((actor, idx))
        per_env.append(built)
    luts = []
    for built in per_env:
        max_id = max(int(a.per_scene_id.max().item()) for a, _ in built) + 1
        lut = torch.zeros(max(max_id, 1) + 64, dtype=torch.long)
        for actor, idx in built:
            lut[actor.per_scene_id.long()] = idx + 1
        luts.append(lut.to(ms_scene.device))
    return luts
