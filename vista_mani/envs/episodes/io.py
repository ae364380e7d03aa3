"""Episode data sets on disk: reading, writing, hashing and manifests (records: :mod:`.schema`).

Layout: ``vista_mani/data/datasets/<task>/<split>.jsonl.gz`` (one JSON episode per line, in the split's
fixed evaluation order) and ``manifest.json`` beside them (counts, rejections, content hashes). Set
``VISTA_MANI_DATA`` to use another root. Positions are in the ManiSkill world frame (z up); RoboTHOR's
``{x, y, z}`` keys are kept, with ``z`` the height (0 on the floor). ``initial_horizon`` records the
data set's value, but the preset's initial horizon is what the environment uses (SPEC §3 presets differ
only in camera settings, not in episodes).
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from vista_mani.envs.episodes.schema import OBJECTNAV, EpisodeError, validate_episode
from vista_mani.paths import DATASETS_DIR


def data_root() -> Path:
    env = os.environ.get("VISTA_MANI_DATA")
    if env:
        return Path(env)
    return DATASETS_DIR


def split_path(split: str, task: str = OBJECTNAV, root: Path | None = None) -> Path:
    return (root or data_root()) / task / f"{split}.jsonl.gz"


def encode_jsonl(episodes: list[dict]) -> bytes:
    return "".join(
        json.dumps(e, sort_keys=True, separators=(",", ":")) + "\n" for e in episodes
    ).encode()


def write_split(path: Path, episodes: list[dict]) -> str:
    """Write a split reproducibly (gzip mtime 0) and atomically; return the content sha256."""
    raw = encode_jsonl(episodes)
    buf = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=buf, mtime=0, compresslevel=9) as gz:
        gz.write(raw)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)
    return hashlib.sha256(raw).hexdigest()


def write_manifest(path: Path, manifest: dict) -> None:
    """Write a data set manifest atomically (sorted keys, so reruns give identical bytes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


@dataclass
class EpisodeSet:
    """A loaded split: its episodes in evaluation order and the sha256 of their canonical JSONL."""

    split: str
    task: str
    episodes: list[dict]
    sha256: str
    path: str

    def __len__(self) -> int:
        return len(self.episodes)

    def by_id(self) -> dict[str, dict]:
        return {e["id"]: e for e in self.episodes}


_CACHE: dict[tuple[str, str, str], EpisodeSet] = {}


def load_split(split: str, task: str = OBJECTNAV, root: Path | None = None) -> EpisodeSet:
    """Load and re-check a split; raises :class:`EpisodeError` with the file and line on bad data."""
    path = split_path(split, task, root)
    key = (str(path), split, task)
    if key in _CACHE:
        return _CACHE[key]
    if not path.exists():
        avail = (
            sorted(p.name.split(".")[0] for p in path.parent.glob("*.jsonl.gz"))
            if path.parent.exists()
            else []
        )
        raise EpisodeError(
            f"{path}: no such data set (task {task!r}, split {split!r}); available splits: {avail}. "
            "Run `vista-mani datasets generate` to create them."
        )
    raw = gzip.decompress(path.read_bytes())
    episodes = []
    seen = set()
    for lineno, line in enumerate(raw.decode().splitlines(), 1):
        try:
            ep = json.loads(line)
        except json.JSONDecodeError as e:
            raise EpisodeError(f"{path}:{lineno}: invalid JSON ({e.msg})") from None
        validate_episode(ep, where=f"{path}:{lineno}")
        if ep["id"] in seen:
            raise EpisodeError(f"{path}:{lineno}: duplicate episode id {ep['id']!r}")
        seen.add(ep["id"])
        episodes.append(ep)
    es = EpisodeSet(split, task, episodes, hashlib.sha256(raw).hexdigest(), str(path))
    _CACHE[key] = es
    return es


def load_manifest(task: str = OBJECTNAV, root: Path | None = None) -> dict:
    path = (root or data_root()) / task / "manifest.json"
    if not path.exists():
        raise EpisodeError(f"{path}: no manifest; run `vista-mani datasets generate`")
    return json.loads(path.read_text())


def verify_splits(task: str, split_names, root: Path | None = None, validate=None) -> list[str]:
    """Problems found re-loading ``split_names`` of ``task``: unreadable files, episodes ``validate``
    rejects (it gets ``(episode, where)``), and hashes or counts that differ from the manifest."""
    problems: list[str] = []
    man = load_manifest(task, root)
    for split in split_names:
        try:
            es = load_split(split, task, root)
            if validate is not None:
                for i, ep in enumerate(es.episodes, 1):
                    validate(ep, where=f"{es.path}:{i}")
        except EpisodeError as e:
            problems.append(str(e))
            continue
        entry = man.get("splits", {}).get(split, {})
        if entry.get("sha256") != es.sha256:
            problems.append(
                f"{es.path}: sha256 {es.sha256} does not match the manifest ({entry.get('sha256')})"
            )
        if entry.get("episodes") != len(es.episodes):
            problems.append(
                f"{es.path}: {len(es.episodes)} episodes, the manifest says {entry.get('episodes')}"
            )
    return problems


def report_problems(problems: list[str]) -> int:
    """Print ``problems`` (stderr) and a verdict (stdout); the CLI exit status."""
    for p in problems:
        print(p, file=sys.stderr)
    print("ok" if not problems else f"{len(problems)} problem(s)")
    return 1 if problems else 0
