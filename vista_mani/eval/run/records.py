"""The ``episodes.jsonl`` schema: one :class:`EpisodeRecord` per finished episode.

Every record the runner writes (a scored episode, an episode that failed, an episode whose worker died)
is built here by keyword, so the file has one shape; docs/dev/INTERFACES.md documents the fields.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from vista_mani.agents.api import PRIVILEGED_KEYS

SCHEMA_VERSION = "1.1"
"""Version of the record's fields, ``"major.minor"``, written as the record's first key. Version 1
records carry no ``schema_version`` key; 1.1 added ``privileged_keys`` and ``sensors``. A reader of
major version 1 reads every 1.x up to its own minor (an older record gets the fields it lacks, see
:func:`upgrade`), so ``--resume``, ``merge`` and the results pages go on reading old files."""

READS_MINOR = 1
"""The newest minor version of major version 1 this code reads."""

OPTIONAL_FIELDS: tuple[str, ...] = ("reference_path", "ndtw", "sdtw", "trace")
"""Fields written only when set: a task's own fields (R2R) and the policy's trace file."""

RESUME_KEYS: tuple[str, ...] = (
    "env",
    "split",
    "preset",
    "resolution",
    "agent",
    "agent_options",
    "seed_base",
)
"""Fields a resumed run must share with the records already in episodes.jsonl."""


@dataclass(frozen=True, kw_only=True)
class Score:
    """What a task's scorer says about one episode: the record's metric fields.

    ``task_metrics`` are the task's own per-episode metrics (R2R: ``ndtw``, ``sdtw``); each is a
    record field of that name.
    """

    # the outcome
    success: bool
    oracle_success: bool
    failure_mode: str
    # the measures
    spl: float
    soft_spl: float
    distance_to_goal: float
    trajectory_length: float
    task_metrics: Mapping[str, float] = field(default_factory=dict)

    def record_fields(self) -> dict[str, Any]:
        """Keyword arguments of :class:`EpisodeRecord` (the record orders its fields itself)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del fields["task_metrics"]
        return {**fields, **self.task_metrics}


@dataclass(kw_only=True)
class EpisodeRecord:
    """One line of ``episodes.jsonl``; the JSON keys are the field names, in this order.

    Non-finite floats are written as ``null``. Fields in :data:`OPTIONAL_FIELDS` are left out of the
    line while they are ``None``.
    """

    # what was run: the episode, the configuration and the seed
    episode_id: str
    episode_index: int
    scene: str | None
    split: str
    task: str
    env: str
    preset: str
    resolution: list[int]
    agent: str
    agent_options: dict[str, Any]
    privileged: bool
    privileged_keys: list[str]
    """The privileged observation keys the policy was granted, sorted ([] for none)."""
    sensors: list[str]
    """The non-privileged sensors it opted into (``gps_compass``, ``last_action_success``), sorted."""
    seed_base: int
    seed: int
    target_category: str | None
    target_instance_id: str | None
    target_position: list[float] | None
    instruction: str | None
    shortest_path_length: float
    reference_path: list[list[float]] | None = None
    # how it went: the scorer's metrics and the loop's bookkeeping
    success: bool
    spl: float
    soft_spl: float
    distance_to_goal: float
    oracle_success: bool
    trajectory_length: float
    steps: int
    termination: str
    error: str | None
    invalid_actions: int
    failure_mode: str
    target_ever_seen: bool
    env_success: bool | None
    trajectory: list[list[float]]
    ndtw: float | None = None
    sdtw: float | None = None
    # files written beside the record, and the time it took
    video: str | None
    trace: str | None = None
    wall_time_s: float

    def to_json(self) -> dict[str, Any]:
        """The record as the JSON object of its line (``results.JsonlWriter`` writes it)."""
        return {"schema_version": SCHEMA_VERSION} | {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if not (f.name in OPTIONAL_FIELDS and getattr(self, f.name) is None)
        }

    @classmethod
    def from_json(cls, obj: Mapping[str, Any]) -> EpisodeRecord:
        """A record from one parsed line; ``ValueError`` names unknown or missing fields."""
        data = upgrade(obj)
        data.pop("schema_version")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"episode record has unknown fields {unknown}")
        try:
            return cls(**data)
        except TypeError as e:
            raise ValueError(f"episode record {data.get('episode_id')!r}: {e}") from None


def record_minor(version: Any) -> int | None:
    """The minor version of a record's ``schema_version`` of major version 1 (absent: 0), else None."""
    if version in (None, 1):
        return 0
    major, _, minor = str(version).partition(".")
    if major != "1" or not minor.isdigit():
        return None
    return int(minor)


def upgrade(obj: Mapping[str, Any]) -> dict[str, Any]:
    """A parsed record as the current version, ``ValueError`` for a version this does not read.

    A version 1 record gets ``privileged_keys`` (every privileged key when it was privileged: what a
    privileged policy saw then) and ``sensors`` ([]: there were none)."""
    data = dict(obj)
    version = data.get("schema_version")
    minor = record_minor(version)
    if minor is None or minor > READS_MINOR:
        raise ValueError(f"episode record schema_version {version!r}, this reads {SCHEMA_VERSION}")
    if minor == 0:
        data.setdefault(
            "privileged_keys", sorted(PRIVILEGED_KEYS) if data.get("privileged") else []
        )
        data.setdefault("sensors", [])
    data["schema_version"] = SCHEMA_VERSION
    return data
