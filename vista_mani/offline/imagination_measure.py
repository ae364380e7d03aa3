"""``vista-mani results imagination``: measure the imaginer and the filter on VAL goals, draw the
contact sheet and write ``docs/models.md``.

Writes ``data/models/imagination_measurements.json``, ``docs/imagination_contact_sheet.png`` and
``docs/models.md`` (the page itself is :mod:`vista_mani.eval.pages.models`; ``--report-only``
rewrites it from the stored measurements); the imagined val inputs are cached in ``--work``.

Measurements (val apartments only; none of their frames was used for training or tuning):

* **Classification accuracy score**: a small CNN trained on REAL train goal views (at the imaginer's
  side) predicts the goal category (object goals) and the room type (all goals). It then classifies
  images generated from the val captions; accuracy against the caption's category / room is the
  score. Reported beside the same classifier on the real val goal views (its ceiling) and chance
  (the majority class among the val goals).
* **Nearest-view rate**: how often a generated image is nearer (cosine of the filter's shared
  ResNet-18 encoder embeddings) to its own goal's real view than to another val goal's view.
* **Filter**: IoU and F1 of thresholded A_t against the exact mask on val observations with the goal in
  view, pixel F1, and false alarms on goal-free views; for the full filter and with the imagined
  inputs blanked (observation only).
* **Speed** on this CPU: seconds per imagined image and per inpainting (batch 1), ms per filter call.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from vista_mani.agents.vista.models import paf as P
from vista_mani.offline import paf_train as PT

DATA = "runs/imagination_data"
WORK = "runs/imagination_measure"


# ----------------------------------------------------------------------------- classifier
def _classifier(n_cat: int, n_room: int):
    from torch import nn

    class Net(nn.Module):
        def __init__(self):
            super().__init__()

            def block(i, o):
                return nn.Sequential(
                    nn.Conv2d(i, o, 3, padding=1), nn.BatchNorm2d(o), nn.ReLU(), nn.MaxPool2d(2)
                )

            self.body = nn.Sequential(block(3, 32), block(32, 64), block(64, 128))
            self.cat = nn.Linear(128, n_cat)
            self.room = nn.Linear(128, n_room)

        def forward(self, x):
            h = self.body(x).mean(dim=(2, 3))
            return self.cat(h), self.room(h)

    return Net()


def train_classifier(train, size: int, seed: int = 0, epochs: int = 25):
    """(model, categories, rooms) trained on real train goal views resized to ``size``."""
    import torch
    import torch.nn.functional as F

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    cats = sorted(set(train["goal_label"][train["goal_kind"] == "object"].tolist()))
    rooms = sorted(set(train["goal_room"].tolist()))
    x = P.to_input(train["goal_rgb"], size)
    yc = np.array(
        [
            cats.index(lbl) if k == "object" else -100
            for lbl, k in zip(train["goal_label"], train["goal_kind"], strict=True)
        ]
    )
    yr = np.array([rooms.index(r) for r in train["goal_room"]])
    net = _classifier(len(cats), len(rooms))
    opt = torch.optim.Adam(net.parameters(), 2e-3)
    n = len(x)
    for _ in range(epochs):
        net.train()
        for _batch in range(0, n, 64):  # a random batch of 64 per step, ceil(n / 64) steps
            idx = rng.permutation(n)[:64]
            xb = x[idx].clone()
            flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
            xb[flip] = xb[flip].flip(-1)
            lc, lr = net(xb)
            loss = F.cross_entropy(lc, torch.from_numpy(yc[idx]), ignore_index=-100)
            loss = loss + F.cross_entropy(lr, torch.from_numpy(yr[idx]))
            opt.zero_grad()
            loss.backward()
            opt.step()
    net.eval()
    return net, cats, rooms


def classify(net, images: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    import torch

    with torch.no_grad():
        lc, lr = net(P.to_input(images, size))
    return lc.argmax(1).numpy(), lr.argmax(1).numpy()


def ca_score(net, cats, rooms, images, data, size: int) -> dict:
    pc, pr = classify(net, images, size)
    obj = data["goal_kind"] == "object"
    yc = np.array([cats.index(c) if c in cats else -1 for c in data["goal_label"]])
    yr = np.array([rooms.index(r) if r in rooms else -1 for r in data["goal_room"]])
    return {
        "category_accuracy": float((pc[obj] == yc[obj]).mean()),
        "room_accuracy": float((pr == yr).mean()),
        "n_object_goals": int(obj.sum()),
        "n_goals": int(len(yr)),
    }


def chance(data) -> dict:
    obj = data["goal_kind"] == "object"
    _, cc = np.unique(data["goal_label"][obj], return_counts=True)
    _, rc = np.unique(data["goal_room"], return_counts=True)
    return {
        "category_accuracy": float(cc.max() / cc.sum()),
        "room_accuracy": float(rc.max() / rc.sum()),
        "category_uniform": 1.0 / len(cc),
        "room_uniform": 1.0 / len(rc),
    }


def nearest_view_rate(model, generated: np.ndarray, real: np.ndarray, seed: int = 0) -> float:
    """Share of goals whose generated image is nearer to its own real view than to another's."""
    import torch

    n = len(real)
    rng = np.random.default_rng(seed)
    other = (np.arange(n) + rng.integers(1, n, n)) % n  # never the goal itself
    s = model.cfg.image_size
    with torch.no_grad():
        eg = model.embed(P.to_input(generated, s)).numpy()
        er = model.embed(P.to_input(real, s)).numpy()
    own = (eg * er).sum(1)
    oth = (eg * er[other]).sum(1)
    return float((own > oth).mean())


