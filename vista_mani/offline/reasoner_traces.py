"""``vista-mani train reasoner``: expert-labelled reasoning traces and a LoRA fine-tune of ``hf``.

Writes ``<out>/pairs_train.jsonl``, ``<out>/pairs_heldout.jsonl``, ``<out>/manifest.json``
(sources, counts, file hashes), ``<out>/{base,lora}`` and ``<out>/metrics.json``; the card
``data/models/reasoner_hf.json``; and, when ``hf`` wins, the shipped model
``data/models/reasoner_hf/{base,lora}``.

Why it is an offline pipeline: the labels use privileged scene geometry (the true navigation grid
and the geodesic distance field to the episode's success region,
:func:`vista_mani.envs.geometry.goal_field`), which the agents package must never import. Nothing
here starts the simulator; the training itself is :mod:`vista_mani.offline.reasoner_lora`.

Pipeline:

1. read finished ``vista`` runs on TRAIN splits (a val/test run is refused: the reasoner would
   be tuned on the episodes it is judged on);
2. for every trace row with a ``reasoning_input`` the expert choice is the candidate whose frontier
   point lies geodesically nearest to the goal (ties: the earlier key). The agent writes
   ``candidates_xy`` in its own start frame (dead reckoning starts at (0, 0), yaw 0), so the points are
   moved into the world frame by the episode's start pose first. A point just off the navigable
   grid (the agent's map inflates obstacles differently) is snapped to the nearest reachable cell
   within :data:`SNAP_M`, adding the snap distance;
3. each decision becomes a (prompt, response) pair: the shared :func:`build_prompt` text and a
   three-stage CoT in the :func:`format_response` format whose answer is the expert's key;
4. pairs are split by episode (every ``--holdout-every``-th episode is held out), a tiny LLaMA is
   built with :func:`build_tiny_llama`, optionally fully trained (``--full-steps``: a random-init base
   gives LoRA little to steer) and then LoRA-tuned with :func:`finetune_lora`;
5. ``hf`` (base + adapter) and ``rules`` are scored on the held-out pairs with
   :func:`evaluate_choices`; the model ships to ``data/models/reasoner_hf/`` only if ``hf`` is more
   accurate than ``rules``. The model card ``data/models/reasoner_hf.json`` is written either way.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import sys
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np

from vista_mani.agents.vista.reasoning.base import (
    STAGES,
    Candidate,
    ReasoningInput,
    build_prompt,
    format_response,
)
from vista_mani.eval.results import atomic_write_text
from vista_mani.offline.files import sha256
from vista_mani.offline.reasoner_lora import (
    build_tiny_llama,
    evaluate_choices,
    finetune_lora,
    train_full,
)
from vista_mani.paths import MODELS_DIR

MODELS = MODELS_DIR
DEFAULT_SHIP = MODELS / "reasoner_hf"
DEFAULT_CARD = MODELS / "reasoner_hf.json"
SNAP_M = 0.5
"""Largest distance (m) a candidate point may be moved to reach a navigable, goal-connected cell."""
MAX_SHIP_BYTES = 10_000_000


class TraceError(ValueError):
    """A run folder, trace row or episode record that cannot be labelled (message says which)."""


# ----------------------------------------------------------------------------- small helpers
def _read_jsonl(path: Path) -> list[dict]:
    rows = []
    for i, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as e:
            raise TraceError(f"{path}:{i}: not valid JSON ({e.msg})") from e
    return rows


def _rel(path: str | Path) -> str:
    """``path`` relative to the working directory when inside it (cards must not name a machine)."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def _dir_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


