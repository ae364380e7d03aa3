"""Data set statistics (``vista-mani datasets stats``): tables, histograms and example route maps.

For each task and split: episode counts, scenes, shortest-path-length statistics; for ObjectNav the
target-category counts; for R2R the rooms crossed, instruction lengths and vocabulary size. Writes
``OUT/STATS.md`` (the tables, with links to the figures), ``OUT/<task>_path_length.png`` (one histogram
per task, all splits overlaid), ``OUT/r2r_instruction_length.png`` and ``OUT/r2r_example_NN.png``: the
first ten R2R episodes of ``val_unseen`` in file order, each a top-down map of its reference path (start,
initial heading, direction arrows, goal, doorways crossed, room labels, the landmarks its instructions
name) with its three instructions printed under the map.

Words are lower-cased runs of letters and digits (an apostrophe may join two runs: "room's"), so
"open-shelf" counts as two words; instruction length is the number of such words. The vocabulary of a
split is the set of distinct words over all instructions (all three per episode) of that split.

Output is deterministic: matplotlib's Agg backend, fixed fonts and sizes, no timestamps in the PNGs.
"""

from __future__ import annotations

import argparse
import math
import re
import textwrap
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from vista_mani.envs.episodes.io import EpisodeSet, load_split
from vista_mani.envs.scenes.splits import LANG_SPLITS

_LANG = LANG_SPLITS
TASK_SPLITS: dict[str, tuple[str, ...]] = {
    "objectnav": ("train", "val", "test", "mini"),
    "langobjectnav": _LANG + tuple(f"train_{s}" for s in _LANG) + ("mini",),
    "r2r": ("train", "val_seen", "val_unseen", "test", "mini"),
}
N_DESCRIPTION_EXAMPLES = 3  # per val split of langobjectnav
EXAMPLE_SPLIT = "val_unseen"
N_EXAMPLES = 10
DPI = 90
_PNG_META = {"Software": None}  # no matplotlib version string: same bytes across installs
_WORD = re.compile(r"[a-z0-9]+(?:'[a-z0-9]+)?")

_SPLIT_COLORS = {
    "train": "#1f77b4",
    "val": "#ff7f0e",
    "val_seen": "#ff7f0e",
    "val_unseen": "#2ca02c",
    "test": "#d62728",
    "mini": "#7f7f7f",
}


# --------------------------------------------------------------------------- numbers


def tokenize(text: str) -> list[str]:
    """Lower-cased word tokens of ``text`` (punctuation and hyphens separate words)."""
    return _WORD.findall(text.lower())


def vocabulary(texts: Iterable[str]) -> set[str]:
    vocab: set[str] = set()
    for t in texts:
        vocab.update(tokenize(t))
    return vocab


def vocabulary_size(texts: Iterable[str]) -> int:
    return len(vocabulary(texts))


def describe(values: Sequence[float]) -> dict[str, float]:
    """count, mean, std, min, median, p90, max of ``values`` (NaN when empty)."""
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        nan = float("nan")
        return {
            "count": 0,
            "mean": nan,
            "std": nan,
            "min": nan,
            "median": nan,
            "p90": nan,
            "max": nan,
        }
    return {
        "count": int(a.size),
        "mean": float(a.mean()),
        "std": float(a.std()),
        "min": float(a.min()),
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "max": float(a.max()),
    }


def episode_instructions(ep: dict) -> list[str]:
    """All language of an episode: R2R's three instructions or the described-object descriptions."""
    for many, one in (("instructions", "instruction"), ("descriptions", "description")):
        if ep.get(many):
            return [str(s) for s in ep[many]]
        if ep.get(one):
            return [str(ep[one])]
    return []


