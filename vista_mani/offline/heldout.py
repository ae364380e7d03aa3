"""Held-out TRAIN episodes for closed-loop tuning of agents (never val).

Why: agent weights and thresholds must be chosen without looking at val, on apartments that the
learned models did not train on. The localizer and filter trainers hold out every 10th train
apartment (sorted ids: train_000, train_010, ..., train_050); this picks ObjectNav episodes there
so that every category appears equally often: apartment i of the held-out ones contributes its
first episode of each of ``per_apartment`` categories, starting at category ``i * per_apartment``
(mod 12) in sorted order.

``python -m vista_mani.offline.heldout`` prints the ids (space-separated, for
``vista-mani eval --split train --episode-ids ...``); with ``--pasture SPLIT`` the first
``--per-apartment`` episodes of each held-out apartment in ``train_<SPLIT>`` of
``VistaLangObjectNav-v1`` (the held-out Pasture episodes the description checks were chosen on).
"""

from __future__ import annotations

import argparse

from vista_mani.envs.episodes.io import load_split

HOLDOUT_EVERY = 10
"""Every this-many-th train apartment (sorted ids) is held out, as in the model trainers."""


def held_out(names: set[str], every: int = HOLDOUT_EVERY) -> list[str]:
    """Every ``every``-th of the sorted apartment ids, the trainers' held-out rule."""
    return [s for i, s in enumerate(sorted(names)) if i % every == 0]


def heldout_objectnav_ids(per_apartment: int = 8, every: int = HOLDOUT_EVERY) -> list[str]:
    """The held-out train ObjectNav episode ids (see the module docstring), in a fixed order."""
    eps = load_split("train").episodes
    cats = sorted({e["object_type"] for e in eps})
    if not 1 <= per_apartment <= len(cats):
        raise ValueError(
            f"per_apartment={per_apartment}: must be in [1, {len(cats)}] (one episode per "
            "category and apartment; more would repeat episodes)"
        )
    held = held_out({e["scene"] for e in eps}, every)
    first: dict[tuple[str, str], str] = {}
    for e in eps:
        first.setdefault((e["scene"], e["object_type"]), e["id"])
    out = []
    for i, scene in enumerate(held):
        for j in range(per_apartment):
            key = (scene, cats[(i * per_apartment + j) % len(cats)])
            if key in first:
                out.append(first[key])
    return out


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
    args = p.parse_args(argv)
    try:
        if args.pasture:
            ids = heldout_pasture_ids(args.pasture, args.per_apartment or 4)
        else:
            ids = heldout_objectnav_ids(args.per_apartment or 8)
    except ValueError as e:
        p.error(str(e))
    print(" ".join(ids))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
