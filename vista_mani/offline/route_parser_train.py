"""``vista-mani train route-parser``: train the learned route-instruction parser.

Writes ``data/models/route_parser.pt`` and its card ``route_parser.json`` (config, data hash,
training history, the measurements of both parsers on every split). The data
(:mod:`.route_parser_data`) are built first when ``--data`` has none (about 4 minutes).
``--resume`` continues ``<work>/checkpoint.pt`` bit-exactly.

Training: summed cross-entropy of the four heads of :class:`~vista_mani.agents.nav.route_parser.
RouteTagger` (the direction head on turn-clause tokens only, the side head on pass-clause tokens
only), Adam with the shared warm-up + cosine schedule (:class:`.train_loop.TrainLoop`).
**Word dropout**, so unseen verbs and function words do not break it: a word outside the slots
(the direction words excepted) becomes UNK with ``word_dropout``, all of a clause's at once with
``clause_dropout`` (an unseen phrasing changes every function word of it), a slot word with
``slot_dropout`` (val apartments have colour and variant words train never has); a dropped word
takes the character 3-grams of a random string with ``gram_dropout``; random words are inserted
and function words deleted (:func:`perturb`). ``garbage_frac`` of each batch are random letter
strings tagged O, so text with nothing known parses to nothing. The rooms of the labels are kept
with the weights (the parser's closed room set).

Selection on TRAIN only: every ``eval_every`` steps the mean clause F1 on ``heldout`` (held-out
train apartments), ``proxy`` (the same apartments, phrasings absent from training) and
``proxy_words`` (the same, landmark modifiers scrambled) drives early stopping and picks the
shipped step (:func:`selection_metric`). Val is only measured, at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from vista_mani.agents.nav import route_parser as rp
from vista_mani.offline import route_parser_data as rd
from vista_mani.offline import route_parser_measure as rm
from vista_mani.offline.files import portable_path
from vista_mani.offline.train_loop import TrainLoop, start_run

KEEP_WORDS = frozenset({"left", "right", "around", "sharp", "hard"})
"""The words of a direction value: dropping them would teach a turn's direction from nothing."""
IGNORE = -100


@dataclass(frozen=True)
class TrainConfig:
    """Training run settings (defaults: a few minutes on 1 CPU thread)."""

    data: str = rd.DEFAULT_OUT
    out: str = str(rp.default_weights_path())
    work: str = "runs/route_parser_train"
    seed: int = 0
    steps: int = 1500
    batch: int = 32
    lr: float = 3e-3
    warmup: int = 100
    eval_every: int = 150
    patience: int = 5
    time_limit_min: float = 10.0
    stop_at: int = 0
    threads: int = 1
    min_count: int = 2
    word_dropout: float = 0.3
    slot_dropout: float = 0.25
    gram_dropout: float = 0.5
    clause_dropout: float = 0.15
    garbage_frac: float = 0.05
    insert_prob: float = 0.5
    max_insert: int = 3
    comma_prob: float = 0.3
    delete_prob: float = 0.3
    word_dim: int = 48
    char_dim: int = 32
    hidden: int = 64
    layers: int = 2
    dropout: float = 0.1
    measure_val: bool = True
    """False: the card measures the held-out train splits only (tests, quick runs)."""


def build_vocab(samples: list[rd.Encoded], min_count: int) -> list[str]:
    """Words seen at least ``min_count`` times in training (sorted: ids do not depend on order)."""
    counts = Counter(w for s in samples for w in s.words)
    return sorted(w for w, c in counts.items() if c >= min_count)


def garbage(rng: np.random.Generator) -> rd.Encoded:
    """A random string of letter 'words' and punctuation, every token O."""
    letters = np.array(list("abcdefghijklmnopqrstuvwxyz"))
    words = []
    for _ in range(int(rng.integers(1, 25))):
        if rng.random() < 0.15:
            words.append(str(rng.choice([".", ",", "!", "?", ";"])))
        else:
            words.append("".join(rng.choice(letters, int(rng.integers(1, 10)))))
    z = [0] * len(words)
    return rd.Encoded(words, z, z, z, z)