def split_stats(es: EpisodeSet) -> dict:
    """The statistics of one loaded split (plain Python values)."""
    eps = es.episodes
    out: dict = {
        "task": es.task,
        "split": es.split,
        "episodes": len(eps),
        "scenes": len({e["scene"] for e in eps}),
        "path_lengths": [float(e["shortest_path_length"]) for e in eps],
    }
    out["path_length"] = describe(out["path_lengths"])
    if es.task == "r2r":
        texts = [t for e in eps for t in episode_instructions(e)]
        out["instructions"] = len(texts)
        out["instruction_words"] = [len(tokenize(t)) for t in texts]
        out["instruction_length"] = describe(out["instruction_words"])
        out["vocabulary"] = vocabulary(texts)
        out["vocabulary_size"] = len(out["vocabulary"])
        out["rooms_crossed"] = describe([len(e.get("rooms") or []) for e in eps])
        out["distinct_rooms"] = describe(
            [len(set(e.get("room_ids") or e.get("rooms") or [])) for e in eps]
        )
        out["doors_crossed"] = describe([len(e.get("doors") or []) for e in eps])
        out["room_types"] = Counter(r for e in eps for r in set(e.get("rooms") or []))
    else:
        out["categories"] = Counter(e["object_type"] for e in eps)
    if es.task == "langobjectnav":
        texts = [t for e in eps for t in episode_instructions(e)]
        out["instructions"] = len(texts)
        out["instruction_words"] = [len(tokenize(t)) for t in texts]
        out["instruction_length"] = describe(out["instruction_words"])
        out["vocabulary"] = vocabulary(texts)
        out["vocabulary_size"] = len(out["vocabulary"])
        out["targets"] = len({(e["scene"], e["target_instance_id"]) for e in eps})
    return out


# --------------------------------------------------------------------------- Markdown


def _f(v: float, nd: int = 2) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"


def _table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return lines


def _overview_table(stats: list[dict]) -> list[str]:
    r2r = stats[0]["task"] == "r2r"
    header = ["split", "episodes", "scenes"]
    header += (
        ["instructions", "rooms crossed (mean / max)", "doors crossed (mean)"]
        if r2r
        else ["categories"]
    )
    header += ["path m: mean", "std", "min", "median", "p90", "max"]
    rows = []
    for s in stats:
        row: list[object] = [s["split"], s["episodes"], s["scenes"]]
        if r2r:
            rc = s["rooms_crossed"]
            row += [
                s["instructions"],
                f"{_f(rc['mean'])} / {_f(rc['max'], 0)}",
                _f(s["doors_crossed"]["mean"]),
            ]
        else:
            row += [len(s["categories"])]
        p = s["path_length"]
        row += [
            _f(p["mean"]),
            _f(p["std"]),
            _f(p["min"]),
            _f(p["median"]),
            _f(p["p90"]),
            _f(p["max"]),
        ]
        rows.append(row)
    return _table(header, rows)


def _instruction_table(stats: list[dict], all_vocab: int, label: str = "instructions") -> list[str]:
    header = [
        "split",
        label,
        "words: mean",
        "std",
        "min",
        "median",
        "p90",
        "max",
        "vocabulary",
    ]
    rows = []
    for s in stats:
        w = s["instruction_length"]
        rows.append(
            [s["split"], s["instructions"], _f(w["mean"], 1), _f(w["std"], 1), _f(w["min"], 0),
             _f(w["median"], 0), _f(w["p90"], 0), _f(w["max"], 0), s["vocabulary_size"]]
        )  # fmt: skip
    rows.append(
        ["**all splits**", sum(s["instructions"] for s in stats), "", "", "", "", "", "", all_vocab]
    )
    return _table(header, rows)


def _count_table(stats: list[dict], key: str, label: str) -> list[str]:
    names = sorted({k for s in stats for k in s[key]})
    header = [label] + [s["split"] for s in stats]
    return _table(header, ([n] + [s[key].get(n, 0) for s in stats] for n in names))


