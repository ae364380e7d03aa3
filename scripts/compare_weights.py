"""Compare a replayed training run's weights with the shipped ones and record the result.

    .venv/bin/python scripts/compare_weights.py SHIPPED.pt REPLAYED.pt --name imagination \
        --command "vista-mani train imagination ..." [--minutes 26.2]

Prints the number of equal tensors and the largest absolute difference, and records them in
``vista_mani/data/models/reproductions.json`` (one entry per model name, replaced on a rerun), which
``vista-mani results imagination`` prints on docs/models.md. Exits 1 if the tensor names differ.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import torch

from vista_mani.paths import model_file

OUT = model_file("reproductions.json")


def load(path: str) -> dict:
    return torch.load(path, map_location="cpu", weights_only=False)


def state_of(path: str, blob: dict) -> dict:
    """The tensors of a weights file: ``state`` (imaginer, filter, localizer v1) or ``state_dict``
    (localizer v2, :mod:`vista_mani.agents.weights_file`)."""
    for key in ("state", "state_dict"):
        if isinstance(blob, dict) and key in blob:
            return blob[key]
    raise SystemExit(f"{path}: not a vista_mani weights file (no 'state' or 'state_dict' entry)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("shipped")
    ap.add_argument("replayed")
    ap.add_argument("--name", required=True, help="model name (imagination, paf, localizer)")
    ap.add_argument("--command", required=True, help="the training command that was replayed")
    ap.add_argument("--minutes", type=float, default=None, help="the replay's training time")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()
    ba, bb = load(a.shipped), load(a.replayed)
    sa, sb = state_of(a.shipped, ba), state_of(a.replayed, bb)
    if set(sa) != set(sb):
        print(f"tensor names differ: {sorted(set(sa) ^ set(sb))[:5]} ...", file=sys.stderr)
        return 1
    equal = sum(torch.equal(sa[k], sb[k]) for k in sa)
    diff = max(
        float((sa[k].double() - sb[k].double()).abs().max()) if sa[k].numel() else 0.0 for k in sa
    )
    entry = {
        "tensors": len(sa),
        "tensors_equal": equal,
        "max_abs_diff": diff,
        "command": a.command,
        "minutes": a.minutes,
        "date": datetime.date.today().isoformat(),
        "shipped": Path(a.shipped).name,
    }
    # localizer v2 also ships per-class thresholds tuned after training: they must match too
    if "thresholds" in ba:
        entry["thresholds_equal"] = ba["thresholds"] == bb.get("thresholds")
    out = Path(a.out)
    data = json.loads(out.read_text()) if out.is_file() else {}
    data[a.name] = entry
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(out)
    print(json.dumps({a.name: entry}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
