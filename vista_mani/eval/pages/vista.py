"""Evaluate ``vista`` and its four ablations against the baselines and write ``docs/results.md``.

``vista-mani results vista [--objectnav-episodes N] [--ablation-episodes A] [--lang-episodes M]
[--r2r-episodes R] [--r2r-ablation-episodes RA] [--workers 2] [--runs runs/results] [--report-only]``

Every (agent, split) pair is an ordinary, resumable evaluation run under ``RUNS/<slug>/<split>``, the
layout of ``vista-mani results baselines`` (whose runs this page reuses). The page is built from the
runs' ``episodes.jsonl`` alone. Comparisons are **paired**: a baseline row is restricted to exactly
the episodes the VISTA row ran (the first N of the split, which interleave scenes and categories),
and the difference to VISTA has its own paired bootstrap interval. The agents:

* ``vista`` with the embedded defaults (rules reasoner, diffusion imaginer, filter, calibrated AIS);
* its ablations ``imagination=false``, ``filter=false``, ``ais=false`` and ``cot=false``;
* the baselines: CoW with the learned localizer (+ commonsense), CoW with the privileged ground-truth
  mask (upper bound), random; on R2R-style routes also the privileged oracle.

Nothing here is tuned on val: the AIS thresholds come from train episodes (``vista-mani train ais``),
every other setting is the agent's default. Two val episodes are re-run with ``--video`` and their
traces are rendered to ``docs/episodes/`` for reading.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vista_mani.envs.scenes.splits import LANG_SPLITS
from vista_mani.eval.pages.baselines import (
    LEARNED_THRESHOLD,
    PUBLISHED_ROBOTHOR,
    Baseline,
    format_ci,
)
from vista_mani.eval.results import atomic_write_text, read_jsonl
from vista_mani.eval.stats import bootstrap_ci, summarize
from vista_mani.paths import model_file

ON_ENV, LANG_ENV, R2R_ENV = "VistaObjectNav-v1", "VistaLangObjectNav-v1", "VistaR2R-v1"
R2R_SPLIT = "val_unseen"

#: SPEC §5: R2R val unseen (TL, NE, SR, SPL) as published in the seed paper.
PUBLISHED_R2R: dict[str, tuple[float, float, float, float]] = {
    "VISTA": (13.26, 2.92, 77.8, 68.3),
    "w/o imagination": (12.55, 3.98, 66.7, 61.0),
    "w/o filter": (14.30, 3.42, 68.3, 62.1),
    "w/o AIS": (13.87, 3.27, 73.4, 63.0),
    "w/o CoT": (13.76, 3.18, 71.5, 64.4),
}

#: shortest-path-length buckets (metres) for the success-versus-path-length breakdown
BUCKETS: tuple[tuple[float, float], ...] = ((0, 2), (2, 4), (4, 6), (6, 1e9))


Agent = Baseline  # one (slug, label, agent, options) record for every row of the page


def privileged(a: Agent) -> bool:
    return a.agent == "oracle" or a.options.get("localizer") == "gt"


VISTA = Agent("vista", "VISTA (embedded defaults)", "vista")
ABLATIONS = (
    Agent("vista_no_imagination", "VISTA imagination=false", "vista", {"imagination": "false"}),
    Agent("vista_no_filter", "VISTA filter=false", "vista", {"filter": "false"}),
    Agent("vista_no_ais", "VISTA ais=false (always dynamic)", "vista", {"ais": "false"}),
    Agent("vista_no_cot", "VISTA cot=false", "vista", {"cot": "false"}),
)
HF_DIR = "vista_mani/data/models/reasoner_hf"  # written by `vista-mani train reasoner` if it ships
VISTA_HF = Agent("vista_hf", "VISTA reasoner=hf (shipped tiny LLaMA + LoRA)", "vista",
                 {"reasoner": "hf", "reasoner_path": f"{HF_DIR}/base",
                  "reasoner_lora": f"{HF_DIR}/lora"})  # fmt: skip


def val_variants() -> tuple[Agent, ...]:
    """The ablations, plus the hf reasoner when a fine-tuned one is shipped (val rows only)."""
    shipped = (model_file("reasoner_hf") / "lora").is_dir()
    return ABLATIONS + ((VISTA_HF,) if shipped else ())


COW_LEARNED = Agent("cow_learned", "CoW + learned localizer", "cow",
                    {"localizer": "learned", "threshold": LEARNED_THRESHOLD})  # fmt: skip
BASELINES = (
    COW_LEARNED,
    Agent("cow_learned_commonsense", "CoW + learned + commonsense (ESC-style)", "cow",
          {"localizer": "learned", "threshold": LEARNED_THRESHOLD, "commonsense": "true"}),
    Agent("cow_gt", "CoW + ground-truth mask [privileged]", "cow", {"localizer": "gt"}),
    Agent("random", "random", "random"),
)  # fmt: skip
ORACLE = Agent("oracle", "oracle [privileged]", "oracle")
R2R_BASELINES = (COW_LEARNED, BASELINES[-1], ORACLE)  # CoW learned, random, oracle
SHOWCASE = Agent("vista_showcase", "VISTA with --video", "vista")


@dataclass(frozen=True)
class Plan:
    objectnav: int = 60
    ablation: int = 36
    lang: int = 12
    r2r: int = 24
    r2r_ablation: int = 12
    showcase: int = 2

    def runs(self) -> list[tuple[Agent, str, str, int]]:
        """(agent, env, split, episodes) for every evaluation this page needs."""
        out = [(VISTA, ON_ENV, "val", self.objectnav)]
        out += [(a, ON_ENV, "val", self.ablation) for a in val_variants()]
        out += [(b, ON_ENV, "val", max(self.objectnav, self.ablation)) for b in BASELINES]
        for s in LANG_SPLITS:
            out += [(VISTA, LANG_ENV, s, self.lang)]
            out += [(b, LANG_ENV, s, self.lang) for b in BASELINES]
        out += [(VISTA, R2R_ENV, R2R_SPLIT, self.r2r)]
        out += [(a, R2R_ENV, R2R_SPLIT, self.r2r_ablation) for a in ABLATIONS]
        out += [(b, R2R_ENV, R2R_SPLIT, self.r2r) for b in R2R_BASELINES]
        return [r for r in out if r[3] > 0]


def run_all(runs: Path, plan: Plan, workers: int, only: list[str] | None = None) -> None:
    from vista_mani.eval.run.runner import EvalConfig, evaluate

    todo = [r for r in plan.runs() if not only or r[0].slug in only]
    for agent, env_id, split, n in todo:
        out = runs / agent.slug / split
        have = len(read_jsonl(out / "episodes.jsonl").records)
        if have >= n:
            continue  # baseline runs from `results baselines` may already hold more episodes
        print(
            f"[results] {agent.slug} on {env_id} {split} ({n} episodes) -> {out}", file=sys.stderr
        )
        evaluate(
            EvalConfig(out=out, env_id=env_id, split=split, agent=agent.agent,
                       agent_options=dict(agent.options), episodes=n, workers=workers,
                       resume=True, progress=True)
        )  # fmt: skip
    if plan.showcase and (not only or SHOWCASE.slug in only):
        ids = showcase_ids(runs, plan.showcase)
        if ids:
            evaluate(
                EvalConfig(out=runs / SHOWCASE.slug / "val", env_id=ON_ENV, split="val",
                           agent="vista", episode_ids=ids, workers=1, resume=True, progress=True,
                           video=True)
            )  # fmt: skip


def showcase_ids(runs: Path, n: int) -> list[str]:
    """Episodes worth reading: in split order, alternately the first success and the first failure
    of the val VISTA run whose trace has at least one reasoning step (a frontier decision)."""
    run = runs / VISTA.slug / "val"
    picks: dict[bool, list[str]] = {True: [], False: []}
    for r in load(runs, VISTA, "val"):
        tf = run / "traces" / f"{r['episode_id']}.jsonl"
        if tf.exists() and any(json.loads(x).get("reasoning") for x in tf.read_text().splitlines()):
            picks[bool(r["success"])].append(r["episode_id"])
    out: list[str] = []
    for i in range(n):
        for ok in (True, False) if i % 2 == 0 else (False, True):
            cand = [x for x in picks[ok] if x not in out]
            if cand:
                out.append(cand[0])
                break
    return out


# ----------------------------------------------------------------------------- loading
def load(runs: Path, agent: Agent, split: str) -> list[dict]:
    """The run's records in split order (``episode_index``), errors included."""
    recs = read_jsonl(runs / agent.slug / split / "episodes.jsonl").records
    return sorted(recs, key=lambda r: r.get("episode_index", 0))


