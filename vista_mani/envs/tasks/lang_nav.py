"""``VistaLangObjectNav-v1``: find the one object instance a natural-language description picks out."""

from __future__ import annotations

from mani_skill.utils.registration import register_env

from vista_mani.envs.episodes.language.descriptions import DescriptionError
from vista_mani.envs.episodes.schema import LANGOBJECTNAV, parse_lang_split
from vista_mani.envs.tasks.object_nav import VistaObjectNavEnv


@register_env("VistaLangObjectNav-v1")
class VistaLangObjectNavEnv(VistaObjectNavEnv):
    """
    **Task Description:**
    CoWs-Pasture-style described-object navigation. The goal is a description of one object instance
    ("the little red apple sitting on the desk next to the laptop", "a yellow rubber duck", "the mug
    under the table"); only that instance counts, so stopping at a same-category distractor fails.
    The description is the episode's ``description`` (the first of its three ``descriptions``); the
    evaluation runner gives it to the policy in ``TaskSpec.instruction`` and in every observation.
    Actions, motion model, observations and presets are those of ``VistaObjectNav-v1``;
    ``privileged=True`` adds the segmentation, the mask of the described instance, the true pose and the
    follower's action towards that instance.

    **Randomizations:**
    The episode comes from one of the Pasture splits (``split``): ``uncommon``, ``appearance``
    (default), ``spatial``, ``appearance_distractors``, ``spatial_distractors``, ``hidden``,
    ``hidden_control`` (15 val scenes, 360 episodes each), ``train_<split>`` (60 train scenes) or
    ``mini``. Scenes are the base apartments or their variants (``"val_003~hidden"``, see
    :mod:`vista_mani.envs.scenes.variants`). ``reset(options={"episode": ep})`` plays a given episode,
    otherwise one is drawn from the split by the reset seed.

    **Success Conditions:**
    As ``VistaObjectNav-v1``, for the described instance: Stop, horizontal distance < 1.0 m to its
    surface, at least ``min_target_pixels`` of its pixels in the final frame and an unoccluded ray to it.
    """

    TASK = LANGOBJECTNAV

    def __init__(self, *args, split: str = "appearance", **kwargs):
        if split != "mini":
            parse_lang_split(split)  # clear error for a wrong split name
        super().__init__(*args, split=split, **kwargs)

    def _episodes_for_reset(self, seed, options: dict, *args, **kwargs) -> list[dict]:
        eps = super()._episodes_for_reset(seed, options, *args, **kwargs)
        for e in eps:
            if not isinstance(e.get("description"), str) or not e["description"].strip():
                raise DescriptionError(f"episode {e.get('id')!r}: field 'description' is missing")
        return eps

    @property
    def current_descriptions(self) -> list[str]:
        """The description of each parallel env's episode."""
        return [str(s.episode["description"]) for s in self._states]
