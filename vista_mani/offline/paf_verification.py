"""Does the alignment filter tell the localizer's true detections from its false alarms?

The reasoner's stage 2 asks the filter about places where the localizer has fired, so this is the
filter's job in the agent. Per (frame, object class) where the shipped localizer v2 detects the
class (>= :data:`.paf_hard_negatives.MIN_DETECT` pixels at the calibrated 0.5):

* **true** when >= 30 % of the detected pixels are the class, **false alarm** when the frame has no
  pixel of it (in between: left out);
* the filter's **agreement** = the share of the detected pixels its dilated mask marks (the
  agent's own :func:`vista_mani.agents.vista.perception.filter_agreement`), and its **peak**
  probability over them.

Printed: the AUC of each for true vs false alarm and, per agreement level, the share of true
detections and of false alarms that pass. Frames of the held-out TRAIN apartments (choices may be
made here) or of val (``--split val``: measurement only). Imagined inputs are blank: with the text
given they move the filter's IoU by < 0.001 (docs/models.md), and blank inputs keep this a
measurement of the frame and the text.

    python -m vista_mani.offline.paf_verification [--weights PAF.pt] [--frames 1500] [--out F.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

DATA = "runs/semantic_data"
TRUE_SHARE = 0.3
"""Share of the detected pixels on the class that makes a detection true."""
LEVELS = (0.1, 0.2, 0.35, 0.5)


def auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(pos > neg) + P(pos == neg) / 2 (nan when either side is empty)."""
    pos, neg = np.asarray(pos, float), np.asarray(neg, float)
    if not len(pos) or not len(neg):
        return float("nan")
    gt = (pos[:, None] > neg[None]).mean()
    eq = (pos[:, None] == neg[None]).mean()
    return float(gt + 0.5 * eq)


def summarize(events: list[dict]) -> dict:
    out: dict = {"events": {k: sum(e["kind"] == k for e in events) for k in ("true", "false")}}
    for key in ("agreement", "peak"):
        t = np.array([e[key] for e in events if e["kind"] == "true"])
        f = np.array([e[key] for e in events if e["kind"] == "false"])
        out[key] = {
            "auc": round(auc(t, f), 4),
            "mean_true": round(float(t.mean()), 4) if len(t) else None,
            "mean_false": round(float(f.mean()), 4) if len(f) else None,
            "pass": {
                str(v): {
                    "true": round(float((t >= v).mean()), 4) if len(t) else None,
                    "false": round(float((f >= v).mean()), 4) if len(f) else None,
                }
                for v in LEVELS
            },
        }
    return out


def measure(
    weights: str, split: str, frames: int, seed: int, data: str = DATA, progress: bool = True
) -> dict:
    import torch
    import torch.nn.functional as F

    from vista_mani.agents.localizers.semantic import default_weights_path, shared_weights
    from vista_mani.agents.vista.models.paf import load_weights, to_input
    from vista_mani.agents.vista.perception import filter_agreement
    from vista_mani.offline.heldout import HOLDOUT_EVERY
    from vista_mani.offline.paf_goal_data import goal_words, load_frames
    from vista_mani.offline.paf_hard_negatives import MIN_DETECT, detected_masks
    from vista_mani.offline.semantic_train import holdout_mask, n_objects

    fr = load_frames(Path(data) / f"{split}.npz")
    if split == "val":
        pool = np.arange(len(fr["inst"]))
    else:
        pool = np.flatnonzero(holdout_mask(fr, HOLDOUT_EVERY))
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(pool, size=min(frames, len(pool)), replace=False))
    classes = shared_weights(default_weights_path()).classes
    obj = np.arange(1, n_objects(classes) + 1)
    paf, threshold = load_weights(weights)
    side = paf.cfg.image_size
    with torch.no_grad():
        blank = torch.zeros(1, 3, side, side)
        feats = paf.encode_imagined(blank, blank)
        goals = {int(c): paf.encode_goal(goal_words(classes[c])) for c in obj}
    events = []
    for s in tqdm(range(0, len(idx), 64), desc=f"verify {split}", disable=not progress):
        b = idx[s : s + 64]
        rgb = np.asarray(fr["rgb"][b])
        masks = detected_masks(rgb, obj)
        det_pix = masks.reshape(len(b), len(obj), -1).sum(-1)
        for k, f in enumerate(b):
            lab = fr["v_class"][fr["frame_version"][f]][np.asarray(fr["inst"][f]).astype(np.int64)]
            for j in np.flatnonzero(det_pix[k] >= MIN_DETECT):
                c = int(obj[j])
                det = masks[k, j]
                on, present = float((lab[det] == c).mean()), int((lab == c).sum())
                kind = "true" if on >= TRUE_SHARE else "false" if present == 0 else None
                if kind is None:
                    continue
                with torch.no_grad():
                    logit = paf(
                        to_input(rgb[k][None], side), goal=goals[c], imagined_features=feats
                    )
                    a = torch.sigmoid(F.interpolate(logit, size=det.shape, mode="bilinear"))
                a = a[0, 0].numpy()
                events.append(
                    {
                        "kind": kind,
                        "class": classes[c],
                        "agreement": filter_agreement(a, det, threshold),
                        "peak": float(a[det].max()),
                    }
                )
    return {"weights": str(weights), "split": split, "frames": int(len(idx)), "seed": seed} | {
        "threshold": threshold,
        **summarize(events),
    }


def main(argv: list[str] | None = None) -> int:
    from vista_mani.agents.vista.models.paf import DEFAULT_WEIGHTS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", default=str(DEFAULT_WEIGHTS))
    p.add_argument("--data", default=DATA, help="`vista-mani data semantic` output folder")
    p.add_argument("--split", default="train", choices=("train", "val"))
    p.add_argument("--frames", type=int, default=1500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    res = measure(a.weights, a.split, a.frames, a.seed, a.data, not a.no_progress)
    text = json.dumps(res, indent=1)
    if a.out:
        Path(a.out).write_text(text + "\n")
    print(text, file=sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
