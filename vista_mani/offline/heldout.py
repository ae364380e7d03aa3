"""Held-out TRAIN episodes for closed-loop tuning of agents (never val).

Why: agent weights and thresholds must be chosen without looking at val, on apartments that the
learned models did not train on. The localizer and filter trainers hold out every 10th train
apartment (sorted ids: train_000, train_010, ..., train_050); this picks ObjectNav episodes there
so that every category appears equally often: apartment i of the held-out ones contributes its
first episode of each of ``per_apartment`` categories, starting at category ``i * per_apartment``
(mod 12) in sorted order. ``episode`` = k takes the k-th episode of each (apartment, category)
instead of the first (each pair has 10): a *fresh* held-out set when the first one has been used
to make choices, or a larger one (``--episode 0 1 2``).

``python -m vista_mani.offline.heldout`` prints the ids (space-separated, for
``vista-mani eval --split train --episode-ids ...``); with ``--pasture SPLIT`` the first
``--per-apartment`` episodes of each held-out apartment in ``train_<SPLIT>`` of
``VistaLangObjectNav-v1`` (the held-out Pasture episodes the description checks were chosen on).
``--repaint FILE`` writes the chosen ObjectNav episodes instead, moved to the ``repaint`` variant of
their apartments (:mod:`vista_mani.envs.scenes.repaint`: unseen colours around the same targets, the
train-side proxy for val's unseen palettes) as an episodes file for
``vista-mani eval --episodes-file FILE``; ids get the suffix ``~repaint``. ``--reshape FILE`` writes
the same (apartment, category, k) choices in the ``reshape`` variant (:mod:`vista_mani.envs.scenes.
reshape`: furniture shapes no style uses, the proxy for val's unseen shapes); the geometry changes,
so each is the k-th start the episode generator draws there (:func:`reshaped_episodes`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vista_mani.envs.episodes.io import load_split

HOLDOUT_EVERY = 10
"""Every this-many-th train apartment (sorted ids) is held out, as in the model trainers."""


def held_out(names: set[str], every: int = HOLDOUT_EVERY) -> list[str]:
    """Every ``every``-th of the sorted apartment ids, the trainers' held-out rule."""
    return [s for i, s in enumerate(sorted(names)) if i % every == 0]


def heldout_objectnav_ids(
    per_apartment: int = 8, every: int = HOLDOUT_EVERY, episode: int = 0
) -> list[str]:
    """The held-out train ObjectNav episode ids (see the module docstring), in a fixed order."""
    eps = load_split("train").episodes
    cats = sorted({e["object_type"] for e in eps})
    if not 1 <= per_apartment <= len(cats):
        raise ValueError(
            f"per_apartment={per_apartment}: must be in [1, {len(cats)}] (one episode per "
            "category and apartment; more would repeat episodes)"
        )
    held = held_out({e["scene"] for e in eps}, every)
    by_pair: dict[tuple[str, str], list[str]] = {}
    for e in eps:
        by_pair.setdefault((e["scene"], e["object_type"]), []).append(e["id"])
    most = min(len(v) for v in by_pair.values())
    if not 0 <= episode < most:
        raise ValueError(
            f"episode={episode}: must be in [0, {most}) (the episodes per apartment and category)"
        )
    out = []
    for i, scene in enumerate(held):
        for j in range(per_apartment):
            key = (scene, cats[(i * per_apartment + j) % len(cats)])
            if key in by_pair:
                out.append(by_pair[key][episode])
    return out


def repainted_episodes(ids: list[str]) -> list[dict]:
    """The train ObjectNav episodes ``ids`` in the ``repaint`` variant of their apartments: the
    same starts, targets and shortest paths (repainting moves nothing)."""
    from vista_mani.envs.scenes.variants import variant_id

    eps = {e["id"]: e for e in load_split("train").episodes}
    missing = [i for i in ids if i not in eps]
    if missing:
        raise ValueError(f"not train ObjectNav episode ids: {missing[:3]}")
    return [
        eps[i] | {"id": f"{i}~repaint", "scene": variant_id(eps[i]["scene"], "repaint")}
        for i in ids
    ]


