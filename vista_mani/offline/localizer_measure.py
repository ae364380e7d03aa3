"""``vista-mani results localizer``: how well a localizer marks the goal's pixels on VAL frames.

Writes ``docs/localizer.md`` and ``data/models/localizer_measurements.json``. The frames are the VAL
split of :mod:`.semantic_data` (``<data>/val.npz``): drawn from the agent's own viewpoint
distribution on val apartments, none used for training or for choosing thresholds. The localizer is
driven only through the public interface an agent uses (``make_localizer(name, options)``,
``reset(text, task)``, ``relevance(observation)``), with the observation an agent gets (``rgb``
uint8, ``depth`` float32 m, ``intrinsics``, ``camera_pose``, ``horizon``), so what is measured is what
the agents run.

Queries, per frame (one ``reset`` + ``relevance`` each), scored at the localizer's own threshold
(``loc.threshold``; 0.5 on the calibrated output of ``learned``):

* **ObjectNav categories**: the category as the agent words it (:func:`~vista_mani.agents.localizers.
  goal_text`); the true mask is every instance of the category in view.
* **Pasture descriptions**: every description text of the frame's scene version
  (``v_descriptions``); the true mask is that exact instance, so a same-category distractor that
  fires counts against it.

Numbers: IoU, precision and recall pool the pixels of all (frame, query) pairs whose object is in
view (>= 1 true pixel); the **absent false-positive rate** is the share of pairs whose object has no
pixel in view but where >= ``min_pixels`` (10, the env's detection size) pixels fire. Distance bands
use the median depth of the object's true pixels. The headline "mean IoU" is the mean over the
ObjectNav categories of their pooled IoU (issue 13's acceptance: >= 0.45, absent FP <= 10 %).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vista_mani.eval.pages.tables import format_number, format_percent, markdown_table
from vista_mani.offline import semantic_data as sd
from vista_mani.offline.files import portable_path, sha256
from vista_mani.paths import PACKAGE_DIR, model_file

SCHEMA_VERSION = 1
KIND = "vista-mani-localizer-measurements"
DEFAULT_PAGE = "docs/localizer.md"
DEFAULT_JSON = str(model_file("localizer_measurements.json"))
MIN_PIXELS = 10
BANDS: tuple[tuple[str, float, float], ...] = (
    ("< 1 m", 0.0, 1.0),
    ("1-2 m", 1.0, 2.0),
    ("2-3.5 m", 2.0, 3.5),
    (">= 3.5 m", 3.5, math.inf),
)
ACCEPT_MEAN_IOU = 0.45
ACCEPT_ABSENT_FPR = 0.10
VAL_KEYS = tuple(
    "rgb_full seg_full depth intrinsics camera_pose frame_pose frame_version versions v_class "
    "v_descriptions".split()
)


@dataclass(frozen=True)
class MeasureConfig:
    """One measurement. ``weights`` None: the localizer's default (the shipped file);
    ``threshold`` None: ``loc.threshold``; ``max_frames`` 0: all frames, else that many evenly
    spaced ones (a quick look, not the page's numbers)."""

    data: str = sd.DEFAULT_OUT
    localizer: str = "learned"
    weights: str | None = None
    options: dict[str, str] = field(default_factory=dict)
    """Further localizer options (strings, as ``--agent-opt`` takes them), e.g. ``describe=false``."""
    page: str = DEFAULT_PAGE
    json_out: str = DEFAULT_JSON
    threshold: float | None = None
    max_frames: int = 0
    min_pixels: int = MIN_PIXELS
    progress: bool = True


@dataclass(frozen=True)
class Query:
    """One goal asked of one frame: ``kind`` "category" or "description"; ``group`` the category or
    the Pasture split; ``instance`` the instance index (seg value - 1) of a description's object."""

    kind: str
    group: str
    text: str
    category: str
    instance: int | None = None


@dataclass
class Counts:
    """Pooled pixel counts of the present pairs and firing counts of the absent ones."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    present: int = 0
    absent: int = 0
    fired: int = 0

    def add(self, pred: np.ndarray, true: np.ndarray, min_pixels: int) -> None:
        n_true = int(true.sum())
        if n_true == 0:
            self.absent += 1
            self.fired += int(int(pred.sum()) >= min_pixels)
            return
        tp = int(np.count_nonzero(pred & true))
        self.present += 1
        self.tp += tp
        self.fn += n_true - tp
        self.fp += int(pred.sum()) - tp

    def summary(self) -> dict:
        def ratio(a: int, b: int) -> float | None:
            return a / b if b > 0 else None

        return {
            "iou": ratio(self.tp, self.tp + self.fp + self.fn) if self.present else None,
            "precision": ratio(self.tp, self.tp + self.fp),
            "recall": ratio(self.tp, self.tp + self.fn),
            "present": self.present,
            "absent": self.absent,
            "absent_fired": self.fired,
            "absent_fpr": ratio(self.fired, self.absent),
            **{k: getattr(self, k) for k in ("tp", "fp", "fn")},
        }


@dataclass
class Tally:
    """Counts per ObjectNav category, per Pasture split and per (distance band, kind)."""

    categories: dict[str, Counts] = field(default_factory=dict)
    splits: dict[str, Counts] = field(default_factory=dict)
    bands: dict[tuple[str, str], Counts] = field(default_factory=dict)

    def add(self, q: Query, pred: np.ndarray, true: np.ndarray, depth: np.ndarray, mp: int):
        table = self.categories if q.kind == "category" else self.splits
        table.setdefault(q.group, Counts()).add(pred, true, mp)
        band = distance_band(depth, true)
        if band is not None:
            self.bands.setdefault((band, q.kind), Counts()).add(pred, true, mp)


def distance_band(depth: np.ndarray, true: np.ndarray) -> str | None:
    """The band of the median valid depth of the true pixels (None: absent or no valid depth)."""
    d = depth[true]
    d = d[d > 0]
    if d.size == 0:
        return None
    med = float(np.median(d))
    return next(name for name, lo, hi in BANDS if lo <= med < hi)


# ----------------------------------------------------------------------------- data
def load_val(data_dir: str | Path) -> tuple[dict[str, np.ndarray], dict, Path]:
    """(arrays of ``<data_dir>/val.npz``, its manifest or {}, the file); errors name the file/key."""
    path = Path(data_dir) / "val.npz"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no such file (render it with `vista-mani data semantic --splits val`)"
        )
    with np.load(path, allow_pickle=False) as z:
        if missing := [k for k in VAL_KEYS if k not in z.files]:
            raise ValueError(f"{path}: missing arrays {missing} (has {sorted(z.files)})")
        data = {k: z[k] for k in VAL_KEYS}
    mpath = path.parent / "manifest.json"
    manifest = json.loads(mpath.read_text()) if mpath.is_file() else {}
    return data, manifest, path


def _episode_splits() -> dict[tuple[str, str], list[str]]:
    """(scene version, description text) -> the val Pasture splits whose episodes use it."""
    from vista_mani.envs.episodes.io import load_split
    from vista_mani.envs.episodes.schema import LANGOBJECTNAV
    from vista_mani.envs.scenes.splits import LANG_SPLITS

    out: dict[tuple[str, str], list[str]] = {}
    for split in LANG_SPLITS:
        for ep in load_split(split, LANGOBJECTNAV).episodes:
            for t in ep.get("descriptions", [ep["description"]]):
                rows = out.setdefault((str(ep["scene"]), str(t)), [])
                if split not in rows:
                    rows.append(split)
    return out


def description_queries(data: dict[str, np.ndarray], classes: list[str], path: Path) -> list:
    """Per scene version, its description :class:`Query` list. ``v_descriptions`` rows are
    ``[split, text]``; data rendered before the split was stored hold bare texts, whose splits are
    then looked up in the val language episodes of that scene version."""
    from vista_mani.envs.scenes.splits import LANG_SPLITS

    lookup = None
    out = []
    for v, (version, blob) in enumerate(zip(data["versions"], data["v_descriptions"], strict=True)):
        queries = []
        for key, rows in json.loads(str(blob)).items():
            inst = int(key)
            cls_id = int(data["v_class"][v][inst + 1])
            if not 0 < cls_id < len(classes):
                raise ValueError(
                    f"{path}: version {version!r} instance {inst} has class id {cls_id}, not an object"
                )
            for row in rows:
                if isinstance(row, str):
                    lookup = _episode_splits() if lookup is None else lookup
                    splits = lookup.get((str(version), row))
                    if not splits:
                        raise ValueError(
                            f"{path}: version {version!r}: description {row!r} is in no val "
                            "language split (data and episode sets out of step?)"
                        )
                    pairs = [(s, row) for s in splits]
                else:
                    pairs = [(str(row[0]), str(row[1]))]
                for split, text in pairs:
                    if split not in LANG_SPLITS:
                        raise ValueError(
                            f"{path}: version {version!r}: split {split!r} not in {LANG_SPLITS}"
                        )
                    queries.append(Query("description", split, text, classes[cls_id], inst))
        out.append(queries)
    return out


def category_queries() -> list[Query]:
    """One query per ObjectNav category, worded as the agents word it."""
    from vista_mani.agents.api import TaskSpec
    from vista_mani.agents.localizers import goal_text
    from vista_mani.envs.scenes.spec import TARGET_CATEGORIES

    return [
        Query("category", c, goal_text(TaskSpec("objectnav", c, None, {}, "")), c)
        for c in TARGET_CATEGORIES
    ]


def frame_indices(n: int, max_frames: int) -> np.ndarray:
    if max_frames <= 0 or max_frames >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_frames).round().astype(np.int64))


# ----------------------------------------------------------------------------- measurement
def code_version() -> str | None:
    """``git describe --always --dirty`` of the checkout holding the package (None outside git)."""
    try:
        r = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=PACKAGE_DIR,
            capture_output=True,
            text=True,
            timeout=20,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return (r.stdout.strip() or None) if r.returncode == 0 else None


def measure(cfg: MeasureConfig, argv: list[str] | None = None) -> dict:
    """Run every query on every (selected) frame; returns the JSON document (module docstring)."""
    from vista_mani.agents.api import TaskSpec
    from vista_mani.agents.localizers import make_localizer
    from vista_mani.offline.localizer_data import progress_bar

    t0 = time.time()
    data, manifest, path = load_val(cfg.data)
    classes = list(manifest.get("classes") or sd.classes())
    options = dict(cfg.options) | ({"weights": cfg.weights} if cfg.weights else {})
    loc = make_localizer(cfg.localizer, options)
    thr = float(loc.threshold if cfg.threshold is None else cfg.threshold)
    cats = category_queries()
    if missing := [q.category for q in cats if q.category not in classes]:
        raise ValueError(f"{path}: classes lack the ObjectNav categories {missing}")
    cat_id = {q.category: classes.index(q.category) for q in cats}
    descs = description_queries(data, classes, path)
    frames = frame_indices(len(data["frame_version"]), cfg.max_frames)
    tally = Tally()
    n_pairs = 0
    for i in progress_bar(frames, f"measure {cfg.localizer}", cfg.progress):
        v = int(data["frame_version"][i])
        seg = data["seg_full"][i]
        labels = data["v_class"][v][seg]
        depth = data["depth"][i].astype(np.float32)
        obs = {  # one rgb object for all of the frame's queries (localizers cache per frame)
            "rgb": data["rgb_full"][i],
            "depth": depth,
            "intrinsics": data["intrinsics"][i],
            "camera_pose": data["camera_pose"][i],
            "horizon": np.float32(data["frame_pose"][i][4]),
        }
        for q in cats + descs[v]:
            if q.kind == "category":
                true = labels == cat_id[q.category]
                task = TaskSpec("objectnav", q.category, None, {}, f"frame{i}")
            else:
                true = seg == q.instance + 1
                task = TaskSpec("langobjectnav", q.category, q.text, {}, f"frame{i}")
            loc.reset(q.text, task)
            rel = np.asarray(loc.relevance(obs))
            if rel.shape != seg.shape:
                raise ValueError(
                    f"localizer {cfg.localizer!r}: relevance shape {rel.shape} for query "
                    f"{q.text!r}, expected {seg.shape}"
                )
            tally.add(q, rel >= thr, true, depth, cfg.min_pixels)
            n_pairs += 1
    weights_path = getattr(loc, "weights_path", None) or cfg.weights
    provenance = {
        "code_version": code_version(),
        "command": " ".join(argv) if argv else None,
        "localizer": cfg.localizer,
        "options": options,
        "weights": {
            "path": portable_path(weights_path),
            "sha256": sha256(weights_path)
            if weights_path and Path(weights_path).is_file()
            else None,
        },
        "data": {
            "dir": str(cfg.data),
            "val_file": str(path),
            "val_sha256": sha256(path),
            "manifest_hash": manifest.get("hash"),
            "manifest_val_sha256": manifest.get("splits", {}).get("val", {}).get("sha256"),
        },
        "thresholds": {
            "threshold": thr,
            "class_thresholds": getattr(loc, "class_thresholds", None),
            "min_pixels": cfg.min_pixels,
        },
        "frames": int(len(frames)),
        "frames_in_file": int(len(data["frame_version"])),
        "queries": n_pairs,
        "seconds": round(time.time() - t0, 1),
    }
    return {"schema_version": SCHEMA_VERSION, "kind": KIND, "provenance": provenance} | results(
        tally
    )


def results(tally: Tally) -> dict:
    """The per-group and overall numbers of a :class:`Tally`."""
    from vista_mani.envs.scenes.spec import TARGET_CATEGORIES
    from vista_mani.envs.scenes.splits import LANG_SPLITS

    cats = {c: tally.categories.get(c, Counts()).summary() for c in TARGET_CATEGORIES}
    splits = {s: tally.splits.get(s, Counts()).summary() for s in LANG_SPLITS}
    bands = {
        name: {
            k: tally.bands.get((name, k), Counts()).summary() for k in ("category", "description")
        }
        for name, _, _ in BANDS
    }

    def pooled(*tables: dict[str, Counts]) -> dict:
        total = Counts()
        for c in (c for t in tables for c in t.values()):
            for k in ("tp", "fp", "fn", "present", "absent", "fired"):
                setattr(total, k, getattr(total, k) + getattr(c, k))
        return total.summary()

    def mean_iou(rows: dict) -> float | None:
        ious = [r["iou"] for r in rows.values() if r["iou"] is not None]
        return float(np.mean(ious)) if ious else None

    overall = {
        "mean_iou": mean_iou(cats),
        "absent_fpr": pooled(tally.categories)["absent_fpr"],
        "category_pooled": pooled(tally.categories),
        "description_mean_iou": mean_iou(splits),
        "description_pooled": pooled(tally.splits),
        "all_absent_fpr": pooled(tally.categories, tally.splits)["absent_fpr"],
    }
    mi, fpr = overall["mean_iou"], overall["absent_fpr"]
    overall["acceptance"] = {
        "mean_iou_min": ACCEPT_MEAN_IOU,
        "absent_fpr_max": ACCEPT_ABSENT_FPR,
        "met": mi is not None
        and fpr is not None
        and mi >= ACCEPT_MEAN_IOU
        and fpr <= ACCEPT_ABSENT_FPR,
    }
    return {"overall": overall, "categories": cats, "pasture": splits, "distance": bands}


# ----------------------------------------------------------------------------- page
def _n(x: float | None, digits: int = 3) -> str:
    return format_number(x, digits)


def _pct(x: float | None) -> str:
    out = format_percent(x)
    return out if out == "-" else f"{out} %"


def render_page(res: dict, json_path: str | Path | None = None) -> str:
    """The Markdown page of a measurement document (``json_path``: where its JSON lies)."""
    p, o = res["provenance"], res["overall"]
    w, d, t = p["weights"], p["data"], p["thresholds"]
    acc = o["acceptance"]
    head = ["IoU", "precision", "recall", "present", "absent FP rate", "absent"]

    def cells(r: dict) -> list[str]:
        return [
            _n(r["iou"]),
            _n(r["precision"]),
            _n(r["recall"]),
            str(r["present"]),
            _pct(r["absent_fpr"]),
            str(r["absent"]),
        ]

    lines = [
        "# Localizer measurements",
        "",
        f"Localizer `{p['localizer']}` on {p['frames']} VAL frames ({p['queries']} queries) of "
        f"`{d['val_file']}`, at threshold {t['threshold']:.2f}. Written by "
        f"`vista-mani results localizer` ({__name__})"
        + (f"; the numbers are in `{json_path}`." if json_path else "."),
        "",
        "The frames are rendered on val apartments from the agents' own viewpoint distribution "
        "(exploration walks, goal approaches, close views, views without any target). The localizer "
        "is queried as an agent queries it: `reset(text, task)`, then `relevance(observation)` on "
        "the observation the env gives. IoU, precision and recall pool the pixels of the (frame, "
        "query) pairs whose object is in view; the absent FP rate is the share of pairs without "
        f"the object in view where >= {t['min_pixels']} pixels fire.",
        "",
        "## Overall",
        "",
        *markdown_table(
            ["measure", "value"],
            [
                ["mean IoU over ObjectNav categories", _n(o["mean_iou"])],
                ["absent FP rate (category queries)", _pct(o["absent_fpr"])],
                ["pooled IoU (category queries)", _n(o["category_pooled"]["iou"])],
                ["mean IoU over Pasture splits", _n(o["description_mean_iou"])],
                [
                    "absent FP rate (description queries)",
                    _pct(o["description_pooled"]["absent_fpr"]),
                ],
                ["absent FP rate (all queries)", _pct(o["all_absent_fpr"])],
            ],
        ),
        "",
        f"Issue 13's acceptance (mean IoU >= {acc['mean_iou_min']}, absent FP <= "
        f"{acc['absent_fpr_max']:.0%}): **{'met' if acc['met'] else 'not met'}**.",
        "",
        "## ObjectNav categories",
        "",
        "Query: the category noun; true mask: every instance of the category in view.",
        "",
        *markdown_table(
            ["category", *head], [[c, *cells(r)] for c, r in res["categories"].items()]
        ),
        "",
        "## Pasture splits",
        "",
        "Queries: every description of the scene version's described objects; true mask: that exact "
        "instance (a same-category distractor that fires is a false positive).",
        "",
        *markdown_table(["split", *head], [[s, *cells(r)] for s, r in res["pasture"].items()]),
        "",
        "## Distance bands",
        "",
        "Band of the median depth of the object's true pixels (present pairs only).",
        "",
        *markdown_table(
            ["distance", "category IoU", "recall", "pairs", "description IoU", "recall", "pairs"],
            [
                [
                    name,
                    *(
                        x
                        for k in ("category", "description")
                        for x in (_n(b[k]["iou"]), _n(b[k]["recall"]), str(b[k]["present"]))
                    ),
                ]
                for name, b in res["distance"].items()
            ],
        ),
        "",
        "## Provenance",
        "",
        f"- code: `{p['code_version']}`; command: `{p['command']}`",
        f"- weights: `{w['path']}` (sha256 `{w['sha256']}`)",
        f"- data: `{d['val_file']}` (sha256 `{d['val_sha256']}`, manifest hash "
        f"`{d['manifest_hash']}`), {p['frames']} of {p['frames_in_file']} frames",
        f"- {p['seconds']} s",
        "",
    ]
    return "\n".join(lines)


def write_outputs(res: dict, page: str | Path, json_out: str | Path, page_only: bool = False):
    """Write the JSON document (unless ``page_only``) and the page; returns the paths written."""
    wrote = []
    if not page_only:
        Path(json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(json_out).write_text(json.dumps(res, indent=1) + "\n")
        wrote.append(str(json_out))
    Path(page).parent.mkdir(parents=True, exist_ok=True)
    Path(page).write_text(render_page(res, json_out))
    wrote.append(str(page))
    return wrote


# ----------------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = MeasureConfig()
    p.add_argument("--weights", default=None, help="weights file (default: the shipped one)")
    p.add_argument("--data", default=d.data, help="`vista-mani data semantic` folder (val.npz)")
    p.add_argument("--out", default=d.page, help="Markdown page to write")
    p.add_argument("--json", default=d.json_out, help="measurements JSON to write")
    p.add_argument("--localizer", default=d.localizer, help="registered localizer name")
    p.add_argument(
        "--opt", action="append", default=[], metavar="KEY=VALUE", help="localizer option"
    )
    p.add_argument("--threshold", type=float, default=None, help="default: the localizer's own")
    p.add_argument("--max-frames", type=int, default=0, help="0: all; else evenly spaced frames")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--report-only", action="store_true", help="rewrite --out from --json")
    p.add_argument("--no-progress", action="store_true")
    return p


def _options(pairs: list[str]) -> dict[str, str]:
    if bad := [p for p in pairs if "=" not in p]:
        raise SystemExit(f"--opt: expected KEY=VALUE, got {bad}")
    return dict(p.split("=", 1) for p in pairs)


def cli(args: argparse.Namespace) -> int:
    """``vista-mani results localizer``: measure a localizer on val frames; write page + JSON."""
    if args.report_only:
        if not Path(args.json).is_file():
            raise SystemExit(f"--report-only: {args.json} does not exist (run without it first)")
        res = json.loads(Path(args.json).read_text())
        wrote = write_outputs(res, args.out, args.json, page_only=True)
    else:
        import torch

        torch.set_num_threads(max(1, args.threads))
        cfg = MeasureConfig(
            data=args.data,
            localizer=args.localizer,
            weights=args.weights,
            options=_options(args.opt),
            page=args.out,
            json_out=args.json,
            threshold=args.threshold,
            max_frames=args.max_frames,
            progress=not args.no_progress,
        )
        res = measure(cfg, getattr(args, "argv", None))
        wrote = write_outputs(res, cfg.page, cfg.json_out)
    o = res["overall"]
    print(
        f"mean IoU {_n(o['mean_iou'])}, absent FP {_pct(o['absent_fpr'])} (categories); "
        f"Pasture mean IoU {_n(o['description_mean_iou'])}"
    )
    print(f"wrote {', '.join(wrote)}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli(add_arguments(argparse.ArgumentParser(description=cli.__doc__)).parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
