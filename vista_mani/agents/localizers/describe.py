"""Decompose a goal description into clauses and score a closed-set segmenter's instances by them.

Why: one sentence embedding cannot tell "the red mug on the table" from the green mug on the floor;
a closed-set segmenter finds every mug, and the description's parts then pick the instance.

* :func:`parse_description`: a deterministic grammar over the segmenter's :class:`Vocabulary`
  -> :class:`DescriptionQuery`. Case, articles and punctuation are ignored, phrases match longest
  first, unknown words are skipped ("a striped road cone" has no class noun: ``category_hint``
  fills it).
* :func:`describe_frame`: the category's confident pixels split into connected components
  (instances in this frame); each scores the product of one :class:`Check` per clause: 1.0 when it
  holds or this frame cannot judge it ("unknown"), ``DescribeConfig.contradicted`` when the frame
  shows it false. Relevance = class probability x the score of the pixel's component.

The tests mirror ``envs.episodes.language.descriptions.holds`` as far as one frame shows it
(``points``: metric, z up, floor at z = 0, NaN without depth):

* colour: median RGB vs the prototypes (the category's palette if any, :mod:`.colors`) in CIELAB,
  within ``color_margin`` of the nearest; part colours ("with a red frame") are parsed, not scored;
* size (:mod:`.sizes`): largest side of the world-axis 3-D box of the points that pass a range gate
  (as ``size_reference``) / the class's reference, cut
  at the geometric midpoints of the generator's scales 0.8 / 1.0 / 1.22 (0.894, 1.105); a component
  cut by the image border is a lower bound and cannot contradict "large";
* ``on X``: X's pixels at the object's bottom height in its footprint; contradicted only by
  positive evidence (it stands on the floor, or another class is its support); ``on floor``: bottom
  within ``floor_tol`` of z = 0;
* ``near X``: X's pixels within ``near_m`` (NEAR_M, horizontal, from the object's centre);
  contradicted when X is in view and all beyond ``near_m + near_margin``;
* ``under X`` (X above the footprint), ``inside X`` (centre in an X component's box, below its
  top): when not seen they take ``near X``'s verdict, as the hidden-control split reads them;
* an anchor out of view is "unknown", never proof of absence; rooms are always "unknown": the
  vocabulary has room nouns but nothing that tells a room from pixels.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from vista_mani.agents.localizers.colors import (
    ColorTable,
    check_rgb_table,
    judge_color,
)
from vista_mani.agents.localizers.sizes import SIZE_LABELS, judge_size, size_extent

SUPPORTED_RELATIONS: tuple[str, ...] = ("on", "near", "in", "under", "inside")
_ARTICLES = frozenset({"the", "a", "an"})
_TOKEN = re.compile(r"[a-z0-9]+(?:['-][a-z0-9]+)*")
_MAX_ANCHOR_MODIFIERS = 2  # unknown words allowed between a relation phrase and its anchor noun
_WORD_TABLES = ("nouns", "sizes", "relations", "rooms")


def tokens(text: str) -> tuple[str, ...]:
    """Lower-case word tokens without articles; "green-coloured" -> "green" (the colour form)."""
    text = re.sub(r"-colou?red\b", " ", text.lower())
    return tuple(
        t for t in _TOKEN.findall(text) if t not in _ARTICLES and t not in ("coloured", "colored")
    )


def _lexicon(entries: Mapping[str, Sequence[str]], what: str) -> dict[tuple[str, ...], str]:
    out: dict[tuple[str, ...], str] = {}
    for key, words in entries.items():
        for w in words:
            tok = tokens(w)
            if not tok:
                raise ValueError(f"vocabulary {what}[{key!r}]: {w!r} has no words")
            if out.get(tok, key) != key:
                raise ValueError(f"vocabulary {what}: {w!r} names both {out[tok]!r} and {key!r}")
            out[tok] = key
    return out


def _longest(seq: tuple[str, ...], i: int, lex: Mapping[tuple[str, ...], str], max_len: int):
    """(key, length) of the longest lexicon entry starting at ``seq[i]``, or (None, 0)."""
    for n in range(min(max_len, len(seq) - i), 0, -1):
        key = lex.get(seq[i : i + n])
        if key is not None:
            return key, n
    return None, 0


class _Lex(NamedTuple):
    """Token-tuple lexicons derived from a :class:`Vocabulary`."""

    nouns: dict  # class nouns -> class
    anchors: dict  # class nouns, room nouns and "floor" -> anchor
    colors: dict
    sizes: dict
    phrases: tuple  # (prefix tokens, relation, fixed anchor or None), longest first
    max_len: int
    pooled: ColorTable  # the colour prototypes over all objects
    palettes: dict  # category -> ColorTable of its own colours (``category_colors``)


@dataclass(frozen=True, eq=False)
class Vocabulary:
    """The segmenter's language tables (its weights' ``VOCABULARY``), see :meth:`from_dict`."""

    classes: tuple[str, ...]
    nouns: Mapping[str, tuple[str, ...]]
    colors: Mapping[str, tuple[float, float, float]]
    sizes: Mapping[str, tuple[str, ...]]
    size_reference: Mapping[str, float]
    relations: Mapping[str, tuple[str, ...]]
    rooms: Mapping[str, tuple[str, ...]]
    category_colors: Mapping[str, Mapping[str, tuple[float, float, float]]] = field(
        default_factory=dict
    )
    lex: _Lex = field(init=False, repr=False)

    @classmethod
    def from_dict(cls, d: Mapping) -> Vocabulary:
        """Build from the ``VOCABULARY`` dict; every error names the key and the offending value.

        ``size_reference`` values may be a number or a list of box sides (the largest side is used).
        Relation keys are :data:`SUPPORTED_RELATIONS` plus ``<rel>_floor`` for fixed phrases without
        ``{x}`` ("down on the floor" -> ``("on", "floor")``). Optional: ``category_colors``.
        """
        for key in ("classes", "nouns", "colors", "sizes", "size_reference", "relations", "rooms"):
            if key not in d:
                raise ValueError(f"vocabulary: missing key {key!r} (has {sorted(d)})")
        classes = tuple(str(c) for c in d["classes"])
        if not classes or len(set(classes)) != len(classes):
            raise ValueError(f"vocabulary classes: empty or repeated: {classes}")
        for what in ("nouns", "size_reference"):
            if bad := [c for c in d[what] if c not in classes]:
                raise ValueError(f"vocabulary {what}: {bad} not in classes")
        colors = check_rgb_table(d["colors"], "vocabulary colors")
        cat_colors = {
            str(c): check_rgb_table(t, f"vocabulary category_colors[{c!r}]")
            for c, t in d.get("category_colors", {}).items()
        }
        if bad := [c for c in cat_colors if c not in classes]:
            raise ValueError(f"vocabulary category_colors: {bad} not in classes")
        if bad := [s for s in d["sizes"] if s not in SIZE_LABELS]:
            raise ValueError(f"vocabulary sizes: {bad} not in {SIZE_LABELS}")
        ref = {c: float(np.max(np.asarray(v, float))) for c, v in d["size_reference"].items()}
        if bad := [c for c, x in ref.items() if not (np.isfinite(x) and x > 0)]:
            raise ValueError(f"vocabulary size_reference: {bad} have no positive extent")
        for rel, tpls in d["relations"].items():
            if rel.removesuffix("_floor") not in SUPPORTED_RELATIONS:
                raise ValueError(f"vocabulary relations: {rel!r} not in {SUPPORTED_RELATIONS}")
            want = (0, False) if rel.endswith("_floor") else (1, True)
            if bad := [t for t in tpls if (t.count("{x}"), t.endswith("{x}")) != want]:
                raise ValueError(f"vocabulary relations[{rel!r}]: {bad} misplace '{{x}}'")
        tup = {k: {str(a): tuple(map(str, b)) for a, b in d[k].items()} for k in _WORD_TABLES}
        return cls(classes, colors=colors, size_reference=ref, category_colors=cat_colors, **tup)

    def __post_init__(self) -> None:
        nouns, rooms = _lexicon(self.nouns, "nouns"), _lexicon(self.rooms, "rooms")
        if clash := sorted(" ".join(k) for k in set(nouns) & set(rooms)):
            raise ValueError(f"vocabulary: {clash} are both class nouns and room nouns")
        phrases = []
        for rel, tpls in self.relations.items():
            for t in tpls:
                fixed = "floor" if rel.endswith("_floor") else None
                prefix = tokens(t.replace("{x}", ""))
                if not prefix:
                    raise ValueError(f"vocabulary relations[{rel!r}]: {t!r} has no words")
                phrases.append((prefix, rel.removesuffix("_floor"), fixed))
        pooled = ColorTable.from_rgb(self.colors)
        palettes = {c: ColorTable.from_rgb(t) for c, t in self.category_colors.items() if t}
        colors = _lexicon({c: (c,) for c in self.colors}, "colors")
        sizes = _lexicon(self.sizes, "sizes")
        max_len = max(len(k) for lx in (nouns, rooms, colors, sizes, {(): 0}) for k in lx)
        anchors = {**nouns, **rooms, ("floor",): "floor"}
        phrases.sort(key=lambda ph: -len(ph[0]))
        lex = _Lex(
            nouns,
            anchors,
            colors,
            sizes,
            tuple(phrases),
            max(max_len, 1),
            pooled,
            palettes,
        )
        object.__setattr__(self, "lex", lex)


@dataclass(frozen=True)
class DescriptionQuery:
    """What a description says about its object. ``category`` is None when no class noun was found
    and no hint was given: callers must handle it (score_description refuses it).

    ``relations``: (relation, anchor) in text order; anchor: a class name, ``"floor"`` or a room.
    ``part_colors``: (colour, part words) named on a part ("with a red frame"); parsed, not scored.
    """

    category: str | None
    color: str | None = None
    size: str | None = None
    relations: tuple[tuple[str, str], ...] = ()
    part_colors: tuple[tuple[str, str], ...] = ()

    def as_clauses(self) -> dict:
        """The data sets' ``description_clauses`` form, for comparison."""
        return {
            "category": self.category,
            "color": self.color,
            "size": self.size,
            "relations": [list(r) for r in self.relations],
        }


