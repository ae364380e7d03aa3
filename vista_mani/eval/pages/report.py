"""Comparison report over finished runs: ``vista-mani report RUN_DIR [RUN_DIR ...] --out FILE``.

Built from the run directories' ``summary.json`` files (each carries its provenance), so a report
can be regenerated anywhere the run folders are. Sections: one table comparing the runs (agent,
preset, split, N, SR, SPL, SoftSPL, DTG with 95 % intervals: Wilson for rates, bootstrap otherwise),
paired differences to the first run, per-category and per-split SR / SPL, the failure taxonomy, and
the provenance of each run. Runs under different presets are flagged: their numbers are not
comparable.

Paired differences use the runs' ``episodes.jsonl`` too: when a run played episodes the first run
also played (same env, data set and preset), the difference per shared episode has a far tighter
interval than two independent means, since both runs see the same easy and hard episodes.

:func:`report_data` gathers the sections once; :func:`build_report` writes them as Markdown and
``pages.html_report`` as one self-contained HTML page (with a per-episode gallery).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vista_mani.eval import results as R
from vista_mani.eval import stats
from vista_mani.eval.pages.tables import format_number

MAIN_METRICS: tuple[str, ...] = ("success", "spl", "soft_spl", "distance_to_goal")
PAIRED_PROVENANCE: tuple[str, ...] = ("env_id", "dataset_sha256")
"""Provenance fields two runs must share (with the preset name) for their episodes to be paired."""
ROUTE_METRICS: tuple[str, ...] = ("ndtw", "sdtw")
ROUTE_LABELS: dict[str, str] = {"ndtw": "nDTW", "sdtw": "sDTW"}
TAXONOMY_NOTE = (
    "exploration = timed out, target never seen; planning = timed out, target seen; vision = "
    "stopped at a wrong place; error = the policy or the simulator failed."
)


@dataclass
class Section:
    """One report section: a heading, a table (``columns`` empty: none) and paragraphs after it.

    Cells are summary entries ({"mean", "ci95", ...}), numbers or text; each writer formats them."""

    heading: str
    columns: list[str] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class ReportData:
    """Everything a report shows, gathered once for the Markdown and the HTML writers."""

    title: str
    dirs: list[Path]
    labels: list[str]
    summaries: list[dict[str, Any]]
    records: list[list[dict[str, Any]]]
    """Per run: its episode records sorted by id, the first per id; [] without episodes.jsonl."""
    warnings: list[str]
    sections: list[Section]


def _agent_label(prov: Mapping[str, Any]) -> str:
    opts = prov.get("agent_options") or {}
    label = str(prov.get("agent", "?"))
    if opts:
        label += " (" + ", ".join(f"{k}={v}" for k, v in sorted(opts.items())) + ")"
    if prov.get("privileged"):
        label += " [privileged]"
    return label


def _run_label(run_dir: Path, names: Sequence[str]) -> str:
    return run_dir.name if names.count(run_dir.name) == 1 else str(run_dir)


def metric_label(name: str) -> str:
    return ROUTE_LABELS.get(name) or R.METRIC_LABELS[name]


def report_data(
    run_dirs: Sequence[str | os.PathLike], title: str = "vista-mani results"
) -> ReportData:
    """The report's sections for ``run_dirs`` (raises :class:`ResultsError` naming a bad run)."""
    if not run_dirs:
        raise R.ResultsError("no run directories given")
    dirs = [Path(d) for d in run_dirs]
    summaries = [R.load_summary(d) for d in dirs]
    records = [R.sort_records(R.read_jsonl(d / R.EPISODES_FILE).records, None) for d in dirs]
    names = [d.name for d in dirs]
    labels = [_run_label(d, names) for d in dirs]
    warnings = []
    presets = {s["provenance"].get("preset", {}).get("name") for s in summaries}
    if len(presets) > 1:
        warnings.append(
            f"these runs use different presets ({', '.join(sorted(map(str, presets)))}); "
            "numbers are comparable only within one preset."
        )
    # route runs (R2R) also report how closely the path followed the reference path
    metrics = list(MAIN_METRICS) + [
        m for m in ROUTE_METRICS if any(m in s.get("metrics", {}) for s in summaries)
    ]
    sections = [_overview(labels, summaries, metrics)]
    paired = _paired_section(labels, summaries, records, metrics)
    sections += [paired] if paired is not None else []
    sections += [_per_category(labels, summaries), _per_split(labels, records)]
    sections += [_taxonomy(labels, summaries), _provenance(labels, summaries)]
    return ReportData(title, dirs, labels, summaries, records, warnings, sections)


