"""Reading the project's own weights files: one check of existence, format and version for all.

Why one helper: every embedded model (localizers v1 and v2, the route parser) saves a dict with a
``format`` tag and a ``version``; a missing, corrupt or foreign file must give the same kind of
error everywhere, naming the file and saying how to make a good one.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch


def read_weights_blob(
    path: str | os.PathLike,
    *,
    fmt: str,
    version: int,
    what: str,
    kind: str,
    train_command: str,
    error: type[Exception],
) -> dict:
    """The saved dict of a weights file, after checking its ``format`` and ``version``.

    ``what`` names the model in messages ("localizer 'learned'"), ``kind`` the file ("semantic-
    localizer"); any failure raises ``error`` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise error(
            f"{what}: weights file {str(path)!r} does not exist (train one with "
            f"`{train_command}` or pass weights=PATH)"
        )
    with loading(path, what, error):
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(blob, dict) or blob.get("format") != fmt:
            raise ValueError(f"not a {kind} weights file")
        if int(blob.get("version", -1)) != version:
            raise ValueError(f"unsupported version {blob.get('version')!r}")
    return blob


@contextmanager
def loading(path: str | os.PathLike, what: str, error: type[Exception]) -> Iterator[None]:
    """Re-raise whatever goes wrong while a model is built from a file as ``error`` naming it
    (``error`` itself passes through)."""
    try:
        yield
    except error:
        raise
    except Exception as e:  # corrupt pickle, wrong keys, shape mismatch ...
        raise error(
            f"{what}: cannot load weights file {str(path)!r}: {type(e).__name__}: {e}"
        ) from e
