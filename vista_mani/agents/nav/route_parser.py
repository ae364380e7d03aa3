"""Route-instruction parsers: R2R text -> ordered :class:`~.sub_instructions.SubInstruction` list.

Two implementations of one :class:`RouteParser` protocol (:func:`make_route_parser` by name):

* ``learned`` (default, :class:`LearnedRouteParser`): a small tagger learned from TRAIN instructions
  (``vista-mani train route-parser``, weights ``data/models/route_parser.pt`` + card ``.json``).
  Words (train vocabulary, UNK otherwise) + hashed character 3-grams -> a BiLSTM (torch's CPU
  LSTM kernel is ~3x faster than its GRU at this size: < 2 ms per instruction) -> four per-token
  heads: clause tags (BIO over the kinds, O for joiners), slot tags (ROOM / LM spans), the
  direction of a turn clause and the side of a pass clause. Clauses and slots are the most
  probable legal BIO sequences (Viterbi); spans give rooms and landmarks (the landmark in the
  text's own case), summed token probabilities give direction and side. It leans on no phrasing
  table: unseen verbs are UNK (word dropout in training), so structure, room / landmark words and
  left / right carry it.
* ``rules`` (:class:`RulesRouteParser`): a BASELINE of hand-written keyword rules for the
  project's own train-time grammar (its verbs and joiners); it has no notion of other phrasings.

``parse`` never raises on odd text: no clause it can ground gives ``[]``, or a single ``stop`` at
the last landmark-looking span when there is one.
"""

from __future__ import annotations

import json
import math
import re
import zlib
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol

import torch
from torch import nn

from vista_mani.agents.nav.sub_instructions import DIRECTIONS, KINDS, SubInstruction
from vista_mani.agents.weights_file import loading, read_weights_blob
from vista_mani.paths import model_file

WEIGHTS_FORMAT = "vista-mani-route-parser"
WEIGHTS_VERSION = 1
MAX_TOKENS = 256
CLAUSE_TAGS: tuple[str, ...] = ("O",) + tuple(f"{p}-{k}" for k in KINDS for p in "BI")
SLOT_TAGS: tuple[str, ...] = ("O", "B-ROOM", "I-ROOM", "B-LM", "I-LM")
DIR_TAGS: tuple[str, ...] = ("-",) + DIRECTIONS
SIDE_TAGS: tuple[str, ...] = ("-", "left", "right")
PAD, UNK = 0, 1
_TOKEN = re.compile(r"[a-z0-9]+(?:['-][a-z0-9]+)*|[^\sa-z0-9]")


class RouteParserError(RuntimeError):
    """A route parser that cannot be built (missing or corrupt weights, unknown name)."""


class RouteParser(Protocol):
    """Instruction text -> its sub-instructions in order (``[]`` when nothing can be grounded)."""

    name: str

    def parse(self, text: str) -> list[SubInstruction]: ...


def default_weights_path() -> Path:
    return model_file("route_parser.pt")


def tokenize(text: str) -> list[tuple[str, int, int]]:
    """(lower-cased token, start, end) in ``text``: words (inner ' and - kept) and punctuation."""
    return [(m.group(), m.start(), m.end()) for m in _TOKEN.finditer(text.lower())]


@lru_cache(maxsize=65536)
def char_grams(word: str, buckets: int, max_grams: int) -> tuple[int, ...]:
    """Hashed character 3-grams of ``<word>`` as ids 1..buckets (crc32: stable across runs)."""
    w = f"<{word}>"
    grams = [w[i : i + 3] for i in range(max(1, len(w) - 2))][:max_grams]
    return tuple(zlib.crc32(g.encode()) % buckets + 1 for g in grams)


# ----------------------------------------------------------------------------- the tagger
@dataclass(frozen=True)
class TaggerConfig:
    """Network shape (the weights file carries it)."""

    vocab_size: int
    buckets: int = 4096
    max_grams: int = 12
    word_dim: int = 48
    char_dim: int = 32
    hidden: int = 64
    layers: int = 2
    dropout: float = 0.1

    @classmethod
    def from_dict(cls, d: dict) -> TaggerConfig:
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