def _relation_at(toks: tuple[str, ...], i: int, vocab: Vocabulary):
    """(relation, anchor, end) of the longest relation phrase + anchor at ``toks[i]``, or None."""
    best = None
    for prefix, rel, fixed in vocab.lex.phrases:
        n = len(prefix)
        if toks[i : i + n] != prefix:
            continue
        if fixed is not None:
            cand = (rel, fixed, i + n)
        else:
            cand = None
            for skip in range(_MAX_ANCHOR_MODIFIERS + 1):
                anchor, m = _longest(toks, i + n + skip, vocab.lex.anchors, vocab.lex.max_len)
                if anchor is not None:
                    cand = (rel, anchor, i + n + skip + m)
                    break
        if cand is not None and (best is None or cand[2] > best[2]):
            best = cand
    if best is None:
        return None
    rel, anchor, end = best
    # "in the dresser" means inside it; "inside the kitchen" means in the room
    if rel == "in" and anchor in vocab.classes:
        rel = "inside"
    elif rel == "inside" and anchor in vocab.rooms:
        rel = "in"
    return rel, anchor, end


def _find(toks: tuple[str, ...], lex, max_len: int, stop: int):
    """(key, position, length) of the first ``lex`` entry in ``toks[:stop]``, or (None, -1, 0)."""
    for i in range(stop):
        key, n = _longest(toks[:stop], i, lex, max_len)
        if key is not None:
            return key, i, n
    return None, -1, 0


