"""The ``reshape`` scene variant: a train apartment furnished with shapes no split's style uses.

Why: val and test apartments are furnished with furniture variants train never shows (see
:mod:`vista_mani.envs.scenes.styles`), and the learned localizer and crop verifier meet those shapes
only on val. ``"train_010~reshape"`` is train_010's layout seed and style (its colours) with every
piece of furniture built as its type's fifth variant (:mod:`.assets.furniture_reshape`), which no
style uses; targets are placed on the new support surfaces by the base rules. It is the shape
counterpart of ``repaint`` (colours) on train apartments, not a copy of any val or test shape.

Unlike ``repaint`` the geometry changes, so a reshaped apartment has its own episodes
(:func:`vista_mani.envs.episodes.gen.objectnav.variant_episodes`).
"""

from __future__ import annotations

from vista_mani.envs.scenes.assets.furniture import RESHAPE_INDEX, VARIANTS
from vista_mani.envs.scenes.gen.errors import SceneGenerationError
from vista_mani.envs.scenes.gen.findability import check_targets_findable
from vista_mani.envs.scenes.gen.generate import MAX_ATTEMPTS, base_attempt, build_scene
from vista_mani.envs.scenes.spec import SceneSpec
from vista_mani.envs.scenes.splits import parse_scene_id, scene_seed

#: furniture type -> the only variant a reshaped apartment uses
RESHAPE_POOL: dict[str, tuple[str, ...]] = {t: (v[RESHAPE_INDEX],) for t, v in VARIANTS.items()}


def reshape(base: str, scene_id: str) -> SceneSpec:
    """``base``'s layout (from its own sub-seed on) with the reshape furniture, under ``scene_id``;
    the first sub-seed whose targets are findable, the same on every machine."""
    split, _ = parse_scene_id(base)
    seed = scene_seed(base)
    first = base_attempt(base)
    last: Exception | None = None
    for attempt in range(first, first + MAX_ATTEMPTS):
        try:
            spec = build_scene(scene_id, split, seed, attempt, variant_pool=RESHAPE_POOL)
            check_targets_findable(spec)
            return spec
        except SceneGenerationError as e:
            last = e
    raise SceneGenerationError(f"{scene_id}: no valid reshaped scene after {MAX_ATTEMPTS} ({last})")
