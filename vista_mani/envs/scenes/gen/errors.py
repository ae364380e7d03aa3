"""Why a layout try fails: the generator catches these and retries with the next sub-seed."""

from __future__ import annotations


class SceneGenerationError(RuntimeError):
    """No valid scene could be generated for a scene id (should not happen for the shipped splits)."""


class TargetNotFindable(SceneGenerationError):
    """A target of a generated layout cannot be won from the navigable area (``target_id`` says which)."""

    def __init__(self, message: str, target_id: str):
        super().__init__(message)
        self.target_id = target_id
