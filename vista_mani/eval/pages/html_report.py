"""The HTML report: ``vista-mani report RUN_DIR ... --out report.html``.

One self-contained file (inline CSS, maps as base64 PNGs; no scripts, fonts or other files), so it
can be mailed or attached to a CI run. The tables are those of the Markdown report
(``pages.report.report_data``: overview with 95 % intervals, paired differences, per category, per
split, failure taxonomy, provenance); the gallery (``pages.html_gallery``) adds a top-down map per
episode with its path and outcome, capped at ``--gallery`` maps.
"""

from __future__ import annotations

import html
import numbers
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vista_mani.eval import results as R
from vista_mani.eval.pages.html_gallery import DEFAULT_GALLERY, gallery_html
from vista_mani.eval.pages.report import ReportData, Section, report_data

CSS = """
:root { --fg: #1f2937; --muted: #6b7280; --line: #e5e7eb; --head: #f3f4f6; --accent: #1d4ed8; }
* { box-sizing: border-box; }
body { margin: 0 auto; max-width: 1400px; padding: 24px 32px 48px; color: var(--fg);
  font: 15px/1.45 system-ui, -apple-system, "Segoe UI", "DejaVu Sans", Arial, sans-serif; }
h1 { font-size: 26px; margin: 0 0 4px; }
h2 { font-size: 20px; margin: 32px 0 10px; padding-bottom: 4px;
  border-bottom: 2px solid var(--line); }
h3 { font-size: 16px; margin: 22px 0 4px; }
nav { margin: 8px 0 16px; font-size: 14px; }
nav a { margin-right: 14px; color: var(--accent); text-decoration: none; }
.warn { background: #fef3c7; border-left: 4px solid #f59e0b; padding: 8px 12px; margin: 12px 0; }
.tablewrap { overflow-x: auto; }
table { border-collapse: collapse; font-size: 14px; margin: 4px 0 8px; }
th, td { border: 1px solid var(--line); padding: 5px 10px; text-align: left; vertical-align: top; }
th { background: var(--head); font-weight: 600; }
tbody tr:nth-child(even) { background: #fafafa; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.sig { font-weight: 600; color: #065f46; }
.ci { color: var(--muted); font-size: 12px; }
td .ci { display: block; font-weight: normal; }
p.note, .muted { color: var(--muted); font-size: 13px; }
p.note { max-width: 1000px; margin: 4px 0 10px; }
.legend { font-size: 13px; background: var(--head); padding: 8px 12px; border-radius: 6px; }
.gallery { display: grid; grid-template-columns: repeat(auto-fill, minmax(290px, 1fr)); gap: 14px; }
.card { margin: 0; border: 1px solid var(--line); border-radius: 8px; overflow: hidden;
  background: #fff; border-top: 4px solid #9ca3af; }
.card.ok { border-top-color: #16a34a; } .card.fail { border-top-color: #dc2626; }
.card.err { border-top-color: #7c3aed; }
.card img, .nomap { display: block; width: 100%; height: 280px; object-fit: contain;
  background: #5a5a5a; }
.card figcaption { padding: 6px 10px 8px; font-size: 13px; }
.eid { font-weight: 600; overflow: hidden; text-overflow: ellipsis; white-space: nowrap; }
.badge { display: inline-block; padding: 0 7px; border-radius: 9px; color: #fff; font-size: 12px; }
.badge.ok { background: #16a34a; } .badge.fail { background: #dc2626; }
.badge.err { background: #7c3aed; }
.nomap { padding: 110px 12px; text-align: center; color: #fff; }
.errtext { color: #7c3aed; font-size: 12px; overflow-wrap: anywhere; }
details { margin-top: 3px; } summary { cursor: pointer; color: var(--accent); }
"""
_NUMERIC = re.compile(r"^[+-]?\d")
_DIFFERENCE = re.compile(r"^([+-]\d+\.\d+) \[([+-]\d+\.\d+), ([+-]\d+\.\d+)\]$")
"""A paired difference cell of ``report._signed``: "+0.500 [+0.12, +0.81]"."""


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"


def cell_html(value: Any) -> tuple[str, str]:
    """(inner HTML, CSS class) of a table cell: a summary entry as its mean plus a grey interval;
    a paired difference whose interval excludes 0 is marked ``sig``; numbers align right."""
    if isinstance(value, dict) and "mean" in value:
        if value.get("mean") is None:
            return "n/a", "num"
        text = f"{value['mean']:.3f}"
        ci = value.get("ci95")
        if ci is not None:
            text += f' <span class="ci">[{ci[0]:.2f}, {ci[1]:.2f}]</span>'
        return text, "num"
    if value is None:
        return "", ""
    if isinstance(value, bool):
        return str(value), ""
    if isinstance(value, numbers.Integral):
        return str(int(value)), "num"
    if isinstance(value, numbers.Real):
        return f"{float(value):.3f}", "num"
    text = str(value)
    diff = _DIFFERENCE.match(text)
    if diff:
        lo, hi = float(diff.group(2)), float(diff.group(3))
        inner = f'{diff.group(1)} <span class="ci">[{diff.group(2)}, {diff.group(3)}]</span>'
        return inner, "num sig" if lo > 0 or hi < 0 else "num"
    return html.escape(text), "num" if _NUMERIC.match(text) else ""


def table_html(columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = []
    for row in rows:
        cells = []
        for c in columns:
            inner, cls = cell_html(row.get(c))
            cells.append(f'<td class="{cls}">{inner}</td>' if cls else f"<td>{inner}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return (
        f'<div class="tablewrap"><table><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table></div>"
    )


def section_html(section: Section) -> str:
    parts = [f'<section id="{_slug(section.heading)}"><h2>{html.escape(section.heading)}</h2>']
    if section.columns:
        parts.append(table_html(section.columns, section.rows))
    notes = list(section.notes)
    if any("sig" in cell_html(v)[1] for row in section.rows for v in row.values()):
        notes.insert(1, "Bold green: a difference whose 95 % interval excludes 0.")
    parts += [f'<p class="note">{html.escape(n)}</p>' for n in notes]
    parts.append("</section>")
    return "\n".join(parts)


def html_report(
    data: ReportData, gallery: int = DEFAULT_GALLERY, out_dir: Path | None = None
) -> str:
    """The page for ``data``; video links are made relative to ``out_dir`` (default: cwd)."""
    out_dir = Path.cwd() if out_dir is None else out_dir
    title = html.escape(data.title)
    runs = ", ".join(html.escape(str(d)) for d in data.dirs)
    links = [(_slug(s.heading), s.heading.split(" (")[0]) for s in data.sections]
    links.append(("gallery", "Episodes"))
    nav = "".join(f'<a href="#{i}">{html.escape(t)}</a>' for i, t in links)
    body = [f"<h1>{title}</h1>", f'<div class="muted">runs: {runs}</div>', f"<nav>{nav}</nav>"]
    body += [f'<div class="warn"><b>Note:</b> {html.escape(w)}</div>' for w in data.warnings]
    body += [section_html(s) for s in data.sections]
    body.append(gallery_html(data.labels, data.dirs, data.records, gallery, out_dir))
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{title}</title><style>{CSS}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )


def write_html_report(
    run_dirs: Sequence[str | os.PathLike],
    out: str | os.PathLike,
    title: str = "vista-mani results",
    gallery: int = DEFAULT_GALLERY,
) -> Path:
    """Build the HTML report and write it atomically to ``out`` (raises ``ResultsError``)."""
    out = Path(out)
    text = html_report(report_data(run_dirs, title), gallery, out.parent)
    R.atomic_write_text(out, text)
    return out
