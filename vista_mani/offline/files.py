"""Content hashes of the files the offline pipelines write, for their manifests and model cards.

One definition, so a data set's manifest, a trainer's card and the reasoner's trace manifest name
their inputs by the same hash.
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB chunks: a data set is never held whole)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def splits_hash(splits: dict[str, dict]) -> str:
    """A data set's short hash: SHA-256 of its splits' file hashes in split-name order (16 hex
    digits); the trainers copy it into their cards as ``data_hash``."""
    return hashlib.sha256(
        "".join(splits[s]["sha256"] for s in sorted(splits)).encode()
    ).hexdigest()[:16]


def portable_path(path: str | Path | None) -> str | None:
    """``path`` relative to the working directory when it lies inside it: model cards and results
    files must not name this machine's folders."""
    if not path:
        return None if path is None else str(path)
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