def _overview(
    labels: Sequence[str], summaries: Sequence[Mapping[str, Any]], metrics: Sequence[str]
) -> Section:
    rows = []
    for label, s in zip(labels, summaries, strict=True):
        prov = s.get("provenance", {})
        row = {
            "run": label,
            "agent": _agent_label(prov),
            "preset": prov.get("preset", {}).get("name"),
            "split": prov.get("split"),
            "N": s.get("episodes"),
        }
        for m in metrics:
            row[metric_label(m)] = s["metrics"].get(m)
        rows.append(row)
    note = (
        "SR = success rate, SPL = success weighted by path length, SoftSPL = progress weighted by "
        "path length, DTG = final geodesic distance to the goal (m)"
        + (
            "; nDTW = normalised dynamic time warping to the reference path, sDTW = SR x nDTW "
            "(route runs; empty for runs without a reference path)."
            if len(metrics) > len(MAIN_METRICS)
            else "."
        )
        + " Intervals: Wilson score for rates (SR), percentile bootstrap otherwise."
    )
    cols = ["run", "agent", "preset", "split", "N", *map(metric_label, metrics)]
    return Section("Overview (mean [95 % CI])", cols, rows, [note])


def _per_category(labels: Sequence[str], summaries: Sequence[Mapping[str, Any]]) -> Section:
    heading = "Per category (SR / SPL)"
    cats = sorted({c for s in summaries for c in s.get("per_category", {})})
    if not cats:
        return Section(heading, notes=["(no per-category data)"])
    rows = []
    for c in cats:
        row: dict[str, Any] = {"category": c}
        for label, s in zip(labels, summaries, strict=True):
            entry = s.get("per_category", {}).get(c)
            if entry is None:
                row[label] = "-"
                continue
            m = entry.get("metrics", {})
            sr, sp = m.get("success", {}).get("mean"), m.get("spl", {}).get("mean")
            row[label] = f"{_mean(sr)} / {_mean(sp)} (n={entry.get('episodes')})"
        rows.append(row)
    return Section(heading, ["category", *labels], rows)


def _per_split(labels: Sequence[str], records: Sequence[Sequence[dict]]) -> Section:
    """SR [95 % CI] / SPL per data set split, from the episode records (a merged run may span
    several splits)."""
    heading = "Per split (SR [95 % CI] / SPL)"
    groups = [stats.per_group_summary(list(r), "split", ["success", "spl"]) for r in records]
    splits = sorted({g for by in groups for g in by})
    if not splits:
        return Section(heading, notes=["(no episodes.jsonl)"])
    rows = []
    for split in splits:
        row: dict[str, Any] = {"split": split}
        for label, by in zip(labels, groups, strict=True):
            s = by.get(split)
            if s is None:
                row[label] = "-"
                continue
            sr, sp = s["metrics"]["success"], s["metrics"]["spl"]
            row[label] = f"{stats.format_estimate(sr)} / {_mean(sp['mean'])} (n={s['episodes']})"
        rows.append(row)
    return Section(heading, ["split", *labels], rows)


def _taxonomy(labels: Sequence[str], summaries: Sequence[Mapping[str, Any]]) -> Section:
    modes: list[str] = []
    for s in summaries:
        for m in s.get("failure_taxonomy", {}):
            if m not in modes:
                modes.append(m)
    rows = []
    for label, s in zip(labels, summaries, strict=True):
        tax = s.get("failure_taxonomy", {})
        row = {"run": label}
        for m in modes:
            e = tax.get(m, {"count": 0, "fraction": 0.0})
            row[m] = f"{e.get('count', 0)} ({100.0 * float(e.get('fraction') or 0.0):.1f} %)"
        rows.append(row)
    heading = "Failure taxonomy (count, fraction of episodes)"
    return Section(heading, ["run", *modes], rows, [TAXONOMY_NOTE])