def parse_description(
    text: str | None, vocab: Vocabulary, category_hint: str | None = None
) -> DescriptionQuery:
    """Clauses of ``text`` in the vocabulary's grammar; returns what parsed, never raises on text.

    The head noun is the first class noun before any "with" (a compound such as "desk globe" takes
    its last noun); colour and size come from the words before it or from "that/which is <colour>"
    after it; relation phrases follow anywhere. ``category_hint`` (a class name, e.g.
    ``TaskSpec.target_category``) fills a missing category; a parsed category wins over it.
    """
    if category_hint is not None and category_hint not in vocab.classes:
        raise ValueError(f"parse_description: category_hint {category_hint!r} is not a class")
    toks = tokens(text or "")
    relations: list[tuple[str, str]] = []
    head_end, i = len(toks), 0
    while i < len(toks):
        found = _relation_at(toks, i, vocab)
        if found is None:
            i += 1
            continue
        head_end = min(head_end, i)
        relations.append(found[:2])
        i = found[2]
    head = toks[:head_end]
    with_at = head.index("with") if "with" in head else len(head)
    L = vocab.lex.max_len
    category, pos, n = _find(head, vocab.lex.nouns, L, with_at)
    while category is not None:  # compound nouns: the head is the last one ("desk globe")
        nxt, m = _longest(head[:with_at], pos + n, vocab.lex.nouns, L)
        if nxt is None:
            break
        category, pos, n = nxt, pos + n, m
    stops = [k for k, t in enumerate(head) if t in ("that", "which", "of")]
    pre_end = pos if category is not None else min([with_at, *stops])
    color = _find(head, vocab.lex.colors, L, pre_end)[0]
    size = _find(head, vocab.lex.sizes, L, pre_end)[0]
    post = pos + n if category is not None else pre_end
    if head[post : post + 2] in (("that", "is"), ("which", "is")):
        k = post + 2
        while k < with_at:
            c, m = _longest(head, k, vocab.lex.colors, L)
            s, m2 = _longest(head, k, vocab.lex.sizes, L)
            if c is None and s is None and head[k] != "and":
                break
            color = color or c
            size = size or s
            k += max(m, m2, 1)
    part_colors = []
    k = with_at + 1
    while k < len(head):
        c, m = _longest(head, k, vocab.lex.colors, L)
        if c is None:
            k += 1
            continue
        end = k + m
        while end < len(head) and head[end] not in ("and", "with"):
            end += 1
        part_colors.append((c, " ".join(head[k + m : end])))
        k = end
    if category is None:
        category = category_hint
    return DescriptionQuery(category, color, size, tuple(relations), tuple(part_colors))


