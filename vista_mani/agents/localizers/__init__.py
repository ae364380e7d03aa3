"""Localizers: RGB observation + text goal -> per-pixel relevance map in [0, 1].

One interface (:class:`~.base.Localizer`) behind the frontier agent's "exploit" step, so CoW's localizers
(``clip_ref``, ``clip_patch``, ``clip_grad``, ``owl``), the project's ``learned`` one and the privileged
``gt`` upper bound are interchangeable (``--agent-opt localizer=NAME``). Find them with
:func:`make_localizer` / :func:`list_localizers`.
"""

from vista_mani.agents.localizers.base import (
    Localizer,
    LocalizerError,
    goal_text,
    list_localizers,
    make_localizer,
    register_localizer,
)

__all__ = [
    "Localizer",
    "LocalizerError",
    "goal_text",
    "list_localizers",
    "make_localizer",
    "register_localizer",
]