def _provenance(labels: Sequence[str], summaries: Sequence[Mapping[str, Any]]) -> Section:
    rows = []
    for label, s in zip(labels, summaries, strict=True):
        p = s.get("provenance", {})
        preset = p.get("preset", {})
        rows.append(
            {
                "run": label,
                "preset": f"{preset.get('name')} {preset.get('width')}x{preset.get('height')}, "
                f"vfov {preset.get('vfov_deg')}, {preset.get('max_steps')} steps",
                "data set sha256": str(p.get("dataset_sha256"))[:12],
                "seed": p.get("base_seed"),
                "vista-mani": f"{p.get('package_version')} @ {str(p.get('git_commit'))[:10]}"
                + (" (dirty)" if p.get("git_dirty") else ""),
                "terminations": ", ".join(f"{k} {v}" for k, v in s.get("terminations", {}).items()),
                "date": p.get("timestamp"),
            }
        )
    cols = ["run", "preset", "data set sha256", "seed", "vista-mani", "terminations", "date"]
    return Section("Provenance", cols, rows)


def _pairing_problem(a: Mapping[str, Any], b: Mapping[str, Any]) -> str | None:
    """Why two runs' episodes cannot be paired (their provenance differs), or None."""
    pa, pb = a.get("provenance", {}), b.get("provenance", {})
    for key in PAIRED_PROVENANCE:
        if pa.get(key) != pb.get(key):
            return f"different {key.replace('_', ' ')}"
    if pa.get("preset", {}).get("name") != pb.get("preset", {}).get("name"):
        return "different preset"
    return None


def _signed(entry: Mapping[str, Any]) -> str:
    if entry.get("mean") is None:
        return "n/a"
    lo, hi = entry["ci95"]
    return f"{entry['mean']:+.3f} [{lo:+.2f}, {hi:+.2f}]"


def _paired_section(
    labels: Sequence[str],
    summaries: Sequence[Mapping[str, Any]],
    records: Sequence[Sequence[dict]],
    metrics: Sequence[str],
) -> Section | None:
    """Run minus the first run over their shared episodes, per metric; None with nothing to pair."""
    if len(labels) < 2 or not records[0]:
        return None
    base = {str(r.get("episode_id")): r for r in records[0]}
    rows, notes = [], []
    names = [metric_label(m) for m in metrics]
    for label, s, recs in zip(labels[1:], summaries[1:], records[1:], strict=True):
        why = _pairing_problem(summaries[0], s)
        other = {str(r.get("episode_id")): r for r in recs}
        shared = sorted(set(base) & set(other))
        if why is None and not shared:
            why = "no shared episodes" if other else "no episodes.jsonl"
        if why is not None:
            notes.append(f"{label}: not paired ({why}).")
            continue
        row: dict[str, Any] = {"run": f"{label} - {labels[0]}", "shared N": len(shared)}
        for m, name in zip(metrics, names, strict=True):
            a = {i: base[i].get(m) for i in shared}
            b = {i: other[i].get(m) for i in shared}
            row[name] = _signed(stats.paired_difference(a, b, m))
        rows.append(row)
    if not rows and not notes:
        return None
    section = Section(f"Paired differences (run - {labels[0]}, over shared episodes)")
    if rows:
        section.columns, section.rows = ["run", "shared N", *names], rows
        section.notes.append(
            "Mean per-episode difference over the episodes both runs played, with its 95 % "
            "interval: Newcombe's paired score interval for SR, a paired bootstrap (episodes "
            "resampled) otherwise. An interval that excludes 0 is a difference these episodes "
            "resolve."
        )
    section.notes += notes
    return section


def _mean(v: float | None) -> str:
    return format_number(v, 3, missing="n/a")


def markdown_report(data: ReportData) -> str:
    """The Markdown text of ``data``: one ``##`` heading, table and paragraphs per section."""
    lines = [f"# {data.title}", ""]
    for w in data.warnings:
        lines += [f"**Note:** {w}", ""]
    for s in data.sections:
        lines += [f"## {s.heading}", ""]
        if s.columns:
            lines.append(stats.format_table(s.rows, s.columns))
        for note in s.notes:
            lines += [note, ""]
    return "\n".join(lines)


def build_report(run_dirs: Sequence[str | os.PathLike], title: str = "vista-mani results") -> str:
    """The Markdown report for ``run_dirs`` (raises :class:`ResultsError` naming a bad run)."""
    return markdown_report(report_data(run_dirs, title))


def write_report(
    run_dirs: Sequence[str | os.PathLike], out: str | os.PathLike, title: str = "vista-mani results"
) -> Path:
    """Build the report and write it atomically to ``out``."""
    text = build_report(run_dirs, title)
    R.atomic_write_text(out, text)
    return Path(out)