# ----------------------------------------------------------------------------- scoring
@dataclass(frozen=True)
class DescribeConfig:
    """Thresholds of :func:`describe_frame` (metres, CIE76 dE, pixels): documented choices, not
    fitted; the semantic localizer's calibration may override them."""

    prob_threshold: float = 0.5  # a pixel belongs to a class's confident part
    halo_px: int = 2  # pixels around a component take its score (the soft edge of its probability)
    contradicted: float = 0.1  # the factor of a clause the frame shows false
    color_margin: float = 8.0  # dE over the nearest prototype that still counts as the named colour
    size_scales: tuple[float, float, float] = (0.8, 1.0, 1.22)  # nominal small/medium/large scales
    robust_pct: float = 5.0  # percentile trimmed at each end of a component's 3-D points
    size_depth_gate: float = 0.6  # x size reference: range gate of the size box (.sizes; 0 = off)
    size_slack: int = 1  # size words this many steps from the seen one are "unknown" (.sizes)
    min_points: int = 10  # 3-D points a component needs before size/relations are judged
    min_anchor_px: int = 10  # an anchor class is in view with at least this many 3-D pixels
    min_support_px: int = 5  # pixels that make a support / covering surface
    support_gap: float = 0.05  # |z - object bottom| of a support surface
    footprint_margin: float = 0.1  # horizontal margin of the object's footprint for on/under
    floor_tol: float = 0.05  # an object's bottom this close to z = 0 stands on the floor
    above_floor: float = 0.15  # ... and this far above it does not
    near_m: float = 1.0  # the ``near`` distance of the data sets' NEAR_M
    near_margin: float = 0.5  # visible X parts beyond near_m + this contradict "near X"
    under_max: float = 1.5  # height above the object's top searched for a covering X
    inside_margin: float = 0.1  # horizontal margin of X's box for "inside X"
    background_class: str = "background"


@dataclass(frozen=True)
class Check:
    """One clause judged on one component: status "holds" / "unknown" / "contradicted"."""

    clause: str
    status: str
    score: float
    detail: str