def _random_word(rng: np.random.Generator) -> str:
    return "".join(rng.choice(list("abcdefghijklmnopqrstuvwxyz"), int(rng.integers(2, 9))))


def perturb(s: rd.Encoded, rng: np.random.Generator, cfg: TrainConfig) -> rd.Encoded:
    """Insert random words (up to ``max_insert`` at ``insert_prob``, led by a comma at
    ``comma_prob``) and delete one function word (``delete_prob``): unseen phrasings have function
    phrases of other lengths and places."""
    cols = [list(s.words), list(s.clause), list(s.slot), list(s.direction), list(s.side)]
    at = int(rng.integers(1, len(cols[0]) + 1))
    in_slot = at < len(cols[0]) and rp.SLOT_TAGS[cols[2][at]].startswith("I-")
    if rng.random() < cfg.insert_prob and not in_slot:  # never split a room or landmark
        inside = at < len(cols[0]) and rp.CLAUSE_TAGS[cols[1][at]].startswith("I-")
        new = [_random_word(rng) for _ in range(int(rng.integers(1, cfg.max_insert + 1)))]
        if rng.random() < cfg.comma_prob:
            new[-1] = ","  # read as the text goes on: a comma, then the new words
        for word in new:
            # inside a clause a new word joins it (I-, its direction and side), else it is O
            row = [word, cols[1][at] if inside else 0, 0]
            row += [cols[3][at], cols[4][at]] if inside else [0, 0]
            for c, v in zip(cols, row, strict=True):
                c.insert(at, v)
    if rng.random() < cfg.delete_prob:
        ok = [
            i
            for i in range(len(cols[0]))
            if cols[2][i] == 0
            and cols[0][i] not in KEEP_WORDS
            and not rp.CLAUSE_TAGS[cols[1][i]].startswith("B-")
        ]
        if ok and len(cols[0]) > 2:
            i = ok[int(rng.integers(len(ok)))]
            for c in cols:
                del c[i]
    return rd.Encoded(*cols)


def collate(
    batch: list[rd.Encoded],
    vocab: dict[str, int],
    c: rp.TaggerConfig,
    rng: np.random.Generator | None,
    cfg: TrainConfig,
):
    """Padded tensors; with ``rng``, word / gram dropout (module docstring)."""
    t = max(len(s.words) for s in batch)
    feats = [rp.featurize(s.words, vocab, c) for s in batch]
    g = c.max_grams  # room for any word's 3-grams (the random strings' too)
    words = torch.zeros(len(batch), t, dtype=torch.long)
    grams = torch.zeros(len(batch), t, g, dtype=torch.long)
    tags = [torch.full((len(batch), t), IGNORE, dtype=torch.long) for _ in range(4)]
    for b, (s, (ids, gr)) in enumerate(zip(batch, feats, strict=True)):
        n = len(s.words)
        if rng is not None:
            is_slot = np.array(s.slot) > 0
            p = np.where(is_slot, cfg.slot_dropout, cfg.word_dropout)
            keep = np.array([w in KEEP_WORDS or not w[0].isalnum() for w in s.words])
            # a whole clause's phrasing unseen at once: every non-slot word of it dropped
            clause_id = np.cumsum([rp.CLAUSE_TAGS[x].startswith("B-") for x in s.clause])
            whole = rng.random(int(clause_id[-1]) + 1) < cfg.clause_dropout
            in_clause = np.array(s.clause) > 0
            drop = ((rng.random(n) < p) | (whole[clause_id] & in_clause & ~is_slot)) & ~keep
            chars = drop & (rng.random(n) < cfg.gram_dropout)
            ids = ids.clone()
            ids[torch.from_numpy(drop)] = rp.UNK
            if chars.any():  # an unseen word has 3-grams of its own: those of a random string
                fake = [_random_word(rng) for _ in range(int(chars.sum()))]
                _, fg = rp.featurize(fake, vocab, c)
                width = max(gr.shape[1], fg.shape[1])
                gr = F.pad(gr, (0, width - gr.shape[1]))
                gr[torch.from_numpy(chars)] = F.pad(fg, (0, width - fg.shape[1]))
        words[b, :n], grams[b, :n, : gr.shape[1]] = ids, gr
        kinds = np.array([rp.CLAUSE_TAGS[x].split("-")[-1] for x in s.clause])
        tags[0][b, :n] = torch.tensor(s.clause)
        tags[1][b, :n] = torch.tensor(s.slot)
        tags[2][b, :n] = torch.from_numpy(np.where(kinds == "turn", s.direction, IGNORE))
        tags[3][b, :n] = torch.from_numpy(np.where(kinds == "pass", s.side, IGNORE))
    lengths = torch.tensor([len(s.words) for s in batch])
    return words, grams, lengths, tags


