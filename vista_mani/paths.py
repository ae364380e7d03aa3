"""Where the package's data lives: the committed episode data sets and the shipped model files.

Every module that needs a packaged file asks here, so moving a module never changes what it loads and
nothing computes paths from its own depth in the tree.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
DATA_DIR = PACKAGE_DIR / "data"
DATASETS_DIR = DATA_DIR / "datasets"
MODELS_DIR = DATA_DIR / "models"


def model_file(name: str) -> Path:
    """The shipped model file ``name`` under ``vista_mani/data/models/`` (it need not exist yet)."""
    return MODELS_DIR / name
