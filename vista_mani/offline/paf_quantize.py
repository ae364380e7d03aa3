"""Calibrate the int8 alignment filter (``paf_int8.pt``) and measure its fidelity to fp32.

Why: :mod:`vista_mani.agents.vista.models.paf_int8` runs the filter's convolutions in int8 for
speed; its activation ranges must come from the inputs the agent gives the filter, and how far it
departs from the fp32 filter must be measured where choices may be made (held-out TRAIN
apartments, never val).

* **Calibration** (train apartments outside the held-out ones): frames from exploration walks at the
  agent's camera (preset ``cow``), each with an ObjectNav goal of its apartment; the imaginations are
  made as the agent makes them (template captions, the shipped diffusion imaginer and its DDIM
  steps, the agent's seeds): I_SD of the final goal's caption and I_inpaint of the frame, with the
  final goal's caption or, every other frame, the immediate goal's (dynamic mode).
* **Fidelity** (held-out train apartments, the same kind of frames): per frame the fp32 and int8
  A_t at the agent's view size; mean |p_int8 - p_fp32|, IoU of the two masks at the filter's
  threshold (frames where either mask is non-empty), share of frames whose mask is empty in one
  and not the other, |s_t| difference (cosine of the view to I_SD), and ms per filter call.

Writes ``vista_mani/data/models/paf_int8.pt`` and the card ``paf_int8.json``. Deterministic for a
seed. About 5 minutes on one core.

    python -m vista_mani.offline.paf_quantize [--calib-scenes 24] [--frames 4] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vista_mani.agents.vista.models.paf_int8 import DEFAULT_INT8


def _frames(scenes: list[str], per_scene: int, seed: int, desc: str) -> list[dict]:
    """``per_scene`` walk frames of each scene with the goal category of one of its episodes."""
    from vista_mani.envs.episodes.io import load_split
    from vista_mani.envs.frame_renderer import FrameRenderer
    from vista_mani.envs.presets import get_preset
    from vista_mani.offline.semantic_data import walk_poses

    preset = get_preset("cow")
    by_scene: dict[str, list[dict]] = {}
    for ep in load_split("train").episodes:
        by_scene.setdefault(ep["scene"], []).append(ep)
    ren = FrameRenderer("cow")
    out = []
    try:
        for k, sid in enumerate(tqdm(scenes, desc=desc)):
            eps = by_scene[sid]
            rng = np.random.default_rng([seed, k])
            state = ren.load(eps[0])
            for j, pose in enumerate(walk_poses(state.geom, eps, per_scene, rng, preset, every=5)):
                ep = eps[int(rng.integers(len(eps)))]
                out.append(
                    {
                        "scene": sid,
                        "rgb": ren.render_frame(pose)["rgb"][..., :3],
                        "category": ep["object_type"],
                        "dynamic": (k * per_scene + j) % 2 == 1,
                    }
                )
    finally:
        ren.close()
    return out


def _imagined(frames: list[dict], seed: int, side: int) -> None:
    """Add each frame's goal text, the final goal's I_SD (s_t), the current caption's I_SD (the
    filter's imagined input) and I_inpaint of the view at the filter's input ``side``, made as
    the agent makes them."""
    from vista_mani.agents.vista.captions.template import TemplateCaptioner
    from vista_mani.agents.vista.components import build_imaginer
    from vista_mani.agents.vista.imagination.base import caption_seed
    from vista_mani.agents.vista.imagination.diffusion import inpaint_mask
    from vista_mani.agents.vista.models.paf import to_input
    from vista_mani.offline.paf_goal_data import goal_words

    imaginer = build_imaginer("diffusion", None, 8)
    captioner = TemplateCaptioner()
    images: dict[str, np.ndarray] = {}
    for f in tqdm(frames, desc="imagine"):
        goal = goal_words(f["category"])
        static = captioner.static(goal, f["category"])
        caption = captioner.immediate(goal, f["category"])[1] if f["dynamic"] else static
        for c in {static, caption}:
            if c not in images:
                images[c] = imaginer.imagine(c, caption_seed(c) ^ seed)
        small = (to_input(f["rgb"][None], side)[0].permute(1, 2, 0).numpy() * 255).round()
        small = small.astype(np.uint8)
        f["goal"], f["static_caption"], f["caption"] = goal, static, caption
        f["i_sd"], f["i_caption"] = images[static], images[caption]
        f["i_inpaint"] = imaginer.inpaint(
            small, inpaint_mask((side, side)), caption, caption_seed(caption) + 1
        )


def _run(model, f: dict, size: tuple[int, int]):
    """(A_t at ``size``, s_t) of ``model`` on one frame, as :class:`ImagineAndAlign` computes them."""
    import torch

    from vista_mani.agents.vista.models.paf import to_input

    side = model.cfg.image_size
    view = to_input(f["rgb"][None], side)
    with torch.no_grad():
        feats = model.encode_imagined(
            to_input(f["i_caption"][None], side), to_input(f["i_inpaint"][None], side)
        )
        goal_emb = model.embed(to_input(f["i_sd"][None], side))
        logits, e_obs, _ = model(
            view, goal=model.encode_goal(f["goal"]), return_embeddings=True, imagined_features=feats
        )
        a = torch.nn.functional.interpolate(
            torch.sigmoid(logits), size=size, mode="bilinear", align_corners=False
        )
    return a[0, 0].numpy(), float((e_obs[0] * goal_emb[0]).sum())


def fidelity(fp32, int8, frames: list[dict], threshold: float) -> dict:
    """The module docstring's fidelity measures of ``int8`` against ``fp32`` on ``frames``."""
    diffs, ious, flips, ds = [], [], 0, []
    for f in frames:
        size = f["rgb"].shape[:2]
        a, s = _run(fp32, f, size)
        b, t = _run(int8, f, size)
        diffs.append(float(np.abs(a - b).mean()))
        ds.append(abs(s - t))
        ma, mb = a >= threshold, b >= threshold
        if ma.any() != mb.any():
            flips += 1
        if ma.any() or mb.any():
            ious.append(float((ma & mb).sum() / (ma | mb).sum()))
    return {
        "frames": len(frames),
        "mean_abs_prob_diff": round(float(np.mean(diffs)), 5),
        "mask_iou_mean": round(float(np.mean(ious)), 4) if ious else None,
        "mask_iou_min": round(float(np.min(ious)), 4) if ious else None,
        "frames_with_a_mask": len(ious),
        "empty_vs_nonempty_frames": flips,
        "similarity_abs_diff_mean": round(float(np.mean(ds)), 5),
        "similarity_abs_diff_max": round(float(np.max(ds)), 5),
    }


