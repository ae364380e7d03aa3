"""Generate the ObjectNav episode data sets (``vista-mani datasets generate``).

Per scene and target category: :data:`EPISODES_PER_CATEGORY` starts for the category's first instance,
drawn (seeded by scene and category) and checked by :func:`.common.sample_starts`, which counts the
rejections by reason.

Order: the file order interleaves scenes and categories (episode ``(scene s, category c, repeat r)``
sorts by ``(r, (c - s) mod 12, s)``), so the first N episodes of a split cover many scenes and categories.
``mini`` is the first :data:`MINI_EPISODES` episodes, in that order, of the ``mini`` scenes.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from vista_mani.envs.episodes.gen.common import (
    CHECK_PRESET,
    MIN_PATH_LENGTH,
    checking_tools,
    map_scenes,
    merge_rejections,
    new_rejections,
    sample_starts,
)
from vista_mani.envs.episodes.io import data_root, verify_splits, write_manifest, write_split
from vista_mani.envs.episodes.schema import OBJECTNAV, validate_episode
from vista_mani.envs.scenes import splits
from vista_mani.envs.scenes.gen.generate import generate_scene
from vista_mani.envs.scenes.spec import TARGET_CATEGORIES

GENERATOR_VERSION = 1
EPISODES_PER_CATEGORY = 10
MINI_EPISODES = 12


def _starts(scene, tools, cat: str, n: int, rejected: dict[str, int]):
    """(the category's first instance, up to ``n`` checked starts for it) in ``scene``."""
    preset, geom, follower, lattice = tools
    tgt = scene.targets(cat)[0]
    starts = sample_starts(
        geom,
        follower,
        preset,
        lattice,
        scene.instance_index(tgt.id),
        n,
        f"{scene.scene_id}/{cat}",
        rejected,
    )
    return tgt, starts


def _episode(episode_id: str, scene_id: str, split: str, cat: str, tgt, start: dict) -> dict:
    return {
        "id": episode_id,
        "scene": scene_id,
        "split": split,
        "task": OBJECTNAV,
        "object_type": cat,
        "target_instance_id": tgt.id,
        "target_position": [round(float(v), 4) for v in tgt.position],
        **start,
    }


def scene_episodes(scene_id: str, split: str) -> tuple[list[dict], dict[str, int]]:
    """All episodes of one scene (before global ordering) and the rejection counts."""
    scene = generate_scene(scene_id)
    tools = checking_tools(scene)
    rejected = new_rejections()
    out = []
    for c_idx, cat in enumerate(TARGET_CATEGORIES):
        if not scene.targets(cat):
            rejected["too_few_starts"] += EPISODES_PER_CATEGORY
            continue
        tgt, starts = _starts(scene, tools, cat, EPISODES_PER_CATEGORY, rejected)
        for made, st in enumerate(starts):
            ep = _episode(f"{scene_id}_{cat}_{made:02d}", scene_id, split, cat, tgt, st)
            out.append(ep | {"_order": (made, c_idx)})
    return out, rejected


def variant_episodes(scene_id: str, split: str, wanted: list[tuple[str, int]]) -> list[dict]:
    """Episodes of a variant scene whose geometry differs from its base (``"train_010~reshape"``):
    for each ``(category, k)`` the k-th start the base generator's rules draw there, under the id
    ``"<base>_<category>_<k>~<variant>"`` (the base episode it stands in for, as ``repaint``'s ids).
    A pair without a k-th start raises ``ValueError`` naming the scene, category and k."""
    from vista_mani.envs.scenes.variants import split_variant_id, variant_scene

    base, variant = split_variant_id(scene_id)
    scene = variant_scene(scene_id)
    tools = checking_tools(scene)
    rejected = new_rejections()
    out = []
    for cat, k in wanted:
        tgt, starts = _starts(scene, tools, cat, k + 1, rejected)
        if len(starts) <= k:
            raise ValueError(f"{scene_id}: {cat} has {len(starts)} starts, no start {k}")
        ep = _episode(f"{base}_{cat}_{k:02d}~{variant}", scene_id, split, cat, tgt, starts[k])
        validate_episode(ep)
        out.append(ep)
    return out


def _order(episodes: list[dict], scene_ids: list[str]) -> list[dict]:
    """The split's file order (see the module docstring); drops the ``_order`` keys."""
    scene_pos = {sid: i for i, sid in enumerate(scene_ids)}
    n_cat = len(TARGET_CATEGORIES)

    def key(e):
        repeat, cat = e["_order"]
        pos = scene_pos[e["scene"]]
        return (repeat, (cat - pos) % n_cat, pos)

    ordered = sorted(episodes, key=key)
    for e in ordered:
        e.pop("_order")
    return ordered


def generate_split(
    split: str, workers: int = 1, progress: bool = True
) -> tuple[list[dict], dict[str, int]]:
    """Episodes of one split in file order and the rejections by reason (``workers`` does not change
    the result: scenes are generated independently)."""
    ids = splits.scene_ids(split)
    results = map_scenes(
        scene_episodes, [(sid, split) for sid in ids], f"{split} scenes", workers, progress
    )
    eps = [e for es, _ in results for e in es]
    rej = merge_rejections(r for _, r in results)
    eps = _order(eps, ids)
    if split == "mini":
        eps = eps[:MINI_EPISODES]
    for e in eps:
        validate_episode(e)
    return eps, rej


def generate_all(split_names: list[str], root: Path | None = None, workers: int = 1) -> dict:
    root = root or data_root()
    task_dir = root / OBJECTNAV
    manifest_path = task_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {"splits": {}}
    manifest.update(
        {
            "task": OBJECTNAV,
            "generator_version": GENERATOR_VERSION,
            "check_preset": CHECK_PRESET,
            "episodes_per_category": EPISODES_PER_CATEGORY,
            "min_path_length": MIN_PATH_LENGTH,
        }
    )
    for split in split_names:
        t0 = time.time()
        eps, rej = generate_split(split, workers=workers)
        sha = write_split(task_dir / f"{split}.jsonl.gz", eps)
        manifest["splits"][split] = {
            "episodes": len(eps),
            "scenes": len({e["scene"] for e in eps}),
            "rejected": rej,
            "sha256": sha,
            "seconds": round(time.time() - t0, 1),
        }
        print(
            f"[datasets] {split}: {len(eps)} episodes, rejected {rej}, sha256 {sha[:12]}",
            file=sys.stderr,
        )
    write_manifest(manifest_path, manifest)
    return manifest


def verify(split_names: list[str], root: Path | None = None) -> list[str]:
    """Re-load every split and compare its hash and count with the manifest; returns the problems."""
    return verify_splits(OBJECTNAV, split_names, root)