class RouteTagger(nn.Module):
    """Words + char 3-grams -> BiLSTM -> (clause, slot, direction, side) logits per token."""

    def __init__(self, config: TaggerConfig):
        super().__init__()
        self.config = c = config
        self.words = nn.Embedding(c.vocab_size, c.word_dim, padding_idx=PAD)
        self.grams = nn.Embedding(c.buckets + 1, c.char_dim, padding_idx=0)
        nn.init.zeros_(self.grams.weight)  # unseen 3-grams stay silent rather than random
        self.drop = nn.Dropout(c.dropout)
        self.rnn = nn.LSTM(
            c.word_dim + c.char_dim,
            c.hidden,
            num_layers=c.layers,
            batch_first=True,
            bidirectional=True,
            dropout=c.dropout if c.layers > 1 else 0.0,
        )
        sizes = (len(CLAUSE_TAGS), len(SLOT_TAGS), len(DIR_TAGS), len(SIDE_TAGS))
        self.heads = nn.ModuleList(nn.Linear(2 * c.hidden, k) for k in sizes)

    def forward(
        self, words: torch.Tensor, grams: torch.Tensor, lengths: torch.Tensor
    ) -> list[torch.Tensor]:
        """words (B, T), grams (B, T, G) (0 = none), lengths (B,) -> four (B, T, K) logits."""
        g = self.grams(grams)
        n = (grams > 0).sum(-1, keepdim=True).clamp(min=1)
        x = self.drop(torch.cat([self.words(words), g.sum(2) / n], -1))
        if bool((lengths == words.shape[1]).all()):  # no padding (one instruction): no packing
            h, _ = self.rnn(x)
        else:
            packed = nn.utils.rnn.pack_padded_sequence(
                x, lengths.cpu(), batch_first=True, enforce_sorted=False
            )
            h, _ = self.rnn(packed)
            h, _ = nn.utils.rnn.pad_packed_sequence(
                h, batch_first=True, total_length=words.shape[1]
            )
        h = self.drop(h)
        return [head(h) for head in self.heads]


def featurize(words: list[str], vocab: dict[str, int], c: TaggerConfig):
    """Token strings -> (word ids (T,), gram ids (T, G)) tensors."""
    ids = torch.tensor([vocab.get(w, UNK) for w in words], dtype=torch.long)
    grams = [char_grams(w, c.buckets, c.max_grams) for w in words]
    width = max(1, max((len(x) for x in grams), default=1))
    g = torch.tensor([list(x) + [0] * (width - len(x)) for x in grams], dtype=torch.long)
    return ids, g.reshape(len(words), width)


def save_weights(path, model: RouteTagger, vocab: list[str], meta: dict | None = None) -> int:
    """Write the tagger + vocabulary (ids 2..); returns the file size in bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "config": asdict(model.config),
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "vocab": list(vocab),
        "meta": dict(meta or {}),
    }
    torch.save(blob, path)
    return path.stat().st_size


def load_weights(path) -> tuple[RouteTagger, list[str], dict]:
    """(model in eval mode, vocabulary, meta); RouteParserError names a missing or bad file."""
    blob = read_weights_blob(
        path,
        fmt=WEIGHTS_FORMAT,
        version=WEIGHTS_VERSION,
        what="route parser 'learned'",
        kind="route-parser",
        train_command="vista-mani train route-parser",
        error=RouteParserError,
    )
    with loading(path, "route parser 'learned'", RouteParserError):
        vocab = [str(w) for w in blob["vocab"]]
        config = TaggerConfig.from_dict(blob["config"])
        if config.vocab_size != len(vocab) + 2:
            raise ValueError(f"vocab has {len(vocab)} words, the embedding {config.vocab_size}")
        model = RouteTagger(config)
        model.load_state_dict(blob["state_dict"])
    return model.eval(), vocab, dict(blob.get("meta") or {})


# ----------------------------------------------------------------------------- decoding
@lru_cache(maxsize=8)
def _predecessors(tags: tuple[str, ...]) -> tuple[tuple[int, ...] | None, ...]:
    """Legal BIO moves: I-x only after B-x or I-x (its predecessors); None = after anything."""
    return tuple(
        tuple(i for i, u in enumerate(tags) if u != "O" and u[2:] == t[2:])
        if t.startswith("I-")
        else None
        for t in tags
    )


def bio_spans(probs: torch.Tensor, tags: tuple[str, ...]) -> list[tuple[str, int, int]]:
    """(label, first token, last token + 1) of the most probable legal BIO sequence (Viterbi on
    per-token log-probabilities): a stray I- tag joins or opens a span instead of splitting one.
    Plain Python: for 11 tags it is faster than numpy's per-call overhead."""
    lp = torch.log(probs.double() + 1e-9).tolist()
    pred = _predecessors(tags)
    k = range(len(tags))
    score = [lp[0][j] if pred[j] is None else -math.inf for j in k]
    back: list[list[int]] = [[0] * len(tags)]
    for row in lp[1:]:
        best = max(k, key=score.__getitem__)
        ptr = [best if pred[j] is None else max(pred[j], key=score.__getitem__) for j in k]
        score = [score[ptr[j]] + row[j] for j in k]
        back.append(ptr)
    j = max(k, key=score.__getitem__)
    path = [j]
    for ptr in reversed(back[1:]):
        j = ptr[j]
        path.append(j)
    spans: list[tuple[str, int, int]] = []
    for i, j in enumerate(reversed(path)):
        if tags[j].startswith("B-"):
            spans.append((tags[j][2:], i, i + 1))
        elif tags[j].startswith("I-"):
            spans[-1] = (spans[-1][0], spans[-1][1], i + 1)
    return spans


