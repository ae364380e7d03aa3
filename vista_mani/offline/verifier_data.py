"""``vista-mani data verifier``: crops of the semantic localizer's detections, labelled from the
ground truth, along CoW's own trajectories (the crop verifier's training and held-out data).

Why CoW's trajectories: the verifier judges what the agent's localizer detects from where the agent
goes (exploration, approaches, close looks), so its data come from that distribution. Every second
frame of each episode, every target category (not only the episode's goal) is detected with its
calibrated threshold; each 4-connected component of >= ``min_pixels`` pixels becomes a crop
(:func:`vista_mani.agents.vista.models.crop_verifier.crop`), labelled **true** when >= 30 % of its
pixels belong to an instance of that category, **false** below 5 % (in between: left out).

Apartments: ``--heldout`` the trainers' held-out train apartments (train_000, 010, ...), else the
other train apartments; ``--episode K`` the K-th episode of each (apartment, category) pair,
``--per-apartment`` categories per apartment; ``--repaint`` the same episodes in the ``repaint``
variant of their apartments (:mod:`vista_mani.envs.scenes.repaint`: unseen colours around the same
targets, so the verifier learns crops whose surroundings no train style paints). Resumable:
episodes are written in chunks of ``--chunk`` (``<out>/chunk_NNN.npz``) and a rerun skips the
chunks already there. ``--reshape`` the same (apartment, category, k) choices in the ``reshape``
variant (:mod:`vista_mani.envs.scenes.reshape`: furniture shapes no style uses), each with its own
start drawn in the reshaped geometry (:func:`vista_mani.offline.heldout.reshaped_episodes`).

    vista-mani data verifier --out runs/verifier_data/train [--heldout] [--episode 2]
        [--repaint | --reshape]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from vista_mani.agents.vista.models.crop_verifier import CropConfig, components, crop

TRUE_SHARE = 0.3
FALSE_SHARE = 0.05
FRAME_EVERY = 2


def episode_ids(heldout: bool, per_apartment: int, episode: int) -> list[str]:
    """``per_apartment`` categories per apartment (rotating, so every category is covered)."""
    from vista_mani.envs.scenes.spec import TARGET_CATEGORIES as cats
    from vista_mani.offline.heldout import HOLDOUT_EVERY

    names = [f"train_{i:03d}" for i in range(60)]
    held = {s for i, s in enumerate(names) if i % HOLDOUT_EVERY == 0}
    apts = [s for s in names if (s in held) == heldout]
    return [
        f"{a}_{cats[(i * 5 + j) % len(cats)]}_{episode:02d}"
        for i, a in enumerate(apts)
        for j in range(per_apartment)
    ]


def label(share: float) -> bool | None:
    """True / false detection from the share of its pixels on the category (None: ambiguous)."""
    if share >= TRUE_SHARE:
        return True
    if share < FALSE_SHARE:
        return False
    return None


def frame_samples(rgb, probs_cal, seg_category, categories, cfg: CropConfig):
    """(crops, labels, category indices, pixel counts) of one frame: ``probs_cal`` (K, H, W) the
    calibrated relevance of each category, ``seg_category`` (H, W) the true category per pixel."""
    xs, ys, cs, ns = [], [], [], []
    for k, cat in enumerate(categories):
        for sl, comp in components(probs_cal[k] >= 0.5, cfg.min_pixels):
            y = label(float((seg_category[sl][comp] == cat).mean()))
            if y is None:
                continue
            xs.append(crop(rgb, sl, comp, cfg))
            ys.append(y)
            cs.append(k)
            ns.append(int(comp.sum()))
    return xs, ys, cs, ns


def run_episodes(
    ids: list[str], out: Path, chunk: int, cfg: CropConfig, variant: str | None = None
) -> None:
    import gymnasium as gym
    from mani_skill.utils.wrappers import CPUGymWrapper
    from tqdm import tqdm

    import vista_mani.envs  # noqa: F401
    from vista_mani.agents.api import TaskSpec
    from vista_mani.agents.localizers.base import category_words
    from vista_mani.agents.registry import make_policy
    from vista_mani.envs.episodes.io import load_split
    from vista_mani.envs.observation import policy_observation
    from vista_mani.envs.scenes.spec import TARGET_CATEGORIES
    from vista_mani.eval.run.config import episode_seed
    from vista_mani.eval.run.loop import ACTION_NAMES

    eps = {e["id"]: e for e in load_split("train").episodes}
    if variant is not None:
        from vista_mani.offline.heldout import repainted_episodes, reshaped_episodes

        remake = {"repaint": repainted_episodes, "reshape": reshaped_episodes}[variant]
        eps = {e["id"]: e for e in remake([i for i in ids if i in eps])}
        ids = [f"{i}~{variant}" for i in ids]
    nouns = [category_words(c) for c in TARGET_CATEGORIES]
    index = {epid: i for i, epid in enumerate(ids)}
    missing = [i for i in ids if i not in eps]
    if missing:
        raise SystemExit(f"vista-mani data verifier: unknown train episode ids {missing[:3]}")
    env = CPUGymWrapper(
        gym.make(
            "VistaObjectNav-v1", preset="cow", split="train", privileged=True, width=224, height=224
        )
    )
    u = env.unwrapped
    pol = make_policy("cow", {"localizer": "learned"})
    out.mkdir(parents=True, exist_ok=True)
    chunks = [ids[i : i + chunk] for i in range(0, len(ids), chunk)]
    bar = tqdm(total=len(ids), desc="verifier data", file=sys.stderr, dynamic_ncols=True)
    for ci, part in enumerate(chunks):
        path = out / f"chunk_{ci:03d}.npz"
        if path.is_file():
            bar.update(len(part))
            continue
        X, Y, C, N, E = [], [], [], [], []
        for epid in part:
            ep = eps[epid]
            seed = episode_seed(0, epid)
            obs, info = env.reset(seed=seed, options={"episode": ep})
            scene = u._states[0].scene
            cat_of = np.array(
                ["_"] + [x.category if x.kind == "target" else "_" for x in scene.instances]
            )
            pol.reset(
                TaskSpec(
                    task="objectnav",
                    target_category=ep["object_type"],
                    instruction=None,
                    preset=u.preset.to_dict(),
                    episode_id=epid,
                    action_names=ACTION_NAMES,
                    seed=seed,
                )
            )
            loc = pol.localizer
            for t in range(int(u.preset.max_steps)):
                flat = policy_observation(obs, 0)
                seg = np.asarray(flat.pop("segmentation")).reshape(flat["rgb"].shape[:2] + (-1,))
                action = pol.act(flat)
                if t % FRAME_EVERY == 0:
                    rgb = loc._rgb(flat)
                    cal = loc.relevance_many(flat, nouns)  # calibrated, one pass
                    segcat = cat_of[np.clip(seg[..., 0], 0, len(cat_of) - 1)]
                    xs, ys, cs, ns = frame_samples(rgb, cal, segcat, TARGET_CATEGORIES, cfg)
                    X += xs
                    Y += ys
                    C += cs
                    N += ns
                    E += [index[epid]] * len(xs)
                obs, _, term, trunc, info = env.step(action)
                if term or trunc:
                    break
            bar.update(1)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(
            tmp,
            x=np.asarray(X, np.uint8).reshape(-1, cfg.size, cfg.size, 4),
            y=np.asarray(Y, bool),
            c=np.asarray(C, np.int8),
            pixels=np.asarray(N, np.int32),
            episode=np.asarray(E, np.int32),
        )
        tmp.rename(path)
    bar.close()
    env.close()


def load(folder: str | Path) -> dict[str, np.ndarray]:
    """All chunks of a data folder, concatenated (``x``, ``y``, ``c``, ``pixels``, ``episode``)."""
    files = sorted(Path(folder).glob("chunk_*.npz"))
    if not files:
        raise FileNotFoundError(
            f"{folder}: no chunk_*.npz (make them with `vista-mani data verifier`)"
        )
    parts = [np.load(f) for f in files]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0].files}


def as_folders(value: str | Path | tuple | list) -> tuple[str, ...]:
    """One data folder or several, as a tuple (configs written before several were allowed name
    one)."""
    return (str(value),) if isinstance(value, (str, Path)) else tuple(str(v) for v in value)


def load_many(folders: str | Path | tuple | list) -> tuple[dict[str, np.ndarray], list[str]]:
    """The crops of several data folders, concatenated, and the episode ids their ``episode``
    field indexes (each folder's indices shifted past the previous folders' manifests); ``folder``
    is each crop's folder index."""
    folders = as_folders(folders)
    if not folders:
        raise FileNotFoundError("no verifier data folder given")
    datas, names = [], []
    for f in folders:
        d = load(f)
        manifest = Path(f) / "manifest.json"
        try:
            ids = json.loads(manifest.read_text())["episodes"]
        except (OSError, ValueError, KeyError) as e:
            raise FileNotFoundError(f"{manifest}: no episode list ({e!r})") from e
        d["episode"] = d["episode"].astype(np.int64) + len(names)
        d["folder"] = np.full(len(d["y"]), len(datas), np.int16)
        datas.append(d)
        names += ids
    return {k: np.concatenate([d[k] for d in datas]) for k in datas[0]}, names


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output folder (chunks, manifest.json)")
    p.add_argument("--heldout", action="store_true", help="the held-out train apartments")
    p.add_argument("--episode", type=int, default=2, help="K-th episode of each pair")
    p.add_argument("--per-apartment", type=int, default=3, help="categories per apartment")
    p.add_argument("--chunk", type=int, default=10, help="episodes per file (resume unit)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--repaint", action="store_true", help="the episodes' repainted apartments")
    how.add_argument("--reshape", action="store_true", help="the episodes' reshaped apartments")


