"""Aggregation of per-episode records: means with 95 % bootstrap CIs, breakdowns, tables.

Records are dicts (one per episode, e.g. the output of ``metrics.episode_metrics`` plus metadata
such as ``object_type``). NaN, inf, missing and non-numeric values are never averaged silently:
they are excluded from the mean and counted under ``"invalid"``. Booleans count as 0/1.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

from vista_mani.eval.metrics import FAILURE_MODES


def bootstrap_ci(
    values: Sequence[float], n_boot: int = 2000, alpha: float = 0.05, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean: the alpha/2 and 1 - alpha/2 quantiles of the means of
    ``n_boot`` resamples (with replacement, size n). Deterministic for a seed; vectorised.

    One value v gives (v, v). Empty input and NaN / inf raise ``ValueError``.
    """
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("bootstrap_ci: values is empty")
    if not np.all(np.isfinite(x)):
        raise ValueError("bootstrap_ci: values contains NaN or inf")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    if x.size == 1 or np.all(x == x[0]):
        v = float(x[0])
        return v, v
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    means = x[idx].mean(axis=1)
    lo, hi = np.quantile(means, [alpha / 2.0, 1.0 - alpha / 2.0])
    return float(lo), float(hi)


def _as_number(v) -> float | None:
    """A finite float for bool / int / float values (numpy scalars included), else None."""
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if isinstance(v, (bool, np.bool_)):
        return float(bool(v))
    if isinstance(v, numbers.Real):
        f = float(v)
        return f if math.isfinite(f) else None
    return None


def summarize(records: list[dict], metrics: list[str], seed: int = 0) -> dict:
    """Mean, 95 % bootstrap CI and valid count per metric.

    Returns {"episodes": n, "metrics": {name: {"mean": m, "ci95": [lo, hi], "n": k}},
    "invalid": {name: count}}. k = number of finite values; a metric with none has mean and ci95
    None.
    """
    out: dict = {"episodes": len(records), "metrics": {}, "invalid": {}}
    for name in metrics:
        vals = [_as_number(r.get(name)) for r in records]
        good = [v for v in vals if v is not None]
        out["invalid"][name] = len(vals) - len(good)
        if good:
            lo, hi = bootstrap_ci(good, seed=seed)
            out["metrics"][name] = {"mean": float(np.mean(good)), "ci95": [lo, hi], "n": len(good)}
        else:
            out["metrics"][name] = {"mean": None, "ci95": None, "n": 0}
    return out


def group_by(records: list[dict], key: str) -> dict[str, list[dict]]:
    """Records grouped by ``str(record.get(key))``, groups in sorted order (order-independent)."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        groups.setdefault(str(r.get(key)), []).append(r)
    return {k: groups[k] for k in sorted(groups)}


def per_group_summary(
    records: list[dict], key: str, metrics: list[str], seed: int = 0
) -> dict[str, dict]:
    """{group: summarize(group_records, metrics)} for each value of ``key`` (e.g. object_type)."""
    return {g: summarize(rs, metrics, seed=seed) for g, rs in group_by(records, key).items()}


def failure_taxonomy(records: list[dict]) -> dict[str, dict]:
    """Counts and fractions of ``record["failure_mode"]``.

    Always lists the five modes of ``metrics.FAILURE_MODES`` (zero counts included), then any other
    value seen; a missing field counts as "unknown". fraction = count / len(records) (0 if empty).
    """
    counts = {m: 0 for m in FAILURE_MODES}
    for r in records:
        mode = r.get("failure_mode")
        mode = "unknown" if mode is None else str(mode)
        counts[mode] = counts.get(mode, 0) + 1
    n = len(records)
    return {m: {"count": c, "fraction": (c / n if n else 0.0)} for m, c in counts.items()}


def format_estimate(entry, mean_digits: int = 3, ci_digits: int = 2) -> str:
    """ "0.532 [0.49, 0.57]" for a summary entry {"mean", "ci95", ...}; "n/a" when mean is None."""
    if entry.get("mean") is None:
        return "n/a"
    s = f"{entry['mean']:.{mean_digits}f}"
    ci = entry.get("ci95")
    if ci is not None:
        s += f" [{ci[0]:.{ci_digits}f}, {ci[1]:.{ci_digits}f}]"
    return s


def _cell(v) -> str:
    if isinstance(v, dict) and "mean" in v:
        s = format_estimate(v)
    elif v is None:
        s = ""
    elif isinstance(v, (bool, np.bool_)):
        s = str(bool(v))
    elif isinstance(v, numbers.Integral):
        s = str(int(v))
    elif isinstance(v, numbers.Real):
        s = f"{float(v):.3f}"
    else:
        s = str(v)
    return s.replace("|", "\\|").replace("\n", " ")


def format_table(summary_rows: list[dict], columns: list[str]) -> str:
    """Markdown table: one header row of ``columns``, one line per row dict.

    Cells: summary entries ({"mean", "ci95", "n"}) as "0.532 [0.49, 0.57]", floats with 3 decimals,
    ints and strings as is, missing keys empty. E.g. rows = [{"category": c, "episodes":
    s["episodes"], **s["metrics"]} for c, s in per_group_summary(...).items()].
    """
    lines = [
        "| " + " | ".join(_cell(c) for c in columns) + " |",
        "|" + "|".join("---" for _ in columns) + "|",
    ]
    for row in summary_rows:
        lines.append("| " + " | ".join(_cell(row.get(c)) for c in columns) + " |")
    return "\n".join(lines) + "\n"