class LearnedRouteParser:
    """The learned tagger (module docstring); ``weights`` defaults to the shipped file, whose
    ``.json`` card (when present) is kept in :attr:`card`. ``model`` + ``vocab`` (+ ``rooms``) wrap
    a tagger in memory (the trainer's evaluations). Rooms are a closed set, those of the training
    labels (``meta["rooms"]``): a ROOM span outside it falls back to a known room named in the
    clause, and a leave / enter clause without one is dropped."""

    name = "learned"

    def __init__(
        self,
        weights: str | Path | None = None,
        model: RouteTagger | None = None,
        vocab: list[str] | None = None,
        rooms: list[str] | None = None,
    ):
        self.meta: dict[str, Any] = {"rooms": list(rooms or [])}
        self.card: dict[str, Any] = {}
        if model is None:
            path = Path(weights) if weights is not None else default_weights_path()
            model, vocab, self.meta = load_weights(path)
            card = path.with_suffix(".json")
            try:
                self.card = json.loads(card.read_text()) if card.is_file() else {}
            except ValueError as e:
                raise RouteParserError(
                    f"route parser 'learned': bad card {str(card)!r}: {e}"
                ) from e
        self.model = model.eval()
        self.vocab = {w: i + 2 for i, w in enumerate(vocab or [])}
        # longest first, so that a room name inside another one never wins
        self.rooms = sorted(self.meta.get("rooms") or [], key=len, reverse=True)
        self._room_res = [(r, re.compile(rf"\b{re.escape(r)}\b")) for r in self.rooms]

    def _room(self, spans: list[str], clause: str) -> str | None:
        """The room a clause names: its ROOM span when known (any span without a room set)."""
        for span in spans:
            if not self.rooms or span.lower() in self.rooms:
                return span.lower()
        return next((r for r, pat in self._room_res if pat.search(clause.lower())), None)

    @torch.inference_mode()
    def tag(self, text: str):
        """Tokens, their word ids and the per-token probabilities of the four heads."""
        toks = tokenize(text)[:MAX_TOKENS]
        if not toks:
            return toks, None, None
        ids, grams = featurize([w for w, _, _ in toks], self.vocab, self.model.config)
        out = self.model(ids[None], grams[None], torch.tensor([len(toks)]))
        return toks, ids, [o[0].softmax(-1) for o in out]

    def parse(self, text: str) -> list[SubInstruction]:
        if len(text.lower()) != len(text):  # a case mapping that moves offsets: spans from lower
            text = text.lower()
        toks, ids, probs = self.tag(text)
        if probs is None:
            return []
        clause_p, slot_p, dir_p, side_p = probs
        slots = bio_spans(slot_p, SLOT_TAGS)
        lm_spans = [(a, b) for k, a, b in slots if k == "LM"]
        room_spans = [(a, b) for k, a, b in slots if k == "ROOM"]

        def inside(spans, a: int, b: int) -> list[str]:
            return [self._span(text, toks, s, e) for s, e in spans if a <= s < b]

        known = [i > UNK and t[0][0].isalnum() for i, t in zip(ids.tolist(), toks, strict=True)]
        result = []
        for kind, a, b in bio_spans(clause_p, CLAUSE_TAGS):
            if not any(known[a:b]):
                continue  # nothing known in it: no evidence for a clause
            rooms, lms = inside(room_spans, a, b), inside(lm_spans, a, b)
            if kind == "turn":
                d = int(dir_p[a:b, 1:].sum(0).argmax())
                result.append(SubInstruction("turn", direction=DIR_TAGS[1 + d]))
            elif kind in ("leave", "enter"):
                room = self._room(rooms, self._span(text, toks, a, b))
                if room is not None:
                    result.append(SubInstruction(kind, room=room))
            elif lms and kind == "pass":
                s = SIDE_TAGS[int(side_p[a:b].sum(0).argmax())]
                result.append(SubInstruction("pass", landmark=lms[0], side=None if s == "-" else s))
            elif lms:
                room = self._room(rooms[::-1], "") if rooms else None
                result.append(SubInstruction("stop", landmark=lms[0], room=room))
        if not result and lm_spans:
            result.append(SubInstruction("stop", landmark=self._span(text, toks, *lm_spans[-1])))
        return result

    @staticmethod
    def _span(text: str, toks, a: int, b: int) -> str:
        """Tokens a..b-1 in the text's own case ("TV stand"), a sentence's capital undone."""
        s = " ".join(text[toks[a][1] : toks[b - 1][2]].split())
        head = text[: toks[a][1]].rstrip()
        if (not head or head.endswith((".", "!", "?"))) and not s.split()[0].isupper():
            s = s[0].lower() + s[1:]
        return s