@dataclass(frozen=True)
class ComponentScore:
    """One instance candidate in the frame and why it was kept or suppressed."""

    label: int  # 1-based component id in this frame
    pixels: int
    bbox: tuple[int, int, int, int]  # row0, col0, row1, col1 (exclusive)
    mean_prob: float
    median_rgb: tuple[int, int, int]
    score: float
    checks: tuple[Check, ...]


@dataclass(frozen=True)
class DescriptionScore:
    """What :func:`describe_frame` returns: the map and the per-component breakdown."""

    relevance: np.ndarray  # (H, W) float32 in [0, 1]
    components: tuple[ComponentScore, ...]


class _Frame:
    """Per-call arrays shared by the components' checks (anchor pixels computed once, lazily); flat
    coordinate columns, where a NaN point fails every comparison (no gather of valid pixels)."""

    def __init__(self, probs, classes, points, labels, cfg: DescribeConfig):
        self.probs, self.classes, self.cfg, self.labels = probs, list(classes), cfg, labels
        self.index = {c: i for i, c in enumerate(self.classes)}
        self.xyz = [np.ascontiguousarray(points[..., i]).ravel() for i in range(3)]
        self.own = labels.ravel()  # component id of each pixel (0: none)
        self._anchor: dict[str, tuple] = {}
        self.boxes: dict[tuple[str, int], list] = {}  # (anchor, own component if same class)

    def _take(self, mask: np.ndarray):
        ids = np.flatnonzero(mask & np.isfinite(self.xyz[2]))
        return np.stack([c[ids] for c in self.xyz], axis=1), ids

    def anchor(self, name: str, category: str, own: int):
        """(points (N, 3), flat ids) of anchor pixels with depth, minus the object's own pixels."""
        if name == category:
            return self._take((self.own > 0) & (self.own != own))
        if name not in self._anchor:
            self._anchor[name] = self._take(
                self.probs[self.index[name]].ravel() >= self.cfg.prob_threshold
            )
        return self._anchor[name]


def _check(clause, status, cfg, detail) -> Check:
    return Check(clause, status, cfg.contradicted if status == "contradicted" else 1.0, detail)


def _color_check(color: str, category: str, med_rgb: np.ndarray, vocab: Vocabulary, cfg) -> Check:
    palette = vocab.lex.palettes.get(category)
    status, detail = judge_color(color, med_rgb, vocab.lex.pooled, palette, cfg.color_margin)
    return _check(f"color {color}", status, cfg, detail)


def _size_check(size, category, pts, cut, vocab: Vocabulary, cfg) -> Check:
    clause, ref = f"size {size}", vocab.size_reference.get(category)
    if ref is None or pts is None:
        why = "no size reference" if ref is None else "too few 3-D points"
        return _check(clause, "unknown", cfg, why)
    extent = size_extent(pts, ref, cfg.robust_pct, cfg.size_depth_gate)
    if extent is None:
        return _check(clause, "unknown", cfg, "too few 3-D points after the range gate")
    status, detail = judge_size(size, extent, ref, cut, cfg.size_scales, cfg.size_slack)
    return _check(clause, status, cfg, detail)


def _near(anchor_pts, centre, cfg):
    """("holds" / "contradicted" / "unknown", distance) of "near" against visible anchor points."""
    if len(anchor_pts) < cfg.min_anchor_px:
        return "unknown", float("nan")
    dist = float(np.min(np.hypot(anchor_pts[:, 0] - centre[0], anchor_pts[:, 1] - centre[1])))
    if dist < cfg.near_m:
        return "holds", dist
    return ("contradicted" if dist > cfg.near_m + cfg.near_margin else "unknown"), dist


def _in_foot(x, y, lo, hi, m):
    """Points whose (x, y) lie in the object's horizontal box grown by ``m``."""
    return (x >= lo[0] - m) & (x <= hi[0] + m) & (y >= lo[1] - m) & (y <= hi[1] + m)


