"""``evaluate(EvalConfig(...)) -> EvalResult``: check the configuration, take the run directory's
lock and write its ``run.json`` (:mod:`.rundir`), run the episodes that are not done yet on the chosen
backend, append each record to ``episodes.jsonl`` the moment it arrives (flush + fsync), then write
``summary.json`` / ``summary.md`` from the file, sorted by the split's order."""

from __future__ import annotations

import contextlib
import importlib.util
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vista_mani.eval import results as R
from vista_mani.eval import stats
from vista_mani.eval.run import rundir
from vista_mani.eval.run.config import (
    EvalConfig,
    EvalConfigError,
    RunPlan,
    WorkerSetup,
    env_task,
    one_line,
    prepare,
    resume_state,
)
from vista_mani.eval.run.pool import RunInterrupted, run_in_process, run_pool
from vista_mani.eval.run.records import EpisodeRecord
from vista_mani.eval.run.tasks import SCORERS, TaskScorer


@dataclass
class EvalResult:
    """What :func:`evaluate` did: the run directory, all records of the selected episodes (split
    order), the summary written, and counts of this invocation's work."""

    out: Path
    records: list[dict]
    summary: dict
    ran: int
    skipped: int
    errors: int
    worker_crashes: int
    retried: int = 0
    """Error records dropped by ``retry_errors`` (their episodes ran again)."""


class RunTerminated(KeyboardInterrupt):
    """SIGTERM reached the run: raised in the main thread so that every ``finally`` stops the
    workers, closes ``episodes.jsonl`` and releases the lock; the run is resumable."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"signal {signum}")
        self.signum = signum


def write_run_summary(
    out: Path, records: list[dict], provenance: Any, order: list[str], seed: int
) -> dict:
    """summary.json / summary.md of ``records`` (one writer for ``evaluate`` and ``merge``)."""
    summary = R.write_summary(out, records, provenance, order, seed=seed)
    return _add_task_metrics(out, summary, records, seed)


def _add_task_metrics(out: Path, summary: dict, records: list[dict], seed: int) -> dict:
    """Add the tasks' own metrics (R2R: nDTW, SDTW) to summary.json and a table of them per task to
    summary.md; the summary unchanged when the records' tasks have none."""
    scorers: list[TaskScorer] = []
    for rec in records:
        scorer = SCORERS.get(str(rec.get("task")))
        if scorer is not None and scorer.task_metrics and scorer not in scorers:
            scorers.append(scorer)
    if not scorers:
        return summary
    names = [m.name for sc in scorers for m in sc.task_metrics]
    s = stats.summarize(records, names, seed=seed)
    summary = dict(summary)
    summary["metrics"] = {**summary.get("metrics", {}), **R.to_jsonable(s["metrics"])}
    summary["invalid"] = {**summary.get("invalid", {}), **s["invalid"]}
    R.atomic_write_json(out / R.SUMMARY_JSON, summary)
    md = R.render_summary_md(summary).rstrip("\n")
    for sc in scorers:
        rows = [
            {
                "metric": f"{m.name} ({m.label})",
                "estimate": summary["metrics"][m.name],
                "n": summary["metrics"][m.name].get("n"),
                "invalid": summary["invalid"].get(m.name, 0),
            }
            for m in sc.task_metrics
        ]
        md += f"\n\n## {sc.summary_title}\n\n"
        md += stats.format_table(rows, ["metric", "estimate", "n", "invalid"]).rstrip("\n") + "\n"
    R.atomic_write_text(out / R.SUMMARY_MD, md)
    return summary


def load_episode_set(config: EvalConfig) -> Any:
    """``--episodes-file``: the user's episodes, every record validated first
    (:mod:`vista_mani.eval.run.episode_file`); None without one."""
    if config.episodes_file is None:
        return None
    path = Path(config.episodes_file)
    if not path.is_file():
        raise EvalConfigError(f"--episodes-file {path}: no such file")
    try:
        from vista_mani.eval.run.episode_file import EpisodeFileError, load_episodes_file
    except ImportError as e:
        raise EvalConfigError(f"--episodes-file: episode files are not available ({e})") from None
    try:
        return load_episodes_file(path, config.env_id, dataset_root=config.dataset_root)
    except EpisodeFileError as e:
        raise EvalConfigError(f"--episodes-file: {one_line(e)}") from None


def _check_backend(config: EvalConfig) -> None:
    if config.backend == "ray" and importlib.util.find_spec("ray") is None:
        raise EvalConfigError(
            "--backend ray: Ray is not installed (scripts/setup.sh installs it; docs/cluster.md)"
        )
    if config.backend == "ray" and config.ray_address is not None:
        from vista_mani.eval.run.ray_pool import check_ray_address

        check_ray_address(config.ray_address)  # before any folder is locked or written