def reasoning_input_from_dict(data: dict, where: str = "reasoning_input") -> ReasoningInput:
    """Rebuild the agent's :class:`ReasoningInput` from its ``dataclasses.asdict`` form."""
    try:
        cands = tuple(
            Candidate(
                key=str(c["key"]),
                description=str(c["description"]),
                cues=tuple((str(n), float(v)) for n, v in c.get("cues", ())),
            )
            for c in data["candidates"]
        )
        return ReasoningInput(
            instruction=str(data["instruction"]),
            candidates=cands,
            attention=str(data.get("attention", "")),
            depth=str(data.get("depth", "")),
            map=str(data.get("map", "")),
            history=tuple(str(h) for h in data.get("history", ())),
            mode=str(data.get("mode", "static")),
            caption=str(data.get("caption", "")),
        )
    except (KeyError, TypeError, ValueError) as e:
        raise TraceError(f"{where}: malformed reasoning_input ({type(e).__name__}: {e})") from e


def start_frame_to_world(xy, start: tuple[float, float, float]) -> np.ndarray:
    """Agent start-frame points (N, 2) -> world (N, 2) for a start pose (x, y, yaw_deg)."""
    x0, y0, yaw = start
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.stack([x0 + c * p[:, 0] - s * p[:, 1], y0 + s * p[:, 0] + c * p[:, 1]], axis=1)


# ----------------------------------------------------------------------------- geodesics
class GoalDistance:
    """Geodesic distance (m) from world points to one episode's success region (privileged).

    Built from the scene spec alone (scene generator -> :class:`SceneGeometry` -> fast marching),
    with the same preset numbers (agent radius, camera height, success distance) the env scores with.
    """

    def __init__(self, scene_id: str, target_instance_id: str, preset: dict):
        from scipy import ndimage

        from vista_mani.envs.geometry import GRID_RES, goal_field, scene_geometry
        from vista_mani.envs.scenes.catalog import get_scene

        scene = get_scene(scene_id)
        self.geom = scene_geometry(
            scene.to_json(), float(preset["agent_radius"]), float(preset["camera_height"])
        )
        try:
            idx = scene.instance_index(target_instance_id)
        except (KeyError, ValueError) as e:
            raise TraceError(
                f"scene {scene_id!r}: no instance target_instance_id={target_instance_id!r}"
            ) from e
        self.field = goal_field(self.geom, idx, float(preset["success_distance"]))
        finite = np.isfinite(self.field)
        if not finite.any():
            raise TraceError(f"scene {scene_id!r}: {target_instance_id!r} has no reachable goal")
        self._snap_m, self._snap_idx = ndimage.distance_transform_edt(~finite, return_indices=True)
        self._snap_m = self._snap_m * GRID_RES

    def query(self, x: float, y: float) -> tuple[float, str]:
        """(distance, how): how is "grid", "snapped" or "unreachable" (distance inf)."""
        rc = self.geom.frame.to_cell(np.array([x, y]))
        if not self.geom.frame.inside(rc):
            return math.inf, "unreachable"
        r, c = int(rc[0]), int(rc[1])
        dist = float(self.field[r, c])
        if math.isfinite(dist):
            return dist, "grid"
        if self._snap_m[r, c] > SNAP_M:
            return math.inf, "unreachable"
        rr, cc = self._snap_idx[0, r, c], self._snap_idx[1, r, c]
        return float(self.field[rr, cc]) + float(self._snap_m[r, c]), "snapped"

    def __call__(self, x: float, y: float) -> float:
        return self.query(x, y)[0]


def expert_choice(keys: list[str], distances: list[float]) -> str | None:
    """The key of the geodesically nearest candidate (ties: the earlier key); None if none reach."""
    best = None
    for k, dist in zip(keys, distances, strict=True):
        if math.isfinite(dist) and (best is None or dist < best[1]):
            best = (k, dist)
    return best[0] if best else None


# ----------------------------------------------------------------------------- responses
def _side(c: Candidate) -> str:
    desc = c.description
    for s in ("ahead", "left", "right"):
        if f", {s} " in desc:
            return s
    return "there"


