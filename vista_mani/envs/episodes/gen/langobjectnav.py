"""Generate the Pasture-style described-object data sets (``vista-mani datasets generate --task langobjectnav``).

Seven splits as in CoWs' Pasture (SPEC §3), each 15 val scenes x 12 targets x 2 starts = 360 episodes:
``uncommon``, ``appearance``, ``spatial``, ``appearance_distractors``, ``spatial_distractors``, ``hidden``
and ``hidden_control``; the same seven on the 60 train scenes as ``train_<split>`` (1,440 each), and
``mini`` (the first 2 episodes of each val split). Scenes are the base apartments (``appearance``,
``spatial``) or their variants (:mod:`vista_mani.envs.scenes.variants`).

Every episode carries three descriptions (``descriptions``, the first also as ``description``) and their
clauses (``description_clauses``); each one is checked by
:func:`~vista_mani.envs.episodes.language.descriptions.check_description` (the
text parses back to its clauses, which pick out exactly the target instance in the episode's scene)
before it is written, and :func:`check_episode` re-runs that check, so a test can run it on every
episode. Starts are checked with the privileged follower exactly as for ObjectNav
(:func:`.common.sample_starts`).

Choices: ``appearance`` always names the colour, the size with probability 1/2. ``spatial`` names the
support ("on the desk" / "on the floor") and the nearest other object or furniture within
:data:`~vista_mani.envs.episodes.language.descriptions.NEAR_M` ("next to the laptop"), or the room when nothing is near. With distractors,
the generator takes the first of a seeded order of clause sets that is unique in the scene (a target for
which none is unique is left out and counted, in targets, as ``not_unique``; the scene's 24 episodes are
then shared by its other targets). ``hidden`` says where the object hides
("the mug under the table"); ``hidden_control`` keeps those texts while the object stands in plain view
at the same furniture, so the pair differs only in occlusion; its check reads ``under``/``inside`` as
``near``. Targets that could not be hidden (or given a plain-view twin) leave both hidden splits, and the
remaining targets of the scene get the 24 episodes between them.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from vista_mani.envs.episodes.gen.common import (
    checking_tools,
    map_scenes,
    merge_rejections,
    new_rejections,
    sample_starts,
)
from vista_mani.envs.episodes.io import (
    data_root,
    load_split,
    verify_splits,
    write_manifest,
    write_split,
)
from vista_mani.envs.episodes.language.descriptions import (
    NEAR_M,
    DescriptionError,
    check_description,
    normalize_clauses,
    rect_gap,
    referents,
    render,
    scene_shapes,
)
from vista_mani.envs.episodes.schema import (
    DESCRIPTIONS_PER_EPISODE,
    LANGOBJECTNAV,
    parse_lang_split,
    validate_episode,
)
from vista_mani.envs.scenes import splits
from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_DESCRIPTIONS
from vista_mani.envs.scenes.catalog import get_scene
from vista_mani.envs.scenes.spec import TARGET_CATEGORIES, Instance, SceneSpec
from vista_mani.envs.scenes.splits import LANG_SPLITS
from vista_mani.envs.scenes.variants import hidden_targets, variant_id

GENERATOR_VERSION = 1
SCENE_VARIANT: dict[str, str | None] = {
    "uncommon": "uncommon",
    "appearance": None,
    "spatial": None,
    "appearance_distractors": "appearance_distractors",
    "spatial_distractors": "spatial_distractors",
    "hidden": "hidden",
    "hidden_control": "hidden_control",
}
EPISODES_PER_SCENE = 24
MINI_PER_SPLIT = 2


# ----------------------------------------------------------------------------- clauses
def _support_relation(scene: SceneSpec, t: Instance) -> list[str]:
    return ["on", "floor"] if t.support is None else ["on", scene.instance(t.support).category]


def _landmark(scene: SceneSpec, t: Instance, shapes) -> str | None:
    """Category of the nearest other object or furniture within reach (not the support, not the same
    category), or None."""
    me = shapes[t.id]
    sup_cat = scene.instance(t.support).category if t.support else None
    best, best_d = None, float("inf")
    for sh in shapes.values():
        c = sh.inst.category
        if sh.inst.id == t.id or c == t.category or c == sup_cat:
            continue
        gap = rect_gap(sh.rect, me.rect.cx, me.rect.cy)
        if gap < best_d:
            best, best_d = c, gap
    return best if best_d < NEAR_M - 0.05 else None


def _room_relation(scene: SceneSpec, t: Instance, shapes) -> list[str]:
    sh = shapes[t.id]
    return ["in", scene.room_of(sh.rect.cx, sh.rect.cy).type]


def target_clauses(
    kind: str, scene: SceneSpec, t: Instance, rng: np.random.Generator
) -> dict | None:
    """The clauses that describe ``t`` for split ``kind``, or None when no unique description exists."""
    shapes = scene_shapes(scene)
    base = {"category": t.category, "color": None, "size": None, "relations": []}
    if kind in ("appearance", "appearance_distractors"):
        base["color"] = t.attributes["color"]
        options = [dict(base, size=t.attributes["size"]), base]
        if rng.random() < 0.5:
            options.reverse()
    elif kind in ("spatial", "spatial_distractors"):
        sup = _support_relation(scene, t)
        lm = _landmark(scene, t, shapes)
        room = _room_relation(scene, t, shapes)
        near = [["near", lm]] if lm else []
        if near:
            sets = [
                [sup, *near],
                [sup, room],
                [*near, room],
                near,
                [room],
                [sup],
                [sup, *near, room],
            ]
            head = [sets[i] for i in rng.permutation(2)]
            sets = head + sets[2:]
        else:
            sets = [[sup, room], [room], [sup]]
        options = [dict(base, relations=r) for r in sets]
    elif kind in ("hidden", "hidden_control"):
        placement = t.attributes.get("placement", "")
        rel, _, fid = placement.partition(" ")
        if rel not in ("under", "inside"):
            return None
        options = [dict(base, relations=[[rel, scene.instance(fid).category]])]
    else:
        raise ValueError(f"target_clauses: kind {kind!r} has no clause rule")
    for cl in options:
        if referents(cl, scene) == [t.id]:
            return cl
    return None


def uncommon_descriptions(t: Instance) -> list[tuple[str, dict]]:
    """The three template descriptions of an uncommon object, each with its clauses."""
    out = []
    for tpl in UNCOMMON_DESCRIPTIONS[t.category]:
        color = t.attributes["color"] if "{color}" in tpl else None
        text = tpl.format(color=color) if color else tpl
        out.append((text, {"category": t.category, "color": color, "size": None, "relations": []}))
    return out


def three_texts(clauses: dict, rng: np.random.Generator) -> list[str]:
    """Three renderings of ``clauses``, distinct where the grammar allows it."""
    texts: list[str] = []
    for _ in range(30):
        text = render(clauses, rng)
        if text not in texts:
            texts.append(text)
        if len(texts) == DESCRIPTIONS_PER_EPISODE:
            break
    while len(texts) < DESCRIPTIONS_PER_EPISODE:
        texts.append(texts[len(texts) % max(1, len(texts))])
    return texts


# ----------------------------------------------------------------------------- episodes
def _targets_for(kind: str, scene: SceneSpec, twin: SceneSpec | None) -> list[Instance]:
    if kind == "uncommon":
        return [t for t in scene.targets() if t.category not in TARGET_CATEGORIES]
    if kind in ("hidden", "hidden_control"):
        other = {t.id for t in hidden_targets(twin)} if twin is not None else None
        ts = [t for t in hidden_targets(scene) if other is None or t.id in other]
        return sorted(ts, key=lambda t: t.id)
    if kind.endswith("_distractors"):  # only categories that got their distractor
        return [scene.targets(c)[0] for c in TARGET_CATEGORIES if len(scene.targets(c)) > 1]
    return [scene.targets(c)[0] for c in TARGET_CATEGORIES if scene.targets(c)]


def _per_target(n: int) -> list[int]:
    if n == 0:
        return []
    return [EPISODES_PER_SCENE // n + (1 if i < EPISODES_PER_SCENE % n else 0) for i in range(n)]


def scene_episodes(base_id: str, split: str) -> tuple[list[dict], dict[str, int]]:
    """Episodes of one scene for one language split, and the rejection counts."""
    _, kind = parse_lang_split(split)
    variant = SCENE_VARIANT[kind]
    scene = get_scene(variant_id(base_id, variant) if variant else base_id)
    twin = None
    if kind in ("hidden", "hidden_control"):
        other = "hidden_control" if kind == "hidden" else "hidden"
        twin = get_scene(variant_id(base_id, other))
    hidden_scene = scene if kind != "hidden_control" else twin
    preset, geom, follower, lattice = checking_tools(scene)
    rejected = new_rejections() | {"not_unique": 0, "not_hidden": 0}
    targets = _targets_for(kind, scene, twin)
    if kind in ("hidden", "hidden_control"):
        rejected["not_hidden"] += len(TARGET_CATEGORIES) - len(targets)
    if kind.endswith("_distractors"):
        rejected["no_distractor"] = len(TARGET_CATEGORIES) - len(targets)
    described = []
    for t in targets:
        if kind == "uncommon":
            described.append((t, uncommon_descriptions(t)))
            continue
        # hidden_control reuses the hidden split's clauses and texts (same seed, hidden scene)
        family = kind.removesuffix("_control")
        src = hidden_scene.instance(t.id) if kind == "hidden_control" else t
        desc_rng = np.random.default_rng(
            int(hashlib.sha256(f"{base_id}/{family}/{t.id}".encode()).hexdigest()[:8], 16)
        )
        cl = target_clauses(family, hidden_scene, src, desc_rng)
        if cl is None:
            rejected["not_unique"] += 1
            continue
        described.append((t, [(text, cl) for text in three_texts(cl, desc_rng)]))
    # the scene's 24 episodes go to the targets that could be described (2 each when all 12 can)
    counts = _per_target(len(described))
    out = []
    for k, ((t, pairs), n) in enumerate(zip(described, counts, strict=True)):
        relax = kind == "hidden_control"
        for text, cl in pairs:
            check_description(text, cl, scene, t.id, relax_hidden=relax)
        # hidden and its control draw the same start order, so the pair shares most starts
        seed_key = f"{base_id}/{kind.removesuffix('_control')}/{t.id}"
        t_idx = scene.instance_index(t.id)
        starts = sample_starts(geom, follower, preset, lattice, t_idx, n, seed_key, rejected)
        for j, st in enumerate(starts):
            out.append(
                {
                    "id": f"{base_id}_{kind}_{t.id}_{j:02d}",
                    "scene": scene.scene_id,
                    "split": split,
                    "task": LANGOBJECTNAV,
                    "lang_split": kind,
                    "object_type": t.category,
                    "target_instance_id": t.id,
                    "target_position": [round(float(v), 4) for v in t.position],
                    "description": pairs[0][0],
                    "descriptions": [p[0] for p in pairs],
                    "description_clauses": [normalize_clauses(p[1]) for p in pairs],
                    **st,
                    "_order": (j, k),
                }
            )
    return out, rejected


def check_episode(ep: dict) -> None:
    """Re-check every description of ``ep`` in its scene (raises :class:`DescriptionError`)."""
    scene = get_scene(ep["scene"])
    relax = ep.get("lang_split") == "hidden_control"
    texts, clauses = ep["descriptions"], ep["description_clauses"]
    if len(texts) != len(clauses) or len(texts) < DESCRIPTIONS_PER_EPISODE:
        raise DescriptionError(
            f"episode {ep['id']}: needs {DESCRIPTIONS_PER_EPISODE} descriptions with clauses"
        )
    if ep["description"] != texts[0]:
        raise DescriptionError(f"episode {ep['id']}: description is not the first of descriptions")
    for text, cl in zip(texts, clauses, strict=True):
        check_description(text, cl, scene, ep["target_instance_id"], relax_hidden=relax)


# ----------------------------------------------------------------------------- splits
def _order(episodes: list[dict], scene_ids: list[str]) -> list[dict]:
    """File order: start j of target k of base scene s sorts by (j, (k - s) mod 12, s, k)."""
    scene_pos = {sid: i for i, sid in enumerate(scene_ids)}

    def key(e):
        start, target = e["_order"]
        pos = scene_pos[e["scene"].split("~")[0]]
        return (start, (target - pos) % 12, pos, target)

    ordered = sorted(episodes, key=key)
    for e in ordered:
        e.pop("_order")
    return ordered


def generate_split(split: str, workers: int = 1, progress: bool = True):
    """Episodes of one language split (not ``mini``) in file order and the rejections by reason."""
    scene_split, _ = parse_lang_split(split)
    ids = splits.scene_ids(scene_split)
    results = map_scenes(scene_episodes, [(sid, split) for sid in ids], split, workers, progress)
    eps = _order([e for es, _ in results for e in es], ids)
    for e in eps:
        validate_episode(e)
    return eps, merge_rejections(r for _, r in results)


def generate_all(split_names, root: Path | None = None, workers: int = 1) -> dict:
    root = root or data_root()
    task_dir = root / LANGOBJECTNAV
    made: dict[str, list[dict]] = {}
    for split in split_names:
        if split == "mini":
            continue
        t0 = time.time()
        eps, rej = generate_split(split, workers=workers)
        made[split] = eps
        _write(task_dir, split, eps, rej, time.time() - t0)
    if "mini" in split_names:
        mini = []
        for s in LANG_SPLITS:
            src = made.get(s) or load_split(s, LANGOBJECTNAV, root).episodes
            mini += [dict(e, split="mini") for e in src[:MINI_PER_SPLIT]]
        _write(task_dir, "mini", mini, {}, 0.0)
    return json.loads((task_dir / "manifest.json").read_text())


def _write(task_dir: Path, split: str, eps, rej, seconds: float) -> None:
    """Write one split and its manifest entry; the manifest is re-read first, so generating other
    splits in another process at the same time does not lose their entries."""
    sha = write_split(task_dir / f"{split}.jsonl.gz", eps)
    path = task_dir / "manifest.json"
    manifest = json.loads(path.read_text()) if path.exists() else {"splits": {}}
    manifest.update(
        {
            "task": LANGOBJECTNAV,
            "generator_version": GENERATOR_VERSION,
            "episodes_per_scene": EPISODES_PER_SCENE,
            "descriptions_per_episode": DESCRIPTIONS_PER_EPISODE,
        }
    )
    manifest["splits"][split] = {
        "episodes": len(eps),
        "scenes": len({e["scene"] for e in eps}),
        "targets": len({(e["scene"], e["target_instance_id"]) for e in eps}),
        "rejected": rej,
        "sha256": sha,
        "seconds": round(seconds, 1),
    }
    manifest["splits"] = dict(sorted(manifest["splits"].items()))
    write_manifest(path, manifest)
    print(
        f"[datasets] {LANGOBJECTNAV}/{split}: {len(eps)} episodes, rejected {rej}, sha256 {sha[:12]}",
        file=sys.stderr,
    )


def verify(split_names, root: Path | None = None) -> list[str]:
    """Re-load every split and compare its hash and count with the manifest; returns the problems."""
    return verify_splits(LANGOBJECTNAV, split_names, root)
