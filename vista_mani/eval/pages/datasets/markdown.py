"""The Markdown of ``STATS.md`` from the split statistics (the figures are drawn elsewhere)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from vista_mani.envs.episodes.io import EpisodeSet
from vista_mani.envs.episodes.language.instructions import room_name
from vista_mani.envs.scenes.splits import LANG_SPLITS
from vista_mani.eval.pages.datasets.stats import (
    Distribution,
    SplitStats,
    episode_instructions,
    route_rooms,
)
from vista_mani.eval.pages.tables import format_number, markdown_table

N_DESCRIPTION_EXAMPLES = 3  # per val split of langobjectnav
TITLES = {
    "objectnav": "ObjectNav (`VistaObjectNav-v1`)",
    "langobjectnav": "Described objects, Pasture-style (`VistaLangObjectNav-v1`)",
    "r2r": "R2R route instructions (`VistaR2R-v1`)",
}
DISTRIBUTION_COLUMNS = ["std", "min", "median", "p90", "max"]


def distribution_cells(d: Distribution, digits: int, whole: bool = False) -> list[str]:
    """mean and std with ``digits`` decimals; min, median, p90, max likewise or, if ``whole``,
    without decimals."""
    rest = 0 if whole else digits
    return [format_number(d.mean, digits), format_number(d.std, digits)] + [
        format_number(v, rest) for v in (d.min, d.median, d.p90, d.max)
    ]


def overview_table(stats: list[SplitStats]) -> list[str]:
    r2r = stats[0].task == "r2r"
    header = ["split", "episodes", "scenes"]
    header += (
        ["instructions", "rooms crossed (mean / max)", "doors crossed (mean)"]
        if r2r
        else ["categories"]
    )
    header += ["path m: mean", *DISTRIBUTION_COLUMNS]
    rows = []
    for s in stats:
        row: list[object] = [s.split, s.episodes, s.scenes]
        if r2r:
            rooms = s.routes.rooms_crossed
            row += [
                s.language.texts,
                f"{format_number(rooms.mean)} / {format_number(rooms.max, 0)}",
                format_number(s.routes.doors_crossed.mean),
            ]
        else:
            row += [len(s.categories)]
        rows.append(row + distribution_cells(s.path_length, 2))
    return markdown_table(header, rows)


def language_table(stats: list[SplitStats], label: str = "instructions") -> list[str]:
    all_vocab = len(set().union(*(s.language.vocabulary for s in stats))) if stats else 0
    header = ["split", label, "words: mean", *DISTRIBUTION_COLUMNS, "vocabulary"]
    rows: list[list[object]] = [
        [s.split, s.language.texts]
        + distribution_cells(s.language.length, 1, whole=True)
        + [s.language.vocabulary_size]
        for s in stats
    ]
    rows.append(
        ["**all splits**", sum(s.language.texts for s in stats), "", "", "", "", "", "", all_vocab]
    )
    return markdown_table(header, rows)


def count_table(columns: Sequence[tuple[str, Mapping[str, int]]], label: str) -> list[str]:
    """One row per name (sorted), one column of counts per split."""
    names = sorted({k for _, counts in columns for k in counts})
    header = [label] + [split for split, _ in columns]
    return markdown_table(header, ([n] + [c.get(n, 0) for _, c in columns] for n in names))


def task_markdown(task: str, stats: list[SplitStats], figures: dict[str, str]) -> list[str]:
    lines = [f"## {TITLES.get(task, task)}", ""]
    lines += overview_table(stats) + [""]
    lines += ["Path length is the episode's `shortest_path_length` (geodesic, metres)."]
    if task == "r2r":
        lines[-1] += (
            " Rooms crossed counts the rooms in the order the reference path visits them (`rooms`); "
            "doors crossed counts the doorways it passes (`doors`)."
        )
    lines += ["", f"![{task} path lengths]({figures['path_length']})", ""]
    if task == "r2r":
        lines += ["### Instructions", ""]
        lines += language_table(stats) + [""]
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
        rooms = [
            (s.split, {room_name(k): v for k, v in s.routes.room_types.items()}) for s in stats
        ]
        lines += count_table(rooms, "room type") + [""]
    elif task == "langobjectnav":
        lines += ["### Descriptions", ""]
        lines += language_table(stats, "descriptions") + [""]
        lines += [
            "Every episode has three descriptions of its target (all counted); words and vocabulary "
            "as for R2R. Targets: distinct (scene, instance) pairs.",
            "",
        ]
        lines += markdown_table(["split", "targets"], ([s.split, s.targets] for s in stats))
        lines += [""]
        lines += [f"![langobjectnav description lengths]({figures['instruction_length']})", ""]
        val = [(s.split, s.categories) for s in stats if s.split in LANG_SPLITS]
        lines += ["### Target categories of the val splits (episodes per category)", ""]
        lines += count_table(val, "category") + [""]
    else:
        lines += ["### Target categories (episodes per category)", ""]
        lines += count_table([(s.split, s.categories) for s in stats], "category") + [""]
    return lines


def description_examples(loaded: Sequence[EpisodeSet]) -> list[str]:
    """The first descriptions of each val split of the described-object task."""
    val = [es for es in loaded if es.split in LANG_SPLITS]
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


def route_examples(split: str, episodes: list[dict], maps: list[str]) -> list[str]:
    """The R2R example section: each episode's map (``maps``, relative paths) and instructions."""
    if not episodes:
        return []
    lines = [
        f"## Example route instructions ({split}, the first {len(episodes)} episodes in file order)",
        "",
        "Each map is north-up. Green dot and arrow: the start and the initial heading; blue line with "
        "arrows: the reference path; red star: the goal; brown squares: doorways the path crosses; "
        "purple diamonds: landmarks the instructions name. Success is stopping within 3.0 m "
        "(geodesic) of the goal.",
        "",
    ]
    for k, (ep, png) in enumerate(zip(episodes, maps, strict=True), 1):
        lines += [
            f"### {k}. `{ep['id']}` (scene `{ep['scene']}`, {float(ep['shortest_path_length']):.1f} m, "
            f"{route_rooms(ep)})",
            "",
            f"![example {k}]({png})",
            "",
        ]
        lines += [f"{j}. {t}" for j, t in enumerate(episode_instructions(ep), 1)] + [""]
    return lines
