"""Result files of an evaluation run and how they are written.

A run directory holds

- ``episodes.jsonl``: one JSON object per finished episode, appended (flush + fsync) the moment the
  episode ends, in completion order. It is the source of truth: everything else is derived from it.
- ``summary.json``: ``{"schema_version", "episodes", "metrics": {name: {"mean", "ci95": [lo, hi],
  "n"}}, "invalid", "terminations", "invalid_actions", "per_category", "failure_taxonomy",
  "provenance"}``, computed from the records sorted by the split's episode order (so it does not
  depend on worker count or completion order).
- ``summary.md``: the same as Markdown tables, with the preset printed.
- ``videos/<episode_id>.mp4`` with ``--video``.

Every file but the append-only JSONL is written atomically (temporary file in the same directory, fsync,
``os.replace``), so a killed run never leaves a half-written summary. JSON is strict: non-finite floats
are stored as ``null`` and counted as invalid by the aggregation, never averaged.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from vista_mani.eval import stats
from vista_mani.paths import PACKAGE_DIR

RESULTS_SCHEMA_VERSION = 1

EPISODES_FILE = "episodes.jsonl"
SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"

#: Metrics aggregated in summary.json, in table order.
SUMMARY_METRICS: tuple[str, ...] = (
    "success",
    "spl",
    "soft_spl",
    "distance_to_goal",
    "oracle_success",
    "trajectory_length",
    "steps",
)
#: Short column names used in Markdown tables.
METRIC_LABELS: dict[str, str] = {
    "success": "SR",
    "spl": "SPL",
    "soft_spl": "SoftSPL",
    "distance_to_goal": "DTG (m)",
    "oracle_success": "OSR",
    "trajectory_length": "TL (m)",
    "steps": "Steps",
}
TERMINATIONS: tuple[str, ...] = ("stop", "timeout", "error")


class ResultsError(ValueError):
    """A results file is malformed or does not match the run; the message names the file and line."""


# --------------------------------------------------------------------------- JSON helpers


def to_jsonable(obj: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays to python, tuples to lists, NaN/inf to ``None``."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, str | bytes):  # numpy scalar / array
        return to_jsonable(obj.tolist())
    if isinstance(obj, bool) or obj is None or isinstance(obj, int | str):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def dumps(obj: Any, **kw: Any) -> str:
    return json.dumps(to_jsonable(obj), allow_nan=False, **kw)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file beside it, fsync, ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results files are for sharing
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, dumps(obj, indent=2, sort_keys=False) + "\n")


# --------------------------------------------------------------------------- episodes.jsonl


class JsonlWriter:
    """Append-only writer for ``episodes.jsonl``: one line per record, flushed and fsynced at once.

    The file is opened lazily on the first record, so a run that fails before any episode finishes
    leaves no file behind.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._f = None

    def write(self, record: Mapping[str, Any]) -> None:
        line = dumps(record, separators=(",", ":")) + "\n"
        if self._f is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115
        self._f.write(line)
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> JsonlWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class JsonlContents:
    """What :func:`read_jsonl` found: the records, the byte length of the good prefix, and whether
    a half-written last line was dropped."""

    records: list[dict]
    good_bytes: int
    dropped_partial: bool


def read_jsonl(path: str | os.PathLike) -> JsonlContents:
    """Parse ``episodes.jsonl``. A last line that is unterminated or not valid JSON (a run killed
    mid-write) is dropped; a malformed line anywhere else raises :class:`ResultsError` naming the
    file and line number. A missing file gives no records."""
    path = Path(path)
    if not path.exists():
        return JsonlContents([], 0, False)
    data = path.read_bytes()
    records: list[dict] = []
    pos = 0
    lineno = 0
    dropped = False
    while pos < len(data):
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        raw = data[pos:end]
        lineno += 1
        last = end >= len(data)
        if not raw.strip():
            pos = end
            continue
        try:
            rec = json.loads(raw.decode("utf-8"))
            if not isinstance(rec, dict):
                raise ValueError("not a JSON object")
            if nl < 0:  # complete JSON but no newline: treat as a half-written line too
                raise ValueError("unterminated last line")
        except (ValueError, UnicodeDecodeError) as e:
            if last:
                dropped = True
                break
            raise ResultsError(f"{path}: line {lineno} is not a valid JSON record ({e})") from None
        records.append(rec)
        pos = end
    return JsonlContents(records, pos, dropped)


def repair_jsonl(path: str | os.PathLike) -> JsonlContents:
    """:func:`read_jsonl`, then truncate the file to its good prefix (drops a half-written line)
    so that appended records start on a fresh line."""
    contents = read_jsonl(path)
    if contents.dropped_partial:
        with open(path, "r+b") as f:
            f.truncate(contents.good_bytes)
            f.flush()
            os.fsync(f.fileno())
    return contents


