"""Regenerate committed episode splits into a scratch root and compare them byte for byte.

    python scripts/regenerate_datasets.py --task objectnav --splits val mini [--workers 2]

For each split: the sha256 of the regenerated ``<split>.jsonl.gz`` against the committed file, and the
manifest's content hash of the split against the committed manifest's. Exits 1 if any split differs. Used to show that refactors keep the data sets (and so
the scene generator's order of random draws) unchanged.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from vista_mani.offline.files import sha256
from vista_mani.paths import DATASETS_DIR


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True, choices=("objectnav", "langobjectnav", "r2r"))
    p.add_argument("--splits", nargs="+", required=True)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    committed = DATASETS_DIR / args.task
    manifest = json.loads((committed / "manifest.json").read_text())["splits"]
    with tempfile.TemporaryDirectory(prefix="vista_regen_") as tmp:
        cmd = ["vista-mani", "datasets", "generate", "--task", args.task, "--splits", *args.splits]
        subprocess.run([*cmd, "--root", tmp, "--workers", str(args.workers)], check=True)
        out = Path(tmp) / args.task
        new_manifest = json.loads((out / "manifest.json").read_text())["splits"]
        ok = True
        for split in args.splits:
            old, new = sha256(committed / f"{split}.jsonl.gz"), sha256(out / f"{split}.jsonl.gz")
            content_old, content_new = manifest[split]["sha256"], new_manifest[split]["sha256"]
            same = old == new and content_old == content_new
            ok &= same
            n = new_manifest[split]["episodes"]
            print(
                f"{args.task}/{split}: {n} episodes, committed {old[:12]}, regenerated {new[:12]}, "
                f"{'identical' if same else 'DIFFERENT'}"
            )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
