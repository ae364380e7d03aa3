"""The showcase episodes in ``docs/episodes/``: each trace and video copied, and a page to read it.

The page lists every step (AIS mode, u_t, s_t, caption, what A_t highlights, action, latency) and
expands the frontier decisions with the reasoner's candidates and its chain of thought.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from vista_mani.eval.pages.tables import table_header, table_row
from vista_mani.eval.pages.vista.model import ShowcaseEpisode
from vista_mani.eval.results import atomic_write_text

TRACE_COLUMNS = ["t", "mode", "u_t", "s_t", "caption", "A_t", "agent", "action", "ms"]


def outcome(record: dict) -> str:
    return "success" if record["success"] else f"failure ({record['failure_mode']})"


def render_trace_md(episode: dict, trace_rows: list[dict], video: str | None) -> str:
    """A person-readable page for one episode: outcome, then every step and its reasoning."""
    lines = [
        f"# {episode['episode_id']}",
        "",
        f"Goal: **{episode.get('instruction') or episode.get('target_category')}** in scene "
        f"`{episode['scene']}` (split {episode['split']}); shortest path "
        f"{episode['shortest_path_length']:.2f} m. Outcome: {outcome(episode)}, "
        f"{episode['steps']} steps, SPL {episode['spl']:.3f}, final distance "
        f"{episode['distance_to_goal']:.2f} m.",
        "",
    ]
    if video:
        lines += [
            "Video (RGB view, map, imagined/inpainted images, A_t and the CoT text): "
            f"[{video}]({video})",
            "",
        ]
    lines += [
        "Columns: imagination mode chosen by the AIS, trajectory uncertainty u_t, visual-semantic "
        "similarity s_t, the caption imagined, what the filter's map A_t highlights, the action and "
        "the policy's time for the step. Steps where the reasoner chose a frontier are expanded below.",
        "",
    ]
    lines += table_header(TRACE_COLUMNS)
    lines += [
        table_row(
            [r["t"], r["mode"], f"{r['u']:.2f}", f"{r['s']:.2f}", r["caption"] or "-"]
            + [r["attention"] or "-", r["agent_mode"], r["action"]]
            + [f"{r['latency_ms']['total']:.0f}"]
        )
        for r in trace_rows
    ]
    lines += ["", "## Reasoning at each frontier decision", ""]
    for r in trace_rows:
        if not r.get("reasoning"):
            continue
        probs = ", ".join(f"{k} {v:.2f}" for k, v in (r.get("probs") or {}).items())
        candidates = (r.get("reasoning_input") or {}).get("candidates") or []
        lines += [f"### step {r['t']} (choice {r['choice']}; distribution {probs})", ""]
        lines += [f"- {c['key']}: {c['description']}" for c in candidates]
        lines += ["", "```", r["reasoning"], "```", ""]
    return "\n".join(lines) + "\n"


def export_showcase(showcase: list[ShowcaseEpisode], docs: Path) -> None:
    """Copy each showcase episode's trace (and video) to ``docs/episodes`` with its page."""
    out = docs / "episodes"
    for ep in showcase:
        eid = ep.record["episode_id"]
        out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ep.trace_file, out / ep.trace_file.name)
        video = None
        if ep.video_file is not None:
            video = f"{eid}.mp4"
            shutil.copyfile(ep.video_file, out / video)
        atomic_write_text(out / f"{eid}.md", render_trace_md(ep.record, ep.trace, video))