def per_image_iou(prob: np.ndarray, true: np.ndarray, thr: float) -> np.ndarray:
    pred = (prob >= thr).reshape(len(true), -1)
    t = true.reshape(len(true), -1)
    pos = t.any(1)
    inter, union = (pred & t).sum(1), (pred | t).sum(1)
    return (inter / np.maximum(union, 1))[pos]


def paired_gain_ci(p_full, p_blank, true, thr: float, n: int = 2000, seed: int = 0) -> list[float]:
    """95 % paired-bootstrap interval of mean IoU(full) - mean IoU(observation only)."""
    d = per_image_iou(p_full, true, thr) - per_image_iou(p_blank, true, thr)
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), (n, len(d)))].mean(1)
    return [float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))]


# ----------------------------------------------------------------------------- speed
def speed(imaginer, model, obs: np.ndarray, caption: str, repeats: int = 3) -> dict:
    import torch

    from vista_mani.agents.vista.imagination.diffusion import inpaint_mask

    t0 = time.time()
    for k in range(repeats):
        imaginer.imagine(caption, seed=100 + k)
    t_img = (time.time() - t0) / repeats
    m = inpaint_mask(obs.shape[:2])
    t0 = time.time()
    for k in range(repeats):
        imaginer.inpaint(obs, m, caption, seed=200 + k)
    t_inp = (time.time() - t0) / repeats
    x = P.to_input(obs[None], model.cfg.image_size)
    with torch.no_grad():
        model(x, x, x)
        t0 = time.time()
        for _ in range(10):
            model(x, x, x)
    return {
        "seconds_per_image": round(t_img, 3),
        "seconds_per_inpaint": round(t_inp, 3),
        "filter_ms": round((time.time() - t0) / 10 * 1000, 1),
        "torch_threads": torch.get_num_threads(),
    }


