"""An evaluation's configuration, checked before anything is written: :func:`prepare` turns an
:class:`EvalConfig` into a :class:`RunPlan` or raises :class:`EvalConfigError` naming the option and
the value."""

from __future__ import annotations

import hashlib
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vista_mani.agents.api import PolicyOptionError
from vista_mani.agents.registry import (
    UnknownPolicyError,
    coerce_options,
    policy_is_privileged,
    resolve_policy,
)
from vista_mani.eval import results as R
from vista_mani.eval.run.records import RESUME_KEYS
from vista_mani.eval.run.tasks import UnknownTaskError, episode_task, scorer_for


class EvalConfigError(ValueError):
    """Bad evaluation input; the message names the option / file / field and the value."""


class WorkerStartError(RuntimeError):
    """A worker could not create the environment or the policy; carries the worker's traceback."""


@dataclass
class EvalConfig:
    """One evaluation run. ``out`` is the run directory. ``episodes=None`` takes the whole split.

    ``agent_options`` are the policy's constructor options (strings from the command line are
    converted to the constructor's types). ``width`` / ``height`` override the preset's resolution.
    ``workers=0`` runs in-process. ``dataset_root`` is passed to ``load_split(split, root=...)``.
    """

    out: str | os.PathLike
    env_id: str = "VistaObjectNav-v1"
    split: str = "val"
    agent: str = "oracle"
    agent_options: dict[str, Any] = field(default_factory=dict)
    episodes: int | None = None
    workers: int = 1
    preset: str = "cow"
    seed: int = 0
    resume: bool = False
    video: bool = False
    width: int | None = None
    height: int | None = None
    dataset_root: str | None = None
    progress: bool = True
    command_line: list[str] | None = None
    episode_ids: list[str] | None = None
    """Run only these episodes (split order); with ``episodes``, taken from that prefix."""