# ----------------------------------------------------------------------------- rules baseline
ROOMS: tuple[str, ...] = ("living room", "kitchen", "bedroom", "office", "bathroom")
_ROOM = "(?P<room>" + "|".join(ROOMS) + ")"
# clause boundaries of the train grammar's joiners; "..., which will be on your left" stays whole
_SPLIT = re.compile(r"\s*(?:,\s*and then|,\s*then|\band\b|[.!?;])\s*", re.IGNORECASE)
_RULES: tuple[tuple[str, re.Pattern], ...] = tuple(
    (kind, re.compile(p))
    for kind, p in (
        ("leave", rf"\b(?:leave|exit|out of)\s+the\s+{_ROOM}\b"),
        ("enter", rf"\b(?:enter|into|to)\s+the\s+{_ROOM}\b"),
        ("stop", rf"\b(?:stop|wait|halt)\b.*?\bthe\s+(?P<lm>.+?)(?:\s+in\s+the\s+{_ROOM})?$"),
        (
            "pass",
            r"\b(?:past|pass|by|keep)\s+the\s+(?P<lm>.+?)(?:,?\s*(?:which will be\s+)?"
            r"on\s+your\s+(?P<side>left|right))?$",
        ),
        (
            "turn",
            r"\b(?:turn|take|make|go|face)\b.*?\b(?P<sharp>sharp|hard)?\s*"
            r"(?P<dir>left|right|around|other way)\b",
        ),
    )
)


class RulesRouteParser:
    """BASELINE: keyword rules written for the train grammar (clauses split at its joiners, one
    pattern per kind). It is what a parser that knows only those phrasings gets; nothing learned."""

    name = "rules"

    def parse(self, text: str) -> list[SubInstruction]:
        out = []
        for part in _SPLIT.split(" ".join(text.split())):
            part = part.strip(" ,")
            low = part.lower()  # str.lower keeps offsets for the ASCII text it can match
            for kind, pat in _RULES:
                m = pat.search(low)
                if m is None:
                    continue
                g = m.groupdict()
                if kind == "turn":
                    d = "around" if g["dir"] in ("around", "other way") else g["dir"]
                    if g["sharp"] and d != "around":
                        d = f"sharp {d}"
                    out.append(SubInstruction("turn", direction=d))
                elif kind in ("leave", "enter"):
                    out.append(SubInstruction(kind, room=g["room"]))
                else:
                    lm = part[m.start("lm") : m.end("lm")] if len(low) == len(part) else g["lm"]
                    if kind == "pass":
                        out.append(SubInstruction("pass", landmark=lm, side=g.get("side")))
                    else:
                        out.append(SubInstruction("stop", landmark=lm, room=g.get("room")))
                break
        return out


PARSERS = ("learned", "rules")


def make_route_parser(name: str = "learned", **options: Any) -> RouteParser:
    """A parser by name (:data:`PARSERS`); ``options`` go to its constructor (``weights=PATH``)."""
    if name == "learned":
        return LearnedRouteParser(**options)
    if name == "rules":
        return RulesRouteParser(**options)
    raise RouteParserError(f"route parser {name!r}: unknown (known: {PARSERS})")