def paired(base: list[dict], ids: list[str]) -> list[dict] | None:
    """``base`` restricted to the episode ids ``ids`` (in that order), or None if any is missing."""
    by = {r["episode_id"]: r for r in base}
    if not ids or any(i not in by for i in ids):
        return None
    return [by[i] for i in ids]


def est(recs: list[dict], key: str, scale: float = 1.0, digits: int = 1) -> str:
    """'mean [lo, hi]' (95 % bootstrap) of a metric over records; '-' when there is none."""
    return format_ci(summarize(recs, [key])["metrics"][key], scale, digits)


def success_pct(recs: list[dict]) -> float:
    return 100 * float(np.mean([bool(r["success"]) for r in recs]))


def paired_diff(
    a: list[dict], b: list[dict], key: str, scale: float = 100.0
) -> tuple[float, float, float]:
    """mean(a - b) per episode with its paired bootstrap 95 % interval (a, b aligned)."""
    d = np.asarray([float(x[key]) - float(y[key]) for x, y in zip(a, b, strict=True)])
    lo, hi = bootstrap_ci(d)
    return scale * float(d.mean()), scale * lo, scale * hi


def differ(a: list[dict], b: list[dict]) -> int:
    """How many paired episodes have different trajectories (the component changed behaviour)."""
    return sum(x.get("trajectory") != y.get("trajectory") for x, y in zip(a, b, strict=True))


