"""``evaluate(EvalConfig(...)) -> EvalResult``: check the configuration, run the episodes that are not
done yet, append each record to ``episodes.jsonl`` the moment it arrives (flush + fsync), then write
``summary.json`` / ``summary.md`` from the file, sorted by the split's order."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vista_mani.eval import results as R
from vista_mani.eval import stats
from vista_mani.eval.run.config import EvalConfig, prepare
from vista_mani.eval.run.pool import run_in_process, run_pool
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


def evaluate(config: EvalConfig, episode_set: Any = None) -> EvalResult:
    """Run (or resume) an evaluation and write its results; see :mod:`vista_mani.eval.run`.

    ``episode_set`` (an object with ``.episodes`` and ``.sha256``) replaces ``load_split`` (tests).
    Raises :class:`EvalConfigError` for bad input (before writing anything) and
    :class:`WorkerStartError` when no worker can start.
    """
    plan = prepare(config, episode_set)
    out = Path(config.out)
    if plan.dropped_partial:
        R.repair_jsonl(plan.jsonl)
        print(f"[vista-mani] {plan.jsonl}: dropped a half-written last line", file=sys.stderr)
    jobs = [(i, ep) for i, ep in enumerate(plan.selected) if str(ep["id"]) not in plan.done]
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
    try:
        if jobs:
            if config.workers == 0:
                run_in_process(plan.setup, jobs, on_record)
            else:
                crashes = run_pool(plan.setup, jobs, config.workers, on_record)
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
        extra={"episodes_selected": len(plan.selected), "resumed_records": skipped},
    )
    out.mkdir(parents=True, exist_ok=True)
    summary = R.write_summary(out, records, provenance, plan.order, seed=config.seed)
    summary = _add_task_metrics(out, summary, records, config.seed)
    return EvalResult(
        out=out,
        records=records,
        summary=summary,
        ran=len(new_records),
        skipped=skipped,
        errors=sum(1 for r in new_records if r.get("termination") == "error"),
        worker_crashes=crashes,
    )
