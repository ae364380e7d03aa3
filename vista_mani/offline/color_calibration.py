"""``vista-mani train colors``: fit the localizer's per-category colour palettes on TRAIN renders.

Why: the pooled colour prototypes (one mean over every object of a colour word) misjudge objects
whose colour word names a part: on held-out train frames the true colour of an instance "holds" for
0.73 of them at the default margin (``docs/localizer.md``). See :mod:`vista_mani.agents.localizers.colors`.

What it does, on ``<data>/train.npz`` of ``vista-mani data semantic`` (exact instance masks):

1. every coloured target instance with >= ``min_pixels`` pixels in a frame gives one sample: its
   median RGB (the statistic :mod:`.describe` takes of a detected component);
2. on the fit apartments (all but every ``holdout_every``-th, as the localizer trainer holds out),
   each (category, colour) with >= ``min_samples`` samples gets a prototype: the channel-wise
   median of its samples;
3. on the held-out apartments, for each sample and each colour of its category's palette, the
   judgement "holds" is compared with the truth: recall (the true colour holds) and false accepts
   (another colour of the palette holds), pooled prototypes vs palettes, per margin; the margin
   with the highest balanced accuracy (mean of recall and 1 - false accepts) of the palettes wins.

Writes ``data/models/localizer_colors.json`` (schema 1) with the table, the chosen margin, the
held-out comparison and provenance (data hash, code version). Deterministic; never reads val.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vista_mani.agents.localizers.colors import (
    COLORS_FILE,
    SCHEMA_VERSION,
    ColorTable,
    judge_color,
)
from vista_mani.offline.files import portable_path
from vista_mani.paths import model_file


@dataclass(frozen=True)
class ColorFitConfig:
    data: str = "runs/semantic_data"
    out: str = str(model_file(COLORS_FILE))
    min_pixels: int = 30
    min_samples: int = 20
    holdout_every: int = 10
    margins: tuple[float, ...] = (0.0, 2.0, 4.0, 8.0, 12.0, 16.0)


@dataclass(frozen=True)
class Sample:
    category: str
    color: str
    apartment: str
    rgb: tuple[float, float, float]


def instance_samples(data: dict, min_pixels: int, progress: bool = True) -> list[Sample]:
    """One :class:`Sample` per (frame, coloured target instance with >= ``min_pixels`` pixels)."""
    attrs = [json.loads(a) for a in data["v_attributes"].tolist()]
    versions = data["versions"].tolist()
    inst, rgb, fv = data["inst"], data["rgb"], data["frame_version"]
    out = []
    for f in tqdm(range(len(inst)), desc="colour samples", disable=not progress):
        seg = inst[f].ravel()
        cnt = np.bincount(seg, minlength=256)
        apt = str(versions[int(fv[f])]).split("~")[0]
        for key, a in attrs[int(fv[f])].items():
            i = int(key) + 1  # the masks store instance index + 1 (0 = nothing)
            if a.get("color") and cnt[i] >= min_pixels:
                med = np.median(rgb[f].reshape(-1, 3)[seg == i], axis=0)
                out.append(Sample(a["category"], a["color"], apt, tuple(float(x) for x in med)))
    return out


def held_apartments(samples: list[Sample], every: int) -> set[str]:
    """Every ``every``-th apartment in sorted order (the localizer trainer's held-out set)."""
    apts = sorted({s.apartment for s in samples})
    return {a for i, a in enumerate(apts) if i % every == 0}


def fit_palettes(samples: list[Sample], min_samples: int) -> dict[str, dict[str, list[float]]]:
    """(category -> colour -> RGB) medians of the samples; (category, colour) with fewer than
    ``min_samples`` samples is left out (the pooled prototype judges it)."""
    groups: dict[tuple[str, str], list] = defaultdict(list)
    for s in samples:
        groups[(s.category, s.color)].append(s.rgb)
    out: dict[str, dict[str, list[float]]] = {}
    for (cat, col), v in sorted(groups.items()):
        if len(v) >= min_samples:
            med = np.median(np.asarray(v, np.float64), axis=0)
            out.setdefault(cat, {})[col] = [round(float(x), 1) for x in med]
    return out


def score(
    samples: list[Sample], pooled: ColorTable, palettes: dict, use_palettes: bool, margin: float
) -> dict:
    """Recall / false accepts of the colour judgement on ``samples`` over their palettes' colours."""
    tables = {c: ColorTable.from_rgb(t) for c, t in palettes.items()}
    tp = fn = fa = tn = 0
    for s in samples:
        pal = tables.get(s.category)
        if pal is None:
            continue
        for q in pal.names:
            status, _ = judge_color(
                q, np.asarray(s.rgb), pooled, pal if use_palettes else None, margin
            )
            holds = status == "holds"
            if q == s.color:
                tp, fn = tp + holds, fn + (not holds)
            else:
                fa, tn = fa + holds, tn + (not holds)
    recall = tp / max(1, tp + fn)
    false_accept = fa / max(1, fa + tn)
    return {
        "margin": margin,
        "recall": round(recall, 4),
        "false_accept": round(false_accept, 4),
        "balanced_accuracy": round((recall + 1.0 - false_accept) / 2.0, 4),
        "judgements": tp + fn + fa + tn,
    }


def calibrate(cfg: ColorFitConfig, progress: bool = True) -> dict:
    """The whole fit (module docstring); returns the JSON written to ``cfg.out``."""
    from vista_mani.agents.localizers.semantic import default_weights_path, shared_weights
    from vista_mani.offline import semantic_data as sd
    from vista_mani.offline.localizer_measure import code_version

    data_dir = Path(cfg.data)
    manifest = json.loads((data_dir / "manifest.json").read_text())
    samples = instance_samples(sd.load_data(data_dir / "train.npz"), cfg.min_pixels, progress)
    if not samples:
        raise SystemExit(f"train colors: {data_dir}/train.npz has no coloured instance samples")
    held = held_apartments(samples, cfg.holdout_every)
    fit = [s for s in samples if s.apartment not in held]
    test = [s for s in samples if s.apartment in held]
    palettes = fit_palettes(fit, cfg.min_samples)
    pooled = ColorTable.from_rgb(shared_weights(default_weights_path()).vocabulary["colors"])
    rows = [
        {"prototypes": kind, **score(test, pooled, palettes, kind == "palette", m)}
        for kind in ("pooled", "palette")
        for m in cfg.margins
    ]
    best = max(
        (r for r in rows if r["prototypes"] == "palette"), key=lambda r: r["balanced_accuracy"]
    )
    return {
        "schema_version": SCHEMA_VERSION,
        "what": "per-category colour prototypes (median rendered RGB) for the learned localizer",
        "margin": best["margin"],
        "palettes": palettes,
        "heldout": rows,
        "samples": {"fit": len(fit), "heldout": len(test)},
        "heldout_apartments": sorted(held),
        "config": {**asdict(cfg), "out": portable_path(cfg.out)},
        "data": {"dir": str(cfg.data), "manifest_hash": manifest.get("hash")},
        "code_version": code_version(),
    }


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = ColorFitConfig()
    p.add_argument("--data", default=d.data, help="`vista-mani data semantic` output folder")
    p.add_argument("--out", default=d.out, help="calibration file to write")
    p.add_argument("--min-pixels", type=int, default=d.min_pixels)
    p.add_argument("--min-samples", type=int, default=d.min_samples)
    p.add_argument("--no-progress", action="store_true")
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani train colors``."""
    if args.min_pixels < 1 or args.min_samples < 1:
        raise SystemExit("train colors: --min-pixels and --min-samples must be >= 1")
    cfg = ColorFitConfig(
        data=args.data, out=args.out, min_pixels=args.min_pixels, min_samples=args.min_samples
    )
    res = calibrate(cfg, progress=not args.no_progress)
    tmp = Path(cfg.out).with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1) + "\n")
    tmp.replace(cfg.out)  # never half-written
    for r in res["heldout"]:
        print(
            f"{r['prototypes']:>8} margin {r['margin']:>4}: recall {r['recall']:.3f}, "
            f"false accepts {r['false_accept']:.3f}, balanced {r['balanced_accuracy']:.3f}"
        )
    print(f"chose margin {res['margin']}; wrote {cfg.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(cli(add_arguments(argparse.ArgumentParser(description=__doc__)).parse_args()))