def run_jobs(
    config: EvalConfig,
    setup: WorkerSetup,
    jobs: list[tuple[int, dict]],
    on_record: Callable[[EpisodeRecord], None],
    stats: dict | None = None,
) -> int:
    """Run ``jobs`` on the configured backend; the number of worker crashes and timeouts.
    ``stats`` (filled by the backend): crashes, timeouts, recycled workers, worker RSS in MiB."""
    if config.backend == "ray":
        from vista_mani.eval.run.ray_pool import run_ray

        return run_ray(setup, jobs, config.workers, on_record, stats, address=config.ray_address)
    if config.workers == 0:
        print(
            "[vista-mani] --workers 0: the policy runs in this process, without isolation (a "
            "policy that exits the process or hangs ends the run; --workers 1 isolates it)",
            file=sys.stderr,
        )
        run_in_process(setup, jobs, on_record)
        return 0
    return run_pool(setup, jobs, config.workers, on_record, stats=stats)


@contextlib.contextmanager
def _sigterm_stops_the_run() -> Iterator[None]:
    """SIGTERM raises :class:`RunTerminated` in the main thread while the run goes on."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise RunTerminated(signum)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _identity(config: EvalConfig, plan: RunPlan, commit: str | None) -> dict[str, Any]:
    return rundir.run_identity(
        env=config.env_id,
        task=env_task(config.env_id),
        split=config.split,
        dataset_sha256=getattr(plan.episode_set, "sha256", None),
        preset=plan.preset.to_dict(),
        agent=config.agent,
        agent_options=plan.options,
        privileged=plan.privileged,
        privileged_keys=plan.setup.privileged_keys,
        sensors=plan.setup.sensors,
        seed=config.seed,
        shard=config.shard,
        git_commit=commit,
    )


def _run_info(config: EvalConfig, plan: RunPlan, dirty: bool | None) -> dict[str, Any]:
    """How the run goes (recorded in run.json, not compared on resume)."""
    import os
    import socket

    return R.to_jsonable(
        {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "git_dirty": dirty,
            "backend": config.backend,
            "ray_address": config.ray_address,
            "workers": config.workers,
            "batch_size": config.batch_size,
            "episode_timeout": config.episode_timeout,
            "max_worker_rss_mb": config.max_worker_rss_mb,
            "episodes_requested": config.episodes,
            "episode_ids": config.episode_ids,
            "episodes_selected": len(plan.selected),
            "episodes_file": config.episodes_file,
            "dataset_root": config.dataset_root,
            "retry_errors": config.retry_errors,
            "command_line": config.command_line,
        }
    )


def evaluate(config: EvalConfig, episode_set: Any = None) -> EvalResult:
    """Run (or resume) an evaluation and write its results; see :mod:`vista_mani.eval.run`.

    ``episode_set`` (an object with ``.episodes`` and ``.sha256``) replaces ``load_split`` (tests).
    Raises :class:`EvalConfigError` for bad input (before writing anything), a run directory that
    another run holds, or a ``--resume`` of another configuration; :class:`WorkerStartError` when no
    worker can start; :class:`RunTerminated` on SIGTERM (the run stays resumable).
    """
    out = Path(config.out)
    rundir.check_unlocked(out)
    if episode_set is None:
        episode_set = load_episode_set(config)
    plan = prepare(config, episode_set)
    _check_backend(config)
    commit, dirty = R.git_state()
    identity = _identity(config, plan, commit)
    lock = rundir.RunLock(out).acquire()
    try:
        with _sigterm_stops_the_run():
            return _run_locked(config, plan, identity, _run_info(config, plan, dirty))
    finally:
        lock.release()


def _run_locked(
    config: EvalConfig, plan: RunPlan, identity: dict[str, Any], info: dict[str, Any]
) -> EvalResult:
    out = Path(config.out)
    plan = resume_state(config, plan)  # again, now that no other run can write the file
    rundir.start_run_json(
        out,
        identity,
        {**info, "records_before": len(plan.done)},
        plan.order,
        resume=config.resume,
        force=config.force,
    )
    if plan.dropped_partial:
        R.repair_jsonl(plan.jsonl)
        print(f"[vista-mani] {plan.jsonl}: dropped a half-written last line", file=sys.stderr)
    retried = 0
    if config.retry_errors:
        retried = rundir.drop_records(plan.jsonl, [str(ep["id"]) for ep in plan.selected])
        if retried:
            print(
                f"[vista-mani] --retry-errors: running {retried} error episodes again",
                file=sys.stderr,
            )
    jobs = plan.jobs()
    skipped = len(plan.selected) - len(jobs)
    new_records: list[dict] = []
    bar = None
    if config.progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=len(plan.selected),
            initial=skipped,
            desc=f"{config.agent}/{config.split}",
            unit="ep",
            dynamic_ncols=True,
        )
    writer = R.JsonlWriter(plan.jsonl)
    successes = 0

    def on_record(record: EpisodeRecord) -> None:
        nonlocal successes
        rec = record.to_json()
        writer.write(rec)
        new_records.append(rec)
        successes += int(bool(rec.get("success")))
        if bar is not None:
            bar.set_postfix(SR=f"{successes / len(new_records):.3f}", refresh=False)
            bar.update(1)

    crashes = 0
    worker_stats: dict = {}
    try:
        if jobs:
            crashes = run_jobs(config, plan.setup, jobs, on_record, worker_stats)
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    wanted = {str(ep["id"]) for ep in plan.selected}
    records = R.sort_records(
        [r for r in R.read_jsonl(plan.jsonl).records if str(r.get("episode_id")) in wanted],
        plan.order,
    )
    provenance = R.Provenance.collect(
        env_id=config.env_id,
        split=config.split,
        preset=plan.preset.to_dict(),
        dataset_sha256=getattr(plan.episode_set, "sha256", None),
        base_seed=config.seed,
        agent=config.agent,
        agent_options=plan.options,
        privileged=plan.privileged,
        workers=config.workers,
        episodes_requested=config.episodes,
        command_line=config.command_line,
        extra={
            "episodes_selected": len(plan.selected),
            "resumed_records": skipped,
            "shard": None if config.shard is None else list(config.shard),
            "backend": config.backend,
            "batch_size": config.batch_size,
            "privileged_keys": list(plan.setup.privileged_keys),
            "sensors": list(plan.setup.sensors),
            "episodes_file": config.episodes_file,
            "episode_timeout_s": config.episode_timeout,
            "max_worker_rss_mb": config.max_worker_rss_mb,
            "workers_this_session": R.to_jsonable(worker_stats),
        },
    )
    summary = write_run_summary(out, records, provenance, plan.order, config.seed)
    return EvalResult(
        out=out,
        records=records,
        summary=summary,
        ran=len(new_records),
        skipped=skipped,
        errors=sum(1 for r in new_records if r.get("termination") == "error"),
        worker_crashes=crashes,
        retried=retried,
    )


def cli(args: Any) -> int:
    """``vista-mani eval`` (the parser is in :mod:`vista_mani.cli`): 0 done, 1 a worker could not
    start, 2 bad input (one line naming the argument and value), 128 + signal when stopped."""
    from vista_mani.agents.api import parse_agent_opts
    from vista_mani.eval.run.config import WorkerStartError

    prog = "vista-mani eval"

    def error(msg: str, code: int) -> int:
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return code

    try:
        options = parse_agent_opts(args.agent_opt)
    except ValueError as e:
        return error(str(e), 2)
    config = EvalConfig(
        out=args.out,
        env_id=args.env,
        split=args.split,
        agent=args.agent,
        agent_options=options,
        episodes=args.episodes,
        workers=args.workers,
        preset=args.preset,
        seed=args.seed,
        resume=args.resume,
        video=args.video,
        width=args.width,
        height=args.height,
        dataset_root=args.dataset_root,
        progress=not args.no_progress,
        command_line=getattr(args, "argv", None),
        episode_ids=args.episode_ids,
        episodes_file=args.episodes_file,
        shard=args.shard,
        backend=args.backend,
        ray_address=args.ray_address,
        episode_timeout=args.episode_timeout,
        max_worker_rss_mb=args.max_worker_rss,
        force=args.force,
        retry_errors=args.retry_errors,
        batch_size=getattr(args, "batch_size", 1),
    )
    try:
        res = evaluate(config)
    except (EvalConfigError, R.ResultsError) as e:
        return error(one_line(e), 2)
    except WorkerStartError as e:
        return error(str(e), 1)
    except KeyboardInterrupt as e:
        print(
            f"\n{prog}: interrupted; finished episodes are in {args.out}/episodes.jsonl "
            "(continue with --resume)",
            file=sys.stderr,
        )
        term = isinstance(e, RunInterrupted)  # the pool's own SIGTERM handler
        return 128 + int(getattr(e, "signum", signal.SIGTERM if term else signal.SIGINT))
    print((res.out / R.SUMMARY_MD).read_text(encoding="utf-8"))
    print(
        f"{res.summary['episodes']} episodes ({res.ran} run now, {res.skipped} resumed, "
        f"{res.errors} errors, {res.worker_crashes} workers replaced after a crash or timeout) -> {res.out}"
    )
    return 0
