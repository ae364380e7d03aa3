"""Evaluate the baselines on val ObjectNav and the Pasture-style splits and write ``docs/baselines.md``.

``vista-mani results baselines [--objectnav-episodes N] [--lang-episodes M] [--workers 2]
[--clip-path DIR] [--owl-path DIR] [--out docs/baselines.md] [--runs runs/results]``

Every (agent, split) pair is one ordinary evaluation run under ``RUNS/<agent-slug>/<split>`` (resumable:
re-running the command only evaluates what is missing), and the document is built from those runs'
``summary.json`` files alone, so it always matches the JSONL it came from (``--report-only`` rebuilds it
without evaluating). The first N episodes of a split interleave scenes and categories, so a prefix is a
fair sample; the counts are printed in every table.

Agents: the CoW frontier agent with the privileged ``gt`` mask (the upper bound), with the project's
``learned`` localizer, each with and without the ESC-style commonsense scorer; CoW's CLIP-Ref, CLIP-Patch,
CLIP-Grad and OWL localizers when a local checkpoint is given (otherwise listed as not run, with the
reason); ``random`` for the floor. The seed paper's RoboTHOR numbers (SPEC §5) are printed in a separate,
labelled block: they come from another simulator and are not comparable one to one.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from vista_mani.envs.scenes.splits import LANG_SPLITS
from vista_mani.paths import model_file

#: SPEC §5: RoboTHOR (SPL, SR) in percent, as published in the seed paper.
PUBLISHED_ROBOTHOR: dict[str, tuple[float, float]] = {
    "CLIP-Ref": (2.4, 2.7),
    "CLIP-Patch": (10.6, 20.3),
    "CLIP-Grad": (9.7, 15.2),
    "MDETR": (8.4, 9.3),
    "OWL": (17.2, 27.5),
    "ESC": (22.2, 38.1),
    "VLTNet": (17.1, 33.2),
    "VISTA": (28.8, 43.1),
}


LEARNED_THRESHOLD = "0.9"
"""The agent's stop/confidence threshold for the learned localizer, tuned on TRAIN episodes: the first
36 of the objectnav train split gave SR 0.194 / 0.250 / 0.278 at 0.63 (the localizer's pixel-F1
threshold) / 0.8 / 0.9 (runs/tune_learned_thr*)."""


@dataclass(frozen=True)
class Baseline:
    slug: str
    label: str
    agent: str
    options: dict[str, str] = field(default_factory=dict)
    needs: str | None = None  # which --*-path option it needs, if any


def baselines(clip_path: str | None, owl_path: str | None) -> list[Baseline]:
    out = [
        Baseline("cow_gt", "CoW + ground-truth mask [privileged upper bound]", "cow", {"localizer": "gt"}),
        Baseline("cow_gt_commonsense", "CoW + ground-truth mask + commonsense [privileged]", "cow",
                 {"localizer": "gt", "commonsense": "true"}),
        Baseline("cow_learned", "CoW + learned localizer (threshold 0.9)", "cow",
                 {"localizer": "learned", "threshold": LEARNED_THRESHOLD}),
        Baseline("cow_learned_commonsense", "CoW + learned localizer + commonsense (ESC-style)", "cow",
                 {"localizer": "learned", "threshold": LEARNED_THRESHOLD, "commonsense": "true"}),
    ]  # fmt: skip
    for slug, label, loc, path, opt in (
        ("cow_clip_ref", "CoW + CLIP-Ref", "clip_ref", clip_path, "--clip-path"),
        ("cow_clip_patch", "CoW + CLIP-Patch", "clip_patch", clip_path, "--clip-path"),
        ("cow_clip_grad", "CoW + CLIP-Grad", "clip_grad", clip_path, "--clip-path"),
        ("cow_owl", "CoW + OWL-ViT", "owl", owl_path, "--owl-path"),
    ):
        opts = {"localizer": loc}
        if path:
            opts["localizer_path"] = path
        out.append(Baseline(slug, label, "cow", opts, None if path else opt))
    out.append(Baseline("random", "random", "random", {}))
    return out


def _splits(on_n: int, lang_n: int) -> list[tuple[str, str, int]]:
    out = [("VistaObjectNav-v1", "val", on_n)]
    out += [("VistaLangObjectNav-v1", s, lang_n) for s in LANG_SPLITS]
    return out


def run_all(runs: Path, bls: list[Baseline], on_n: int, lang_n: int, workers: int) -> None:
    from vista_mani.eval.run.runner import EvalConfig, evaluate

    for b in bls:
        if b.needs:
            continue
        for env_id, split, n in _splits(on_n, lang_n):
            if n <= 0:
                continue
            out = runs / b.slug / split
            print(
                f"[results] {b.slug} on {env_id} {split} ({n} episodes) -> {out}", file=sys.stderr
            )
            evaluate(
                EvalConfig(out=out, env_id=env_id, split=split, agent=b.agent,
                           agent_options=dict(b.options), episodes=n, workers=workers, resume=True,
                           progress=True)
            )  # fmt: skip


def _summary(runs: Path, b: Baseline, split: str) -> dict | None:
    p = runs / b.slug / split / "summary.json"
    return json.loads(p.read_text()) if p.exists() else None


def format_ci(m: dict | None, scale: float = 100.0, digits: int = 1) -> str:
    """'mean [lo, hi]' of a summary entry ({"mean", "ci95"}) times ``scale``; '-' without a mean."""
    if not m or m.get("mean") is None:
        return "-"
    lo, hi = m.get("ci95") or (None, None)
    s = f"{scale * m['mean']:.{digits}f}"
    if lo is not None:
        s += f" [{scale * lo:.{digits}f}, {scale * hi:.{digits}f}]"
    return s


def build_markdown(runs: Path, bls: list[Baseline], on_n: int, lang_n: int) -> str:
    splits = _splits(on_n, lang_n)
    L = ["# Baseline results", ""]
    L += [
        "Generated by `vista-mani results baselines` from the run directories under "
        f"`{runs}` (each `summary.json` next to its `episodes.jsonl`). SR and SPL in percent with 95 % "
        "bootstrap confidence intervals; `n` = episodes. Preset `cow` (224x224, 90 deg FOV, 250 steps). "
        "The first N episodes of each split are used (they interleave scenes and categories). "
        "Thresholds: the learned localizer's pixel threshold was tuned on held-out train frames and "
        "the agent's threshold for it (0.9) on 36 train episodes; CoW's published thresholds for the "
        "CLIP / OWL localizers; nothing was tuned on val. Agents or splits without a finished run "
        "show '-' or 'not run yet'.",
        "",
        "## Val ObjectNav (`VistaObjectNav-v1`, split `val`)",
        "",
        "| agent | n | SR | SPL | exploration fail | planning fail | vision fail |",
        "|---|---|---|---|---|---|---|",
    ]
    not_run = []
    for b in bls:
        if b.needs:
            not_run.append(b)
            continue
        s = _summary(runs, b, "val")
        if s is None:
            L.append(f"| {b.label} | - | not run yet | | | | |")
            continue
        ft = s.get("failure_taxonomy", {})
        L.append(
            f"| {b.label} | {s['episodes']} | {format_ci(s['metrics']['success'])} | "
            f"{format_ci(s['metrics']['spl'])} | "
            + " | ".join(
                f"{100 * ft.get(k, {}).get('fraction', 0):.1f}"
                for k in ("exploration", "planning", "vision")
            )  # fmt: skip
            + " |"
        )
    L += [
        "",
        "Failure taxonomy (CoWs): exploration = timed out without ever seeing the target (in the "
        "runner's records: the target never reached the pixel threshold in view); planning = timed "
        "out after seeing it; vision = stopped where the success test fails. Percent of episodes.",
        "",
    ]
    if not_run:
        L += ["Not run here:", ""]
        L += [
            f"- {b.label}: needs a local checkpoint (`{b.needs} DIR`, passed to the agent as "
            "`--agent-opt localizer_path=DIR`); no weights can be downloaded on this machine. The code "
            "path is tested on a tiny random model (`tests/test_clip_localizers.py`)."
            for b in not_run
        ]
        L += [""]
    L += ["## Pasture-style splits (`VistaLangObjectNav-v1`), SR / SPL", ""]
    ran = [b for b in bls if not b.needs]
    L += ["| agent | " + " | ".join(s for _, s, _ in splits[1:]) + " |"]
    L += ["|---|" + "---|" * (len(splits) - 1)]
    for b in ran:
        cells = []
        for _, split, _ in splits[1:]:
            s = _summary(runs, b, split)
            cells.append(
                "-"
                if s is None
                else f"{100 * s['metrics']['success']['mean']:.1f} / "
                f"{100 * s['metrics']['spl']['mean']:.1f} (n={s['episodes']})"
            )
        L.append(f"| {b.label} | " + " | ".join(cells) + " |")
    L += [""]
    # per category on ObjectNav
    L += ["## Val ObjectNav per category (SR %)", ""]
    cats = sorted(
        {c for b in ran for c in ((_summary(runs, b, "val") or {}).get("per_category") or {})}
    )
    if cats:
        L += ["| category | " + " | ".join(b.slug for b in ran) + " |"]
        L += ["|---|" + "---|" * len(ran)]
        for c in cats:
            row = []
            for b in ran:
                pc = ((_summary(runs, b, "val") or {}).get("per_category") or {}).get(c)
                row.append(
                    "-"
                    if not pc
                    else f"{100 * pc['metrics']['success']['mean']:.0f} (n={pc['episodes']})"
                )
            L.append(f"| {c} | " + " | ".join(row) + " |")  # fmt: skip
        L += [""]
    L += _learned_card()
    L += [
        "## Published numbers (seed paper, RoboTHOR; other simulator, not comparable one to one)",
        "",
        "| method | SPL | SR |",
        "|---|---|---|",
    ]
    L += [f"| {k} | {v[0]} | {v[1]} |" for k, v in PUBLISHED_ROBOTHOR.items()]
    L += [
        "",
        "These come from AI2-THOR's RoboTHOR scenes with real CLIP / OWL-ViT / GLIP weights; ours from "
        "procedural ManiSkill apartments with the localizers available offline here.",
        "",
    ]
    return "\n".join(L)


def _learned_card() -> list[str]:
    """The learned localizer's mask quality on val frames, from its shipped model card."""
    card_path = model_file("localizer_learned.json")
    if not card_path.exists():
        return []
    card = json.loads(card_path.read_text())
    val = card.get("val") or {}
    L = [
        "## The learned localizer (mask quality on val frames)",
        "",
        f"From its model card (`vista_mani/data/models/localizer_learned.json`): {card.get('parameters')} "
        f"parameters, {card.get('weights_bytes', 0) / 1e6:.2f} MB, trained {card.get('steps')} steps "
        f"({card.get('stop')}), threshold {card.get('threshold')} tuned on held-out TRAIN apartments; "
        f"{val.get('frames', '?')} frames of the 15 val apartments (`vista-mani results localizer`).",
        "",
        "| query | n | IoU |",
        "|---|---|---|",
    ]
    for k in ("category", "furniture", "description", "uncommon"):
        if k in val:
            L.append(f"| {k} | {val[k]['n']} | {val[k]['iou']:.3f} |")
    if "mean_iou" in val:
        L.append(
            f"| all positives | | {val['mean_iou']:.3f} (pixel F1 {val.get('pixel_f1', 0):.3f}) |"
        )
    neg = val.get("negative")
    if neg:
        L += ["", f"Absent-object queries that still mark >= 10 pixels: {100 * neg['fpr']:.1f} % "
              f"(n = {neg['n']})."]  # fmt: skip
    if card.get("train_config"):
        from vista_mani.eval.pages.models import replay_command

        L += [
            "",
            "Reproduce the shipped weights (`vista-mani data localizer` first; training is "
            "deterministic for a seed and thread count, and this command replays the time-limited "
            "run with the same schedule):",
            "",
            f"    {replay_command('localizer', card)}",
        ]
    return L + [""]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--objectnav-episodes", type=int, default=180, help="first N val ObjectNav episodes"
    )
    p.add_argument(
        "--lang-episodes", type=int, default=48, help="first N episodes of each Pasture split"
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs", default="runs/results", help="run directories")
    p.add_argument("--out", default="docs/baselines.md")
    p.add_argument("--clip-path", default=None, help="local CLIP checkpoint (save_pretrained dir)")
    p.add_argument("--owl-path", default=None, help="local OWL-ViT checkpoint")
    p.add_argument("--only", nargs="+", default=None, help="run only these agent slugs")
    p.add_argument(
        "--report-only", action="store_true", help="rebuild the document without evaluating"
    )


def cli(args: argparse.Namespace) -> int:
    runs = Path(args.runs)
    bls = baselines(args.clip_path, args.owl_path)
    if args.only:
        known = {b.slug for b in bls}
        bad = [s for s in args.only if s not in known]
        if bad:
            raise SystemExit(f"--only: unknown agent slug(s) {bad}; known: {sorted(known)}")
    if not args.report_only:
        todo = [b for b in bls if not args.only or b.slug in args.only]
        run_all(runs, todo, args.objectnav_episodes, args.lang_episodes, args.workers)
    md = build_markdown(runs, bls, args.objectnav_episodes, args.lang_episodes)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(md)
    tmp.replace(out)
    print(md)
    print(f"wrote {out}", file=sys.stderr)
    return 0