def task_markdown(task: str, stats: list[dict], figures: dict[str, str]) -> list[str]:
    title = {
        "objectnav": "ObjectNav (`VistaObjectNav-v1`)",
        "langobjectnav": "Described objects, Pasture-style (`VistaLangObjectNav-v1`)",
        "r2r": "R2R route instructions (`VistaR2R-v1`)",
    }
    lines = [f"## {title.get(task, task)}", ""]
    lines += _overview_table(stats) + [""]
    lines += ["Path length is the episode's `shortest_path_length` (geodesic, metres)."]
    if task == "r2r":
        lines[-1] += (
            " Rooms crossed counts the rooms in the order the reference path visits them (`rooms`); "
            "doors crossed counts the doorways it passes (`doors`)."
        )
    lines += ["", f"![{task} path lengths]({figures['path_length']})", ""]
    if task == "r2r":
        all_vocab = len(set().union(*(s["vocabulary"] for s in stats))) if stats else 0
        lines += ["### Instructions", ""]
        lines += _instruction_table(stats, all_vocab) + [""]
        lines += [
            'Words are lower-cased runs of letters and digits ("open-shelf" is two words); the '
            "vocabulary is the number of distinct words over all three instructions of every episode "
            "in the split.",
            "",
            f"![r2r instruction lengths]({figures['instruction_length']})",
            "",
            "### Room types visited (episodes whose path enters the room type)",
            "",
        ]
        lines += _count_table(
            [{**s, "room_types": {_nice_room(k): v for k, v in s["room_types"].items()}} for s in stats],
            "room_types", "room type",
        ) + [""]  # fmt: skip
    elif task == "langobjectnav":
        all_vocab = len(set().union(*(s["vocabulary"] for s in stats))) if stats else 0
        lines += ["### Descriptions", ""]
        lines += _instruction_table(stats, all_vocab, "descriptions") + [""]
        lines += [
            "Every episode has three descriptions of its target (all counted); words and vocabulary "
            "as for R2R. Targets: distinct (scene, instance) pairs.",
            "",
            "| split | targets |",
            "|---|---|",
        ]
        lines += [f"| {s['split']} | {s['targets']} |" for s in stats] + [""]
        lines += [f"![langobjectnav description lengths]({figures['instruction_length']})", ""]
        val = [s for s in stats if s["split"] in _LANG]
        lines += ["### Target categories of the val splits (episodes per category)", ""]
        lines += _count_table(val, "categories", "category") + [""]
    else:
        lines += ["### Target categories (episodes per category)", ""]
        lines += _count_table(stats, "categories", "category") + [""]
    return lines


# --------------------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {"font.family": "DejaVu Sans", "svg.hashsalt": "vista-mani", "path.simplify": True}
    )
    return plt


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, metadata=_PNG_META)
    _plt().close(fig)
    return path


def histogram_png(
    stats: list[dict], key: str, path: Path, xlabel: str, title: str, integer: bool = False
) -> Path:
    """All splits of a task overlaid (fraction of the split's episodes per bin)."""
    plt = _plt()
    vals = [np.asarray(s[key], dtype=float) for s in stats]
    allv = np.concatenate([v for v in vals if v.size] or [np.zeros(1)])
    lo, hi = float(allv.min()), float(allv.max())
    if integer:
        bins = np.arange(math.floor(lo), math.ceil(hi) + 2) - 0.5
    else:
        bins = np.linspace(math.floor(lo), math.ceil(hi) if hi > lo else lo + 1, 31)
    fig, ax = plt.subplots(figsize=(8, 4.2), layout="constrained")
    for s, v in zip(stats, vals, strict=True):
        if not v.size:
            continue
        w = np.full(v.shape, 1.0 / v.size)
        ax.hist(
            v, bins=bins, weights=w, histtype="step", linewidth=1.8,
            color=_SPLIT_COLORS.get(s["split"]), label=f"{s['split']} (n={v.size}, mean {v.mean():.1f})",
        )  # fmt: skip
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of the split")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, path)


def _nice_room(t: str) -> str:
    from vista_mani.envs.episodes.language.instructions import room_name

    return room_name(t)