def loss_fn(logits: list[torch.Tensor], tags: list[torch.Tensor]) -> torch.Tensor:
    total = torch.zeros(())
    for lg, tg in zip(logits, tags, strict=True):
        if (tg != IGNORE).any():
            total = total + F.cross_entropy(
                lg.reshape(-1, lg.shape[-1]), tg.reshape(-1), ignore_index=IGNORE
            )
    return total


def selection_metric(parser: rp.LearnedRouteParser, sets: dict[str, list[dict]]) -> dict:
    """Clause F1 and exact-sequence accuracy per held-out train set; ``mean`` (the early-stop
    metric) is the mean clause F1: exact sequences hinge on a single clause (one proxy phrasing
    with no direction word, "face the other way", swings them by a fifth between evaluations)."""
    out: dict[str, float] = {}
    for k, v in sets.items():
        m = rm.measure(parser, v)
        out[f"f1_{k}"], out[f"exact_{k}"] = m["clause"]["f1"], m["exact_sequence"]
    out["mean"] = float(np.mean([out[f"f1_{k}"] for k in sets]))
    return out


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> dict:
    """Build the data if needed, train, select on held-out train, ship weights + card."""
    rng, work = start_run(cfg)
    data = Path(cfg.data)
    if not (data / "manifest.json").is_file():
        rd.build(data, progress=progress)
    manifest = json.loads((data / "manifest.json").read_text())
    train_recs = rd.load_set(data, "train")
    samples = rd.encode_records(train_recs)
    select = {k: rm.split_episodes(k, data)[0] for k in ("heldout", "proxy", "proxy_words")}
    vocab_list = build_vocab(samples, cfg.min_count)
    vocab = {w: i + 2 for i, w in enumerate(vocab_list)}
    rooms = sorted(
        {
            lab["room"]
            for r in train_recs
            for ls in r["sub_instructions"]
            for lab in ls
            if lab.get("room")
        }
    )
    mcfg = rp.TaggerConfig(
        vocab_size=len(vocab_list) + 2,
        word_dim=cfg.word_dim,
        char_dim=cfg.char_dim,
        hidden=cfg.hidden,
        layers=cfg.layers,
        dropout=cfg.dropout,
    )
    model = rp.RouteTagger(mcfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    loop = TrainLoop(cfg, work, model, opt, rng, higher_is_better=True)
    loop.start("train route-parser", resume=resume, progress=progress)
    n_garbage = int(round(cfg.garbage_frac * cfg.batch))
    while loop.running:
        model.train()
        k = cfg.batch - n_garbage
        idx = rng.choice(len(samples), size=k, replace=len(samples) < k)
        batch = [perturb(samples[int(i)], rng, cfg) for i in idx]
        batch += [garbage(rng) for _ in range(n_garbage)]
        words, grams, lengths, tags = collate(batch, vocab, mcfg, rng, cfg)
        loop.set_lr()
        loss = loss_fn(model(words, grams, lengths), tags)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        lv = float(loss.detach())
        if loop.step_done(lv, loss=f"{np.mean(loop.losses[-49:] + [lv]):.3f}"):
            parser = rp.LearnedRouteParser(model=model, vocab=vocab_list, rooms=rooms)
            m = selection_metric(parser, select)
            model.train()
            loop.record(m["mean"], **{k: round(v, 4) for k, v in m.items()})
            print(f"\nstep {loop.step}: held-out train {m}", file=sys.stderr)
    done = loop.finish()
    model.eval()
    meta = {"data_hash": manifest["hash"], "rooms": rooms}
    meta.update(steps=done["steps"], best_step=done["best_step"])
    size = rp.save_weights(cfg.out, model, vocab_list, meta)
    parsers = {"learned": rp.LearnedRouteParser(cfg.out), "rules": rp.RulesRouteParser()}
    splits = rm.SPLITS if cfg.measure_val else ("heldout", "proxy", "proxy_words")
    measurements = rm.measure_splits(parsers, data, splits)
    card = {
        "model": "learned route-instruction parser: words + char 3-grams -> BiLSTM -> clause / "
        "slot / direction / side tags (vista_mani.agents.nav.route_parser)",
        "weights": portable_path(cfg.out),
        "weights_bytes": size,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "vocabulary": len(vocab_list),
        "model_config": asdict(mcfg),
        "train_config": {**asdict(cfg), "out": portable_path(cfg.out)},
        "data": {
            "dir": str(cfg.data),
            "data_hash": manifest["hash"],
            "files": manifest["files"],
            "holdout_scenes": manifest["holdout_scenes"],
            "proxy_phrasings": manifest["proxy_phrasings"],
            "train_instructions": len(samples),
        },
        "selection": "mean clause F1 on held-out train apartments (heldout), their proxy-unseen "
        "phrasing (proxy) and scrambled landmark words (proxy_words); val only measured",
        **done,
        "measurements": measurements,
    }
    Path(cfg.out).with_suffix(".json").write_text(json.dumps(card, indent=1))
    print(f"weights {cfg.out} ({size / 1e6:.2f} MB)")
    print("\n".join(rm.summary_lines(measurements)))
    return card


# ----------------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    d = TrainConfig()
    p.add_argument("--data", default=d.data, help="route-parser data folder (built if empty)")
    p.add_argument("--out", default=d.out, help="weights file (card written beside it)")
    p.add_argument("--work", default=d.work, help="checkpoint folder")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--word-dropout", type=float, default=d.word_dropout)
    p.add_argument("--slot-dropout", type=float, default=d.slot_dropout)
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--patience", type=int, default=d.patience)
    p.add_argument("--time-limit-min", type=float, default=d.time_limit_min, help="0: none")
    p.add_argument("--stop-at", type=int, default=d.stop_at, help="replay a time-limited run")
    p.add_argument("--threads", type=int, default=d.threads)
    p.add_argument("--resume", action="store_true", help="continue <work>/checkpoint.pt")
    p.add_argument("--no-progress", action="store_true")
    return p


def cli(args: argparse.Namespace) -> int:
    """``vista-mani train route-parser``."""
    for name in ("word_dropout", "slot_dropout"):
        v = getattr(args, name)
        if not 0.0 <= v < 1.0:
            raise SystemExit(f"--{name.replace('_', '-')}: must be in [0, 1), got {v}")
    cfg = replace(
        TrainConfig(),
        **{k: getattr(args, k) for k in TrainConfig.__dataclass_fields__ if hasattr(args, k)},
    )
    train(cfg, resume=args.resume, progress=not args.no_progress)
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli(
        add_arguments(argparse.ArgumentParser(description=__doc__.splitlines()[0])).parse_args(argv)
    )


if __name__ == "__main__":
    raise SystemExit(main())