def expert_trace(inp: ReasoningInput, choice: str, verify_ratio: float = 0.5) -> dict[str, str]:
    """The three stages for an expert decision, justified from ``choice``'s own cues.

    Why not the ``rules`` reasoner's stage texts: they repeat the caption and the attention summary
    and run past the ``hf`` backend's 96 generated tokens, so the answer would be cut off at run
    time. These say the same things (goal, mode, where the attention is and whether the text
    detector confirms it, as ``rules`` checks with ``verify_ratio``) in about 60 tokens.
    """
    best = next(c for c in inp.candidates if c.key == choice)
    att = max(inp.candidates, key=lambda c: c.cue("attention"))
    unconfirmed = [
        c.key for c in inp.candidates if c.cue("evidence") < verify_ratio * c.cue("attention")
    ]
    why = []
    if best.cue("attention") > 0.05:
        why.append(f"attention {best.cue('attention'):.2f}")
    if best.cue("evidence") > 0.05:
        why.append(f"text evidence {best.cue('evidence'):.2f}")
    cs = best.cue("commonsense")
    if cs != 0:
        why.append(f"commonsense {cs:+.1f}")
    if best.cue("previous") > 0:
        why.append("current route")
    why.append(f"{_side(best)}, {best.cue('distance_m'):.1f} m")
    return {
        STAGES[0]: f"find '{inp.instruction}' ({inp.mode} imagination)",
        STAGES[1]: f"most attention on {att.key} ({att.cue('attention'):.2f}); "
        + (f"unconfirmed {', '.join(unconfirmed)}" if unconfirmed else "all confirmed"),
        STAGES[2]: f"choose {choice}: " + ", ".join(why),
    }


# ----------------------------------------------------------------------------- labelling
def _preset_of(run: Path, summary: dict, ep: dict) -> dict:
    p = (summary.get("provenance") or {}).get("preset")
    if isinstance(p, dict) and {"agent_radius", "camera_height", "success_distance"} <= set(p):
        return p
    from vista_mani.envs.presets import get_preset

    name = ep.get("preset")
    try:
        return get_preset(str(name)).to_dict()
    except KeyError as e:
        raise TraceError(
            f"{run}/episodes.jsonl: episode {ep.get('episode_id')!r} preset={name!r}"
        ) from e


def load_run(run: str | Path) -> tuple[Path, dict, list[dict]]:
    """(run dir, summary, episode records) of a finished TRAIN run; refuses other splits."""
    run = Path(run)
    eps_path, sum_path = run / "episodes.jsonl", run / "summary.json"
    if not eps_path.is_file():
        raise TraceError(f"{run}: no episodes.jsonl (not an eval run folder?)")
    if not sum_path.is_file():
        raise TraceError(f"{run}: no summary.json (the run has not finished)")
    summary = json.loads(sum_path.read_text())
    split = (summary.get("provenance") or {}).get("split")
    episodes = _read_jsonl(eps_path)
    splits = {str(split)} if split is not None else set()
    splits |= {str(e.get("split")) for e in episodes}
    bad = sorted(s for s in splits if not s.startswith("train"))
    if bad:
        raise TraceError(
            f"{run}: split {', '.join(map(repr, bad))}; reasoner traces come from train splits only"
        )
    return run, summary, episodes