def _named_landmarks(
    ep: dict, scene, max_distance: float = 2.5
) -> list[tuple[str, tuple[float, float], bool]]:
    """(label, xy, is_goal_landmark) for the episode's landmarks that its instructions name.

    A landmark counts as named when one of its noun phrases (``instructions.landmark_phrases``) is in
    an instruction and it lies within ``max_distance`` m of the reference path (instances with the same
    phrase elsewhere in the scene are left out); its label is the shortest such phrase. The goal
    landmark is always shown.
    """
    from vista_mani.envs.episodes.language.instructions import category_name, landmark_phrases

    text = " ".join(episode_instructions(ep)).lower()
    inst = {i.id: i for i in scene.instances}
    ref = _dense(np.asarray(ep.get("reference_path") or [], dtype=float).reshape(-1, 3)[:, :2])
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


def _dense(path: np.ndarray, step: float = 0.1) -> np.ndarray:
    """``path`` (N, 2) resampled so consecutive points are at most ``step`` apart."""
    if len(path) < 2:
        return path
    pts = [path[0]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        pts += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    return np.asarray(pts)


def _place_labels(
    items, px_per_pt: float, taken: list[tuple[float, float, float, float]], size: tuple[int, int]
):
    """Greedy label placement: per (text, x, y, fontsize) pick the first offset whose box is free.

    Boxes are in map data pixels; ``px_per_pt`` converts points to data pixels. Returns
    (dx_pt, dy_pt, ha) per item.
    """
    offsets = [(4, 4, "left"), (4, -12, "left"), (-4, 4, "right"), (-4, -12, "right"),
               (4, 14, "left"), (-4, -22, "right")]  # fmt: skip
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


def _path_arrows(px: np.ndarray, spacing: float) -> list[tuple[np.ndarray, np.ndarray]]:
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


def example_png(ep: dict, path: Path, index: int | None = None) -> Path:
    """One R2R episode: the top-down map with its reference path and its three instructions."""
    from vista_mani.envs.scenes.catalog import get_scene
    from vista_mani.envs.topdown import topdown_map

    plt = _plt()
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
            c[0], c[1], _nice_room(room.type).upper(), ha="center", va="center", fontsize=11,
            color="#333333", weight="bold", alpha=0.8,
            bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.6),
        )  # fmt: skip
    for di in ep.get("doors") or []:
        if 0 <= int(di) < len(scene.doors):
            d = px([scene.doors[int(di)].center])[0]
            ax.plot(d[0], d[1], marker="s", ms=9, mfc="none", mec="#8a4b00", mew=2, zorder=4)
    px_per_pt = w / (fig_w * 72.0)
    taken: list[tuple[float, float, float, float]] = []
    for room in scene.rooms:  # keep landmark labels off the room labels
        x0, y0, x1, y1 = room.bounds
        c = px([[(x0 + x1) / 2, y1 - 0.35]])[0]
        half = (0.56 * 11 * len(_nice_room(room.type)) / 2 + 3) * px_per_pt
        taken.append((c[0] - half, c[1] - 8 * px_per_pt, c[0] + half, c[1] + 8 * px_per_pt))
    for c, (ux0, uy0, ux1, uy1) in (
        (px([ref[0]])[0], (-12, -20, 40, 10)),  # start dot and START label (points; y up)
        (px([ep.get("goal_position", ref[-1])[:2]])[0], (-12, -10, 30, 24)),  # star and GOAL
    ):
        taken.append((c[0] + ux0 * px_per_pt, c[1] - uy1 * px_per_pt, c[0] + ux1 * px_per_pt,
                      c[1] - uy0 * px_per_pt))  # fmt: skip
    lms = _named_landmarks(ep, scene)
    lm_px = [px([xy])[0] for _, xy, _ in lms]
    places = _place_labels(
        [(n, p[0], p[1], 8.5) for (n, _, _), p in zip(lms, lm_px, strict=True)],
        px_per_pt,
        taken,
        (w, h),
    )
    for (name, _, is_goal), p, (dx, dy, ha) in zip(lms, lm_px, places, strict=True):
        ax.plot(p[0], p[1], marker="D", ms=5, color="#7b2cbf", zorder=5)
        ax.annotate(
            name, (p[0], p[1]), xytext=(dx, dy), textcoords="offset points", fontsize=8.5, ha=ha,
            color="#4a148c", weight="bold" if is_goal else "normal", zorder=6,
            bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.75),
        )  # fmt: skip

    ax.plot(ref_px[:, 0], ref_px[:, 1], color="#1f5fff", lw=3, solid_capstyle="round", zorder=7)
    for tail, head in _path_arrows(ref_px, spacing=0.9 * m_px):
        ax.annotate(
            "", xy=tuple(head), xytext=tuple(tail), zorder=8,
            arrowprops=dict(arrowstyle="-|>,head_length=0.7,head_width=0.4", color="#0b2f99", lw=1.5,
                            shrinkA=0, shrinkB=0),
        )  # fmt: skip
    s = ref_px[0]
    yaw = math.radians(float(ep.get("initial_orientation", 0.0)))
    start_w = ref[0]
    tip = px([[start_w[0] + 0.6 * math.cos(yaw), start_w[1] + 0.6 * math.sin(yaw)]])[0]
    ax.annotate(
        "", xy=tuple(tip), xytext=tuple(s), zorder=9,
        arrowprops=dict(arrowstyle="-|>,head_length=0.8,head_width=0.5", color="#0a8f2a", lw=2.5,
                        shrinkA=0, shrinkB=0),
    )  # fmt: skip
    ax.plot(s[0], s[1], "o", ms=12, color="#19c24a", mec="black", mew=1.2, zorder=10)
    ax.annotate("START", (s[0], s[1]), xytext=(-8, -16), textcoords="offset points", fontsize=10,
                weight="bold", color="#0a6b20", zorder=11,
                bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.7))  # fmt: skip
    g = px([ep.get("goal_position", ref[-1])[:2]])[0]
    ax.plot(g[0], g[1], "*", ms=20, color="#e02020", mec="black", mew=1.0, zorder=10)
    ax.annotate("GOAL", (g[0], g[1]), xytext=(-8, 10), textcoords="offset points", fontsize=10,
                weight="bold", color="#a00000", zorder=11,
                bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.7))  # fmt: skip

    rooms = " -> ".join(_nice_room(r) for r in ep.get("rooms") or [])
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
        0.99, 0.005 / total_h + 0.005,
        "green: start + initial heading; blue: reference path with direction arrows; red star: goal; "
        "brown squares: doorways crossed; purple: landmarks named",
        fontsize=7, ha="right", va="bottom", color="#555555",
    )  # fmt: skip
    return _save(fig, path)


