"""The per-episode gallery of the HTML report: a top-down map per episode with its outcome.

Maps are drawn from the scene id alone (``envs.topdown.topdown_map``: the scene's occupancy grid,
no SAPIEN rendering) and the episode record: ``trajectory`` (x, y, z, yaw_deg, horizon_deg per
step) gives the path, its first pose the start and its last the stop point; ``target_position``
the goal; R2R records add ``reference_path``. Images are palette PNGs, inlined as base64: 3 to 6 kB a map
(60 ObjectNav maps: a 0.22 MB page; 180: 0.57 MB).

A run's gallery holds at most a cap of episodes, chosen deterministically: the failures first (all
of them, or evenly spaced in episode-id order when there are more than the cap), then successes
evenly spaced in episode-id order to fill the cap.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from vista_mani.envs.episodes.schema import R2R_SUCCESS_DISTANCE
from vista_mani.envs.topdown import topdown_map
from vista_mani.eval.pages.datasets.figures import PNG_META, pyplot

DEFAULT_GALLERY = 60
"""Default cap of maps in the whole gallery (shared evenly among the runs)."""
MAP_WIDTH_IN = 3.4
MAP_DPI = 90
PALETTE_COLORS = 64
"""Colours of the palette PNGs: the maps are flat colours plus anti-aliased lines."""
PATH_COLOR = "#1d4ed8"
REFERENCE_COLOR = "#f59e0b"
LEGEND = (
    "Blue: the agent's path, from the green start dot (with its initial heading) to the stop "
    "point (green cross: success, black cross: failure); red star: goal (the target object, or the "
    "route's end with its dashed success radius); orange dashes: the R2R reference path. Rooms are "
    "tinted by type, obstacles dark grey."
)


@dataclass(frozen=True)
class Selection:
    """The episodes a run's gallery shows and one line saying how they were chosen."""

    records: list[dict[str, Any]]
    note: str