def _ms_per_call(model, f: dict, n: int = 50) -> float:
    """Median ms of the agent's per-step call (imagined features and goal vector cached)."""
    import torch

    from vista_mani.agents.vista.models.paf import to_input

    side = model.cfg.image_size
    with torch.no_grad():
        feats = model.encode_imagined(
            to_input(f["i_caption"][None], side), to_input(f["i_inpaint"][None], side)
        )
        goal = model.encode_goal(f["goal"])
        times = []
        for _ in range(n + 3):
            t0 = time.perf_counter()
            view = to_input(f["rgb"][None], side)
            logits, _, _ = model(view, goal=goal, return_embeddings=True, imagined_features=feats)
            torch.nn.functional.interpolate(
                torch.sigmoid(logits), size=f["rgb"].shape[:2], mode="bilinear"
            )
            times.append(time.perf_counter() - t0)
    return round(1000 * float(np.median(times[3:])), 2)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calib-scenes", type=int, default=24)
    ap.add_argument("--frames", type=int, default=4, help="calibration frames per scene")
    ap.add_argument("--heldout-frames", type=int, default=12, help="per held-out apartment")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(DEFAULT_INT8))
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from vista_mani.agents.vista.models import paf_int8
    from vista_mani.agents.vista.models.paf import DEFAULT_WEIGHTS, load_weights
    from vista_mani.envs.scenes.splits import scene_ids
    from vista_mani.offline.heldout import held_out

    train = scene_ids("train")
    held = held_out(set(train))
    calib_scenes = [s for s in train if s not in held][: args.calib_scenes]
    calib = _frames(calib_scenes, args.frames, args.seed, "calibration frames")
    check = _frames(held, args.heldout_frames, args.seed + 1, "held-out frames")
    fp32, threshold = load_weights(DEFAULT_WEIGHTS)
    _imagined(calib + check, 0, fp32.cfg.image_size)

    def calibrate(model) -> None:
        for f in calib:
            _run(model, f, f["rgb"].shape[:2])

    int8 = paf_int8.quantize(fp32, calibrate)
    fid = fidelity(fp32, int8, check, threshold)
    speed = {"fp32_ms": _ms_per_call(fp32, check[0]), "int8_ms": _ms_per_call(int8, check[0])}
    speed["fp32_ms_again"] = _ms_per_call(fp32, check[0])  # the machine is noisy: twice each
    speed["int8_ms_again"] = _ms_per_call(int8, check[0])
    meta = {
        "calibration": {
            "apartments": calib_scenes,
            "frames": len(calib),
            "dynamic_frames": sum(f["dynamic"] for f in calib),
            "seed": args.seed,
            "imagination": "diffusion, 8 DDIM steps, template captions, the agent's seeds",
        },
        "fidelity_heldout_train": {"apartments": held, **fid},
        "speed_one_thread": speed,
        "threshold": threshold,
    }
    sha = paf_int8.file_sha256(DEFAULT_WEIGHTS)
    size = paf_int8.save_int8(args.out, int8, sha, meta)
    card = {
        "model": "Perceptual Alignment Filter, int8 convolutions (FX static quantization, fbgemm)",
        "format": paf_int8.FORMAT,
        "weights": Path(args.out).name,
        "weights_bytes": size,
        "fp32_weights": Path(DEFAULT_WEIGHTS).name,
        "fp32_sha256": sha,
        **meta,
    }
    Path(args.out).with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")
    print(
        json.dumps({k: card[k] for k in ("fidelity_heldout_train", "speed_one_thread")}, indent=1)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
