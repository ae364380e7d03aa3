"""Aggregation of per-episode records: means with 95 % intervals, paired differences, tables.

Records are dicts (one per episode, e.g. the output of ``metrics.episode_metrics`` plus metadata
such as ``object_type``). NaN, inf, missing and non-numeric values are never averaged silently:
they are excluded from the mean and counted under ``"invalid"``. Booleans count as 0/1.

Intervals: a rate (a 0/1 metric such as SR or oracle success) gets the Wilson score interval, which
is never zero-width (at 0/6 it is [0, 0.39]; a percentile bootstrap would say [0, 0]); a continuous
metric (SPL, DTG, nDTW, ...) gets the percentile bootstrap of the mean. Two runs over the same
episodes are compared per episode (:func:`paired_difference`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from statistics import NormalDist

import numpy as np

from vista_mani.eval.metrics import FAILURE_MODES

RATE_METRICS: tuple[str, ...] = ("success", "oracle_success", "env_success")
"""Metrics that are rates: their 0/1 values get the Wilson interval even when stored as 0 / 1
numbers; any other metric whose values are all booleans is treated as a rate too."""
WILSON = "wilson"
BOOTSTRAP = "bootstrap"
NEWCOMBE = "newcombe"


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


def _z(alpha: float) -> float:
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    return NormalDist().inv_cdf(1.0 - alpha / 2.0)


def wilson_ci(successes: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Wilson score interval of the rate ``successes / n``: its width stays > 0 at 0 / n and n / n,
    where the sample proportion has no spread. ``n`` must be > 0 and 0 <= successes <= n."""
    if n <= 0:
        raise ValueError(f"wilson_ci: n must be > 0, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_ci: successes must be in [0, {n}], got {successes}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(1.0 - alpha, method="wilson")
    return float(ci.low), float(ci.high)


def is_rate(values: Sequence[float], name: str | None = None, raw: Sequence | None = None) -> bool:
    """True when ``values`` are all 0 or 1 and the metric is a rate: ``name`` in
    :data:`RATE_METRICS`, or every raw value (before conversion to float) a boolean."""
    if len(values) == 0 or any(v not in (0.0, 1.0) for v in values):
        return False
    if name in RATE_METRICS:
        return True
    return raw is not None and all(isinstance(v, (bool, np.bool_)) for v in raw)


def mean_ci(
    values: Sequence[float], rate: bool, seed: int = 0, alpha: float = 0.05
) -> tuple[float, float, str]:
    """(lo, hi, method): Wilson for a rate (0/1 values), the percentile bootstrap otherwise."""
    if rate:
        lo, hi = wilson_ci(int(round(sum(values))), len(values), alpha)
        return lo, hi, WILSON
    lo, hi = bootstrap_ci(values, seed=seed, alpha=alpha)
    return lo, hi, BOOTSTRAP


def newcombe_paired_ci(
    a: Sequence[float], b: Sequence[float], alpha: float = 0.05
) -> tuple[float, float]:
    """Interval of rate(b) - rate(a) for paired 0/1 outcomes: Newcombe's (1998) square-and-add
    method 10, built from the two Wilson intervals and the (corrected) phi correlation of the
    pairs, so it is not zero-width when every pair agrees (a bootstrap of all-zero differences is
    [0, 0])."""
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    n = x.size
    both, only_a = int(np.sum((x == 1) & (y == 1))), int(np.sum((x == 1) & (y == 0)))
    only_b, neither = int(np.sum((x == 0) & (y == 1))), int(np.sum((x == 0) & (y == 0)))
    pa, pb = (both + only_a) / n, (both + only_b) / n
    la, ua = wilson_ci(both + only_a, n, alpha)
    lb, ub = wilson_ci(both + only_b, n, alpha)
    den = (both + only_a) * (only_b + neither) * (both + only_b) * (only_a + neither)
    cross = both * neither - only_a * only_b
    # the continuity-corrected phi of Newcombe's method 10: shrunk by n / 2, 0 in between
    cross = cross - n / 2.0 if cross > n / 2.0 else (cross if cross < 0 else 0.0)
    phi = cross / math.sqrt(den) if den > 0 else 0.0
    d = pb - pa
    lower = math.sqrt(max(0.0, (pb - lb) ** 2 - 2 * phi * (pb - lb) * (ua - pa) + (ua - pa) ** 2))
    upper = math.sqrt(max(0.0, (ub - pb) ** 2 - 2 * phi * (ub - pb) * (pa - la) + (pa - la) ** 2))
    return float(max(-1.0, d - lower)), float(min(1.0, d + upper))


def paired_difference(
    a: Mapping[str, object],
    b: Mapping[str, object],
    name: str | None = None,
    seed: int = 0,
    alpha: float = 0.05,
    n_boot: int = 2000,
) -> dict:
    """mean(b - a) over the episode ids both runs have a finite value for (``a`` / ``b``: episode
    id -> value), with its 95 % interval: Newcombe's paired interval for a rate (see
    :func:`is_rate`), else the bootstrap of the per-episode differences (resampling episodes keeps
    the pairing). Returns {"mean", "ci95", "n", "ci_method"}; mean and ci95 None when n = 0."""
    ids = sorted(set(a) & set(b))
    pairs = [(_as_number(a[i]), _as_number(b[i]), a[i], b[i]) for i in ids]
    pairs = [p for p in pairs if p[0] is not None and p[1] is not None]
    if not pairs:
        return {"mean": None, "ci95": None, "n": 0, "ci_method": None}
    xa = [p[0] for p in pairs]
    xb = [p[1] for p in pairs]
    raw = [p[2] for p in pairs] + [p[3] for p in pairs]
    diff = np.asarray(xb) - np.asarray(xa)
    if is_rate(xa + xb, name, raw):
        lo, hi = newcombe_paired_ci(xa, xb, alpha)
        method = NEWCOMBE
    else:
        lo, hi = bootstrap_ci(diff, n_boot=n_boot, alpha=alpha, seed=seed)
        method = BOOTSTRAP
    return {"mean": float(diff.mean()), "ci95": [lo, hi], "n": len(pairs), "ci_method": method}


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
    """Mean, 95 % CI and valid count per metric; the CI is Wilson's for a rate (:func:`is_rate`),
    the bootstrap's otherwise.

    Returns {"episodes": n, "metrics": {name: {"mean": m, "ci95": [lo, hi], "n": k, "ci_method":
    "wilson" | "bootstrap"}}, "invalid": {name: count}}. k = number of finite values; a metric with
    none has mean and ci95 None.
    """
    out: dict = {"episodes": len(records), "metrics": {}, "invalid": {}}
    for name in metrics:
        raw = [r.get(name) for r in records]
        vals = [_as_number(v) for v in raw]
        good = [v for v in vals if v is not None]
        out["invalid"][name] = len(vals) - len(good)
        if good:
            valid_raw = [r for r, v in zip(raw, vals, strict=True) if v is not None]
            lo, hi, method = mean_ci(good, is_rate(good, name, valid_raw), seed=seed)
            out["metrics"][name] = {
                "mean": float(np.mean(good)),
                "ci95": [lo, hi],
                "n": len(good),
                "ci_method": method,
            }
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