# --------------------------------------------------------------------------- driver


def _rel(p: Path, out: Path) -> str:
    return p.relative_to(out).as_posix()


def write_stats(
    out: str | Path,
    tasks: Sequence[str] = ("objectnav", "r2r"),
    splits: dict[str, Sequence[str]] | None = None,
    root: Path | None = None,
    n_examples: int = N_EXAMPLES,
    example_split: str | None = EXAMPLE_SPLIT,
) -> str:
    """Compute the statistics, write ``out/STATS.md`` and the PNGs; return the Markdown."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    splits = splits or {}
    md = [
        "# Data set statistics",
        "",
        "Generated by `vista-mani datasets stats` from the packaged episode files "
        "(`vista_mani/data/datasets/<task>/<split>.jsonl.gz`).",
        "",
    ]
    examples_md: list[str] = []
    for task in tasks:
        if task not in TASK_SPLITS:
            raise ValueError(
                f"--task: unknown task {task!r}; expected one of {sorted(TASK_SPLITS)} or 'all'"
            )
        names = list(splits.get(task) or TASK_SPLITS[task])
        loaded = [load_split(s, task=task, root=root) for s in names]
        stats = [split_stats(es) for es in loaded]
        # langobjectnav has 15 splits: its histograms overlay the seven val splits only
        hist = [s for s in stats if s["split"] in _LANG] if task == "langobjectnav" else stats
        hist = hist or stats
        figs = {
            "path_length": _rel(
                histogram_png(hist, "path_lengths", out / f"{task}_path_length.png",
                              "shortest-path length (m)", f"{task}: shortest-path length per split"),
                out,
            )
        }  # fmt: skip
        if task == "langobjectnav":
            figs["instruction_length"] = _rel(
                histogram_png(hist, "instruction_words", out / "langobjectnav_description_length.png",
                              "description length (words)",
                              "langobjectnav: description length per split", integer=True),
                out,
            )  # fmt: skip
            md_lang_examples = _description_examples(loaded)
        if task == "r2r":
            figs["instruction_length"] = _rel(
                histogram_png(stats, "instruction_words", out / "r2r_instruction_length.png",
                              "instruction length (words)", "r2r: instruction length per split",
                              integer=True),
                out,
            )  # fmt: skip
            ex_split = example_split if example_split in names else names[0]
            ex_set = loaded[names.index(ex_split)]
            examples_md = _examples(ex_set, out, n_examples)
        md += task_markdown(task, stats, figs)
        if task == "langobjectnav":
            md += md_lang_examples
    md += examples_md
    text = "\n".join(md).rstrip() + "\n"
    (out / "STATS.md").write_text(text, encoding="utf-8")
    return text


def _description_examples(loaded: Sequence[EpisodeSet]) -> list[str]:
    val = [es for es in loaded if es.split in _LANG]
    if not val:
        return []
    lines = ["### Example descriptions (the first episodes of each val split)", ""]
    for es in val:
        lines += [f"**{es.split}**", ""]
        for ep in es.episodes[:N_DESCRIPTION_EXAMPLES]:
            texts = "; ".join(f"“{t}”" for t in episode_instructions(ep))
            lines += [f"- `{ep['scene']}` / `{ep['target_instance_id']}`: {texts}"]
        lines += [""]
    return lines


def _examples(es: EpisodeSet, out: Path, n: int) -> list[str]:
    eps = es.episodes[:n]
    if not eps:
        return []
    lines = [
        f"## Example route instructions ({es.split}, the first {len(eps)} episodes in file order)",
        "",
        "Each map is north-up. Green dot and arrow: the start and the initial heading; blue line with "
        "arrows: the reference path; red star: the goal; brown squares: doorways the path crosses; "
        "purple diamonds: landmarks the instructions name. Success is stopping within 3.0 m "
        "(geodesic) of the goal.",
        "",
    ]
    for k, ep in enumerate(eps, 1):
        p = example_png(ep, out / f"r2r_example_{k:02d}.png", index=k)
        rooms = " -> ".join(_nice_room(r) for r in ep.get("rooms") or [])
        lines += [
            f"### {k}. `{ep['id']}` (scene `{ep['scene']}`, {float(ep['shortest_path_length']):.1f} m, "
            f"{rooms})",
            "",
            f"![example {k}]({_rel(p, out)})",
            "",
        ]
        lines += [f"{j}. {t}" for j, t in enumerate(episode_instructions(ep), 1)] + [""]
    return lines


def stats_cli(args: argparse.Namespace) -> int:
    task = getattr(args, "task", "all") or "all"
    tasks = list(TASK_SPLITS) if task == "all" else [task]
    splits = None
    if getattr(args, "splits", None):
        splits = {t: [s for s in args.splits if s in TASK_SPLITS[t]] or None for t in tasks}
        for s in args.splits:
            if not any(s in TASK_SPLITS[t] for t in tasks):
                raise ValueError(f"--splits: unknown split {s!r} for task(s) {tasks}")
    root = Path(args.root) if getattr(args, "root", None) else None
    text = write_stats(
        args.out, tasks=tasks, splits=splits, root=root,
        n_examples=getattr(args, "examples", N_EXAMPLES),
    )  # fmt: skip
    print(text)
    print(f"wrote {Path(args.out) / 'STATS.md'} and its figures")
    return 0
