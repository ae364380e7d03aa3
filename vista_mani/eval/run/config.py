"""An evaluation's configuration, checked before anything is written: :func:`prepare` turns an
:class:`EvalConfig` into a :class:`RunPlan` or raises :class:`EvalConfigError` naming the option and
the value."""

from __future__ import annotations

import hashlib
import importlib
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vista_mani.agents.api import (
    PRIVILEGED_KEYS,
    PolicyGrantError,
    PolicyOptionError,
    batch_method,
    granted_keys,
)
from vista_mani.agents.registry import (
    UnknownPolicyError,
    coerce_options,
    policy_grants,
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
    episodes_file: str | None = None
    """A user's own episodes (jsonl / jsonl.gz in the packaged record format) instead of ``split``."""
    shard: tuple[int, int] | None = None
    """``(i, n)``: run every n-th episode of the selection, starting at index i (0 <= i < n)."""
    backend: str = "local"
    """``"local"`` (spawned worker processes) or ``"ray"`` (Ray actors)."""
    ray_address: str | None = None
    """Ray cluster address for ``backend="ray"`` (None: start a local Ray instance)."""
    episode_timeout: float | None = 600.0
    """Seconds one episode (reset + all its act/step calls) may take before its worker is killed and
    the episode recorded as an error; None disables the limit. 600 s is over 3x the slowest
    legitimate episode of the 2,569 recorded under runs/ here (VISTA, 250 steps of the cow preset:
    177 s on this 2-core CPU, two workers sharing it); the challenge preset's 500 steps would take
    about twice that, still under the limit."""
    max_worker_rss_mb: float | None = None
    """Recycle a worker between episodes once its resident memory exceeds this many MiB."""
    force: bool = False
    """With ``resume``: continue even when the run directory's provenance differs (recorded)."""
    retry_errors: bool = False
    """With ``resume``: run again the episodes whose record is an error."""
    batch_size: int = 1
    """Episode slots each worker runs in lockstep (:mod:`.batch`); 1 runs one episode at a time."""


def parse_positive(text: str) -> float:
    """A command-line number > 0 (``--max-worker-rss``); ``ValueError`` says what was wrong."""
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"expected a number > 0, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"expected a finite number > 0, got {text!r}")
    return v


def parse_timeout(text: str) -> float | None:
    """``--episode-timeout``: seconds > 0, or ``none`` / ``off`` for no limit."""
    return None if text.strip().lower() in ("none", "off") else parse_positive(text)


def parse_shard(text: str) -> tuple[int, int]:
    """``--shard I/N`` as ``(I, N)``, 0 <= I < N."""
    i, sep, n = text.partition("/")
    try:
        if not sep:
            raise ValueError
        shard = int(i), int(n)
    except ValueError:
        raise ValueError(f"expected I/N such as 0/4, got {text!r}") from None
    if not (shard[1] >= 1 and 0 <= shard[0] < shard[1]):
        raise ValueError(f"expected I/N with 0 <= I < N, got {text!r}")
    return shard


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
    """Whether any privileged key is granted (the env is made with ``privileged=True``)."""
    width: int | None
    height: int | None
    agent: str
    agent_options: dict
    base_seed: int
    video_dir: str | None
    trace_dir: str | None = None
    """Where a policy's per-step trace goes (policies with ``episode_trace() -> list[dict]``)."""
    dataset_root: str | None = None
    """The data set root the env loads scenes / splits from (None: the packaged data sets)."""
    episode_timeout: float | None = None
    """Seconds one episode may take in a worker (enforced by the parent / backend)."""
    max_worker_rss_mb: float | None = None
    """Recycle a worker between episodes above this resident memory (MiB)."""
    env_episodes: list[dict] | None = None
    """Episodes the env is built with (``episodes=`` of the Vista envs) when the run's episodes do not
    come from the packaged data sets (``--dataset-root``, ``--episodes-file``), so that building the
    env never reads a packaged split; the run's first episode is enough (resets get theirs)."""
    privileged_keys: tuple[str, ...] = ()
    """The privileged observation keys the policy sees (sorted; all of them for ``True``)."""
    sensors: tuple[str, ...] = ()
    """The non-privileged sensors it opted into (sorted)."""
    batch_size: int = 1
    """Episode slots per worker (``--batch-size``)."""

    def __post_init__(self) -> None:
        # a setup built the version 1 way (privileged=True, no keys) grants every key, as then
        if self.privileged and not self.privileged_keys:
            self.privileged_keys = tuple(sorted(PRIVILEGED_KEYS))
        self.privileged = bool(self.privileged_keys)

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
            "privileged_keys": list(self.privileged_keys),
            "sensors": list(self.sensors),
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
    """The episodes of this run (this shard's, with ``--shard``), in selection order."""
    done: dict[str, dict]
    """Records already in episodes.jsonl (``--resume``), by episode id."""
    jsonl: Path
    dropped_partial: bool
    privileged: bool
    options: dict[str, Any]
    positions: list[int] = field(default_factory=list)
    """Each selected episode's index in the unsharded selection (its record's ``episode_index``)."""

    def jobs(self) -> list[tuple[int, dict]]:
        """(episode_index, episode) of the selected episodes that have no record yet."""
        return [
            (i, ep)
            for i, ep in zip(self.positions, self.selected, strict=True)
            if str(ep["id"]) not in self.done
        ]


def one_line(e: BaseException) -> str:
    """An exception as one line: its message with newlines folded, or its type without one."""
    text = " ".join(str(e).split())
    return text or type(e).__name__


def _check_env(env_id: str) -> None:
    """``--env``: a registered gymnasium id, or ``module:Id`` whose module imports (the id itself is
    looked up when a worker makes the env; a failure there stops the run with its traceback)."""
    if not isinstance(env_id, str) or not env_id.strip():
        raise EvalConfigError(f"--env {env_id!r}: expected an environment id")
    if ":" in env_id:
        module = env_id.partition(":")[0]
        try:
            importlib.import_module(module)
        except Exception as e:
            raise EvalConfigError(
                f"--env {env_id!r}: cannot import module {module!r} ({one_line(e)})"
            ) from None
        return
    try:
        import gymnasium as gym

        import vista_mani.envs  # noqa: F401  (registers the Vista environments)
    except ImportError as e:
        raise EvalConfigError(f"--env {env_id!r}: cannot load the environments ({e})") from None
    if env_id not in gym.registry:
        known = ", ".join(sorted(k for k in gym.registry if k.startswith("Vista")))
        raise EvalConfigError(
            f"--env {env_id!r}: unknown environment (vista-mani's: {known}; or module:EnvId)"
        )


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
        raise EvalConfigError(f"--split {config.split!r}: {one_line(e)}") from e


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
        if isinstance(config.episodes, bool) or not isinstance(config.episodes, int):
            raise EvalConfigError(f"--episodes must be an integer > 0, got {config.episodes!r}")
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


def _check_run_options(config: EvalConfig) -> None:
    """The options that need no data: workers, backend, shard, limits, resume flags."""
    if (
        isinstance(config.workers, bool)
        or not isinstance(config.workers, int)
        or config.workers < 0
    ):
        raise EvalConfigError(f"--workers must be an integer >= 0, got {config.workers!r}")
    if config.backend not in ("local", "ray"):
        raise EvalConfigError(f"--backend {config.backend!r}: expected 'local' or 'ray'")
    if config.backend == "ray" and config.workers < 1:
        raise EvalConfigError(
            f"--workers must be >= 1 with --backend ray, got {config.workers} (one actor each)"
        )
    b = config.batch_size
    if isinstance(b, bool) or not isinstance(b, int) or b < 1:
        raise EvalConfigError(f"--batch-size must be an integer >= 1, got {b!r}")
    if config.backend == "ray" and b > 1:
        raise EvalConfigError(
            f"--batch-size {b}: the ray backend runs one episode per actor; use --backend local "
            "(or more --workers)"
        )
    if config.ray_address is not None and config.backend != "ray":
        raise EvalConfigError(
            f"--ray-address {config.ray_address!r} needs --backend ray (got {config.backend!r})"
        )
    for name, value in (
        ("--episode-timeout", config.episode_timeout),
        ("--max-worker-rss", config.max_worker_rss_mb),
    ):
        if value is None:
            continue
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not math.isfinite(value) or value <= 0:
            raise EvalConfigError(f"{name} must be a finite number > 0, got {value!r}")
    if config.shard is not None:
        s = config.shard
        ok = isinstance(s, tuple | list) and len(s) == 2
        ok = ok and all(isinstance(v, int) and not isinstance(v, bool) for v in s)
        if not ok or not (s[1] >= 1 and 0 <= s[0] < s[1]):
            raise EvalConfigError(f"--shard {s!r}: expected I/N with 0 <= I < N")
    if config.force and not config.resume:
        raise EvalConfigError("--force only applies with --resume (it overrides its check)")
    if config.retry_errors and not config.resume:
        raise EvalConfigError("--retry-errors only applies with --resume")
    if config.dataset_root is not None and not Path(config.dataset_root).is_dir():
        raise EvalConfigError(f"--dataset-root {config.dataset_root}: no such directory")


def _check_out(out: Path) -> None:
    """``--out``: a directory or a path one can create (creation is tried before the first
    episode, by the run-directory lock)."""
    if out.exists() and not out.is_dir():
        raise EvalConfigError(f"--out {out}: exists and is not a directory")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise EvalConfigError(f"--out {out}: {parent} is not a directory")
            break


def _grants(spec: str, factory: Any, options: dict[str, Any]) -> tuple[tuple, tuple]:
    """(privileged keys, sensors) of the policy; an invalid declaration is the user's input error."""
    try:
        return policy_grants(factory, options, spec)
    except PolicyGrantError as e:
        raise EvalConfigError(f"--agent {spec}: {one_line(e)}") from None
    except Exception as e:
        raise EvalConfigError(f"--agent-opt ({spec}): {one_line(e)}") from None


def check_instance(spec: str, policy: Any, grants: tuple[tuple, tuple]) -> str | None:
    """What is wrong with a built policy object (None: nothing): no ``reset`` / ``act``, an
    ``act_batch`` that is an instance method, or grants other than its class/factory declared."""
    for meth in ("reset", "act"):
        if not callable(getattr(policy, meth, None)):
            return f"--agent {spec}: the policy it builds has no {meth}() method"
    try:
        batch_method(spec, type(policy))
        privileged = getattr(policy, "privileged", False)
        mine = granted_keys(spec, privileged, getattr(policy, "sensors", ()))
    except PolicyGrantError as e:
        return f"--agent {spec}: {one_line(e)}"
    if mine != grants:
        return (
            f"--agent {spec}: the policy instance grants privileged={list(mine[0])} "
            f"sensors={list(mine[1])}, its class/factory privileged={list(grants[0])} "
            f"sensors={list(grants[1])}; declare them on the class"
        )
    return None


def _check_policy(spec: str, factory: Any, options: dict[str, Any]) -> tuple[tuple, tuple]:
    """(privileged keys, sensors) of the policy, after checking every option value in this process:
    the factory's ``validate_options(options)`` classmethod when it has one, otherwise by building
    the policy once (and dropping it), so that a bad value stops the run before any worker starts."""
    what = f"--agent {spec}" + (f" --agent-opt {R.to_jsonable(options)}" if options else "")
    grants = _grants(spec, factory, options)
    try:
        batch_method(spec, factory)
    except PolicyGrantError as e:
        raise EvalConfigError(f"--agent {spec}: {one_line(e)}") from None
    validate = getattr(factory, "validate_options", None)
    try:
        if callable(validate):
            validate(dict(options))
            return grants
        policy = factory(**options)
    except Exception as e:
        raise EvalConfigError(f"{what}: {type(e).__name__}: {one_line(e)}") from None
    problem = check_instance(spec, policy, grants)
    if problem:
        raise EvalConfigError(problem)
    close = getattr(policy, "close", None)
    if callable(close):
        try:
            close()
        except Exception as e:  # a failing close is the worker's problem, not the user's input
            print(f"[vista-mani] policy check: close() raised {one_line(e)}", file=sys.stderr)
    return grants


def check_resume(jsonl: Path, records: list[dict], expect: dict[str, Any]) -> None:
    """Refuse records of another configuration (the :data:`RESUME_KEYS` of each record)."""
    for n, rec in enumerate(records, 1):
        for key in RESUME_KEYS:
            if R.to_jsonable(rec.get(key)) != R.to_jsonable(expect[key]):
                raise EvalConfigError(
                    f"{jsonl}: record {n} (episode {rec.get('episode_id')!r}) has {key}="
                    f"{rec.get(key)!r}, but this run has {key}={expect[key]!r}; --resume needs "
                    "the same configuration (or choose another --out)"
                )


def resume_state(config: EvalConfig, plan: RunPlan) -> RunPlan:
    """``plan`` with ``done`` / ``dropped_partial`` read from its episodes.jsonl now (the run
    directory's lock held); refuses existing records without ``--resume``, or of another
    configuration. With ``retry_errors``, error records do not count as done."""
    existing = R.read_jsonl(plan.jsonl)
    done: dict[str, dict] = {}
    if existing.records or existing.dropped_partial:
        if not config.resume:
            raise EvalConfigError(
                f"{plan.jsonl} already holds {len(existing.records)} episode records; pass --resume "
                "to continue that run, or choose another --out"
            )
        first = plan.selected[0] if plan.selected else {"id": "", "shortest_path_length": 0}
        check_resume(plan.jsonl, existing.records, plan.setup.record_identity(first, 0, 0))
        for rec in existing.records:
            if config.retry_errors and rec.get("termination") == "error":
                continue
            done.setdefault(str(rec.get("episode_id")), rec)
    plan.done, plan.dropped_partial = done, existing.dropped_partial
    return plan


def prepare(config: EvalConfig, episode_set: Any = None) -> RunPlan:
    """Validate ``config`` (nothing is written) and return the resolved run plan.

    ``episode_set`` (``.episodes``, ``.sha256``) replaces loading the split; with ``episodes_file``
    it must be given (:func:`vista_mani.eval.run.evaluate.load_episode_set` loads the file)."""
    preset = _load_preset(config)
    try:
        factory = resolve_policy(config.agent)
        options = coerce_options(factory, config.agent_options)
    except UnknownPolicyError as e:
        raise EvalConfigError(f"--agent: {e}") from None
    except PolicyOptionError as e:
        raise EvalConfigError(f"--agent-opt: {e}") from None
    _check_run_options(config)
    out = Path(config.out)
    _check_out(out)
    _check_env(config.env_id)
    if episode_set is None and config.episodes_file is not None:
        raise EvalConfigError("--episodes-file: prepare() needs the loaded episode set")
    eps = episode_set if episode_set is not None else _load_episodes(config)
    all_eps = list(eps.episodes)
    selected = _select(config, all_eps)
    positions = list(range(len(selected)))
    if config.shard is not None:
        i, n = config.shard
        if i >= len(selected):
            raise EvalConfigError(
                f"--shard {i}/{n}: no episodes (the selection has {len(selected)} episodes)"
            )
        positions, selected = positions[i::n], selected[i::n]
    privileged_keys, sensors = _check_policy(config.agent, factory, options)
    privileged = bool(privileged_keys)
    custom = config.dataset_root is not None or config.episodes_file is not None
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
        dataset_root=None if config.dataset_root is None else str(config.dataset_root),
        episode_timeout=config.episode_timeout,
        max_worker_rss_mb=config.max_worker_rss_mb,
        env_episodes=[selected[0]] if custom and selected else None,
        privileged_keys=privileged_keys,
        sensors=sensors,
        batch_size=config.batch_size,
    )
    plan = RunPlan(
        preset=preset,
        setup=setup,
        episode_set=eps,
        order=[str(ep["id"]) for ep in all_eps],
        selected=selected,
        done={},
        jsonl=out / R.EPISODES_FILE,
        dropped_partial=False,
        privileged=privileged,
        options=options,
        positions=positions,
    )
    return resume_state(config, plan)