def collect_pairs(runs: list[str | Path], progress: bool = False) -> dict:
    """Label every frontier decision of ``runs``; returns pairs, per-episode order and counts."""
    from tqdm import tqdm

    pairs: list[dict] = []
    counts = Counter()
    sources = []
    episode_order: list[str] = []
    loaded = [load_run(r) for r in runs]  # refuse a bad run before any work
    for run, summary, episodes in loaded:
        sources.append(
            {
                "run": str(run),
                "episodes": len(episodes),
                "episodes_sha256": sha256(run / "episodes.jsonl"),
                "summary_sha256": sha256(run / "summary.json"),
                "git_commit": (summary.get("provenance") or {}).get("git_commit"),
                "agent_options": (summary.get("provenance") or {}).get("agent_options"),
            }
        )
        bar = tqdm(episodes, desc=f"label {run.name}", disable=not progress)
        for ep in bar:
            eid = ep.get("episode_id")
            tpath = run / "traces" / f"{eid}.jsonl"
            if ep.get("agent") not in (None, "vista"):
                raise TraceError(f"{run}/episodes.jsonl: episode {eid!r} agent={ep.get('agent')!r}")
            if not tpath.is_file():
                counts["episodes_without_trace"] += 1
                continue
            for field in ("scene", "target_instance_id", "trajectory"):
                if not ep.get(field):
                    raise TraceError(f"{run}/episodes.jsonl: episode {eid!r} has no {field!r}")
            x0, y0, _z, yaw0 = (float(v) for v in ep["trajectory"][0][:4])
            dist = GoalDistance(ep["scene"], ep["target_instance_id"], _preset_of(run, summary, ep))
            episode_order.append(f"{run}::{eid}")
            counts["episodes"] += 1
            for line_no, row in enumerate(_read_jsonl(tpath), 1):
                ri = row.get("reasoning_input")
                if ri is None:
                    continue
                where = f"{tpath}:{line_no}"
                counts["decisions"] += 1
                inp = reasoning_input_from_dict(ri, where)
                xy = row.get("candidates_xy")
                if not isinstance(xy, list) or len(xy) != len(inp.candidates):
                    raise TraceError(
                        f"{where}: candidates_xy has {len(xy) if isinstance(xy, list) else xy!r} "
                        f"points for {len(inp.candidates)} candidates"
                    )
                if len(inp.candidates) < 2:
                    counts["skipped_single_candidate"] += 1
                    continue
                world = start_frame_to_world(xy, (x0, y0, yaw0))
                q = [dist.query(float(x), float(y)) for x, y in world]
                dists = [v for v, _ in q]
                counts.update(f"points_{how}" for _, how in q)
                expert = expert_choice(inp.keys, dists)
                if expert is None:
                    counts["skipped_unreachable"] += 1
                    continue
                pairs.append(
                    {
                        "run": str(run),
                        "episode_id": eid,
                        "t": row.get("t"),
                        "keys": inp.keys,
                        "geodesic_m": {
                            k: (round(v, 4) if math.isfinite(v) else None)
                            for k, v in zip(inp.keys, dists, strict=True)
                        },
                        "expert": expert,
                        "agent_choice": row.get("choice"),
                        "prompt": build_prompt(inp, cot=True),
                        "response": format_response(expert_trace(inp, expert), expert, cot=True),
                        "reasoning_input": asdict(inp),
                    }
                )
    counts["pairs"] = len(pairs)
    return {
        "pairs": pairs,
        "episode_order": episode_order,
        "counts": dict(counts),
        "sources": sources,
    }


def split_by_episode(pairs: list[dict], episode_order: list[str], every: int) -> tuple[list, list]:
    """Every ``every``-th episode (1-based position in run/record order) is held out."""
    if every < 2:
        raise TraceError(f"--holdout-every {every}: must be >= 2")
    held = {e for i, e in enumerate(episode_order) if (i + 1) % every == 0}
    train = [p for p in pairs if f"{p['run']}::{p['episode_id']}" not in held]
    val = [p for p in pairs if f"{p['run']}::{p['episode_id']}" in held]
    return train, val


# ----------------------------------------------------------------------------- training
def _items(pairs: list[dict]) -> list[tuple[ReasoningInput, str]]:
    return [(reasoning_input_from_dict(p["reasoning_input"]), p["expert"]) for p in pairs]


def baselines(train: list[dict], val: list[dict]) -> dict:
    """Reference accuracies: always the first candidate, and always the train majority key."""
    maj = Counter(p["expert"] for p in train).most_common(1)[0][0] if train else "A"
    n = max(1, len(val))
    return {
        "first_candidate": {"key": "A", "accuracy": sum(p["expert"] == "A" for p in val) / n},
        "train_majority": {"key": maj, "accuracy": sum(p["expert"] == maj for p in val) / n},
        "agent_rules_at_run_time": {
            "accuracy": sum(p.get("agent_choice") == p["expert"] for p in val) / n
        },
    }


