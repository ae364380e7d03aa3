"""The results model of the VISTA page, read from the run folders: every number the page prints.

Rows are paired to the VISTA row's episodes (a baseline that ran more episodes is cut to VISTA's), so
each difference to VISTA is per episode and gets a paired bootstrap interval. Rendering
(:mod:`.render`, :mod:`.figures`, :mod:`.episodes`) only formats what is here.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vista_mani.agents.vista.ais import load_thresholds
from vista_mani.envs.scenes.splits import LANG_SPLITS
from vista_mani.eval.pages.runs import PageAgent, read_records
from vista_mani.eval.pages.vista.plan import (
    ABLATIONS,
    BASELINES,
    COW_LEARNED,
    PHRASING_SPLIT,
    R2R_BASELINES,
    R2R_SPLIT,
    SHOWCASE,
    VISTA,
    Plan,
    privileged,
    val_variants,
)
from vista_mani.eval.stats import bootstrap_ci, summarize
from vista_mani.paths import model_file

ON_METRICS = ("success", "spl", "distance_to_goal", "trajectory_length")
R2R_METRICS = ("trajectory_length", "distance_to_goal", "success", "spl", "ndtw", "sdtw")
PASTURE_METRICS = ("success", "spl")
FAILURE_MODES = ("exploration", "planning", "vision")

#: shortest-path-length buckets (metres) for the success-versus-path-length breakdown
BUCKETS: tuple[tuple[float, float], ...] = ((0, 2), (2, 4), (4, 6), (6, 1e9))


# ----------------------------------------------------------------------------- pairing
def paired(base: list[dict], ids: list[str]) -> list[dict] | None:
    """``base`` restricted to the episode ids ``ids`` (in that order), or None if any is missing."""
    by_id = {r["episode_id"]: r for r in base}
    if not ids or any(i not in by_id for i in ids):
        return None
    return [by_id[i] for i in ids]


@dataclass(frozen=True)
class PairedDiff:
    """mean(a - b) per paired episode, in points, with its paired bootstrap 95 % interval."""

    mean: float
    lo: float
    hi: float


def paired_diff(a: list[dict], b: list[dict], key: str, scale: float = 100.0) -> PairedDiff:
    """mean(a - b) per episode with its paired bootstrap 95 % interval (a, b aligned)."""
    d = np.asarray([float(x[key]) - float(y[key]) for x, y in zip(a, b, strict=True)])
    lo, hi = bootstrap_ci(d)
    return PairedDiff(scale * float(d.mean()), scale * lo, scale * hi)


def differ(a: list[dict], b: list[dict]) -> int:
    """How many paired episodes have different trajectories (the component changed behaviour)."""
    return sum(x.get("trajectory") != y.get("trajectory") for x, y in zip(a, b, strict=True))


def success_pct(records: list[dict]) -> float:
    return 100 * float(np.mean([bool(r["success"]) for r in records]))


def bucket_of(length: float) -> str:
    for lo, hi in BUCKETS:
        if lo <= length < hi:
            return f"{lo:g}-{hi:g} m" if hi < 1e8 else f">= {lo:g} m"
    return "?"


BUCKET_NAMES = [bucket_of(lo) for lo, _ in BUCKETS]


def by_bucket(records: list[dict]) -> dict[str, list[dict]]:
    """Records per shortest-path-length bucket (every bucket present, possibly empty)."""
    out: dict[str, list[dict]] = {b: [] for b in BUCKET_NAMES}
    for r in records:
        out[bucket_of(float(r["shortest_path_length"]))].append(r)
    return out


# ----------------------------------------------------------------------------- rows
@dataclass(frozen=True)
class Row:
    """One agent's (paired) records with the 95 % bootstrap estimate of each metric of its table."""

    label: str
    records: list[dict]
    metrics: dict[str, dict]  # {metric: {"mean", "ci95", "n"}} as eval.stats.summarize gives it
    failure_pct: dict[str, float] = field(default_factory=dict)  # percent of episodes per mode

    @property
    def n(self) -> int:
        return len(self.records)