def episode_seed(base_seed: int, episode_id: str) -> int:
    """Stable per-episode seed in [0, 2**31): sha256 of ``"<base_seed>/<episode_id>"``.

    Independent of worker count, order and Python's hash randomisation.
    """
    digest = hashlib.sha256(f"vista-mani/{int(base_seed)}/{episode_id}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


@dataclass
class WorkerSetup:
    """Everything a worker needs; picklable (sent to spawned processes)."""

    env_id: str
    split: str
    preset_name: str
    preset: dict
    max_steps: int
    success_distance: float
    privileged: bool
    width: int | None
    height: int | None
    agent: str
    agent_options: dict
    base_seed: int
    video_dir: str | None
    trace_dir: str | None = None
    """Where a policy's per-step trace goes (policies with ``episode_trace() -> list[dict]``)."""

    def record_identity(self, ep: dict, index: int, seed: int) -> dict[str, Any]:
        """The record fields that do not depend on how the episode went (EpisodeRecord keywords)."""
        tp = ep.get("target_position")
        return {
            "episode_id": str(ep["id"]),
            "episode_index": int(index),
            "scene": ep.get("scene"),
            "split": ep.get("split", self.split),
            "task": episode_task(ep),
            "env": self.env_id,
            "preset": self.preset_name,
            "resolution": [int(self.preset["width"]), int(self.preset["height"])],
            "agent": self.agent,
            "agent_options": dict(self.agent_options),
            "privileged": bool(self.privileged),
            "seed_base": int(self.base_seed),
            "seed": int(seed),
            "target_category": ep.get("object_type"),
            "target_instance_id": ep.get("target_instance_id"),
            "target_position": None if tp is None else [float(v) for v in tp],
            "instruction": ep.get("instruction", ep.get("description")),
            "shortest_path_length": float(ep["shortest_path_length"]),
            **scorer_for(episode_task(ep)).episode_fields(ep),
        }


def env_task(env_id: str) -> str:
    """The task of an environment id: ``TASK`` of its registered ManiSkill class, else "objectnav"."""
    if ":" in env_id:
        return "objectnav"
    try:
        from mani_skill.utils.registration import REGISTERED_ENVS

        import vista_mani.envs  # noqa: F401  (registers the environments)
    except ImportError:
        return "objectnav"
    spec = REGISTERED_ENVS.get(env_id)
    return str(getattr(getattr(spec, "cls", None), "TASK", "objectnav"))


@dataclass
class RunPlan:
    """What :func:`prepare` resolved: the worker setup, the episodes to run and the records that a
    resumed run already has."""

    preset: Any
    """The :class:`vista_mani.envs.presets.Preset` with the resolution applied."""
    setup: WorkerSetup
    episode_set: Any
    order: list[str]
    """Every episode id of the split, in the split's order (summary order)."""
    selected: list[dict]
    done: dict[str, dict]
    """Records already in episodes.jsonl (``--resume``), by episode id."""
    jsonl: Path
    dropped_partial: bool
    privileged: bool
    options: dict[str, Any]


def _load_episodes(config: EvalConfig) -> Any:
    try:
        from vista_mani.envs.episodes.io import load_split
    except ImportError as e:
        raise EvalConfigError(f"cannot load episode splits: {e}") from e
    task = env_task(config.env_id)
    try:
        if config.dataset_root is not None:
            return load_split(config.split, task=task, root=Path(config.dataset_root))
        return load_split(config.split, task=task)
    except (KeyError, FileNotFoundError, ValueError) as e:
        raise EvalConfigError(f"--split {config.split!r}: {e}") from e


def _load_preset(config: EvalConfig) -> Any:
    try:
        from vista_mani.envs.presets import get_preset
    except ImportError as e:
        raise EvalConfigError(f"cannot load presets: {e}") from e
    try:
        preset = get_preset(config.preset)
    except KeyError as e:
        raise EvalConfigError(f"--preset: {e.args[0] if e.args else config.preset}") from None
    try:
        return preset.with_resolution(config.width, config.height)
    except ValueError as e:
        raise EvalConfigError(f"--width/--height: {e}") from None


def _select(config: EvalConfig, all_eps: list[dict]) -> list[dict]:
    """The episodes ``--episodes`` / ``--episode-ids`` pick, in the split's order, checked."""
    if config.episodes is not None:
        if config.episodes <= 0:
            raise EvalConfigError(f"--episodes must be > 0, got {config.episodes}")
        if config.episodes > len(all_eps):
            print(
                f"[vista-mani] --episodes {config.episodes} > {len(all_eps)} episodes in split "
                f"{config.split!r}; running all {len(all_eps)}",
                file=sys.stderr,
            )
        selected = all_eps[: config.episodes]
    else:
        selected = all_eps
    if config.episode_ids is not None:
        want = [str(x) for x in config.episode_ids]
        have = {str(ep["id"]) for ep in selected}
        missing = [x for x in want if x not in have]
        if missing:
            raise EvalConfigError(
                f"--episode-ids: {missing[:5]} not in split {config.split!r}"
                + (f" (first {config.episodes} episodes)" if config.episodes else "")
            )
        selected = [ep for ep in selected if str(ep["id"]) in set(want)]
    for i, ep in enumerate(selected):
        for key in ("id", "object_type", "shortest_path_length"):
            if key not in ep:
                raise EvalConfigError(f"split {config.split!r}: episode #{i} has no field {key!r}")
        try:
            scorer_for(episode_task(ep))
        except UnknownTaskError as e:
            raise EvalConfigError(f"split {config.split!r}: episode {ep['id']!r}: {e}") from None
    ids = [str(ep["id"]) for ep in selected]
    if len(set(ids)) != len(ids):
        raise EvalConfigError(f"split {config.split!r}: duplicate episode ids")
    return selected


def _check_resume(jsonl: Path, records: list[dict], expect: dict[str, Any]) -> dict[str, dict]:
    """The records already written, by episode id, after checking they come from this configuration."""
    done: dict[str, dict] = {}
    for n, rec in enumerate(records, 1):
        for key in RESUME_KEYS:
            if R.to_jsonable(rec.get(key)) != R.to_jsonable(expect[key]):
                raise EvalConfigError(
                    f"{jsonl}: record {n} (episode {rec.get('episode_id')!r}) has {key}="
                    f"{rec.get(key)!r}, but this run has {key}={expect[key]!r}; --resume needs "
                    "the same configuration (or choose another --out)"
                )
        done.setdefault(str(rec.get("episode_id")), rec)
    return done


def prepare(config: EvalConfig, episode_set: Any = None) -> RunPlan:
    """Validate ``config`` (nothing is written) and return the resolved run plan."""
    preset = _load_preset(config)
    try:
        factory = resolve_policy(config.agent)
        options = coerce_options(factory, config.agent_options)
    except UnknownPolicyError as e:
        raise EvalConfigError(f"--agent: {e}") from None
    except PolicyOptionError as e:
        raise EvalConfigError(f"--agent-opt: {e}") from None
    if not isinstance(config.workers, int) or config.workers < 0:
        raise EvalConfigError(f"--workers must be an integer >= 0, got {config.workers!r}")
    eps = episode_set if episode_set is not None else _load_episodes(config)
    all_eps = list(eps.episodes)
    selected = _select(config, all_eps)
    out = Path(config.out)
    if out.exists() and not out.is_dir():
        raise EvalConfigError(f"--out {out}: exists and is not a directory")
    privileged = policy_is_privileged(factory, options)
    setup = WorkerSetup(
        env_id=config.env_id,
        split=config.split,
        preset_name=preset.name,
        preset=preset.to_dict(),
        max_steps=int(preset.max_steps),
        success_distance=float(preset.success_distance),
        privileged=privileged,
        width=config.width,
        height=config.height,
        agent=config.agent,
        agent_options=options,
        base_seed=int(config.seed),
        video_dir=str(out / "videos") if config.video else None,
        trace_dir=str(out / "traces"),
    )
    jsonl = out / R.EPISODES_FILE
    done: dict[str, dict] = {}
    existing = R.read_jsonl(jsonl)
    if existing.records or existing.dropped_partial:
        if not config.resume:
            raise EvalConfigError(
                f"{jsonl} already holds {len(existing.records)} episode records; pass --resume to "
                "continue that run, or choose another --out"
            )
        first = selected[0] if selected else {"id": "", "shortest_path_length": 0}
        done = _check_resume(jsonl, existing.records, setup.record_identity(first, 0, 0))
    return RunPlan(
        preset=preset,
        setup=setup,
        episode_set=eps,
        order=[str(ep["id"]) for ep in all_eps],
        selected=selected,
        done=done,
        jsonl=jsonl,
        dropped_partial=existing.dropped_partial,
        privileged=privileged,
        options=options,
    )
