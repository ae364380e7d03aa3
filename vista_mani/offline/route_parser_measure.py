"""Measure route parsers against gold sub-instructions, per split.

``measure(parser, episodes)``: ``episodes`` are R2R episode dicts (or the pseudo episodes of
:mod:`.route_parser_data`) with ``instructions`` and ``sub_instructions`` (one label list per
instruction). Reported: exact-sequence accuracy (the whole predicted list equals the gold one),
clause precision / recall / F1 where a predicted clause matches a gold one of the same instruction
when kind and every field are equal (multiset matching, each gold clause used once), the same with
kind only, F1 per kind, and the parse time per instruction.

Splits (:func:`split_episodes`): ``heldout``, ``proxy`` and ``proxy_words`` (held-out TRAIN
apartments: seen phrasing, proxy-unseen phrasing, scrambled landmark words, from
:mod:`.route_parser_data`), ``val_unseen`` and ``val_unseen_phrasing`` (the R2R data set files'
gold ``sub_instructions``). ``python -m vista_mani.offline.route_parser_measure`` re-measures
both parsers and rewrites the card's ``measurements``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

from vista_mani.agents.nav.route_parser import RouteParser, default_weights_path, make_route_parser
from vista_mani.agents.nav.sub_instructions import KINDS, SubInstruction
from vista_mani.envs.episodes.io import EpisodeError, load_split
from vista_mani.offline import route_parser_data as rd

SPLITS = ("heldout", "proxy", "proxy_words", "val_unseen", "val_unseen_phrasing")
EXAMPLES = 3


def _prf(tp: int, n_pred: int, n_gold: int) -> dict:
    p = tp / n_pred if n_pred else 0.0
    r = tp / n_gold if n_gold else 0.0
    return {
        "precision": round(p, 4),
        "recall": round(r, 4),
        "f1": round(2 * p * r / (p + r), 4) if p + r else 0.0,
    }


def _overlap(a: list, b: list) -> int:
    return sum((Counter(a) & Counter(b)).values())


def measure(parser: RouteParser, episodes: list[dict]) -> dict:
    """The measures of the module docstring over every instruction of ``episodes``."""
    n = exact = tp = tp_kind = n_pred = n_gold = 0
    per_kind = {k: [0, 0, 0] for k in KINDS}  # tp, pred, gold (full match)
    wrong: list[dict] = []
    seconds = 0.0
    for ep in episodes:
        for text, labels in zip(ep["instructions"], ep["sub_instructions"], strict=True):
            gold = [SubInstruction.from_dict(d) for d in labels]
            t0 = time.perf_counter()
            pred = parser.parse(text)
            seconds += time.perf_counter() - t0
            n += 1
            exact += pred == gold
            tp += _overlap(pred, gold)
            tp_kind += _overlap([p.kind for p in pred], [g.kind for g in gold])
            n_pred, n_gold = n_pred + len(pred), n_gold + len(gold)
            for k in KINDS:
                pk, gk = [p for p in pred if p.kind == k], [g for g in gold if g.kind == k]
                per_kind[k][0] += _overlap(pk, gk)
                per_kind[k][1] += len(pk)
                per_kind[k][2] += len(gk)
            if pred != gold and len(wrong) < EXAMPLES:
                wrong.append(
                    {
                        "text": text,
                        "gold": [g.describe() for g in gold],
                        "pred": [p.describe() for p in pred],
                    }
                )
    return {
        "instructions": n,
        "exact_sequence": round(exact / n, 4) if n else 0.0,
        "clause": _prf(tp, n_pred, n_gold),
        "clause_kind_only": _prf(tp_kind, n_pred, n_gold),
        "f1_per_kind": {k: _prf(*v)["f1"] for k, v in per_kind.items()},
        "ms_per_instruction": round(1000 * seconds / n, 3) if n else 0.0,
        "examples_wrong": wrong,
    }


def split_episodes(split: str, data: str | Path = rd.DEFAULT_OUT) -> tuple[list[dict], str] | None:
    """(episodes, where they come from) for a split of :data:`SPLITS`; None when it has no gold
    labels (a data set file written before ``sub_instructions`` existed)."""
    if split in ("val_unseen", "val_unseen_phrasing"):
        try:
            eps = load_split(split, task="r2r").episodes
        except EpisodeError:
            return None
        ok = eps and all("sub_instructions" in e for e in eps)
        return (list(eps), f"data set file r2r/{split}") if ok else None
    if split == "proxy_words":
        got = split_episodes("heldout", data)
        return None if got is None else (rd.scramble_landmarks(got[0]), "heldout, scrambled")
    return rd.load_set(data, split), f"route_parser_data/{split}"


def measure_splits(
    parsers: dict[str, RouteParser], data: str | Path = rd.DEFAULT_OUT, splits=SPLITS
) -> dict:
    """``{split: {"source": ..., parser name: measures}}`` for every split that has labels."""
    out = {}
    for split in splits:
        got = split_episodes(split, data)
        if got is None:
            out[split] = {"source": "no labels yet"}
            continue
        eps, source = got
        out[split] = {"source": source, **{n: measure(p, eps) for n, p in parsers.items()}}
    return out


def summary_lines(measurements: dict) -> list[str]:
    """One line per split and parser: exact-sequence accuracy, clause F1, kind-only F1."""
    lines = []
    for split, m in measurements.items():
        for name, r in m.items():
            if isinstance(r, dict):
                lines.append(
                    f"{split:<20} {name:<8} exact {r['exact_sequence']:.3f}  clause F1 "
                    f"{r['clause']['f1']:.3f}  kind F1 {r['clause_kind_only']['f1']:.3f}  "
                    f"{r['ms_per_instruction']:.2f} ms ({r['instructions']} instr.)"
                )
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="measure the route parsers; update the model card")
    p.add_argument("--weights", default=str(default_weights_path()))
    p.add_argument("--data", default=rd.DEFAULT_OUT, help="route_parser_data output folder")
    p.add_argument("--no-card", action="store_true", help="print only, leave the card alone")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    parsers = {
        "learned": make_route_parser("learned", weights=args.weights),
        "rules": make_route_parser("rules"),
    }
    m = measure_splits(parsers, args.data)
    print("\n".join(summary_lines(m)))
    if not args.no_card:
        card_path = Path(args.weights).with_suffix(".json")
        card = json.loads(card_path.read_text()) if card_path.is_file() else {}
        card["measurements"] = m
        card_path.write_text(json.dumps(card, indent=1))
        print(f"wrote measurements into {card_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
