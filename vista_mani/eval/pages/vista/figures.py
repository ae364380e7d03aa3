"""The VISTA page's figures: SR / SPL per ablation, and success per shortest-path length."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vista_mani.eval.pages.vista.model import BUCKET_NAMES, ChartPanel, ShareRow, VistaResults
from vista_mani.eval.pages.vista.render import ABLATION_FIGURE, LENGTH_FIGURE


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)


def ablation_chart(panels: list[ChartPanel], path: Path) -> None:
    """Bar chart of SR and SPL (95 % CI error bars) for VISTA and each ablation, one panel per task."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 3.6), squeeze=False)
    for ax, panel in zip(axes[0], panels, strict=True):
        xs = np.arange(len(panel.bars))
        for j, (key, colour) in enumerate((("success", "#3465a4"), ("spl", "#f57900"))):
            means, errs = [], [[], []]
            for _, row in panel.bars:
                entry = row.metrics[key]
                m = 100 * entry["mean"] if entry["mean"] is not None else 0.0
                lo, hi = (100 * c for c in entry["ci95"]) if entry["ci95"] else (0.0, 0.0)
                means.append(m)
                errs[0].append(max(0.0, m - lo))
                errs[1].append(max(0.0, hi - m))
            ax.bar(
                xs + (j - 0.5) * 0.38,
                means,
                0.38,
                yerr=errs,
                capsize=3,
                color=colour,
                label="SR" if key == "success" else "SPL",
            )
        ax.set_xticks(xs, [name for name, _ in panel.bars], rotation=20, ha="right", fontsize=8)
        ax.set_ylabel("%")
        n = panel.bars[0][1].n if panel.bars else 0
        ax.set_title(f"{panel.title} (n = {n} paired episodes)", fontsize=9)
        ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
    _save(fig, path)


def length_plot(rows: list[ShareRow], path: Path) -> None:
    """Success rate per shortest-path-length bucket, one line per agent."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for row in rows:
        ys = [cell.pct if cell else np.nan for cell in row.cells]
        ax.plot(BUCKET_NAMES, ys, marker="o", label=row.label)
    ax.set_xlabel("shortest path length (val ObjectNav)")
    ax.set_ylabel("success rate (%)")
    ax.legend(fontsize=7)
    _save(fig, path)


def draw_figures(results: VistaResults, fig_dir: Path) -> None:
    """The two figures ``render_markdown`` links (only when VISTA has run on val)."""
    section = results.objectnav
    if section is None:
        return
    length_plot(section.by_length, fig_dir / LENGTH_FIGURE)
    panels = [section.chart]
    if results.r2r and results.r2r.chart:
        panels.append(results.r2r.chart)
    ablation_chart(panels, fig_dir / ABLATION_FIGURE)
