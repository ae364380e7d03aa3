"""One run per folder: the run directory's lock and its start-time provenance (``run.json``).

Why: two runs writing one ``episodes.jsonl`` interleave their records, and a ``--resume`` that only
compares a few record fields can silently mix records of another data set, code version or set of
weights. So a run holds an exclusive ``flock`` on ``OUT/.lock`` from before its first episode to its
end (released by the kernel when the process dies, even by ``kill -9``), and writes ``OUT/run.json``
when it starts: what produced its records (:func:`run_identity`) plus how it ran. ``--resume``
refuses when the identity differs, naming the key and both values; ``--resume --force`` goes on and
appends the differences to ``run.json``'s ``forced_resumes``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import fnmatch
import hashlib
import json
import os
import socket
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from vista_mani.agents.api import PRIVILEGED_KEYS
from vista_mani.eval import results as R
from vista_mani.eval.run.config import EvalConfigError
from vista_mani.paths import MODELS_DIR

LOCK_FILE = ".lock"
RUN_JSON = "run.json"
RUN_JSON_VERSION = 1

IDENTITY_KEYS: tuple[str, ...] = (
    "env",
    "task",
    "split",
    "dataset_sha256",
    "preset",
    "resolution",
    "agent",
    "agent_options",
    "privileged",
    "privileged_keys",
    "sensors",
    "seed",
    "package_version",
    "git_commit",
    "weights",
    "shard",
)
"""What a resumed run must share with ``run.json`` (the episode count / ids may grow)."""


def upgrade_identity(identity: Mapping[str, Any]) -> dict[str, Any]:
    """A run.json identity written before ``privileged_keys`` / ``sensors`` existed, with them: every
    privileged key when it was privileged (what such a policy saw), no sensors."""
    out = dict(identity)
    if "privileged_keys" not in out:
        out["privileged_keys"] = sorted(PRIVILEGED_KEYS) if out.get("privileged") else []
    out.setdefault("sensors", [])
    return out


NOT_WEIGHTS: tuple[str, ...] = ("*_measurements.json", "reproductions.json")
"""Files under the models folder that no policy reads: the measurement commands write them for the
docs pages, so re-measuring must not block a resume."""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# --------------------------------------------------------------------------- the lock


def _holder(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8").strip() or "unknown"
    except OSError:
        return "unknown"


def _locked_message(out: Path, holder: str) -> str:
    return (
        f"--out {out}: another vista-mani run holds this run directory (pid {holder}); wait for "
        "it to end, or choose another --out"
    )


def check_unlocked(out: str | os.PathLike) -> None:
    """Refuse (:class:`EvalConfigError`) when a live run holds ``out``'s lock; writes nothing."""
    path = Path(out) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return  # no lock file: no run has held this directory
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise EvalConfigError(_locked_message(Path(out), _holder(path))) from None
    except OSError:
        return
    finally:
        os.close(fd)