def make_row(
    label: str, records: list[dict], metrics: Sequence[str], failure_modes: Sequence[str] = ()
) -> Row:
    fails = {
        k: 100 * float(np.mean([r["failure_mode"] == k for r in records])) for k in failure_modes
    }
    return Row(label, records, summarize(records, list(metrics))["metrics"], fails)


@dataclass(frozen=True)
class Comparison:
    """A paired SR difference to VISTA, with what it compares."""

    what: str
    diff: PairedDiff


@dataclass(frozen=True)
class AblationRow:
    label: str
    row: Row | None  # None: not run yet
    vs_vista: PairedDiff | None = None
    differing: int = 0  # paired episodes whose trajectory is not VISTA's


@dataclass(frozen=True)
class SuccessShare:
    pct: float  # success rate in percent (NaN without episodes)
    n: int

    @classmethod
    def of(cls, records: list[dict]) -> SuccessShare:
        return cls(success_pct(records), len(records))


@dataclass(frozen=True)
class ShareRow:
    """Success per group (category or path-length bucket); None for an empty bucket."""

    label: str
    cells: list[SuccessShare | None]


@dataclass(frozen=True)
class ChartPanel:
    title: str
    bars: list[tuple[str, Row]]  # short label, row


# ----------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class ObjectNavSection:
    vista: Row
    baselines: list[Row]  # paired to VISTA's episodes; baselines without every episode left out
    verdicts: list[Comparison]  # VISTA against each non-privileged, non-random baseline
    ablation_episodes: int
    ablation_vista: Row  # VISTA on the ablations' episodes
    ablations: list[AblationRow]
    category_columns: list[str]
    categories: list[ShareRow]
    by_length: list[ShareRow]
    chart: ChartPanel


@dataclass(frozen=True)
class PastureSplit:
    split: str
    vista: Row | None  # None: not run yet
    baselines: list[Row | None]  # one per plan.BASELINES; None: not paired


@dataclass(frozen=True)
class PastureSection:
    splits: list[PastureSplit]
    pooled: Comparison | None  # VISTA - CoW learned over every split both ran


@dataclass(frozen=True)
class R2RSection:
    rows: list[Row]  # VISTA, then the paired baselines
    ablation_routes: int
    ablations: list[Row] | None  # VISTA on the first routes, then each ablation; None: not planned
    chart: ChartPanel | None
    ablation_diffs: list[AblationRow] = field(default_factory=list)  # SR vs VISTA, paths changed
    phrasing: list[Row] = field(default_factory=list)  # VISTA, CoW on ``val_unseen_phrasing``
    phrasing_diff: PairedDiff | None = None  # VISTA: phrasing - val_unseen on the same routes
    parser: list[tuple[str, str, dict]] = field(default_factory=list)  # (parser, split, scores)


@dataclass(frozen=True)
class SpeedStats:
    """Per-decision latency from the per-step traces of the val VISTA run."""

    decisions: int
    stage_ms: list[tuple[str, float]]  # mean per decision, largest first
    policy_ms: float
    cow_stack_ms: float  # the rest of the policy: mapping, planning, frontiers
    simulator_ms: float  # wall time per step minus the policy
    mode_pct: list[tuple[str, float]]  # AIS mode shares in percent, by mode name

    @property
    def decisions_per_s(self) -> float:
        return 1000 / self.policy_ms


@dataclass(frozen=True)
class ShowcaseEpisode:
    record: dict
    trace_file: Path
    trace: list[dict]
    video_file: Path | None  # the run's video, when the record names one that exists


