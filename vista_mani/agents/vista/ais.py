"""The Adaptive Imagination Scheduler's calibrated thresholds, as the agent reads them at start-up.

``vista-mani train ais`` (:mod:`vista_mani.offline.ais_calibrate`) writes the file from TRAIN episodes;
the agent only reads it, so the runtime never imports the calibration pipeline.
"""

from __future__ import annotations

import json
from pathlib import Path

from vista_mani.paths import model_file

THRESHOLDS_FILE = model_file("ais_thresholds.json")


def load_thresholds(path: str | Path = THRESHOLDS_FILE) -> dict:
    """{"tau_u": ..., "tau_s": ...} from the calibration file, or {} if it was never run."""
    p = Path(path)
    return json.loads(p.read_text()) if p.is_file() else {}