def verdict(diff: tuple[float, float, float], what: str) -> str:
    m, lo, hi = diff
    if lo > 0:
        return f"{what}: **+{m:.1f} points** [{lo:+.1f}, {hi:+.1f}], better"
    if hi < 0:
        return f"{what}: **{m:.1f} points** [{lo:+.1f}, {hi:+.1f}], worse"
    return f"{what}: {m:+.1f} points [{lo:+.1f}, {hi:+.1f}], not distinguishable"


def bucket_of(length: float) -> str:
    for lo, hi in BUCKETS:
        if lo <= length < hi:
            return f"{lo:g}-{hi:g} m" if hi < 1e8 else f">= {lo:g} m"
    return "?"


BUCKET_NAMES = [bucket_of(lo) for lo, _ in BUCKETS]


def by_bucket(recs: list[dict]) -> dict[str, list[dict]]:
    """Records per shortest-path-length bucket (every bucket present, possibly empty)."""
    out: dict[str, list[dict]] = {b: [] for b in BUCKET_NAMES}
    for r in recs:
        out[bucket_of(float(r["shortest_path_length"]))].append(r)
    return out


# ----------------------------------------------------------------------------- figures
def ablation_chart(rows: list[tuple[str, list[dict]]], rows_r2r: list[tuple[str, list[dict]]],
                   path: Path) -> None:  # fmt: skip
    """Bar chart of SR and SPL (95 % CI error bars) for VISTA and each ablation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("val ObjectNav", rows)] + ([("R2R val_unseen", rows_r2r)] if rows_r2r else [])
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 3.6), squeeze=False)
    for ax, (title, rs) in zip(axes[0], panels, strict=True):
        xs = np.arange(len(rs))
        for j, (key, colour) in enumerate((("success", "#3465a4"), ("spl", "#f57900"))):
            means, errs = [], [[], []]
            for _, recs in rs:
                e = summarize(recs, [key])["metrics"][key]
                m = 100 * e["mean"] if e["mean"] is not None else 0.0
                lo, hi = (100 * c for c in e["ci95"]) if e["ci95"] else (0.0, 0.0)
                means.append(m)
                errs[0].append(max(0.0, m - lo))
                errs[1].append(max(0.0, hi - m))
            ax.bar(xs + (j - 0.5) * 0.38, means, 0.38, yerr=errs, capsize=3, color=colour,
                   label="SR" if key == "success" else "SPL")  # fmt: skip
        ax.set_xticks(xs, [name for name, _ in rs], rotation=20, ha="right", fontsize=8)
        ax.set_ylabel("%")
        ax.set_title(f"{title} (n = {len(rs[0][1]) if rs else 0} paired episodes)", fontsize=9)
        ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def length_plot(rows: list[tuple[str, list[dict]]], path: Path) -> None:
    """Success rate per shortest-path-length bucket, one line per agent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for name, recs in rows:
        ys = [success_pct(sub) if sub else np.nan for sub in by_bucket(recs).values()]
        ax.plot(BUCKET_NAMES, ys, marker="o", label=name)
    ax.set_xlabel("shortest path length (val ObjectNav)")
    ax.set_ylabel("success rate (%)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- traces
def speed_table(run_dir: Path, recs: list[dict]) -> tuple[list[str], dict]:
    """Decisions/s and the per-stage breakdown from a vista run's per-step traces."""
    steps, total, stages, modes = 0, 0.0, {}, {}
    for f in sorted((run_dir / "traces").glob("*.jsonl")):
        for line in f.read_text().splitlines():
            row = json.loads(line)
            lat = row["latency_ms"]
            steps += 1
            total += lat["total"]
            modes[row["mode"]] = modes.get(row["mode"], 0) + 1
            for k, v in lat.items():
                if k != "total":
                    stages[k] = stages.get(k, 0.0) + v
    if not steps:
        return ["(no traces found)"], {}
    wall_ms = (
        1000 * sum(float(r["wall_time_s"]) for r in recs) / max(1, sum(r["steps"] for r in recs))
    )
    ms = total / steps
    L = [
        "| stage | mean ms per decision (amortised) |",
        "|---|---|",
    ]
    for k, v in sorted(stages.items(), key=lambda kv: -kv[1]):
        L.append(f"| {k} | {v / steps:.1f} |")
    other = ms - sum(stages.values()) / steps
    L.append(f"| mapping, planning, frontiers (the CoW stack) | {other:.1f} |")
    L.append(f"| **policy total** | **{ms:.1f}** ({1000 / ms:.2f} decisions/s) |")
    L.append(f"| simulator step + rendering (wall minus policy) | {max(0.0, wall_ms - ms):.1f} |")
    share = ", ".join(f"{k} {100 * v / steps:.0f} %" for k, v in sorted(modes.items()))
    info = {"steps": steps, "ms": ms, "dps": 1000 / ms, "modes": share}
    return L, info


def render_trace_md(episode: dict, trace_rows: list[dict], video: str | None) -> str:
    """A person-readable page for one episode: outcome, then every step and its reasoning."""
    L = [
        f"# {episode['episode_id']}",
        "",
        f"Goal: **{episode.get('instruction') or episode.get('target_category')}** in scene "
        f"`{episode['scene']}` (split {episode['split']}); shortest path "
        f"{episode['shortest_path_length']:.2f} m. Outcome: "
        f"{'success' if episode['success'] else 'failure (' + str(episode['failure_mode']) + ')'}, "
        f"{episode['steps']} steps, SPL {episode['spl']:.3f}, final distance "
        f"{episode['distance_to_goal']:.2f} m.",
        "",
    ]
    if video:
        L += [
            f"Video (RGB view, map, imagined/inpainted images, A_t and the CoT text): [{video}]({video})",
            "",
        ]
    L += [
        "Columns: imagination mode chosen by the AIS, trajectory uncertainty u_t, visual-semantic "
        "similarity s_t, the caption imagined, what the filter's map A_t highlights, the action and "
        "the policy's time for the step. Steps where the reasoner chose a frontier are expanded below.",
        "",
        "| t | mode | u_t | s_t | caption | A_t | agent | action | ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in trace_rows:
        L.append(
            f"| {r['t']} | {r['mode']} | {r['u']:.2f} | {r['s']:.2f} | {r['caption'] or '-'} | "
            f"{r['attention'] or '-'} | {r['agent_mode']} | {r['action']} | "
            f"{r['latency_ms']['total']:.0f} |"
        )
    L += ["", "## Reasoning at each frontier decision", ""]
    for r in trace_rows:
        if not r.get("reasoning"):
            continue
        probs = ", ".join(f"{k} {v:.2f}" for k, v in (r.get("probs") or {}).items())
        cands = (r.get("reasoning_input") or {}).get("candidates") or []
        L += [f"### step {r['t']} (choice {r['choice']}; distribution {probs})", ""]
        L += [f"- {c['key']}: {c['description']}" for c in cands]
        L += ["", "```", r["reasoning"], "```", ""]
    return "\n".join(L) + "\n"


def export_showcase(runs: Path, docs: Path) -> list[tuple[dict, str]]:
    """Copy the showcase episodes' videos and traces to ``docs/episodes`` with a readable page each."""
    run = runs / SHOWCASE.slug / "val"
    out = docs / "episodes"
    made = []
    for ep in load(runs, SHOWCASE, "val"):
        tf = run / "traces" / f"{ep['episode_id']}.jsonl"
        if not tf.exists():
            continue
        out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(tf, out / tf.name)
        video = None
        if ep.get("video") and (run / ep["video"]).exists():
            video = f"{ep['episode_id']}.mp4"
            shutil.copyfile(run / ep["video"], out / video)
        rows = [json.loads(x) for x in tf.read_text().splitlines()]
        page = f"{ep['episode_id']}.md"
        atomic_write_text(out / page, render_trace_md(ep, rows, video))
        made.append((ep, f"episodes/{page}"))
    return made


# ----------------------------------------------------------------------------- page
def reasoner_section(card_path: Path | None = None) -> list[str]:
    """The hf-vs-rules comparison from the reasoner card (`vista-mani train reasoner`)."""
    p = card_path or model_file("reasoner_hf.json")
    if not p.is_file():
        return []
    c = json.loads(p.read_text())
    m = c.get("metrics_heldout") or {}
    hf, rules = m.get("hf") or {}, m.get("rules") or {}
    base = (m.get("baselines") or {}).get("first_candidate") or {}
    counts = (c.get("data") or {}).get("counts") or {}

    def pct(d: dict) -> str:
        return f"{100 * d['accuracy']:.1f} %" if d.get("accuracy") is not None else "-"

    return [
        "## Reasoner backends on train-split validation",
        "",
        f"`vista-mani train reasoner` labelled {counts.get('decisions', '?')} frontier decisions of "
        f"{counts.get('episodes', '?')} train episodes with the geodesically best candidate (privileged "
        f"expert), fine-tuned {c.get('model', 'the hf backend')}, and compared the backends on "
        f"{counts.get('heldout_pairs', '?')} decisions of held-out train episodes: expert agreement hf "
        f"{pct(hf)} ({hf.get('fallbacks', 0)} unparsed answers), rules {pct(rules)}, always the first "
        f"candidate {pct(base)}. "
        + (
            "hf beats rules, so the fine-tuned model ships (`vista_mani/data/models/reasoner_hf/`, "
            f"{c.get('bytes', 0) / 1e6:.1f} MB; `{c.get('use')}`). `rules` stays the default: the "
            "margin comes from 4 held-out episodes, and the closed-loop row `VISTA reasoner=hf` "
            "in the ablation table is the test that counts."
            if c.get("shipped")
            else "hf does not beat rules, so no LM is shipped and `rules` stays the default; the "
            "card is `vista_mani/data/models/reasoner_hf.json`."
        ),
        "",
        f"    {c.get('command', '')}",
        "",
    ]


def _metric_row(label: str, recs: list[dict], keys: list[tuple[str, float, int]]) -> str:
    return f"| {label} | {len(recs)} | " + " | ".join(est(recs, k, s, d) for k, s, d in keys) + " |"


ON_KEYS = [("success", 100.0, 1), ("spl", 100.0, 1), ("distance_to_goal", 1.0, 2),
           ("trajectory_length", 1.0, 2)]  # fmt: skip
R2R_KEYS = [("trajectory_length", 1.0, 2), ("distance_to_goal", 1.0, 2), ("success", 100.0, 1),
            ("spl", 100.0, 1), ("ndtw", 100.0, 1), ("sdtw", 100.0, 1)]  # fmt: skip


def build_markdown(runs: Path, plan: Plan, docs: Path) -> str:
    from vista_mani.agents.vista.ais import load_thresholds

    fig_dir = docs / "figures"
    cal = load_thresholds()
    L = ["# VISTA results", ""]
    L += [
        "Generated by `vista-mani results vista` from the run directories under "
        f"`{runs}` (each an ordinary `vista-mani eval` run; the tables are computed from their "
        "`episodes.jsonl`). Means with 95 % bootstrap intervals; SR, SPL, nDTW, sDTW in percent, NE "
        "and TL in metres; `n` = episodes. Baseline rows are **paired**: restricted to the episodes "
        "the VISTA row ran (the first N of the split). Preset `cow` (224x224, 90 deg FOV, 250 "
        "steps). All numbers come from this project's procedural ManiSkill apartments on a 2-core "
        "CPU; the seed paper's numbers are in separate, labelled blocks.",
        "",
        "VISTA runs with its embedded defaults: the `rules` reasoner, the shipped diffusion imaginer "
        "(8 DDIM steps in the agent), the shipped Perceptual Alignment Filter, the learned text "
        f"localizer, and AIS thresholds tau_u = {cal.get('tau_u', 0.5):.3f}, tau_s = "
        f"{cal.get('tau_s', 0.5):.3f} "
        + (
            f"calibrated on {cal.get('episodes')} {cal.get('split')} episodes "
            "(`vista-mani train ais`). "
            if cal
            else "(uncalibrated defaults). "
        )
        + "Nothing was tuned on val. The full baseline tables (180 val episodes, 48 per Pasture "
        "split, per-category breakdowns) are in [baselines.md](baselines.md).",
        "",
    ]
    # ---- val ObjectNav: VISTA vs baselines
    v = load(runs, VISTA, "val")
    ids = [r["episode_id"] for r in v]
    L += ["## Val ObjectNav (`VistaObjectNav-v1`, split `val`)", ""]
    if not v:
        L += ["VISTA has not been run on val yet.", ""]
    else:
        L += ["| agent | n | SR | SPL | NE | TL | exploration / planning / vision fail |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
        base_val = {b.slug: paired(load(runs, b, "val"), ids) for b in BASELINES}
        rows = [(VISTA.label, v)] + [(b.label, base_val[b.slug]) for b in BASELINES
                                     if base_val[b.slug] is not None]  # fmt: skip
        for label, recs in rows:
            fails = " / ".join(
                f"{100 * np.mean([r['failure_mode'] == k for r in recs]):.0f}"
                for k in ("exploration", "planning", "vision")
            )
            L.append(_metric_row(label, recs, ON_KEYS) + f" {fails} |")
        L += [""]
        for b in BASELINES:
            p = base_val[b.slug]
            if p is None or privileged(b) or b.agent == "random":
                continue
            L.append("- " + verdict(paired_diff(v, p, "success"), f"VISTA - {b.label}, SR"))
        L += [""]
        # ---- ablations
        a_ids = ids[: plan.ablation]
        L += [f"### Ablations (first {len(a_ids)} val episodes, paired)", ""]
        L += [
            "| agent | n | SR | SPL | NE | TL | SR vs VISTA (paired) | trajectories that differ |",
            "|---|---|---|---|---|---|---|---|",
        ]
        v_a = paired(v, a_ids) or []
        abl_rows = [("VISTA", v_a)]
        L.append(_metric_row(VISTA.label, v_a, ON_KEYS) + " - | - |")
        abl_val = {a.slug: paired(load(runs, a, "val"), a_ids) for a in val_variants()}
        for a in val_variants():
            p = abl_val[a.slug]
            if p is None:
                L.append(f"| {a.label} | - | not run yet | | | | |")
                continue
            abl_rows.append((a.label.replace("VISTA ", ""), p))
            d = paired_diff(p, v_a, "success")
            L.append(
                _metric_row(a.label, p, ON_KEYS)
                + f" {d[0]:+.1f} [{d[1]:+.1f}, {d[2]:+.1f}] | {differ(p, v_a)} of {len(p)} |"
            )
        p = paired(base_val[COW_LEARNED.slug] or [], a_ids)
        if p is not None:
            abl_rows.append(("CoW learned", p))
        L += [""]
        L += [
            "An ablation *hurts* when its SR difference to VISTA has an interval entirely below 0. "
            "With a few dozen episodes the intervals are wide; read the differences as such. The "
            "last column counts the episodes whose pose sequence is not the same as VISTA's: how "
            "often the ablated component changed what the agent did at all.",
            "",
        ]
        # ---- per category
        L += ["### Per category (val ObjectNav, SR %)", ""]
        cats = sorted({r["target_category"] for r in v})
        cols = [(VISTA.label, v)] + [(b.slug, base_val[b.slug]) for b in BASELINES
                                     if base_val[b.slug] is not None]  # fmt: skip
        L += [
            "| category | " + " | ".join(n_ for n_, _ in cols) + " |",
            "|---|" + "---|" * len(cols),
        ]
        for c in cats:
            cells = []
            for _, recs in cols:
                sub = [r for r in recs if r["target_category"] == c]
                cells.append(f"{success_pct(sub):.0f} (n={len(sub)})")
            L.append(f"| {c} | " + " | ".join(cells) + " |")
        L += [""]
        # ---- path-length buckets
        L += ["### Success versus shortest-path length (val ObjectNav, SR % (n))", ""]
        len_rows = list(rows)  # VISTA and the baselines
        len_rows += [(a.label, abl_val[a.slug]) for a in ABLATIONS if abl_val[a.slug]]
        L += ["| agent | " + " | ".join(BUCKET_NAMES) + " |", "|---|" + "---|" * len(BUCKET_NAMES)]
        for name, recs in len_rows:
            cells = [
                f"{success_pct(sub):.0f} ({len(sub)})" if sub else "-"
                for sub in by_bucket(recs).values()
            ]
            L.append(f"| {name} | " + " | ".join(cells) + " |")
        length_plot(len_rows, fig_dir / "vista_success_vs_path_length.png")
        L += ["", "![success versus path length](figures/vista_success_vs_path_length.png)", ""]
    # ---- Pasture
    L += ["## Pasture-style splits (`VistaLangObjectNav-v1`), SR / SPL (paired)", ""]
    L += ["| split | n | " + " | ".join([VISTA.label] + [b.label for b in BASELINES]) + " |",
          "|---|---|" + "---|" * (1 + len(BASELINES))]  # fmt: skip
    pooled_v, pooled_b = [], []
    for s in LANG_SPLITS:
        vs = load(runs, VISTA, s)
        if not vs:
            L.append(f"| {s} | - | not run yet |" + " |" * len(BASELINES))
            continue
        sids = [r["episode_id"] for r in vs]
        cells = [f"{est(vs, 'success', 100)} / {est(vs, 'spl', 100)}"]
        for b in BASELINES:
            p = paired(load(runs, b, s), sids)
            cells.append("-" if p is None else f"{est(p, 'success', 100)} / {est(p, 'spl', 100)}")
            if b is COW_LEARNED and p is not None:
                pooled_v += vs
                pooled_b += p
        L.append(f"| {s} | {len(vs)} | " + " | ".join(cells) + " |")
    L += [""]
    if pooled_v:
        L += ["- " + verdict(paired_diff(pooled_v, pooled_b, "success"),
                             f"all Pasture splits pooled (n = {len(pooled_v)}): VISTA - CoW learned, SR"), ""]  # fmt: skip
    # ---- R2R
    L += [f"## R2R-style routes (`VistaR2R-v1`, split `{R2R_SPLIT}`)", ""]
    vr = load(runs, VISTA, R2R_SPLIT)
    rows_r2r = []
    if not vr:
        L += ["VISTA has not been run on R2R yet.", ""]
    else:
        rids = [r["episode_id"] for r in vr]
        L += [
            "| agent | n | TL | NE | SR | SPL | nDTW | sDTW |",
            "|---|---|---|---|---|---|---|---|",
        ]
        L.append(_metric_row(VISTA.label, vr, R2R_KEYS))
        for b in R2R_BASELINES:
            p = paired(load(runs, b, R2R_SPLIT), rids)
            if p is not None:
                L.append(_metric_row(b.label, p, R2R_KEYS))
        ra_ids = rids[: plan.r2r_ablation]
        vra = paired(vr, ra_ids) or []
        if plan.r2r_ablation:
            L += ["", f"Ablations on the first {len(ra_ids)} routes (paired):", "",
                  "| agent | n | TL | NE | SR | SPL | nDTW | sDTW |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
            L.append(_metric_row(VISTA.label, vra, R2R_KEYS))
            rows_r2r = [("VISTA", vra)]
            for a in ABLATIONS:
                p = paired(load(runs, a, R2R_SPLIT), ra_ids)
                if p is not None:
                    L.append(_metric_row(a.label, p, R2R_KEYS))
                    rows_r2r.append((a.label.replace("VISTA ", ""), p))
        L += [
            "",
            "R2R goal grounding: both CoW and VISTA search for the landmark of the instruction's "
            "stopping clause (`vista_mani/agents/nav/goal_grounding.py`); the reasoner also sees the whole "
            "instruction. Success = Stop within 3 m of the goal (SPEC §4).",
            "",
        ]
    # ---- ablation chart
    if v:
        ablation_chart(abl_rows, rows_r2r, fig_dir / "vista_ablations.png")
        L += ["## Ablation chart", "", "![ablations](figures/vista_ablations.png)", ""]
    # ---- speed
    L += ["## Decisions per second (this 2-core CPU)", ""]
    if v:
        tab, info = speed_table(runs / VISTA.slug / "val", v)
        L += [
            f"From the per-step traces of the val ObjectNav run ({info.get('steps', 0)} decisions, one "
            "torch thread per worker, two workers sharing the two cores). Imagination stages are "
            "amortised: the imaginer runs only on refresh steps. AIS modes: "
            f"{info.get('modes', '-')}. The seed reports 8 decisions/s on an A100. "
            "`benchmarks/bench_vista.py` measures the same per variant on an idle machine "
            "([vista_speed.md](vista_speed.md), when it has been run with `--md docs/vista_speed.md`).",
            "",
        ]
        L += tab + [""]
        bench = docs / "vista_speed.md"
        if bench.is_file():
            rows = [ln for ln in bench.read_text().splitlines() if ln.startswith("|")]
            L += ["On an idle machine (from [vista_speed.md](vista_speed.md)):", ""] + rows + [""]
    # ---- showcase
    made = export_showcase(runs, docs)
    if made:
        L += ["## Two val episodes, step by step", ""]
        for ep, page in made:
            L.append(
                f"- [{ep['episode_id']}]({page}): "
                f"{'success' if ep['success'] else 'failure (' + ep['failure_mode'] + ')'} in "
                f"{ep['steps']} steps"
                + (f"; [video](episodes/{ep['episode_id']}.mp4)" if ep.get("video") else "")
                + f"; [raw trace](episodes/{ep['episode_id']}.jsonl)"
            )
        L += [""]
    # ---- reasoner backends
    L += reasoner_section()
    # ---- published
    L += [
        "## Published numbers (seed paper; other simulators and scenes, not comparable one to one)",
        "",
        "RoboTHOR ObjectNav (SPL / SR): "
        + ", ".join(f"{k} {a} / {b}" for k, (a, b) in PUBLISHED_ROBOTHOR.items())
        + ".",
        "",
        "| R2R val unseen (seed) | TL | NE | SR | SPL |",
        "|---|---|---|---|---|",
    ]
    L += [f"| {k} | {a} | {b} | {c} | {d} |" for k, (a, b, c, d) in PUBLISHED_R2R.items()]
    L += [
        "",
        "The seed's agent uses Stable Diffusion, Qwen2-VL and a LLaMA-family LLM on a GPU; vista-mani's "
        "embedded defaults are small models trained here on a CPU (docs/models.md).",
        "",
    ]
    return "\n".join(L)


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
    for name in ("objectnav_episodes", "ablation_episodes", "lang_episodes", "r2r_episodes",
                 "r2r_ablation_episodes", "showcase_episodes"):  # fmt: skip
        if getattr(args, name) < 0:
            raise SystemExit(f"--{name.replace('_', '-')}: must be >= 0")
    plan = Plan(args.objectnav_episodes, args.ablation_episodes, args.lang_episodes,
                args.r2r_episodes, args.r2r_ablation_episodes, args.showcase_episodes)  # fmt: skip
    known = {a.slug for a, *_ in plan.runs()} | {SHOWCASE.slug}
    if args.only:
        bad = [s for s in args.only if s not in known]
        if bad:
            raise SystemExit(f"--only: unknown agent slug(s) {bad}; known: {sorted(known)}")
    runs, docs = Path(args.runs), Path(args.docs)
    if not args.report_only:
        run_all(runs, plan, args.workers, args.only)
    md = build_markdown(runs, plan, docs)
    atomic_write_text(docs / "results.md", md)
    print(md)
    print(f"wrote {docs / 'results.md'}", file=sys.stderr)
    return 0
