"""The run folders behind the results pages: one resumable evaluation per (agent, split).

Every row of ``docs/baselines.md`` and ``docs/results.md`` is an ordinary ``vista-mani eval`` run under
``RUNS/<slug>/<split>``; the two pages share these folders (the VISTA page reuses the baseline runs).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from vista_mani.eval.results import read_jsonl


@dataclass(frozen=True)
class PageAgent:
    """One agent configuration of a page: its run folder, its row label, the policy and options."""

    slug: str
    label: str
    agent: str
    options: dict[str, str] = field(default_factory=dict)
    needs: str | None = None  # which --*-path option it needs, if any

    def run_dir(self, runs: Path, split: str) -> Path:
        return runs / self.slug / split


def evaluate_run(
    runs: Path, agent: PageAgent, env_id: str, split: str, episodes: int, workers: int
) -> None:
    """Evaluate (or resume) ``agent`` on the first ``episodes`` episodes of ``split``."""
    from vista_mani.eval.run import EvalConfig, evaluate

    out = agent.run_dir(runs, split)
    print(
        f"[results] {agent.slug} on {env_id} {split} ({episodes} episodes) -> {out}",
        file=sys.stderr,
    )
    evaluate(
        EvalConfig(
            out=out,
            env_id=env_id,
            split=split,
            agent=agent.agent,
            agent_options=dict(agent.options),
            episodes=episodes,
            workers=workers,
            resume=True,
            progress=True,
        )
    )


def read_records(runs: Path, agent: PageAgent, split: str) -> list[dict]:
    """The run's records in split order (``episode_index``), errors included."""
    records = read_jsonl(agent.run_dir(runs, split) / "episodes.jsonl").records
    return sorted(records, key=lambda r: r.get("episode_index", 0))


def read_summary(runs: Path, agent: PageAgent, split: str) -> dict | None:
    """The run's ``summary.json``, or None before the run has finished once."""
    path = agent.run_dir(runs, split) / "summary.json"
    return json.loads(path.read_text()) if path.exists() else None


def check_only(only: Iterable[str] | None, known: set[str]) -> None:
    """``--only``: every slug must name an agent of the page."""
    bad = [s for s in only or () if s not in known]
    if bad:
        raise SystemExit(f"--only: unknown agent slug(s) {bad}; known: {sorted(known)}")


def run_commit(runs: Path, agent: PageAgent, split: str) -> str | None:
    """The git commit the run was measured at (``run.json``), None without one."""
    path = agent.run_dir(runs, split) / "run.json"
    if not path.is_file():
        return None
    return (json.loads(path.read_text()).get("identity") or {}).get("git_commit")


def provenance_lines(runs: Path, rows: Iterable[tuple[PageAgent, str]]) -> list[str]:
    """A "Provenance" section: the commit of every run the page reads, and a warning when they
    differ (a row measured before a later change does not reflect it; re-run it to compare)."""
    by_commit: dict[str, list[str]] = {}
    for agent, split in rows:
        commit = run_commit(runs, agent, split)
        records = agent.run_dir(runs, split) / "episodes.jsonl"
        if commit is not None and records.is_file() and records.stat().st_size > 0:
            by_commit.setdefault(commit[:10], []).append(f"`{agent.slug}/{split}`")
    if not by_commit:
        return []
    lines = ["## Provenance", ""]
    if len(by_commit) > 1:
        lines += [
            f"**The rows were measured at {len(by_commit)} different commits.** A row measured "
            "at an older commit does not reflect the changes after it; compare rows of one "
            "commit, or re-run the older ones.",
            "",
        ]
    lines += ["| commit | runs |", "|---|---|"]
    lines += [f"| `{c}` | {', '.join(names)} |" for c, names in by_commit.items()]
    return lines + [""]