def sort_records(records: Iterable[dict], order: Sequence[str] | None) -> list[dict]:
    """Records sorted by the position of their ``episode_id`` in ``order`` (the split's episode
    order); ids not in ``order`` go last, sorted by id. Duplicate ids keep the first record."""
    rank = {eid: i for i, eid in enumerate(order or ())}
    seen: set[str] = set()
    unique = []
    for r in records:
        eid = str(r.get("episode_id"))
        if eid in seen:
            continue
        seen.add(eid)
        unique.append(r)
    return sorted(
        unique, key=lambda r: (rank.get(str(r["episode_id"]), len(rank)), str(r["episode_id"]))
    )


# --------------------------------------------------------------------------- provenance


def _dist_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def git_state(path: str | os.PathLike | None = None) -> tuple[str | None, bool | None]:
    """(commit sha or None, dirty flag or None) of the git checkout holding ``path`` (read-only)."""
    cwd = Path(path) if path is not None else PACKAGE_DIR
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=10
        )
        if head.returncode != 0:
            return None, None
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=10,
        )
        dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
        return head.stdout.strip() or None, dirty
    except (OSError, subprocess.SubprocessError):
        return None, None


@dataclass
class Provenance:
    """Everything needed to reproduce (and to judge the comparability of) a run."""

    package_version: str | None
    git_commit: str | None
    git_dirty: bool | None
    python_version: str
    platform: str
    versions: dict[str, str | None]
    env_id: str
    split: str
    preset: dict[str, Any]
    dataset_sha256: str | None
    episodes_requested: int | None
    base_seed: int
    agent: str
    agent_options: dict[str, Any]
    privileged: bool
    workers: int
    command_line: list[str]
    timestamp: str
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def collect(
        cls,
        *,
        env_id: str,
        split: str,
        preset: Mapping[str, Any],
        dataset_sha256: str | None,
        base_seed: int,
        agent: str,
        agent_options: Mapping[str, Any],
        privileged: bool,
        workers: int,
        episodes_requested: int | None = None,
        command_line: Sequence[str] | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> Provenance:
        """Fill in versions (from installed metadata, without importing torch/sapien), git state,
        platform and a UTC timestamp."""
        from vista_mani import __version__

        commit, dirty = git_state()
        return cls(
            package_version=_dist_version("vista-mani") or __version__,
            git_commit=commit,
            git_dirty=dirty,
            python_version=sys.version.split()[0],
            platform=platform.platform(),
            versions={
                n: _dist_version(n)
                for n in ("torch", "sapien", "mani-skill", "gymnasium", "numpy", "open3d")
            },
            env_id=env_id,
            split=split,
            preset=dict(preset),
            dataset_sha256=dataset_sha256,
            episodes_requested=episodes_requested,
            base_seed=int(base_seed),
            agent=agent,
            agent_options=dict(agent_options),
            privileged=bool(privileged),
            workers=int(workers),
            command_line=list(sys.argv if command_line is None else command_line),
            timestamp=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            extra=dict(extra or {}),
        )

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable(asdict(self))


# --------------------------------------------------------------------------- summaries


def build_summary(
    records: Sequence[dict],
    provenance: Provenance | Mapping[str, Any],
    order: Sequence[str] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """summary.json's content for ``records`` (sorted by ``order`` first); CIs use ``seed``."""
    recs = sort_records(records, order)
    metrics = list(SUMMARY_METRICS)
    s = stats.summarize(recs, metrics, seed=seed)
    per_cat = stats.per_group_summary(recs, "target_category", metrics, seed=seed)
    term = {t: 0 for t in TERMINATIONS}
    for r in recs:
        t = str(r.get("termination"))
        term[t] = term.get(t, 0) + 1
    prov = provenance.to_dict() if isinstance(provenance, Provenance) else to_jsonable(provenance)
    return to_jsonable(
        {
            "schema_version": RESULTS_SCHEMA_VERSION,
            "episodes": len(recs),
            "metrics": s["metrics"],
            "invalid": s["invalid"],
            "terminations": term,
            "invalid_actions": int(sum(int(r.get("invalid_actions") or 0) for r in recs)),
            "privileged": bool(prov.get("privileged", False)),
            "per_category": {
                c: {"episodes": v["episodes"], "metrics": v["metrics"]} for c, v in per_cat.items()
            },
            "failure_taxonomy": stats.failure_taxonomy(recs),
            "provenance": prov,
        }
    )


def _preset_line(preset: Mapping[str, Any]) -> str:
    keys = [k for k in preset if k != "description"]
    return ", ".join(f"{k}={preset[k]}" for k in keys)


def render_summary_md(summary: Mapping[str, Any]) -> str:
    """summary.md: provenance, the preset, the metrics table, per category, failure taxonomy."""
    prov = summary.get("provenance", {})
    preset = prov.get("preset", {})
    opts = prov.get("agent_options") or {}
    lines = [
        f"# {prov.get('agent', '?')} on {prov.get('env_id', '?')} / {prov.get('split', '?')}",
        "",
        f"- episodes: {summary.get('episodes')}",
        f"- agent: `{prov.get('agent')}`"
        + (f" options `{dumps(opts, sort_keys=True)}`" if opts else "")
        + (" (privileged)" if prov.get("privileged") else ""),
        f"- preset: **{preset.get('name', '?')}** ({_preset_line(preset)})",
        f"- data set sha256: `{prov.get('dataset_sha256')}`",
        f"- base seed: {prov.get('base_seed')}",
        f"- vista-mani {prov.get('package_version')}, commit `{prov.get('git_commit')}`"
        + (" (dirty)" if prov.get("git_dirty") else ""),
        f"- terminations: {', '.join(f'{k} {v}' for k, v in summary.get('terminations', {}).items())};"
        f" invalid actions: {summary.get('invalid_actions', 0)}",
        "",
        "## Metrics (mean [95 % CI: Wilson for rates, bootstrap otherwise])",
        "",
    ]
    rows = []
    invalid = summary.get("invalid", {})
    for name in SUMMARY_METRICS:
        entry = summary.get("metrics", {}).get(name)
        if entry is None:
            continue
        rows.append(
            {
                "metric": f"{name} ({METRIC_LABELS[name]})",
                "estimate": entry,
                "n": entry.get("n"),
                "invalid": invalid.get(name, 0),
            }
        )
    lines.append(stats.format_table(rows, ["metric", "estimate", "n", "invalid"]))
    per_cat = summary.get("per_category", {})
    if per_cat:
        lines += ["## Per category", ""]
        cols = ["success", "spl", "soft_spl", "distance_to_goal"]
        rows = [
            {"category": c, "episodes": v.get("episodes"), **{k: v["metrics"].get(k) for k in cols}}
            for c, v in per_cat.items()
        ]
        lines.append(_relabel(stats.format_table(rows, ["category", "episodes", *cols]), cols))
    tax = summary.get("failure_taxonomy", {})
    if tax:
        lines += ["## Failure taxonomy", ""]
        rows = [
            {"mode": m, "count": v.get("count"), "fraction": v.get("fraction")}
            for m, v in tax.items()
        ]
        lines.append(stats.format_table(rows, ["mode", "count", "fraction"]))
    lines += [
        "exploration = timed out, target never seen; planning = timed out, target seen; "
        "vision = stopped at a wrong place; error = the policy or the simulator failed.",
        "",
    ]
    return "\n".join(lines)


def _relabel(table: str, cols: Sequence[str]) -> str:
    head, rest = table.split("\n", 1)
    for c in cols:
        head = head.replace(f" {c} ", f" {METRIC_LABELS.get(c, c)} ")
    return head + "\n" + rest


def write_summary(
    run_dir: str | os.PathLike,
    records: Sequence[dict],
    provenance: Provenance | Mapping[str, Any],
    order: Sequence[str] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Write ``summary.json`` and ``summary.md`` atomically; return the summary dict."""
    run_dir = Path(run_dir)
    summary = build_summary(records, provenance, order, seed)
    atomic_write_json(run_dir / SUMMARY_JSON, summary)
    atomic_write_text(run_dir / SUMMARY_MD, render_summary_md(summary))
    return summary


def load_summary(run_dir: str | os.PathLike) -> dict[str, Any]:
    """Read a run's summary.json; :class:`ResultsError` names the file when it is missing, not JSON,
    or of another schema version."""
    path = Path(run_dir) / SUMMARY_JSON
    if not path.is_file():
        raise ResultsError(f"{path}: no such file (is {run_dir} a finished vista-mani eval run?)")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as e:
        raise ResultsError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(summary, dict) or "metrics" not in summary:
        raise ResultsError(f"{path}: has no 'metrics' field; not a vista-mani summary")
    version = summary.get("schema_version")
    if version != RESULTS_SCHEMA_VERSION:
        raise ResultsError(
            f"{path}: schema_version {version!r}, this vista-mani reads {RESULTS_SCHEMA_VERSION}"
        )
    return summary
