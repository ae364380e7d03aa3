"""Comparison report over finished runs: ``vista-mani report RUN_DIR [RUN_DIR ...] --out docs/report.md``.

Built only from the run directories' ``summary.json`` files (each carries its provenance), so a
report can be regenerated anywhere the run folders are. Sections: one table comparing the runs
(agent, preset, split, N, SR, SPL, SoftSPL, DTG with 95 % bootstrap CIs), per-category SR / SPL, the
failure taxonomy, and the provenance of each run. Runs under different presets are flagged: their
numbers are not comparable.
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
    lines += ["## Overview (mean [95 % bootstrap CI])", ""]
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
        ),
        "",
    ]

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


def _mean(v: float | None) -> str:
    return format_number(v, 3, missing="n/a")


def write_report(
    run_dirs: Sequence[str | os.PathLike], out: str | os.PathLike, title: str = "vista-mani results"
) -> Path:
    """Build the report and write it atomically to ``out``."""
    text = build_report(run_dirs, title)
    R.atomic_write_text(out, text)
    return Path(out)
