"""The held-out phrasing table of the ``val_unseen_phrasing`` R2R split, and its instruction seed.

Why: ``val_unseen`` changes the apartments but keeps train's wording, so an instruction parser can
pass it by memorising templates. ``val_unseen_phrasing`` keeps val_unseen's routes and re-words
their instructions with :data:`HELDOUT_PHRASINGS`, isolating generalisation to unseen phrasing.

The rule (checked against the shipped train file by ``tests/test_phrasing_split.py``): the table has
the keys and structure of :data:`~vista_mani.envs.episodes.language.instructions.PHRASINGS`, at
least three phrasings per entry; no word 3-gram of a template's fixed text (the text between its
``{...}`` slots) occurs in any train instruction, and every template (and padding) has a word that
no train instruction has. What stays are the grounded words: room and landmark names (from the
scene) and left / right / around (the semantics of the route).
Templates are about as long as train's so that R2R's 15 - 60 word bounds hold without more drops.
This module is pure data (``instructions`` imports it), so it imports nothing from the package.
"""

from __future__ import annotations

import hashlib

import numpy as np

HELDOUT_PHRASINGS: dict = {
    "start": (
        "make your way from the {room}",
        "step outside the {room}",
        "depart from the {room}",
    ),
    "orient": {
        "left": ("swing left", "pivot left", "rotate to the left"),
        "right": ("swing right", "pivot right", "rotate to the right"),
        "around": ("spin around", "pivot around", "rotate yourself around"),
    },
    "turn": {
        "left": ("bear left", "veer left", "hang a left", "swing left"),
        "right": ("bear right", "veer right", "hang a right", "swing right"),
        "sharp left": ("veer sharply left", "swing sharply to the left", "hang a tight left"),
        "sharp right": ("veer sharply right", "swing sharply to the right", "hang a tight right"),
    },
    "door": (
        "step into the {room}",
        "proceed into the {room}",
        "cross the threshold into the {room}",
    ),
    "pass": (
        "keep going past the {lm}",
        "proceed beyond the {lm}",
        "move along past the {lm}",
    ),
    "pass_side": (
        "keep going past the {lm} at your {side}",
        "proceed beyond the {lm}, keeping it at your {side}",
        "move along past the {lm} on the {side}-hand side",
    ),
    "goal": (
        "come to a halt by the {lm}",
        "finish up alongside the {lm}",
        "end your walk at the {lm}",
    ),
    "goal_room": (
        "come to a halt by the {lm} in the {room}",
        "finish up alongside the {lm} inside the {room}",
        "end your walk at the {lm} within the {room}",
    ),
    "joiners": ("; now ", ", after that ", ", afterwards "),
    "padding": ("and remain there", "and hold your position"),
}
"""Clause phrasings and joiners of ``val_unseen_phrasing`` (same keys as ``PHRASINGS``)."""


def heldout_instruction_rng(route) -> np.random.Generator:
    """The seeded generator of a route's held-out instructions: ``instruction_rng``'s hashing under
    its own key prefix, so the held-out texts do not replay the draws of val_unseen's texts."""
    key = f"instr_heldout/{route.scene_id}/{route.start}/{route.goal}/{route.start_yaw}"
    return np.random.default_rng(int(hashlib.sha256(key.encode()).hexdigest()[:12], 16))
