"""Object-furniture co-occurrence statistics of the TRAIN scenes, for the commonsense frontier scorer.

``vista-mani data cooccurrence`` writes ``vista_mani/data/models/cooccurrence.json``; the agent side
(:mod:`vista_mani.agents.nav.commonsense`) only reads that file, so policies never touch scene internals.

For every target instance of the 60 train apartments (the 12 RoboTHOR categories from the base scenes,
the 12 uncommon objects from their ``~uncommon`` variants) and every furniture type f: is some piece of
type f within :data:`RADIUS_M` (gap from the object's centre to the furniture footprint)? ``p_near[c][f]``
is that frequency per category (add-one smoothed), ``p_near_any[f]`` over all objects, and
``lift = p_near / p_near_any``: > 1 means "look near f for c" (mugs near counters, pillows near beds).
The file also carries the noun tables the scorer needs to read a goal text (category and furniture nouns),
so the agent does not import the environment's grammar module.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from vista_mani.paths import model_file

RADIUS_M = 2.0
SCHEMA_VERSION = 1


def default_path() -> Path:
    return model_file("cooccurrence.json")


def build(scene_ids: list[str] | None = None, progress: bool = True) -> dict:
    """The statistics over ``scene_ids`` (default: all train scenes)."""
    from vista_mani.envs.episodes.language import descriptions
    from vista_mani.envs.scenes import splits
    from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_CATEGORIES
    from vista_mani.envs.scenes.catalog import get_scene
    from vista_mani.envs.scenes.spec import FURNITURE_TYPES, TARGET_CATEGORIES
    from vista_mani.envs.scenes.variants import variant_id

    ids = scene_ids or splits.scene_ids("train")
    cats = list(TARGET_CATEGORIES) + list(UNCOMMON_CATEGORIES)
    near = {c: {f: 0 for f in FURNITURE_TYPES} for c in cats}
    count = {c: 0 for c in cats}
    it = ids
    if progress:
        from tqdm import tqdm

        it = tqdm(ids, desc="co-occurrence", file=sys.stderr)
    for sid in it:
        for scene in (get_scene(sid), get_scene(variant_id(sid, "uncommon"))):
            shapes = descriptions.scene_shapes(scene)
            furn = [sh for sh in shapes.values() if sh.inst.kind == "furniture"]
            for sh in shapes.values():
                inst = sh.inst
                if inst.kind != "target" or inst.id.endswith("_01"):
                    continue
                if scene.scene_id.endswith("~uncommon") and inst.category in TARGET_CATEGORIES:
                    continue  # counted in the base scene already
                count[inst.category] += 1
                for f in FURNITURE_TYPES:
                    if any(
                        o.inst.category == f
                        and descriptions.rect_gap(o.rect, sh.rect.cx, sh.rect.cy) < RADIUS_M
                        for o in furn
                    ):
                        near[inst.category][f] += 1
    total = sum(count.values())
    p_any = {f: (sum(near[c][f] for c in cats) + 1) / (total + 2) for f in FURNITURE_TYPES}
    p_near = {c: {f: (near[c][f] + 1) / (count[c] + 2) for f in FURNITURE_TYPES} for c in cats}
    lift = {c: {f: round(p_near[c][f] / p_any[f], 4) for f in FURNITURE_TYPES} for c in cats}
    nouns = {n: c for c, ns in descriptions.CATEGORY_NOUNS.items() for n in ns}
    nouns.update({n: c for c, n in descriptions.uncommon_nouns().items()})
    out = {
        "schema_version": SCHEMA_VERSION,
        "radius_m": RADIUS_M,
        "scenes": ids,
        "objects": count,
        "p_near": {c: {f: round(v, 4) for f, v in row.items()} for c, row in p_near.items()},
        "p_near_any": {f: round(v, 4) for f, v in p_any.items()},
        "lift": lift,
        "category_nouns": dict(sorted(nouns.items())),
        "furniture_nouns": {f: list(ns) for f, ns in descriptions.FURNITURE_NOUNS.items()},
    }
    body = json.dumps(out, sort_keys=True).encode()
    out["sha256"] = hashlib.sha256(body).hexdigest()
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=None, help="output JSON (default: the packaged file)")


def cli(args: argparse.Namespace) -> int:
    out = Path(args.out) if getattr(args, "out", None) else default_path()
    stats = build()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(stats, indent=1, sort_keys=True) + "\n")
    tmp.replace(out)
    top = {c: max(stats["lift"][c], key=stats["lift"][c].get) for c in stats["lift"]}
    print(
        f"wrote {out} ({sum(stats['objects'].values())} objects); strongest furniture per object:"
    )
    for c, f in top.items():
        print(f"  {c:17s} {f:9s} lift {stats['lift'][c][f]:.2f}")
    return 0