def data_command(args: argparse.Namespace) -> str:
    """The command line that makes this folder (the trainer copies it into the model card, so the
    models page can print it on a checkout without the folder)."""
    from vista_mani.eval.pages.models import verifier_data_command

    return verifier_data_command(
        args.out, args.heldout, args.episode, args.per_apartment, args.repaint, args.reshape
    )


def cli(args: argparse.Namespace) -> int:
    ids = episode_ids(args.heldout, args.per_apartment, args.episode)
    variant = "repaint" if args.repaint else "reshape" if args.reshape else None
    out = Path(args.out)
    cfg = CropConfig()
    out.mkdir(parents=True, exist_ok=True)
    manifest = {
        "schema_version": 1,
        "episodes": [f"{i}~{variant}" for i in ids] if variant else ids,
        "heldout": bool(args.heldout),
        "repaint": bool(args.repaint),
        "reshape": bool(args.reshape),
        "crop": cfg.__dict__,
        "agent": "cow + learned localizer",
        "labels": {"true_share": TRUE_SHARE, "false_share": FALSE_SHARE},
        "frame_every": FRAME_EVERY,
        "command": data_command(args),
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    run_episodes(ids, out, args.chunk, cfg, variant=variant)
    d = load(out)
    print(f"{out}: {len(d['y'])} crops, {int(d['y'].sum())} true, {int((~d['y']).sum())} false")
    return 0
