"""Matplotlib set-up for byte-stable PNGs, and the per-split histograms of a task."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

DPI = 90
PNG_META = {"Software": None}  # no matplotlib version string: same bytes across installs
SPLIT_COLORS = {
    "train": "#1f77b4",
    "val": "#ff7f0e",
    "val_seen": "#ff7f0e",
    "val_unseen": "#2ca02c",
    "val_unseen_phrasing": "#9467bd",
    "test": "#d62728",
    "mini": "#7f7f7f",
}


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend with the fixed font of every data set figure."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {"font.family": "DejaVu Sans", "svg.hashsalt": "vista-mani", "path.simplify": True}
    )
    return plt


def save_png(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, metadata=PNG_META)
    pyplot().close(fig)
    return path


def histogram_png(
    series: Sequence[tuple[str, Sequence[float]]],
    path: Path,
    xlabel: str,
    title: str,
    integer: bool = False,
) -> Path:
    """(split, values) series overlaid, as the fraction of the split's episodes per bin."""
    plt = pyplot()
    vals = [np.asarray(v, dtype=float) for _, v in series]
    allv = np.concatenate([v for v in vals if v.size] or [np.zeros(1)])
    lo, hi = float(allv.min()), float(allv.max())
    if integer:
        bins = np.arange(math.floor(lo), math.ceil(hi) + 2) - 0.5
    else:
        bins = np.linspace(math.floor(lo), math.ceil(hi) if hi > lo else lo + 1, 31)
    fig, ax = plt.subplots(figsize=(8, 4.2), layout="constrained")
    for (split, _), v in zip(series, vals, strict=True):
        if not v.size:
            continue
        ax.hist(
            v,
            bins=bins,
            weights=np.full(v.shape, 1.0 / v.size),
            histtype="step",
            linewidth=1.8,
            color=SPLIT_COLORS.get(split),
            label=f"{split} (n={v.size}, mean {v.mean():.1f})",
        )
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of the split")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    return save_png(fig, path)