def train_and_evaluate(
    train: list[dict],
    val: list[dict],
    work: Path,
    full_steps: int = 0,
    full_lr: float = 3e-3,
    lora_steps: int = 200,
    lora_lr: float = 2e-3,
    rank: int = 8,
    batch: int = 4,
    seed: int = 0,
    progress: bool = True,
) -> dict:
    """Build the tiny base in ``work/base``, train it, LoRA to ``work/lora``, score hf vs rules."""
    import torch

    from vista_mani.agents.vista.reasoning.hf import HFReasoner
    from vista_mani.agents.vista.reasoning.rules import RulesReasoner

    if not train or not val:
        raise TraceError(f"need train and held-out pairs; got {len(train)} and {len(val)}")
    torch.manual_seed(seed)
    base, lora = Path(work) / "base", Path(work) / "lora"
    for folder in (base, lora):
        if folder.exists():
            shutil.rmtree(folder)
    t0 = time.time()
    texts = [t for p in train for t in (p["prompt"], p["response"])]
    build_tiny_llama(base, texts, seed=seed)
    examples = [{"prompt": p["prompt"], "response": p["response"]} for p in train]
    full = (
        train_full(examples, base, full_steps, full_lr, seed, batch, progress)
        if full_steps > 0
        else None
    )
    lo = finetune_lora(
        examples, str(base), str(lora), lora_steps, lora_lr, rank, seed, batch, progress
    )
    train_min = (time.time() - t0) / 60
    items = _items(val)
    t1 = time.time()
    hf = evaluate_choices(HFReasoner(path=str(base), lora=str(lora)), items, cot=True)
    rules = evaluate_choices(RulesReasoner(), items, cot=True)
    return {
        "full": full,
        "lora": lo,
        "train_minutes": round(train_min, 3),
        "eval_minutes": round((time.time() - t1) / 60, 3),
        "hf": hf,
        "rules": rules,
        "baselines": baselines(train, val),
        "base": str(base),
        "adapter": str(lora),
    }