def _relation_check(rel, anchor, comp, frame: _Frame, category, vocab, cfg) -> Check:
    clause = f"{rel} {anchor}"
    box, bottom_cut, label = comp["box"], comp["bottom_cut"], comp["label"]
    if anchor in vocab.rooms:
        return _check(clause, "unknown", cfg, "rooms are not judged from pixels")
    if box is None:
        return _check(clause, "unknown", cfg, "too few 3-D points")
    lo, hi = box
    on_floor = lo[2] < cfg.floor_tol
    if anchor == "floor":
        if rel != "on":
            return _check(clause, "unknown", cfg, "only 'on the floor' is judged")
        status = "holds" if on_floor else "unknown"
        if not on_floor and lo[2] > cfg.above_floor and not bottom_cut:
            status = "contradicted"
        return _check(clause, status, cfg, f"bottom z {lo[2]:.2f} m")
    if anchor not in frame.index:
        return _check(clause, "unknown", cfg, "anchor is not a segmenter class")
    apts, aids = frame.anchor(anchor, category, label)
    if len(apts) < cfg.min_anchor_px:
        return _check(clause, "unknown", cfg, f"{anchor} not in view")
    m = cfg.footprint_margin
    centre = (lo + hi) / 2.0
    if rel == "on":
        if on_floor:
            return _check(clause, "contradicted", cfg, f"on the floor (bottom z {lo[2]:.2f} m)")
        gap = cfg.support_gap
        band = lambda x, y, z: _in_foot(x, y, lo, hi, m) & (np.abs(z - lo[2]) <= gap)  # noqa: E731
        n_x = int(band(apts[:, 0], apts[:, 1], apts[:, 2]).sum())
        if n_x >= cfg.min_support_px:
            return _check(clause, "holds", cfg, f"{n_x} {anchor} pixels at its bottom")
        ids = np.flatnonzero(band(*frame.xyz) & (frame.own != label))
        cls = frame.probs.reshape(len(frame.classes), -1)[:, ids].argmax(axis=0)
        skip = [frame.index.get(cfg.background_class, -1), frame.index[category]]
        counts = np.bincount(cls[~np.isin(cls, skip)], minlength=len(frame.classes))
        if counts.max(initial=0) >= cfg.min_support_px:
            other = frame.classes[int(counts.argmax())]
            return _check(clause, "contradicted", cfg, f"supported by {other}")
        return _check(clause, "unknown", cfg, "its support is not in view")
    near, dist = _near(apts, centre, cfg)
    ndet = f"{anchor} {dist:.2f} m away"
    if rel == "near":
        return _check(clause, near, cfg, ndet)
    if rel == "under":
        z = apts[:, 2]
        above = _in_foot(apts[:, 0], apts[:, 1], lo, hi, m) & (z > hi[2])
        n_x = int((above & (z <= hi[2] + cfg.under_max)).sum())
        if n_x >= cfg.min_support_px:
            return _check(clause, "holds", cfg, f"{n_x} {anchor} pixels above it")
    if rel == "inside":
        key = (anchor, label if anchor == category else 0)
        if key not in frame.boxes:
            frame.boxes[key] = _boxes(apts, aids, frame.labels.shape, cfg)
        if _inside(frame.boxes[key], centre, hi[2], cfg):
            return _check(clause, "holds", cfg, f"within a {anchor}'s box, below its top")
    if rel in ("under", "inside"):  # not seen: an object under / inside X is near X
        status = "contradicted" if near == "contradicted" else "unknown"
        return _check(clause, status, cfg, f"not seen {rel} it; {ndet}")
    return _check(clause, "unknown", cfg, f"relation {rel!r} has no 3-D test")


def _boxes(apts, aids, shape, cfg) -> list[tuple[np.ndarray, np.ndarray]]:
    """Trimmed 3-D boxes of the connected image components of one anchor class."""
    mask = np.zeros(shape[0] * shape[1], bool)
    mask[aids] = True
    lab, n = ndimage.label(mask.reshape(shape), structure=np.ones((3, 3), bool))
    comp = lab.ravel()[aids]
    out = []
    for k in range(1, n + 1):
        p = apts[comp == k]
        if len(p) >= cfg.min_anchor_px:
            lo_hi = np.percentile(p, [cfg.robust_pct, 100 - cfg.robust_pct], axis=0)
            out.append((lo_hi[0], lo_hi[1]))
    return out


def _inside(boxes, centre, top, cfg) -> bool:
    """Whether the object's centre is in one X component's box (+ margin), its top below X's."""
    m = cfg.inside_margin
    for plo, phi in boxes:
        inx = plo[0] - m <= centre[0] <= phi[0] + m and plo[1] - m <= centre[1] <= phi[1] + m
        if inx and top < phi[2] and centre[2] > plo[2]:
            return True
    return False


