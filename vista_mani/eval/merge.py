"""``vista-mani merge OUT SHARD_DIR...``: the run directories of one evaluation, sharded with
``--shard I/N`` (or by hand with ``--episode-ids``), merged into one run directory.

Why a command: shards run on different machines, and a summary is not the average of the shards'
summaries (the intervals, per-category tables and the failure taxonomy need every record). The merge
refuses, in one line, shards whose provenance (``run.json`` identity: data set, code version,
policy, options, weights, seed ...) differs in anything but the shard spec, a shard that a live run
still holds, and an episode that two shards both recorded. ``OUT/episodes.jsonl`` holds the records
in the data set's order, byte for byte as the shards wrote them, and the summary is recomputed by
the writer ``vista-mani eval`` uses.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vista_mani.eval import results as R
from vista_mani.eval.run import rundir
from vista_mani.eval.run.config import EvalConfigError
from vista_mani.eval.run.evaluate import write_run_summary


@dataclass
class MergeResult:
    """What :func:`merge_runs` wrote: the run directory, its records (data-set order), summary."""

    out: Path
    records: list[dict]
    summary: dict


def _read_shard(d: Path) -> tuple[dict[str, Any], list[tuple[dict, bytes]]]:
    """(run.json, [(record, its line)]) of one shard directory, checked."""
    if not d.is_dir():
        raise EvalConfigError(f"merge: {d}: no such run directory")
    rundir.check_unlocked(d)
    run = rundir.read_run_json(d)
    if run is None:
        raise EvalConfigError(
            f"merge: {d}: no {rundir.RUN_JSON} (not a vista-mani eval run, or one from before "
            "run provenance was recorded)"
        )
    path = d / R.EPISODES_FILE
    R.read_jsonl(path)  # names the file and line of a malformed record
    lines: list[tuple[dict, bytes]] = []
    if path.exists():
        for raw in path.read_bytes().splitlines(keepends=True):
            if raw.strip() and raw.endswith(b"\n"):
                lines.append((json.loads(raw), raw))
    return run, lines


def _merged_identity(runs: Sequence[tuple[Path, dict]]) -> dict[str, Any]:
    """The shards' common identity (``shard`` None); refuses any other difference."""
    runs = [(d, {**run, "identity": rundir.upgrade_identity(run["identity"])}) for d, run in runs]
    (d0, first), *rest = runs
    keys = [k for k in rundir.IDENTITY_KEYS if k != "shard"]
    for d, run in rest:
        diff = rundir.differences(first["identity"], run["identity"], keys)
        if diff:
            key, a, b = diff[0]
            raise EvalConfigError(
                f"merge: {d0} has {key}={json.dumps(a, default=str)[:120]} but {d} has "
                f"{key}={json.dumps(b, default=str)[:120]}; shards of one run differ only in --shard"
            )
    specs = [tuple(run["identity"].get("shard") or ()) for _, run in runs]
    given = [s for s in specs if s]
    if len(set(given)) != len(given):
        dup = next(s for s in given if given.count(s) > 1)
        raise EvalConfigError(f"merge: shard {dup[0]}/{dup[1]} is given twice")
    if len({s[1] for s in given}) > 1:
        raise EvalConfigError(f"merge: shards of different N: {sorted(given)}")
    return {**first["identity"], "shard": None}


def merge_runs(
    out: str | os.PathLike,
    shard_dirs: Sequence[str | os.PathLike],
    command_line: Sequence[str] | None = None,
) -> MergeResult:
    """Merge ``shard_dirs`` into the new run directory ``out``; :class:`EvalConfigError` names what
    is refused (nothing is written then)."""
    out = Path(out)
    dirs = [Path(d) for d in shard_dirs]
    if not dirs:
        raise EvalConfigError("merge: no SHARD_DIR given")
    if len({d.resolve() for d in dirs}) != len(dirs):
        raise EvalConfigError("merge: a SHARD_DIR is given twice")
    if out.resolve() in {d.resolve() for d in dirs}:
        raise EvalConfigError(f"merge: OUT {out} is one of the shards")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise EvalConfigError(f"merge: OUT {out} exists and is not an empty directory")
    shards = [(d, *_read_shard(d)) for d in dirs]
    identity = _merged_identity([(d, run) for d, run, _ in shards])
    seen: dict[str, Path] = {}
    lines: list[tuple[dict, bytes]] = []
    for d, _, recs in shards:
        for rec, raw in recs:
            eid = str(rec.get("episode_id"))
            if eid in seen:
                raise EvalConfigError(f"merge: episode {eid!r} is in both {seen[eid]} and {d}")
            seen[eid] = d
            lines.append((rec, raw))
    order = list(shards[0][1].get("order") or [])
    rank = {eid: i for i, eid in enumerate(order)}
    lines.sort(key=lambda x: (rank.get(str(x[0]["episode_id"]), len(rank)), x[0]["episode_index"]))
    with rundir.RunLock(out):
        info = {
            "pid": os.getpid(),
            "merged_from": [
                {"dir": str(d), "shard": run["identity"].get("shard"), "records": len(recs)}
                for d, run, recs in shards
            ],
            "command_line": list(sys.argv if command_line is None else command_line),
        }
        rundir.start_run_json(out, identity, info, order, resume=False, force=False)
        R.atomic_write_text(out / R.EPISODES_FILE, b"".join(raw for _, raw in lines).decode())
        records = [rec for rec, _ in lines]
        first = shards[0][1]["started"]
        provenance = R.Provenance.collect(
            env_id=identity["env"],
            split=identity["split"],
            preset=identity["preset"],
            dataset_sha256=identity["dataset_sha256"],
            base_seed=identity["seed"],
            agent=identity["agent"],
            agent_options=identity["agent_options"],
            privileged=identity["privileged"],
            workers=int(first.get("workers") or 0),
            episodes_requested=first.get("episodes_requested"),
            command_line=info["command_line"],
            extra={
                "episodes_selected": len(records),
                "merged_from": info["merged_from"],
                "privileged_keys": identity["privileged_keys"],
                "sensors": identity["sensors"],
            },
        )
        summary = write_run_summary(out, records, provenance, order, int(identity["seed"]))
    return MergeResult(out=out, records=records, summary=summary)


def cli(args: Any) -> int:
    """``vista-mani merge OUT SHARD_DIR...``: 0 merged, 2 refused (one line saying why)."""
    try:
        res = merge_runs(args.out, args.shard_dirs, command_line=getattr(args, "argv", None))
    except (EvalConfigError, R.ResultsError) as e:
        print(f"vista-mani merge: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    print((res.out / R.SUMMARY_MD).read_text(encoding="utf-8"))
    print(f"{res.summary['episodes']} episodes from {len(args.shard_dirs)} shards -> {res.out}")
    return 0