# ----------------------------------------------------------------------------- shipping
def ship(base: Path, lora: Path, dest: Path) -> int:
    """Copy base + adapter to ``dest/{base,lora}`` (via a temp folder + rename); returns bytes."""
    size = _dir_bytes(base) + _dir_bytes(lora)
    if size >= MAX_SHIP_BYTES:
        raise TraceError(f"model + adapter are {size / 1e6:.2f} MB; the limit is 10 MB")
    dest = Path(dest)
    tmp = dest.with_name(dest.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    shutil.copytree(base, tmp / "base")
    shutil.copytree(lora, tmp / "lora")
    if dest.exists():
        shutil.rmtree(dest)
    os.replace(tmp, dest)
    return _dir_bytes(dest)


def _command(args: argparse.Namespace) -> str:
    argv = ["--runs", *map(str, args.runs), "--out", str(args.out)]
    for name in "holdout_every full_steps full_lr lora_steps lora_lr rank batch seed".split():
        argv += [f"--{name.replace('_', '-')}", str(getattr(args, name))]
    return "vista-mani train reasoner " + shlex.join(argv)


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument(
        "--runs",
        nargs="+",
        default=["runs/ais_calibration"],
        help="finished vista run folders on train splits",
    )
    p.add_argument("--out", default="runs/reasoner_train", help="pairs, model and metrics go here")
    p.add_argument("--holdout-every", type=int, default=5, help="every N-th episode is held out")
    p.add_argument(
        "--full-steps",
        type=int,
        default=0,
        help="full-model steps before LoRA (0: LoRA on the random base only)",
    )
    p.add_argument("--full-lr", type=float, default=3e-3)
    p.add_argument("--lora-steps", type=int, default=200)
    p.add_argument("--lora-lr", type=float, default=2e-3)
    p.add_argument("--rank", type=int, default=8)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--ship-dir", default=str(DEFAULT_SHIP), help=argparse.SUPPRESS)
    p.add_argument("--card", default=str(DEFAULT_CARD), help=argparse.SUPPRESS)
    p.add_argument("--labels-only", action="store_true", help="write the pairs, train nothing")
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani train reasoner``."""
    import torch

    torch.set_num_threads(max(1, int(args.threads)))
    out = Path(args.out)
    t0 = time.time()
    try:
        data = collect_pairs(args.runs, progress=True)
        train, val = split_by_episode(data["pairs"], data["episode_order"], args.holdout_every)
    except TraceError as e:
        raise SystemExit(f"train reasoner: {e}") from e
    files = {}
    for name, rows in (("pairs_train.jsonl", train), ("pairs_heldout.jsonl", val)):
        atomic_write_text(out / name, "".join(json.dumps(r) + "\n" for r in rows))
        files[name] = {"rows": len(rows), "sha256": sha256(out / name)}
    counts = {
        **data["counts"],
        "train_pairs": len(train),
        "heldout_pairs": len(val),
        "heldout_episodes": len({(p["run"], p["episode_id"]) for p in val}),
    }
    manifest = {
        "schema_version": 1,
        "sources": data["sources"],
        "counts": counts,
        "files": files,
        "expert_key_share": dict(Counter(p["expert"] for p in data["pairs"])),
        "holdout_every": args.holdout_every,
        "label": "candidate whose goal point is geodesically nearest the success region",
        "label_seconds": round(time.time() - t0, 2),
    }
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1))
    print(json.dumps(counts), file=sys.stderr)
    if args.labels_only:
        return 0
    try:
        res = train_and_evaluate(
            train,
            val,
            out,
            full_steps=args.full_steps,
            full_lr=args.full_lr,
            lora_steps=args.lora_steps,
            lora_lr=args.lora_lr,
            rank=args.rank,
            batch=args.batch,
            seed=args.seed,
        )
    except TraceError as e:
        raise SystemExit(f"train reasoner: {e}") from e
    better = res["hf"]["accuracy"] > res["rules"]["accuracy"]
    size = _dir_bytes(Path(res["base"])) + _dir_bytes(Path(res["adapter"]))
    shipped, why = False, "hf is not more accurate than rules on the held-out episodes"
    if better:
        try:
            size = ship(Path(res["base"]), Path(res["adapter"]), Path(args.ship_dir))
            shipped, why = True, "hf is more accurate than rules on the held-out episodes"
        except TraceError as e:
            why = str(e)
    card = {
        "schema_version": 1,
        "model": "tiny LLaMA (hidden 64, 2 layers, byte-level BPE 2048) + LoRA on q/k/v/o, "
        "trained on expert-labelled vista reasoning traces",
        "shipped": shipped,
        "decision": why,
        "path": _rel(Path(args.ship_dir) / "base") if shipped else None,
        "lora": _rel(Path(args.ship_dir) / "lora") if shipped else None,
        "use": (
            "--agent vista --agent-opt reasoner=hf "
            f"--agent-opt reasoner_path={_rel(Path(args.ship_dir) / 'base')} "
            f"--agent-opt reasoner_lora={_rel(Path(args.ship_dir) / 'lora')}"
            if shipped
            else None
        ),
        "bytes": size,
        "data": {**manifest, "out": str(out)},
        "training": {
            "full_pretrain": res["full"],
            "lora": {k: v for k, v in res["lora"].items() if k != "out"},
            "train_minutes": res["train_minutes"],
            "eval_minutes": res["eval_minutes"],
        },
        "metrics_heldout": {"hf": res["hf"], "rules": res["rules"], "baselines": res["baselines"]},
        "command": _command(args),
        "total_minutes": round((time.time() - t0) / 60, 3),
    }
    atomic_write_text(out / "metrics.json", json.dumps(card, indent=1))
    atomic_write_text(Path(args.card), json.dumps(card, indent=1))
    print(json.dumps(card["metrics_heldout"], indent=1))
    print(f"shipped={shipped} ({why}); wrote {args.card}", file=sys.stderr)
    return 0
