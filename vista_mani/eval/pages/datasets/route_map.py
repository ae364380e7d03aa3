"""The R2R example maps: a top-down map of an episode's reference path with its instructions.

Start and initial heading, the path with direction arrows, the goal, the doorways crossed, room
labels and the landmarks the instructions name (labels placed greedily so they do not overlap).
"""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import numpy as np

from vista_mani.envs.episodes.language.instructions import (
    category_name,
    landmark_phrases,
    room_name,
)
from vista_mani.envs.scenes.catalog import get_scene
from vista_mani.envs.topdown import topdown_map
from vista_mani.eval.pages.datasets.figures import pyplot, save_png
from vista_mani.eval.pages.datasets.stats import episode_instructions, route_rooms


def named_landmarks(
    ep: dict, scene, max_distance: float = 2.5
) -> list[tuple[str, tuple[float, float], bool]]:
    """(label, xy, is_goal_landmark) for the episode's landmarks that its instructions name.

    A landmark counts as named when one of its noun phrases (``instructions.landmark_phrases``) is in
    an instruction and it lies within ``max_distance`` m of the reference path (instances with the same
    phrase elsewhere in the scene are left out); its label is the shortest such phrase. The goal
    landmark is always shown.
    """
    text = " ".join(episode_instructions(ep)).lower()
    inst = {i.id: i for i in scene.instances}
    ref = densify(np.asarray(ep.get("reference_path") or [], dtype=float).reshape(-1, 3)[:, :2])
    out = []
    ids = list(ep.get("landmarks") or [])
    goal = ep.get("goal_landmark")
    if goal and goal not in ids:
        ids.append(goal)
    for lid in ids:
        i = inst.get(lid)
        if i is None:
            continue
        said = [
            ph for ph in landmark_phrases(i) if re.search(rf"\b{re.escape(ph.lower())}\b", text)
        ]
        xy = np.asarray(i.position[:2], dtype=float)
        near = bool(np.min(np.hypot(*(ref - xy).T)) <= max_distance) if len(ref) else True
        if (said and near) or lid == goal:
            label = min(said, key=len) if said else category_name(i.category)
            out.append((label, (float(i.position[0]), float(i.position[1])), lid == goal))
    return out