def _spread(items: Sequence[dict], k: int) -> list[dict]:
    """``k`` items evenly spaced over ``items`` (all of them when k >= len)."""
    if k >= len(items):
        return list(items)
    return [items[(i * len(items)) // k] for i in range(k)]


def select_episodes(records: Sequence[dict], cap: int) -> Selection:
    """Failures first, then evenly spaced successes, at most ``cap`` (records in episode order)."""
    fails = [r for r in records if not r.get("success")]
    wins = [r for r in records if r.get("success")]
    if cap <= 0 or not records:
        return Selection([], "no episodes shown")
    if len(records) <= cap:
        return Selection(fails + wins, f"all {len(records)} episodes, failures first")
    shown_fails = _spread(fails, cap)
    shown_wins = _spread(wins, cap - len(shown_fails))
    parts = [
        f"all {len(fails)} failures"
        if len(shown_fails) == len(fails)
        else f"{len(shown_fails)} of {len(fails)} failures evenly spaced in episode order"
    ]
    if shown_wins:
        parts.append(f"then {len(shown_wins)} of {len(wins)} successes evenly spaced")
    return Selection(
        shown_fails + shown_wins, f"{cap} of {len(records)} episodes: " + ", ".join(parts)
    )


def _points(value: Any, width: int) -> np.ndarray:
    """A record's list of poses / points as an (N, width) array; (0, width) when absent or bad."""
    try:
        a = np.asarray(value if value is not None else [], dtype=float)
    except (TypeError, ValueError):
        return np.zeros((0, width))
    if a.ndim != 2 or a.shape[1] < width or not np.all(np.isfinite(a[:, :width])):
        return np.zeros((0, width))
    return a[:, :width]


def map_png(rec: dict[str, Any]) -> bytes:
    """The episode's top-down map with its path, start, goal and stop point (palette PNG bytes).

    Raises ``ValueError`` for a scene id the catalog does not know."""
    from PIL import Image

    plt = pyplot()
    td = topdown_map(str(rec.get("scene")))
    h, w = td.image.shape[:2]

    def px(xy: np.ndarray) -> np.ndarray:  # world -> imshow data coordinates
        return td.world_to_pixel(np.asarray(xy, dtype=float).reshape(-1, 2)) - 0.5

    fig = plt.figure(figsize=(MAP_WIDTH_IN, MAP_WIDTH_IN * h / w))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.imshow(td.image, interpolation="nearest")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_axis_off()
    m_px = td.scale / td.res  # pixels per metre
    ref = _points(rec.get("reference_path"), 2)
    if len(ref) > 1:
        r = px(ref)
        ax.plot(r[:, 0], r[:, 1], "--", color=REFERENCE_COLOR, lw=2.2, zorder=3)
    goal = _points([rec.get("target_position") or []], 2)
    if len(goal):
        g = px(goal)[0]
        if rec.get("task") == "r2r":
            circle = plt.Circle(
                tuple(g), R2R_SUCCESS_DISTANCE * m_px, fill=False, ls="--", ec="#dc2626", lw=1.5
            )
            ax.add_patch(circle)
        ax.plot(g[0], g[1], "*", ms=15, color="#dc2626", mec="black", mew=0.8, zorder=8)
    traj = _points(rec.get("trajectory"), 4)
    if len(traj):
        p = px(traj[:, :2])
        ax.plot(p[:, 0], p[:, 1], color=PATH_COLOR, lw=2.0, solid_capstyle="round", zorder=5)
        yaw = math.radians(float(traj[0, 3]))
        tip = px(traj[:1, :2] + 0.6 * np.array([[math.cos(yaw), math.sin(yaw)]]))[0]
        ax.annotate(
            "",
            xy=tuple(tip),
            xytext=tuple(p[0]),
            zorder=6,
            arrowprops=dict(arrowstyle="-|>", color="#15803d", lw=1.8, shrinkA=0, shrinkB=0),
        )
        ax.plot(p[0, 0], p[0, 1], "o", ms=9, color="#22c55e", mec="black", mew=0.8, zorder=7)
        stop_color = "#16a34a" if rec.get("success") else "#111111"
        ax.plot(p[-1, 0], p[-1, 1], "X", ms=11, color=stop_color, mec="white", mew=1.0, zorder=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=MAP_DPI, metadata=PNG_META)
    plt.close(fig)
    buf.seek(0)
    img = Image.open(buf).convert("RGB").quantize(colors=PALETTE_COLORS)
    out = io.BytesIO()
    img.save(out, format="PNG", optimize=True)
    return out.getvalue()


def _fmt(v: Any, digits: int = 3) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return "n/a"
    return f"{f:.{digits}f}" if math.isfinite(f) else "n/a"


def _outcome(rec: dict[str, Any]) -> tuple[str, str]:
    """(css class, label) of the episode's outcome badge."""
    if rec.get("success"):
        return "ok", "success"
    if rec.get("termination") == "error":
        return "err", "error"
    return "fail", str(rec.get("failure_mode") or "failure")


def _video_link(rec: dict[str, Any], run_dir: Path, out_dir: Path) -> str:
    """A link to the episode's video relative to the report's folder ('' without a video)."""
    video = rec.get("video")
    if not video:
        return ""
    path = run_dir / str(video)
    if not path.is_file():
        return f' · <span class="muted">video missing: {html.escape(str(video))}</span>'
    rel = os.path.relpath(path.resolve(), out_dir.resolve()).replace(os.sep, "/")
    return f' · <a href="{html.escape(quote(rel))}">video</a>'


def episode_card(rec: dict[str, Any], run_dir: Path, out_dir: Path) -> str:
    """One gallery card: the map (or why there is none) and the outcome of the episode."""
    eid = html.escape(str(rec.get("episode_id")))
    try:
        data = base64.b64encode(map_png(rec)).decode("ascii")
        img = f'<img src="data:image/png;base64,{data}" alt="top-down map of {eid}">'
    except ValueError as e:
        img = f'<div class="nomap">no map: {html.escape(str(e))}</div>'
    cls, label = _outcome(rec)
    facts = [
        f'<span class="badge {cls}">{html.escape(label)}</span>',
        html.escape(str(rec.get("termination"))),
        f"{int(rec.get('steps') or 0)} steps",
        f"SPL {_fmt(rec.get('spl'))}",
        f"DTG {_fmt(rec.get('distance_to_goal'), 2)} m",
    ]
    if rec.get("ndtw") is not None:
        facts.append(f"nDTW {_fmt(rec.get('ndtw'))}")
    target = html.escape(str(rec.get("target_category")))
    sub = f"{target} · scene {html.escape(str(rec.get('scene')))}"
    sub += _video_link(rec, run_dir, out_dir)
    extra = ""
    if rec.get("instruction"):
        extra = f"<details><summary>instruction</summary>{html.escape(str(rec['instruction']))}"
        extra += "</details>"
    if rec.get("error"):
        err = html.escape(str(rec["error"]).splitlines()[0][:300])
        extra += f'<div class="errtext">{err}</div>'
    return (
        f'<figure class="card {cls}">{img}<figcaption><div class="eid" title="{eid}">{eid}</div>'
        f'<div>{" · ".join(facts)}</div><div class="muted">{sub}</div>{extra}'
        "</figcaption></figure>"
    )


def gallery_html(
    labels: Sequence[str],
    dirs: Sequence[Path],
    records: Sequence[Sequence[dict]],
    cap: int,
    out_dir: Path,
) -> str:
    """The gallery section: per run a heading, how its episodes were chosen, and a grid of cards.

    ``cap`` maps in all, shared evenly among the runs that have records."""
    runs = [i for i, r in enumerate(records) if r]
    if cap <= 0 or not runs:
        why = "--gallery 0" if cap <= 0 else "no episodes.jsonl"
        return f'<section id="gallery"><h2>Episodes</h2><p class="muted">({why})</p></section>'
    per_run = max(1, cap // len(runs))
    parts = ['<section id="gallery"><h2>Episodes</h2>', f'<p class="legend">{LEGEND}</p>']
    for i in runs:
        sel = select_episodes(records[i], per_run)
        parts.append(f"<h3>{html.escape(labels[i])}</h3>")
        parts.append(f'<p class="muted">{html.escape(sel.note)}</p><div class="gallery">')
        parts += [episode_card(r, dirs[i], out_dir) for r in sel.records]
        parts.append("</div>")
    parts.append("</section>")
    return "\n".join(parts)