def reshaped_episodes(ids: list[str], workers: int = 1) -> list[dict]:
    """The train ObjectNav episodes ``ids`` (``train_010_Mug_03``) remade in the ``reshape`` variant
    of their apartments: same apartment, category and index k, with a start drawn and checked in
    the reshaped geometry (ids ``train_010_Mug_03~reshape``). One pool task per apartment."""
    from vista_mani.envs.episodes.gen.common import map_scenes
    from vista_mani.envs.episodes.gen.objectnav import variant_episodes
    from vista_mani.envs.scenes.variants import variant_id

    eps = {e["id"]: e for e in load_split("train").episodes}
    missing = [i for i in ids if i not in eps]
    if missing:
        raise ValueError(f"not train ObjectNav episode ids: {missing[:3]}")
    wanted: dict[str, list[tuple[str, int]]] = {}
    for i in ids:
        wanted.setdefault(eps[i]["scene"], []).append((eps[i]["object_type"], int(i[-2:])))
    calls = [(variant_id(s, "reshape"), "train", w) for s, w in wanted.items()]
    made = map_scenes(variant_episodes, calls, "reshaped apartments", workers, True)
    by_id = {e["id"]: e for es in made for e in es}
    return [by_id[f"{i}~reshape"] for i in ids]


def heldout_pasture_ids(
    split: str, per_apartment: int = 4, every: int = HOLDOUT_EVERY
) -> list[str]:
    """The first ``per_apartment`` episodes of each held-out apartment in ``train_<split>``."""
    eps = load_split(f"train_{split}", task="langobjectnav").episodes
    held = set(held_out({e["scene"].split("~")[0] for e in eps}, every))
    out: dict[str, list[str]] = {}
    for e in eps:
        base = e["scene"].split("~")[0]
        if base in held and len(out.setdefault(base, [])) < per_apartment:
            out[base].append(e["id"])
    return [i for ids in out.values() for i in ids]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-apartment", type=int, default=None, help="8 (ObjectNav) / 4 (Pasture)")
    p.add_argument("--pasture", metavar="SPLIT", help="a Pasture split, e.g. appearance")
    p.add_argument(
        "--episode",
        type=int,
        nargs="+",
        default=[0],
        help="ObjectNav: which episode(s) of each (apartment, category) pair (default 0, the first)",
    )
    p.add_argument(
        "--repaint",
        metavar="FILE",
        help="write the ObjectNav episodes, repainted, as an episodes file (.jsonl)",
    )
    p.add_argument(
        "--reshape",
        metavar="FILE",
        help="write the ObjectNav episodes remade in reshaped apartments as an episodes file",
    )
    p.add_argument("--workers", type=int, default=1, help="--reshape: processes")
    args = p.parse_args(argv)
    try:
        if args.pasture:
            ids = heldout_pasture_ids(args.pasture, args.per_apartment or 4)
        else:
            per = args.per_apartment or 8
            ids = [i for k in args.episode for i in heldout_objectnav_ids(per, episode=k)]
        if (args.repaint or args.reshape) and args.pasture:
            raise ValueError("--repaint / --reshape: ObjectNav only (not with --pasture)")
        if args.repaint and args.reshape:
            raise ValueError("--repaint and --reshape: one at a time")
    except ValueError as e:
        p.error(str(e))
    if args.repaint:
        lines = [json.dumps(e) for e in repainted_episodes(ids)]
        Path(args.repaint).write_text("\n".join(lines) + "\n")
        print(f"wrote {args.repaint}: {len(lines)} repainted held-out train episodes")
        return 0
    if args.reshape:
        lines = [json.dumps(e) for e in reshaped_episodes(ids, args.workers)]
        Path(args.reshape).write_text("\n".join(lines) + "\n")
        print(f"wrote {args.reshape}: {len(lines)} reshaped held-out train episodes")
        return 0
    print(" ".join(ids))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