def describe_frame(
    query: DescriptionQuery,
    probs: np.ndarray,
    classes: Sequence[str],
    rgb: np.ndarray,
    points: np.ndarray,
    vocab: Vocabulary,
    config: DescribeConfig | None = None,
) -> DescriptionScore:
    """Relevance map of ``query`` in one frame and the per-component breakdown (see the module doc).

    ``probs`` (K, H, W) softmax over ``classes``; ``rgb`` (H, W, 3) uint8; ``points`` (H, W, 3)
    metric, z up, NaN without depth.
    """
    cfg = config or DescribeConfig()
    probs = np.asarray(probs)
    hw = probs.shape[1:]
    for bad, msg in (
        (probs.ndim != 3 or len(probs) != len(classes), f"probs {probs.shape} is not (K, H, W)"),
        (rgb.shape != (*hw, 3) or rgb.dtype != np.uint8, f"rgb {rgb.shape} {rgb.dtype}"),
        (points.shape != (*hw, 3), f"points {points.shape} is not (H, W, 3)"),
        (query.category is None, "query.category is None (parse with a category_hint)"),
        (query.category not in classes, f"category {query.category!r} is not a class"),
    ):
        if bad:
            raise ValueError(f"describe_frame: {msg} (probs {probs.shape}, {len(classes)} classes)")
    cat = query.category
    p = np.asarray(probs[list(classes).index(cat)], np.float32)
    labels, n = ndimage.label(p >= cfg.prob_threshold, structure=np.ones((3, 3), bool))
    frame = _Frame(probs, classes, points, labels, cfg) if query.relations else None
    q = cfg.robust_pct
    comps = []
    lut = np.ones(n + 1, np.float32)
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        m = labels[sl] == k
        med = np.median(rgb[sl][m], axis=0)
        pts = points[sl][m]
        pts = pts[np.isfinite(pts).all(axis=1)]
        box = None
        if query.relations and len(pts) >= cfg.min_points:  # size takes the points (.sizes)
            lo_hi = np.percentile(pts, [q, 100 - q], axis=0).astype(np.float64)
            box = (lo_hi[0], lo_hi[1])
        r0, r1, c0, c1 = sl[0].start, sl[0].stop, sl[1].start, sl[1].stop
        cut = r0 == 0 or c0 == 0 or r1 == hw[0] or c1 == hw[1]
        info = {"box": box, "bottom_cut": r1 == hw[0], "label": k}
        checks = []
        if query.color is not None:
            checks.append(_color_check(query.color, cat, med, vocab, cfg))
        if query.size is not None:
            enough = pts if len(pts) >= cfg.min_points else None
            checks.append(_size_check(query.size, cat, enough, cut, vocab, cfg))
        checks += [_relation_check(r, a, info, frame, cat, vocab, cfg) for r, a in query.relations]
        checks = tuple(checks)
        score = float(np.prod([c.score for c in checks])) if checks else 1.0
        lut[k] = score
        med_t, mean = tuple(int(round(v)) for v in med), float(p[sl][m].mean())
        comps.append(ComponentScore(k, int(m.sum()), (r0, c0, r1, c1), mean, med_t, score, checks))
    if cfg.halo_px > 0 and n:
        grown = ndimage.grey_dilation(labels, size=(2 * cfg.halo_px + 1,) * 2)
        labels = np.where(labels > 0, labels, grown)
    rel = np.clip(p * lut[labels], 0.0, 1.0, dtype=np.float32)
    return DescriptionScore(rel, tuple(comps))


def score_description(
    query: DescriptionQuery,
    probs: np.ndarray,
    classes: Sequence[str],
    rgb: np.ndarray,
    points: np.ndarray,
    vocab: Vocabulary,
    config: DescribeConfig | None = None,
) -> np.ndarray:
    """(H, W) float32 relevance in [0, 1]: :func:`describe_frame`'s map without the breakdown."""
    return describe_frame(query, probs, classes, rgb, points, vocab, config).relevance
