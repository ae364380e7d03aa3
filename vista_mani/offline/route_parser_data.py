"""Labelled route instructions for the learned route parser, and their alignment to tokens.

Why a data module: the parser (:mod:`vista_mani.agents.nav.route_parser`) must be *learned* from
train instructions and measured on phrasings it never saw, so the sets are cut here, once:

* ``train``: TRAIN routes of every train apartment except every ``HOLDOUT_EVERY``-th (sorted ids),
  3 instructions per route, phrased from the train table minus the proxy phrasings;
* ``heldout``: the held-out train apartments, same reduced table (unseen scenes, seen phrasing);
* ``proxy``: the held-out train apartments phrased ONLY with the proxy phrasings: a train-only
  stand-in for ``val_unseen_phrasing`` (its verbs and function phrases are absent from ``train``).
  The proxy is fixed by a rule chosen before any training: the last phrasing of each clause kind
  (of each direction for orient / turn) and the last joiner of :data:`PHRASINGS`;
* ``proxy_words`` (:func:`scramble_landmarks` of ``heldout``, made on the fly): landmark
  modifiers replaced by random strings, the train-only stand-in for val's unseen style words.

Val (``val_unseen``, ``val_unseen_phrasing``) is not made here: the R2R data set files carry the
gold ``sub_instructions`` and :mod:`.route_parser_measure` reads them, for measurement only.

Every record is a pseudo R2R episode ``{"id", "scene", "instructions", "sub_instructions"}`` whose
labels keep ``clause`` (the clause's text, used for the alignment). ``encode`` turns one
instruction into per-token tags of the four heads of :class:`~vista_mani.agents.nav.route_parser.
RouteTagger`; a label that cannot be found in its text raises, naming both.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vista_mani.agents.nav import route_parser as rp
from vista_mani.envs.episodes.language import instructions as ins
from vista_mani.envs.episodes.language.routes import scene_routes
from vista_mani.envs.scenes import splits
from vista_mani.envs.scenes.gen.generate import generate_scene
from vista_mani.offline.files import sha256
from vista_mani.offline.heldout import HOLDOUT_EVERY

DEFAULT_OUT = "runs/route_parser_data"
SETS = ("train", "heldout", "proxy")
INSTRUCTIONS = 3
FORMAT = "vista-mani-route-parser-data/1"


class RouteDataError(ValueError):
    """A label that does not align with its instruction (names the text and the label)."""


# ----------------------------------------------------------------------------- phrasing tables
def _last(options):
    return options[-1:]


def _rest(options):
    return options[:-1]


def split_phrasings(table: dict) -> tuple[dict, dict]:
    """(train table without the proxy phrasings, proxy table of only them); see the module doc."""
    train, proxy = {}, {}
    for key, options in table.items():
        if key == "padding":  # the filler of routes with nothing to vary is not a clause
            train[key] = proxy[key] = options
        elif isinstance(options, dict):
            train[key] = {d: _rest(o) for d, o in options.items()}
            proxy[key] = {d: _last(o) for d, o in options.items()}
        else:
            train[key], proxy[key] = _rest(options), _last(options)
    return train, proxy


def heldout_scenes(every: int = HOLDOUT_EVERY) -> list[str]:
    """Every ``every``-th train apartment (sorted ids), as the other trainers hold out."""
    return [s for i, s in enumerate(sorted(splits.scene_ids("train"))) if i % every == 0]


def _records(routes, scene, sid: str, split: str, table: dict | None) -> list[dict]:
    out = []
    for r, route in enumerate(routes):
        got = ins.make_labeled_instructions(
            route, scene, ins.instruction_rng(route), k=INSTRUCTIONS, phrasings=table
        )
        out.append(
            {
                "id": f"{sid}_{split}_{r:03d}",
                "scene": sid,
                "instructions": [t for t, _, _ in got],
                "sub_instructions": [labels for _, _, labels in got],
            }
        )
    return out


def build(out: str | Path = DEFAULT_OUT, progress: bool = True) -> dict:
    """Generate every set (module docstring) into ``out/<set>.jsonl.gz`` + ``manifest.json``."""
    train_t, proxy_t = split_phrasings(ins.PHRASINGS)
    held = set(heldout_scenes())
    sets: dict[str, list[dict]] = {s: [] for s in SETS}
    for sid in tqdm(splits.scene_ids("train"), desc="route parser data", disable=not progress):
        routes, _ = scene_routes("train", sid)
        if not routes:
            continue  # a one-room apartment has no route
        scene = generate_scene(sid)
        if sid in held:
            sets["heldout"] += _records(routes, scene, sid, "heldout", train_t)
            sets["proxy"] += _records(routes, scene, sid, "proxy", proxy_t)
        else:
            sets["train"] += _records(routes, scene, sid, "train", train_t)
    return write_sets(out, sets, sorted(held), proxy_t)


def write_sets(
    out: str | Path, sets: dict[str, list[dict]], holdout: list[str], proxy: dict
) -> dict:
    """``out/<set>.jsonl.gz`` (gzip mtime 0: same records, same bytes) and ``manifest.json``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    for name, recs in sets.items():
        if not recs:
            continue
        path = out / f"{name}.jsonl.gz"
        body = "".join(json.dumps(r, sort_keys=True) + "\n" for r in recs).encode()
        path.write_bytes(gzip.compress(body, mtime=0))
        files[name] = {"episodes": len(recs), "sha256": sha256(path)}
    manifest = {
        "format": FORMAT,
        "holdout_scenes": holdout,
        "proxy_phrasings": proxy,
        "files": files,
        "hash": hashlib.sha256(
            "".join(files[k]["sha256"] for k in sorted(files)).encode()
        ).hexdigest()[:16],
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def load_set(data: str | Path, name: str) -> list[dict]:
    """The records of one set (``FileNotFoundError`` names the file and how to make it)."""
    path = Path(data) / f"{name}.jsonl.gz"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no route-parser set {name!r} (run `vista-mani train route-parser`, which "
            "builds the data first)"
        )
    return [json.loads(line) for line in gzip.decompress(path.read_bytes()).decode().splitlines()]


def scramble_landmarks(records: list[dict], seed: int = 0) -> list[dict]:
    """``records`` with every landmark modifier (a word outside the category names) replaced by
    a random letter string, in text and labels alike: a train-only stand-in for val apartments,
    whose held-out styles bring colour, material and variant words train never has."""
    rng = np.random.default_rng(seed)
    keep = {w for name in ins.CATEGORY_NAMES.values() for w in name.split()}
    letters = list("abcdefghijklmnopqrstuvwxyz")
    out = []
    for r in records:
        texts, subs = [], []
        for text, labels in zip(r["instructions"], r["sub_instructions"], strict=True):
            words = sorted(
                {w for lab in labels if lab.get("landmark") for w in lab["landmark"].split()} - keep
            )
            new = {w: "".join(rng.choice(letters, int(rng.integers(4, 10)))) for w in words}

            def sub(t: str, new=new) -> str:
                return re.sub(r"[A-Za-z][A-Za-z-]*", lambda m: new.get(m.group(), m.group()), t)

            texts.append(sub(text))
            subs.append(
                [
                    dict(lab, landmark=sub(lab["landmark"]), clause=sub(lab["clause"]))
                    if lab.get("landmark")
                    else lab
                    for lab in labels
                ]
            )
        out.append(dict(r, id=f"{r['id']}_words", instructions=texts, sub_instructions=subs))
    return out


# ----------------------------------------------------------------------------- alignment
@dataclass(frozen=True)
class Encoded:
    """One instruction as per-token training targets (indices into the route_parser tag tables)."""

    words: list[str]
    clause: list[int]
    slot: list[int]
    direction: list[int]
    side: list[int]


def _find(hay: str, needle: str, start: int, end: int, text: str, label: dict) -> tuple[int, int]:
    i = hay.find(needle, start, end)
    if i < 0:
        raise RouteDataError(f"label {label!r}: {needle!r} not found in instruction {text!r}")
    return i, i + len(needle)


def encode(text: str, labels: list[dict]) -> Encoded:
    """Align gold labels (with ``clause``) to the tokens of :func:`route_parser.tokenize`.

    Clauses are found left to right in the lower-cased text; slots inside their clause (a stop's
    room after its landmark). Tokens of a clause get B-/I-kind, the rest O (joiners, fillers)."""
    toks = rp.tokenize(text)
    low = text.lower()
    n = len(toks)
    clause, slot = [0] * n, [0] * n
    dirs, sides = [0] * n, [0] * n
    starts = [s for _, s, _ in toks]

    def covered(a: int, b: int) -> list[int]:
        idx = [k for k in range(n) if a <= starts[k] < b]
        if not idx or toks[idx[0]][1] != a or toks[idx[-1]][2] != b:
            raise RouteDataError(f"span {low[a:b]!r} of {text!r} does not fall on token bounds")
        return idx

    cursor = 0
    for lab in labels:
        a, b = _find(low, lab["clause"].lower(), cursor, len(low), text, lab)
        cursor = b
        kind = lab["kind"]
        idx = covered(a, b)
        for j, k in enumerate(idx):
            clause[k] = rp.CLAUSE_TAGS.index(f"{'B' if j == 0 else 'I'}-{kind}")
            if kind == "turn":
                dirs[k] = rp.DIR_TAGS.index(lab["direction"])
            if kind == "pass":
                sides[k] = rp.SIDE_TAGS.index(lab["side"] or "-")
        lm_end = a
        if lab.get("landmark"):
            la, lm_end = _find(low, lab["landmark"].lower(), a, b, text, lab)
            for j, k in enumerate(covered(la, lm_end)):
                slot[k] = rp.SLOT_TAGS.index("B-LM" if j == 0 else "I-LM")
        if lab.get("room"):
            ra = low.rfind(lab["room"].lower(), lm_end, b)
            if ra < 0:
                raise RouteDataError(f"label {lab!r}: room not found in instruction {text!r}")
            for j, k in enumerate(covered(ra, ra + len(lab["room"]))):
                slot[k] = rp.SLOT_TAGS.index("B-ROOM" if j == 0 else "I-ROOM")
    return Encoded([w for w, _, _ in toks], clause, slot, dirs, sides)


def encode_records(records: list[dict]) -> list[Encoded]:
    """Every instruction of every record, in order."""
    return [
        encode(t, labels)
        for r in records
        for t, labels in zip(r["instructions"], r["sub_instructions"], strict=True)
    ]
