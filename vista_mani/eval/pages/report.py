"""Comparison report over finished runs: ``vista-mani report RUN_DIR [RUN_DIR ...] --out FILE``.

Built from the run directories' ``summary.json`` files (each carries its provenance), so a report
can be regenerated anywhere the run folders are. Sections: one table comparing the runs (agent,
preset, split, N, SR, SPL, SoftSPL, DTG with 95 % intervals: Wilson for rates, bootstrap otherwise),
paired differences to the first run, per-category SR / SPL, the failure taxonomy, and the provenance
of each run. Runs under different presets are flagged: their numbers are not comparable.

Paired differences use the runs' ``episodes.jsonl`` too: when a run played episodes the first run
also played (same env, data set and preset), the difference per shared episode has a far tighter
interval than two independent means, since both runs see the same easy and hard episodes.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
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


def build_report(run_dirs: Sequence[str | os.PathLike], title: str = "vista-mani results") -> str:
    """The Markdown report for ``run_dirs`` (raises :class:`ResultsError` naming a bad run)."""
    if not run_dirs:
        raise R.ResultsError("no run directories given")
    dirs = [Path(d) for d in run_dirs]
    summaries = [R.load_summary(d) for d in dirs]
    names = [d.name for d in dirs]
    labels = [_run_label(d, names) for d in dirs]
    lines = [f"# {title}", ""]
    presets = {s["provenance"].get("preset", {}).get("name") for s in summaries}
    if len(presets) > 1:
        lines += [
            f"**Note:** these runs use different presets ({', '.join(sorted(map(str, presets)))}); "
            "numbers are comparable only within one preset.",
            "",
        ]
    lines += ["## Overview (mean [95 % CI])", ""]
    # route runs (R2R) also report how closely the path followed the reference path
    metrics = list(MAIN_METRICS) + [
        m for m in ROUTE_METRICS if any(m in s.get("metrics", {}) for s in summaries)
    ]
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
            row[ROUTE_LABELS.get(m) or R.METRIC_LABELS[m]] = s["metrics"].get(m)
        rows.append(row)
    cols = ["run", "agent", "preset", "split", "N"]
    cols += [ROUTE_LABELS.get(m) or R.METRIC_LABELS[m] for m in metrics]
    lines.append(stats.format_table(rows, cols))
    lines += [
        "SR = success rate, SPL = success weighted by path length, SoftSPL = progress weighted by "
        "path length, DTG = final geodesic distance to the goal (m)"
        + (
            "; nDTW = normalised dynamic time warping to the reference path, sDTW = SR x nDTW "
            "(route runs; empty for runs without a reference path)."
            if len(metrics) > len(MAIN_METRICS)
            else "."
        )
        + " Intervals: Wilson score for rates (SR), percentile bootstrap otherwise.",
        "",
    ]
    lines += _paired_section(dirs, labels, summaries, metrics)

    lines += ["## Per category (SR / SPL)", ""]
    cats = sorted({c for s in summaries for c in s.get("per_category", {})})
    if cats:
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
        lines.append(stats.format_table(rows, ["category", *labels]))
    else:
        lines += ["(no per-category data)", ""]

    lines += ["## Failure taxonomy (count, fraction of episodes)", ""]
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
    lines.append(stats.format_table(rows, ["run", *modes]))
    lines += [
        "exploration = timed out, target never seen; planning = timed out, target seen; vision = "
        "stopped at a wrong place; error = the policy or the simulator failed.",
        "",
        "## Provenance",
        "",
    ]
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
    lines.append(
        stats.format_table(
            rows, ["run", "preset", "data set sha256", "seed", "vista-mani", "terminations", "date"]
        )
    )
    return "\n".join(lines)


def _episode_values(run_dir: Path) -> dict[str, dict] | None:
    """The run's records by episode id (the first per id, as in its summary); None without any."""
    recs = R.read_jsonl(run_dir / R.EPISODES_FILE).records
    if not recs:
        return None
    return {str(r.get("episode_id")): r for r in R.sort_records(recs, None)}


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
    dirs: Sequence[Path],
    labels: Sequence[str],
    summaries: Sequence[Mapping[str, Any]],
    metrics: Sequence[str],
) -> list[str]:
    """Run minus the first run over their shared episodes, per metric; [] with nothing to pair."""
    if len(dirs) < 2:
        return []
    base = _episode_values(dirs[0])
    if base is None:
        return []
    rows, notes = [], []
    names = [ROUTE_LABELS.get(m) or R.METRIC_LABELS[m] for m in metrics]
    for d, label, s in zip(dirs[1:], labels[1:], summaries[1:], strict=True):
        why = _pairing_problem(summaries[0], s)
        other = _episode_values(d) if why is None else None
        shared = sorted(set(base) & set(other)) if other is not None else []
        if why is None and not shared:
            why = "no shared episodes" if other is not None else "no episodes.jsonl"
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
        return []
    lines = [f"## Paired differences (run - {labels[0]}, over shared episodes)", ""]
    if rows:
        lines.append(stats.format_table(rows, ["run", "shared N", *names]))
        lines += [
            "Mean per-episode difference over the episodes both runs played, with its 95 % "
            "interval: Newcombe's paired score interval for SR, a paired bootstrap (episodes "
            "resampled) otherwise. An interval that excludes 0 is a difference these episodes "
            "resolve.",
            "",
        ]
    lines += [*notes, ""] if notes else []
    return lines


def _mean(v: float | None) -> str:
    return format_number(v, 3, missing="n/a")


def write_report(
    run_dirs: Sequence[str | os.PathLike], out: str | os.PathLike, title: str = "vista-mani results"
) -> Path:
    """Build the report and write it atomically to ``out``."""
    text = build_report(run_dirs, title)
    R.atomic_write_text(out, text)
    return Path(out)