class RunLock:
    """The exclusive lock of a run directory; :meth:`acquire` creates the directory (the check that
    it is writable, before the first episode) and records this process's pid in the lock file."""

    def __init__(self, out: str | os.PathLike) -> None:
        self.out = Path(out)
        self.path = self.out / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise EvalConfigError(
                f"--out {self.out}: cannot create the run directory ({e.strerror or e})"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise EvalConfigError(_locked_message(self.out, _holder(self.path))) from None
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
            os.fsync(fd)
        except OSError as e:
            os.close(fd)
            raise EvalConfigError(f"--out {self.out}: not writable ({e.strerror or e})") from None
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


# --------------------------------------------------------------------------- provenance

_HASHES: dict[tuple[str, int, int], str] = {}


def file_sha256(path: Path) -> str:
    """sha256 of a file, remembered per (path, size, mtime) for this process."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _HASHES[key] = h.hexdigest()
    return _HASHES[key]


def tree_sha256(root: Path) -> str:
    """sha256 over the relative paths and contents of every file under ``root``."""
    h = hashlib.sha256()
    for p in sorted(q for q in root.rglob("*") if q.is_file()):
        h.update(f"{p.relative_to(root).as_posix()}\0{file_sha256(p)}\n".encode())
    return h.hexdigest()


def weight_hashes(options: Mapping[str, Any], models_dir: Path = MODELS_DIR) -> dict[str, str]:
    """sha256 of every shipped model file (``vista_mani/data/models``: policies load them by
    default) and of every file or folder an option names (``localizer_path=``, ``paf_weights=``)."""
    out: dict[str, str] = {}
    if models_dir.is_dir():
        for p in sorted(q for q in models_dir.rglob("*") if q.is_file()):
            if not any(fnmatch.fnmatch(p.name, pat) for pat in NOT_WEIGHTS):
                out[f"models/{p.relative_to(models_dir).as_posix()}"] = file_sha256(p)
    for key, value in sorted(options.items()):
        if not isinstance(value, str) or not value or len(value) > 4096:
            continue
        p = Path(value).expanduser()
        try:
            if p.is_file():
                out[f"option {key}"] = file_sha256(p)
            elif p.is_dir():
                out[f"option {key}"] = tree_sha256(p)
        except OSError:
            continue
    return out


def run_identity(
    *,
    env: str,
    task: str,
    split: str,
    dataset_sha256: str | None,
    preset: Mapping[str, Any],
    agent: str,
    agent_options: Mapping[str, Any],
    privileged: bool,
    privileged_keys: Sequence[str] = (),
    sensors: Sequence[str] = (),
    seed: int,
    shard: tuple[int, int] | None,
    git_commit: str | None,
) -> dict[str, Any]:
    """The :data:`IDENTITY_KEYS` of a run: what decides its records."""
    from vista_mani import __version__

    return R.to_jsonable(
        {
            "env": env,
            "task": task,
            "split": split,
            "dataset_sha256": dataset_sha256,
            "preset": dict(preset),
            "resolution": [int(preset["width"]), int(preset["height"])],
            "agent": agent,
            "agent_options": dict(agent_options),
            "privileged": bool(privileged),
            "privileged_keys": list(privileged_keys),
            "sensors": list(sensors),
            "seed": int(seed),
            "package_version": R._dist_version("vista-mani") or __version__,
            "git_commit": git_commit,
            "weights": weight_hashes(agent_options),
            "shard": None if shard is None else [int(shard[0]), int(shard[1])],
        }
    )


def _short(v: Any, n: int = 120) -> str:
    text = json.dumps(v, sort_keys=True, default=str)
    return text if len(text) <= n else text[: n - 3] + "..."


def differences(old: Mapping[str, Any], new: Mapping[str, Any], keys: Iterable[str]) -> list:
    """[(key, old value, new value)] of the keys that differ; a dict's entries are compared one by
    one (``weights/models/paf.pt``), so the message names the file that changed."""
    out = []
    for key in keys:
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            for sub in sorted(set(a) | set(b)):
                if a.get(sub) != b.get(sub):
                    out.append((f"{key}/{sub}", a.get(sub), b.get(sub)))
        else:
            out.append((key, a, b))
    return out


def read_run_json(out: str | os.PathLike) -> dict[str, Any] | None:
    """``OUT/run.json``, or None when the directory has none; a corrupt one names the file."""
    path = Path(out) / RUN_JSON
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise EvalConfigError(f"{path}: not a readable run.json ({e}); move it away") from None
    if not isinstance(data, dict) or not isinstance(data.get("identity"), dict):
        raise EvalConfigError(f"{path}: has no 'identity' object; not a vista-mani run.json")
    return data


def start_run_json(
    out: str | os.PathLike,
    identity: Mapping[str, Any],
    run: Mapping[str, Any],
    order: list[str],
    *,
    resume: bool,
    force: bool,
) -> dict[str, Any]:
    """Write (or, on ``--resume``, check and update) ``OUT/run.json`` as the run starts.

    A resumed run whose identity differs is refused, naming the first differing key and both
    values, unless ``force``: then the differences are appended to ``forced_resumes``. The first
    run's identity stays, so the file always says what the oldest records came from. ``order`` is
    every episode id of the data set in its fixed order (``vista-mani merge`` sorts by it)."""
    old = read_run_json(out) if resume else None
    entry = {"time": _now(), **dict(run)}
    if old is None:
        data = {
            "version": RUN_JSON_VERSION,
            "identity": dict(identity),
            "order": list(order),
            "started": entry,
            "resumes": [],
            "forced_resumes": [],
        }
    else:
        diff = differences(upgrade_identity(old["identity"]), identity, IDENTITY_KEYS)
        if diff and not force:
            key, a, b = diff[0]
            more = f" (and {len(diff) - 1} more)" if len(diff) > 1 else ""
            raise EvalConfigError(
                f"--resume: {Path(out) / RUN_JSON} has {key}={_short(a)}, this run has "
                f"{key}={_short(b)}{more}; run the same configuration, choose another --out, or "
                "pass --force to mix them anyway (recorded in run.json)"
            )
        data = dict(old)
        data.setdefault("resumes", []).append(entry)
        if diff:
            forced = [{"key": k, "run_json": a, "this_run": b} for k, a, b in diff]
            data.setdefault("forced_resumes", []).append({**entry, "differences": forced})
    R.atomic_write_json(Path(out) / RUN_JSON, data)
    return data


def drop_records(jsonl: Path, drop: Iterable[str]) -> int:
    """Rewrite ``jsonl`` atomically without the error records of the episode ids in ``drop``
    (``--retry-errors``: their new records replace them, nothing counts twice). Other lines stay
    byte for byte; a half-written last line goes too. Returns the number of lines dropped."""
    ids = set(drop)
    if not jsonl.exists() or not ids:
        return 0
    keep: list[bytes] = []
    dropped = 0
    for raw in jsonl.read_bytes().splitlines(keepends=True):
        try:
            rec = json.loads(raw)
        except ValueError:
            continue  # the half-written last line (read_jsonl refuses any other bad line)
        if not raw.endswith(b"\n"):
            continue
        if rec.get("termination") == "error" and str(rec.get("episode_id")) in ids:
            dropped += 1
            continue
        keep.append(raw)
    if dropped:
        tmp = jsonl.with_name(jsonl.name + f".tmp{os.getpid()}")
        with open(tmp, "wb") as f:
            f.write(b"".join(keep))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, jsonl)
    return dropped