# ----------------------------------------------------------------------------- contact sheet
def contact_sheet(path: Path, data, imag, model, thr: float, n: int = 10) -> list[int]:
    """Rows: caption, imagined, inpainted, observation, predicted A_t, true mask (val goals)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    has = data["obs_mask"].reshape(len(data["obs_mask"]), -1).any(1)
    picked, seen = [], set()
    for i in np.flatnonzero(has):
        g = int(data["obs_goal"][i])
        if g not in seen:
            picked.append(int(i))
            seen.add(g)
        if len(picked) == n:
            break
    prob = PT.predict(model, data, imag, np.asarray(picked))
    cols = ["imagined I_SD", "inpainted I_inpaint", "observation O_t", "predicted A_t", "true mask"]
    fig, axes = plt.subplots(len(picked), 5, figsize=(11, 2.3 * len(picked)))
    for r, i in enumerate(picked):
        g = int(data["obs_goal"][i])
        ims = [imag["sd"][g], imag["inpaint"][i], data["obs_rgb"][i], prob[r], data["obs_mask"][i]]
        for c, im in enumerate(ims):
            ax = axes[r, c]
            ax.imshow(
                im, cmap="magma" if c == 3 else "gray", vmin=0, vmax=1
            ) if c >= 3 else ax.imshow(im)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(cols[c], fontsize=9)
        axes[r, 0].set_ylabel(
            _wrap(data["goal_caption"][g]), fontsize=7, rotation=0, ha="right", va="center"
        )
    fig.suptitle(f"val goals: caption, imagination, alignment (A_t threshold {thr})", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return picked


def _wrap(text: str, width: int = 28) -> str:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if len(cur) + len(w) + 1 > width:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}".strip()
    return "\n".join([*lines, cur])


# ----------------------------------------------------------------------------- main
def measure(
    data_dir: str,
    work: str,
    out_json: str,
    sheet: str,
    progress: bool = True,
    paf_weights: str | None = None,
) -> dict:
    import torch

    from vista_mani.agents.vista.imagination import diffusion as D
    from vista_mani.agents.vista.imagination.base import make_imaginer
    from vista_mani.offline.imagination_data import load

    torch.manual_seed(0)
    train = load(Path(data_dir) / "train.npz")
    val = load(Path(data_dir) / "val.npz")
    w = Path(work)
    model, thr = P.load_weights(paf_weights or P.DEFAULT_WEIGHTS)
    res: dict = {"data": json.loads((Path(data_dir) / "manifest.json").read_text()).get("hash")}
    size = D.read_card().get("model_config", {}).get("image_size", 32)
    net, cats, rooms = train_classifier(train, size)
    res["classifier"] = {"size": size, "categories": cats, "rooms": rooms}
    res["chance"] = chance(val)
    res["real_val_views"] = ca_score(net, cats, rooms, val["goal_rgb"], val, size)
    for backend in ("diffusion", "retrieval"):
        im = make_imaginer(backend)
        imag = PT.imagined_inputs(val, im, w, "val", progress)
        r = ca_score(net, cats, rooms, imag["sd"], val, size)
        r["nearest_view_rate"] = nearest_view_rate(model, imag["sd"], val["goal_rgb"])
        r["describe"] = im.describe()
        res[backend] = r
        if backend == "diffusion":
            d_imag = imag
            res["speed"] = speed(im, model, val["obs_rgb"][0], val["goal_caption"][0])
    idx = np.arange(len(val["obs_rgb"]))
    true = PT.targets(val, idx, model.cfg.out_size)
    p_full = PT.predict(model, val, d_imag, idx)
    p_blank = PT.predict(model, val, d_imag, idx, blank=True)
    res["filter"] = {
        "threshold": thr,
        "full": PT.mask_metrics(p_full, true, thr),
        "observation_only": PT.mask_metrics(p_blank, true, thr),
        "iou_gain_ci95": paired_gain_ci(p_full, p_blank, true, thr),
    }
    res["contact_sheet_observations"] = contact_sheet(Path(sheet), val, d_imag, model, thr)
    Path(out_json).parent.mkdir(parents=True, exist_ok=True)
    Path(out_json).write_text(json.dumps(res, indent=1, default=float))
    return res


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--data", default=DATA, help="`vista-mani data imagine` output folder")
    p.add_argument("--work", default=WORK, help="cache of the imagined val inputs")
    p.add_argument("--out", default="vista_mani/data/models/imagination_measurements.json")
    p.add_argument("--sheet", default="docs/imagination_contact_sheet.png")
    p.add_argument("--docs", default="docs/models.md", help="model cards document to write")
    p.add_argument("--paf-weights", default=None, help="default: the shipped filter")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--report-only", action="store_true", help="rewrite --docs from the --out measurements"
    )
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani results imagination``."""
    import torch

    torch.set_num_threads(args.threads)
    if args.report_only:
        if not Path(args.out).is_file():
            raise SystemExit(f"--report-only: {args.out} does not exist (run without it first)")
        res = json.loads(Path(args.out).read_text())
    else:
        res = measure(
            args.data, args.work, args.out, args.sheet, not args.no_progress, args.paf_weights
        )
    from vista_mani.eval.pages.models import write_models_md

    write_models_md(args.docs, res)
    print(json.dumps({k: v for k, v in res.items() if k != "classifier"}, indent=1, default=float))
    wrote = [args.docs] if args.report_only else [args.out, args.sheet, args.docs]
    print(f"wrote {', '.join(wrote)}", file=sys.stderr)
    return 0