@dataclass(frozen=True)
class VistaResults:
    runs: Path
    calibration: dict  # the AIS thresholds in force, {} when uncalibrated
    objectnav: ObjectNavSection | None  # None: VISTA has not run on val
    pasture: PastureSection
    r2r: R2RSection | None  # None: VISTA has not run on R2R
    speed: SpeedStats | None  # None: no traces (or no val run)
    bench_rows: list[str]  # table lines of docs/vista_speed.md, when it exists
    showcase: list[ShowcaseEpisode]
    reasoner_card: dict | None
    run_rows: list[tuple[PageAgent, str]] = field(default_factory=list)  # for the provenance


# ----------------------------------------------------------------------------- building
def read_trace(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def short_label(agent: PageAgent) -> str:
    return agent.label.replace("VISTA ", "")


def objectnav_section(runs: Path, plan: Plan, vista: list[dict]) -> ObjectNavSection:
    ids = [r["episode_id"] for r in vista]
    paired_val = {b.slug: paired(read_records(runs, b, "val"), ids) for b in BASELINES}
    ran = [b for b in BASELINES if paired_val[b.slug] is not None]
    vista_row = make_row(VISTA.label, vista, ON_METRICS, FAILURE_MODES)
    base_rows = [make_row(b.label, paired_val[b.slug], ON_METRICS, FAILURE_MODES) for b in ran]
    verdicts = [
        Comparison(f"VISTA - {b.label}, SR", paired_diff(vista, paired_val[b.slug], "success"))
        for b in ran
        if not privileged(b) and b.agent != "random"
    ]
    ablation_ids = ids[: plan.ablation]
    vista_first = paired(vista, ablation_ids) or []
    ablation_vista = make_row(VISTA.label, vista_first, ON_METRICS)
    chart = [("VISTA", ablation_vista)]
    ablations, ablation_val = [], {}
    for a in val_variants():
        recs = ablation_val[a.slug] = paired(read_records(runs, a, "val"), ablation_ids)
        if recs is None:
            ablations.append(AblationRow(a.label, None))
            continue
        row = make_row(a.label, recs, ON_METRICS)
        chart.append((short_label(a), row))
        ablations.append(
            AblationRow(
                a.label, row, paired_diff(recs, vista_first, "success"), differ(recs, vista_first)
            )
        )
    cow = paired(paired_val[COW_LEARNED.slug] or [], ablation_ids)
    if cow is not None:
        chart.append(("CoW learned", make_row("CoW learned", cow, ON_METRICS)))
    columns = [(VISTA.label, vista)] + [(b.slug, paired_val[b.slug]) for b in ran]
    categories = [
        ShareRow(
            c,
            [
                SuccessShare.of([r for r in recs if r["target_category"] == c])
                for _, recs in columns
            ],
        )
        for c in sorted({r["target_category"] for r in vista})
    ]
    length_rows = [(row.label, row.records) for row in [vista_row, *base_rows]]
    length_rows += [(a.label, ablation_val[a.slug]) for a in ABLATIONS if ablation_val[a.slug]]
    by_length = [
        ShareRow(label, [SuccessShare.of(sub) if sub else None for sub in by_bucket(recs).values()])
        for label, recs in length_rows
    ]
    return ObjectNavSection(
        vista=vista_row,
        baselines=base_rows,
        verdicts=verdicts,
        ablation_episodes=len(ablation_ids),
        ablation_vista=ablation_vista,
        ablations=ablations,
        category_columns=[label for label, _ in columns],
        categories=categories,
        by_length=by_length,
        chart=ChartPanel("val ObjectNav", chart),
    )


def pasture_section(runs: Path) -> PastureSection:
    splits, pooled_v, pooled_b = [], [], []
    for split in LANG_SPLITS:
        vista = read_records(runs, VISTA, split)
        if not vista:
            splits.append(PastureSplit(split, None, []))
            continue
        ids = [r["episode_id"] for r in vista]
        rows: list[Row | None] = []
        for b in BASELINES:
            recs = paired(read_records(runs, b, split), ids)
            rows.append(None if recs is None else make_row(b.label, recs, PASTURE_METRICS))
            if b is COW_LEARNED and recs is not None:
                pooled_v += vista
                pooled_b += recs
        splits.append(PastureSplit(split, make_row(VISTA.label, vista, PASTURE_METRICS), rows))
    pooled = None
    if pooled_v:
        what = f"all Pasture splits pooled (n = {len(pooled_v)}): VISTA - CoW learned, SR"
        pooled = Comparison(what, paired_diff(pooled_v, pooled_b, "success"))
    return PastureSection(splits, pooled)


def r2r_section(runs: Path, plan: Plan, vista: list[dict]) -> R2RSection:
    ids = [r["episode_id"] for r in vista]
    rows = [make_row(VISTA.label, vista, R2R_METRICS)]
    for b in R2R_BASELINES:
        recs = paired(read_records(runs, b, R2R_SPLIT), ids)
        if recs is not None:
            rows.append(make_row(b.label, recs, R2R_METRICS))
    phrasing, phrasing_diff = [], None
    vista_phr = read_records(runs, VISTA, PHRASING_SPLIT)
    if vista_phr:
        phrasing.append(make_row(VISTA.label, vista_phr, R2R_METRICS))
        # the phrasing split has val_unseen's routes: pair each with its val_unseen episode
        base = paired(vista, _route_ids(vista_phr))
        if base is not None:
            phrasing_diff = paired_diff(vista_phr, base, "success")
        cow = read_records(runs, COW_LEARNED, PHRASING_SPLIT)
        if cow and len(cow) >= len(vista_phr):
            phrasing.append(make_row(COW_LEARNED.label, cow[: len(vista_phr)], R2R_METRICS))
    ablation_ids = ids[: plan.r2r_ablation]
    if not plan.r2r_ablation:
        return R2RSection(
            rows, len(ablation_ids), None, None, [], phrasing, phrasing_diff, parser_scores()
        )
    vista_recs = paired(vista, ablation_ids) or []
    vista_first = make_row(VISTA.label, vista_recs, R2R_METRICS)
    ablations, chart, diffs = [vista_first], [("VISTA", vista_first)], []
    for a in ABLATIONS:
        recs = paired(read_records(runs, a, R2R_SPLIT), ablation_ids)
        if recs is not None:
            row = make_row(a.label, recs, R2R_METRICS)
            ablations.append(row)
            chart.append((short_label(a), row))
            diffs.append(
                AblationRow(
                    a.label, row, paired_diff(recs, vista_recs, "success"), differ(recs, vista_recs)
                )
            )
    return R2RSection(
        rows,
        len(ablation_ids),
        ablations,
        ChartPanel("R2R val_unseen", chart),
        diffs,
        phrasing,
        phrasing_diff,
        parser_scores(),
    )


def parser_scores() -> list[tuple[str, str, dict]]:
    """The route parsers' accuracy on the val splits, from the learned parser's model card
    (``vista-mani train route-parser`` measures both parsers against the gold labels)."""
    p = model_file("route_parser.json")
    if not p.is_file():
        return []
    m = json.loads(p.read_text()).get("measurements", {})
    return [
        (name, split, m[split][name])
        for split in (R2R_SPLIT, PHRASING_SPLIT)
        for name in ("learned", "rules")
        if name in m.get(split, {})
    ]


def _route_ids(records: list[dict]) -> list[str]:
    """The val_unseen ids of ``val_unseen_phrasing`` records (same scene and route index)."""
    return [r["episode_id"].replace(f"_{PHRASING_SPLIT}_", f"_{R2R_SPLIT}_") for r in records]


def speed_stats(run_dir: Path, records: list[dict]) -> SpeedStats | None:
    """Decisions/s and the per-stage breakdown from a vista run's per-step traces."""
    steps, total, stages, modes = 0, 0.0, {}, {}
    for f in sorted((run_dir / "traces").glob("*.jsonl")):
        for row in read_trace(f):
            latency = row["latency_ms"]
            steps += 1
            total += latency["total"]
            modes[row["mode"]] = modes.get(row["mode"], 0) + 1
            for k, v in latency.items():
                if k != "total":
                    stages[k] = stages.get(k, 0.0) + v
    if not steps:
        return None
    wall_ms = (
        1000
        * sum(float(r["wall_time_s"]) for r in records)
        / max(1, sum(r["steps"] for r in records))
    )
    ms = total / steps
    return SpeedStats(
        decisions=steps,
        stage_ms=[(k, v / steps) for k, v in sorted(stages.items(), key=lambda kv: -kv[1])],
        policy_ms=ms,
        cow_stack_ms=ms - sum(stages.values()) / steps,
        simulator_ms=max(0.0, wall_ms - ms),
        mode_pct=[(k, 100 * v / steps) for k, v in sorted(modes.items())],
    )


def showcase_episodes(runs: Path) -> list[ShowcaseEpisode]:
    """The showcase run's episodes that have a trace (the ones the page can show step by step)."""
    run = SHOWCASE.run_dir(runs, "val")
    out = []
    for ep in read_records(runs, SHOWCASE, "val"):
        trace_file = run / "traces" / f"{ep['episode_id']}.jsonl"
        if not trace_file.exists():
            continue
        video = run / ep["video"] if ep.get("video") else None
        out.append(
            ShowcaseEpisode(
                ep, trace_file, read_trace(trace_file), video if video and video.exists() else None
            )
        )
    return out


def showcase_ids(runs: Path, n: int) -> list[str]:
    """Episodes worth reading: in split order, alternately the first success and the first failure
    of the val VISTA run whose trace has at least one reasoning step (a frontier decision)."""
    run = VISTA.run_dir(runs, "val")
    picks: dict[bool, list[str]] = {True: [], False: []}
    for r in read_records(runs, VISTA, "val"):
        trace_file = run / "traces" / f"{r['episode_id']}.jsonl"
        if trace_file.exists() and any(row.get("reasoning") for row in read_trace(trace_file)):
            picks[bool(r["success"])].append(r["episode_id"])
    out: list[str] = []
    for i in range(n):
        for ok in (True, False) if i % 2 == 0 else (False, True):
            candidates = [x for x in picks[ok] if x not in out]
            if candidates:
                out.append(candidates[0])
                break
    return out


def reasoner_card(path: Path | None = None) -> dict | None:
    """The hf reasoner's card (`vista-mani train reasoner`), None when it was never trained."""
    p = path or model_file("reasoner_hf.json")
    return json.loads(p.read_text()) if p.is_file() else None


def build_results(runs: Path, plan: Plan, docs: Path) -> VistaResults:
    """Everything the page shows, read from ``runs`` (and ``docs/vista_speed.md`` if present)."""
    vista = read_records(runs, VISTA, "val")
    vista_r2r = read_records(runs, VISTA, R2R_SPLIT)
    bench = docs / "vista_speed.md"
    bench_rows = []
    if bench.is_file():
        bench_rows = [ln for ln in bench.read_text().splitlines() if ln.startswith("|")]
    return VistaResults(
        runs=runs,
        calibration=load_thresholds(),
        objectnav=objectnav_section(runs, plan, vista) if vista else None,
        pasture=pasture_section(runs),
        r2r=r2r_section(runs, plan, vista_r2r) if vista_r2r else None,
        speed=speed_stats(VISTA.run_dir(runs, "val"), vista) if vista else None,
        bench_rows=bench_rows,
        showcase=showcase_episodes(runs),
        reasoner_card=reasoner_card(),
        run_rows=[(agent, split) for agent, _, split, _ in plan.runs()]
        + [(VISTA, PHRASING_SPLIT), (COW_LEARNED, PHRASING_SPLIT)],
    )
