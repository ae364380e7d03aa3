"""``vista-mani datasets generate`` / ``datasets verify``: the generator of each task, looked up by name.

Each generator module has ``generate_all(split_names, root, workers)`` and ``verify(split_names, root)``;
none of them imports another, so this table is the only place that knows all three.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from types import ModuleType

from vista_mani.envs.episodes.gen import langobjectnav, objectnav, r2r
from vista_mani.envs.episodes.io import report_problems
from vista_mani.envs.episodes.schema import (
    LANGOBJECTNAV,
    LANGOBJECTNAV_SPLITS,
    OBJECTNAV,
    OBJECTNAV_SPLITS,
    R2R,
    R2R_SPLITS,
    TASKS,
)

GENERATORS: dict[str, tuple[ModuleType, tuple[str, ...]]] = {
    OBJECTNAV: (objectnav, OBJECTNAV_SPLITS),
    LANGOBJECTNAV: (langobjectnav, LANGOBJECTNAV_SPLITS),
    R2R: (r2r, R2R_SPLITS),
}
"""Task -> (its generator module, the splits made when ``--splits`` is not given)."""


def _generator(args: argparse.Namespace) -> tuple[ModuleType, list[str], Path | None]:
    """(generator module, split names, data root) of the parsed command line."""
    task = getattr(args, "task", None) or OBJECTNAV
    if task not in GENERATORS:
        raise ValueError(f"--task: unknown task {task!r} (known: {', '.join(TASKS)})")
    module, default_splits = GENERATORS[task]
    names = getattr(args, "splits", None) or list(default_splits)
    root = Path(args.root) if getattr(args, "root", None) else None
    return module, names, root


def generate_cli(args: argparse.Namespace) -> int:
    module, names, root = _generator(args)
    module.generate_all(names, root, workers=getattr(args, "workers", 1) or 1)
    return 0


def verify_cli(args: argparse.Namespace) -> int:
    module, names, root = _generator(args)
    return report_problems(module.verify(names, root))
