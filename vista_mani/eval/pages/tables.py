"""Markdown tables and number cells for the results pages, so every page prints a value one way.

The per-run summary tables (``summary.md``, ``vista-mani report``) use ``eval.stats.format_table``,
which formats summary entries itself; the pages build their own cells with the helpers here.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def table_header(columns: Sequence[object]) -> list[str]:
    """The header row and the ``|---|`` rule of a Markdown table."""
    return [table_row(columns), "|" + "---|" * len(columns)]


def table_row(cells: Iterable[object]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def markdown_table(columns: Sequence[object], rows: Iterable[Iterable[object]]) -> list[str]:
    return table_header(columns) + [table_row(r) for r in rows]


def format_number(value: float | None, digits: int = 2, scale: float = 1.0, missing="-") -> str:
    """``scale * value`` with ``digits`` decimals; ``missing`` for None and NaN."""
    if value is None or value != value:
        return missing
    return f"{scale * value:.{digits}f}"


def format_percent(value: float | None, digits: int = 1) -> str:
    """A fraction in percent ('-' for None and NaN)."""
    return format_number(value, digits, scale=100)


def format_ci(entry: dict | None, scale: float = 100.0, digits: int = 1) -> str:
    """'mean [lo, hi]' of a summary entry ({"mean", "ci95"}) times ``scale``; '-' without a mean."""
    if not entry or entry.get("mean") is None:
        return "-"
    lo, hi = entry.get("ci95") or (None, None)
    text = f"{scale * entry['mean']:.{digits}f}"
    if lo is not None:
        text += f" [{scale * lo:.{digits}f}, {scale * hi:.{digits}f}]"
    return text


def format_interval(lo: float, hi: float, digits: int = 1) -> str:
    """'[lo, hi]' with signs, for an interval of a difference."""
    return f"[{lo:+.{digits}f}, {hi:+.{digits}f}]"


def not_run_row(label: str, empty_cells: int) -> str:
    """A row for an agent or split without a finished run."""
    return f"| {label} | - | not run yet |" + " |" * empty_cells