def densify(path: np.ndarray, step: float = 0.1) -> np.ndarray:
    """``path`` (N, 2) resampled so consecutive points are at most ``step`` apart."""
    if len(path) < 2:
        return path
    pts = [path[0]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        pts += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    return np.asarray(pts)


def place_labels(
    items, px_per_pt: float, taken: list[tuple[float, float, float, float]], size: tuple[int, int]
):
    """Greedy label placement: per (text, x, y, fontsize) pick the first offset whose box is free.

    Boxes are in map data pixels; ``px_per_pt`` converts points to data pixels. Returns
    (dx_pt, dy_pt, ha) per item.
    """
    offsets = [
        (4, 4, "left"),
        (4, -12, "left"),
        (-4, 4, "right"),
        (-4, -12, "right"),
        (4, 14, "left"),
        (-4, -22, "right"),
    ]
    placed = []
    for text, x, y, fs in items:
        wpt, hpt = 0.56 * fs * len(text) + 4, fs + 3
        choice = offsets[2] if x > size[0] / 2 else offsets[0]
        for off in offsets:
            dx, dy, ha = off
            x0 = x + dx * px_per_pt - (wpt * px_per_pt if ha == "right" else 0)
            y1 = y - dy * px_per_pt  # rows grow downwards
            box = (x0, y1 - hpt * px_per_pt, x0 + wpt * px_per_pt, y1)
            inside = box[0] >= 0 and box[1] >= 0 and box[2] <= size[0] and box[3] <= size[1]
            if inside and not any(
                box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in taken
            ):
                choice = off
                break
        dx, dy, ha = choice
        x0 = x + dx * px_per_pt - (wpt * px_per_pt if ha == "right" else 0)
        y1 = y - dy * px_per_pt
        taken.append((x0, y1 - hpt * px_per_pt, x0 + wpt * px_per_pt, y1))
        placed.append(choice)
    return placed


def path_arrows(px: np.ndarray, spacing: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(tail, head) pixel pairs every ``spacing`` pixels of arc length along the polyline ``px``."""
    seg = np.diff(px, axis=0)
    seglen = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    total = cum[-1]
    out = []
    if total <= 0:
        return out
    n = max(1, int(total // spacing))
    for k in range(n):
        s = (k + 0.5) * total / n
        j = int(np.clip(np.searchsorted(cum, s) - 1, 0, len(seg) - 1))
        if seglen[j] == 0:
            continue
        d = seg[j] / seglen[j]
        p = px[j] + d * (s - cum[j])
        out.append((p - d * 1.0, p + d * 1.0))
    return out


def _arrow(ax, tail, head, style: str, color: str, lw: float, zorder: int) -> None:
    arrow = dict(arrowstyle=style, color=color, lw=lw, shrinkA=0, shrinkB=0)
    ax.annotate("", xy=tuple(head), xytext=tuple(tail), zorder=zorder, arrowprops=arrow)


def _end_label(ax, text: str, at, offset: tuple[int, int], color: str) -> None:
    """The START / GOAL label beside its marker."""
    ax.annotate(
        text,
        (at[0], at[1]),
        xytext=offset,
        textcoords="offset points",
        fontsize=10,
        weight="bold",
        color=color,
        zorder=11,
        bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.7),
    )


def route_map_png(ep: dict, path: Path, index: int | None = None) -> Path:
    """One R2R episode: the top-down map with its reference path and its three instructions."""
    plt = pyplot()
    scene = get_scene(ep["scene"])
    td = topdown_map(ep["scene"])
    img = td.image
    h, w = img.shape[:2]

    def px(xy) -> np.ndarray:  # world -> imshow data coordinates (pixel centres at integers)
        return np.asarray(td.world_to_pixel(np.asarray(xy, dtype=float)), dtype=float) - 0.5

    ref = np.asarray(ep["reference_path"], dtype=float)[:, :2]
    ref_px = px(ref)
    m_px = td.scale / td.res  # pixels per metre

    fig_w = 9.0
    wrap = 92
    blocks = [textwrap.wrap(t, wrap) for t in episode_instructions(ep)]
    n_lines = sum(len(b) for b in blocks) + len(blocks)
    text_h = 0.27 * n_lines + 0.3
    map_h = fig_w * h / w
    fig = plt.figure(figsize=(fig_w, map_h + text_h + 0.5))
    ax = fig.add_axes((0.0, (text_h) / (map_h + text_h + 0.5), 1.0, map_h / (map_h + text_h + 0.5)))
    ax.imshow(img, interpolation="nearest")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_axis_off()

    for room in scene.rooms:
        x0, y0, x1, y1 = room.bounds
        c = px([[(x0 + x1) / 2, y1 - 0.35]])[0]
        ax.text(
            c[0],
            c[1],
            room_name(room.type).upper(),
            ha="center",
            va="center",
            fontsize=11,
            color="#333333",
            weight="bold",
            alpha=0.8,
            bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.6),
        )
    for di in ep.get("doors") or []:
        if 0 <= int(di) < len(scene.doors):
            d = px([scene.doors[int(di)].center])[0]
            ax.plot(d[0], d[1], marker="s", ms=9, mfc="none", mec="#8a4b00", mew=2, zorder=4)
    px_per_pt = w / (fig_w * 72.0)
    taken: list[tuple[float, float, float, float]] = []
    for room in scene.rooms:  # keep landmark labels off the room labels
        x0, y0, x1, y1 = room.bounds
        c = px([[(x0 + x1) / 2, y1 - 0.35]])[0]
        half = (0.56 * 11 * len(room_name(room.type)) / 2 + 3) * px_per_pt
        taken.append((c[0] - half, c[1] - 8 * px_per_pt, c[0] + half, c[1] + 8 * px_per_pt))
    for c, (ux0, uy0, ux1, uy1) in (
        (px([ref[0]])[0], (-12, -20, 40, 10)),  # start dot and START label (points; y up)
        (px([ep.get("goal_position", ref[-1])[:2]])[0], (-12, -10, 30, 24)),  # star and GOAL
    ):
        taken.append(
            (
                c[0] + ux0 * px_per_pt,
                c[1] - uy1 * px_per_pt,
                c[0] + ux1 * px_per_pt,
                c[1] - uy0 * px_per_pt,
            )
        )
    lms = named_landmarks(ep, scene)
    lm_px = [px([xy])[0] for _, xy, _ in lms]
    places = place_labels(
        [(n, p[0], p[1], 8.5) for (n, _, _), p in zip(lms, lm_px, strict=True)],
        px_per_pt,
        taken,
        (w, h),
    )
    for (name, _, is_goal), p, (dx, dy, ha) in zip(lms, lm_px, places, strict=True):
        ax.plot(p[0], p[1], marker="D", ms=5, color="#7b2cbf", zorder=5)
        ax.annotate(
            name,
            (p[0], p[1]),
            xytext=(dx, dy),
            textcoords="offset points",
            fontsize=8.5,
            ha=ha,
            color="#4a148c",
            weight="bold" if is_goal else "normal",
            zorder=6,
            bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.75),
        )

    ax.plot(ref_px[:, 0], ref_px[:, 1], color="#1f5fff", lw=3, solid_capstyle="round", zorder=7)
    for tail, head in path_arrows(ref_px, spacing=0.9 * m_px):
        _arrow(ax, tail, head, "-|>,head_length=0.7,head_width=0.4", "#0b2f99", 1.5, zorder=8)
    s = ref_px[0]
    yaw = math.radians(float(ep.get("initial_orientation", 0.0)))
    start_w = ref[0]
    tip = px([[start_w[0] + 0.6 * math.cos(yaw), start_w[1] + 0.6 * math.sin(yaw)]])[0]
    _arrow(ax, s, tip, "-|>,head_length=0.8,head_width=0.5", "#0a8f2a", 2.5, zorder=9)
    ax.plot(s[0], s[1], "o", ms=12, color="#19c24a", mec="black", mew=1.2, zorder=10)
    _end_label(ax, "START", s, (-8, -16), "#0a6b20")
    g = px([ep.get("goal_position", ref[-1])[:2]])[0]
    ax.plot(g[0], g[1], "*", ms=20, color="#e02020", mec="black", mew=1.0, zorder=10)
    _end_label(ax, "GOAL", g, (-8, 10), "#a00000")

    rooms = route_rooms(ep)
    head = f"{'' if index is None else f'Example {index}: '}{ep['id']}  (scene {ep['scene']}, "
    head += f"{float(ep['shortest_path_length']):.1f} m, {rooms})"
    fig.text(0.01, 1 - 0.3 / (map_h + text_h + 0.5), head, fontsize=11, weight="bold", va="center")
    y = text_h - 0.2
    total_h = map_h + text_h + 0.5
    for k, lines in enumerate(blocks, 1):
        for j, line in enumerate(lines):
            prefix = f"{k}. " if j == 0 else "    "
            fig.text(0.02, y / total_h, prefix + line, fontsize=11, va="top", family="DejaVu Sans")
            y -= 0.27
        y -= 0.27
    fig.text(
        0.99,
        0.005 / total_h + 0.005,
        "green: start + initial heading; blue: reference path with direction arrows; red star: goal; "
        "brown squares: doorways crossed; purple: landmarks named",
        fontsize=7,
        ha="right",
        va="bottom",
        color="#555555",
    )
    return save_png(fig, path)
