"""``vista-mani results vista``: evaluate what the plan lacks, then rebuild ``docs/results.md``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vista_mani.eval.pages.runs import check_only, evaluate_run, read_records
from vista_mani.eval.pages.vista.episodes import export_showcase
from vista_mani.eval.pages.vista.figures import draw_figures
from vista_mani.eval.pages.vista.model import build_results, showcase_ids
from vista_mani.eval.pages.vista.plan import ON_ENV, SHOWCASE, Plan
from vista_mani.eval.pages.vista.render import render_markdown
from vista_mani.eval.results import atomic_write_text

PLAN_OPTIONS = (
    "objectnav_episodes",
    "ablation_episodes",
    "lang_episodes",
    "r2r_episodes",
    "r2r_ablation_episodes",
    "showcase_episodes",
)


def run_all(runs: Path, plan: Plan, workers: int, only: list[str] | None = None) -> None:
    """Evaluate every planned run that holds fewer episodes than planned, then the showcase."""
    from vista_mani.eval.run import EvalConfig, evaluate

    for agent, env_id, split, n in plan.runs():
        if only and agent.slug not in only:
            continue
        if len(read_records(runs, agent, split)) >= n:
            continue  # baseline runs from `results baselines` may already hold more episodes
        evaluate_run(runs, agent, env_id, split, n, workers)
    if plan.showcase and (not only or SHOWCASE.slug in only):
        ids = showcase_ids(runs, plan.showcase)
        if ids:
            evaluate(
                EvalConfig(
                    out=SHOWCASE.run_dir(runs, "val"),
                    env_id=ON_ENV,
                    split="val",
                    agent="vista",
                    episode_ids=ids,
                    workers=1,
                    resume=True,
                    progress=True,
                    video=True,
                )
            )


def build_page(runs: Path, plan: Plan, docs: Path) -> str:
    """Read the runs into the results model, write the figures and episode pages under ``docs``,
    and return the Markdown of ``docs/results.md``."""
    results = build_results(runs, plan, docs)
    draw_figures(results, docs / "figures")
    export_showcase(results.showcase, docs)
    return render_markdown(results)


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = Plan()
    p.add_argument("--objectnav-episodes", type=int, default=d.objectnav, help="VISTA on val")
    p.add_argument("--ablation-episodes", type=int, default=d.ablation, help="each ablation on val")
    p.add_argument("--lang-episodes", type=int, default=d.lang, help="VISTA per Pasture split")
    p.add_argument("--r2r-episodes", type=int, default=d.r2r, help="VISTA on R2R val_unseen")
    p.add_argument("--r2r-ablation-episodes", type=int, default=d.r2r_ablation)
    p.add_argument("--showcase-episodes", type=int, default=d.showcase, help="re-run with --video")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs", default="runs/results", help="run directories")
    p.add_argument("--docs", default="docs", help="the page, figures/ and episodes/ go here")
    p.add_argument("--only", nargs="+", default=None, help="run only these agent slugs")
    p.add_argument("--report-only", action="store_true", help="rebuild the page without evaluating")


def cli(args: argparse.Namespace) -> int:
    """``vista-mani results vista``."""
    for name in PLAN_OPTIONS:
        if getattr(args, name) < 0:
            raise SystemExit(f"--{name.replace('_', '-')}: must be >= 0")
    plan = Plan(*(getattr(args, name) for name in PLAN_OPTIONS))
    check_only(args.only, {a.slug for a, *_ in plan.runs()} | {SHOWCASE.slug})
    runs, docs = Path(args.runs), Path(args.docs)
    if not args.report_only:
        run_all(runs, plan, args.workers, args.only)
    md = build_page(runs, plan, docs)
    atomic_write_text(docs / "results.md", md)
    print(md)
    print(f"wrote {docs / 'results.md'}", file=sys.stderr)
    return 0
