"""Description decomposition: the parser against the data sets' clauses, the scorer on synthetic
frames."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from vista_mani.agents.localizers.colors import srgb_to_lab
from vista_mani.agents.localizers.describe import (
    DescribeConfig,
    DescriptionQuery,
    Vocabulary,
    describe_frame,
    parse_description,
    score_description,
)
from vista_mani.agents.localizers.sizes import judge_size, size_extent
from vista_mani.envs.episodes.language.descriptions import (
    CATEGORY_NOUNS,
    FURNITURE_NOUNS,
    RELATION_PHRASES,
    ROOM_NOUNS,
    SIZE_WORDS,
    normalize_clauses,
    uncommon_nouns,
)
from vista_mani.envs.scenes.assets.objects import COLOR_PALETTES
from vista_mani.envs.scenes.assets.uncommon import UNCOMMON_PALETTES
from vista_mani.paths import DATASETS_DIR

VAL_SPLITS = (
    "appearance",
    "appearance_distractors",
    "hidden",
    "hidden_control",
    "spatial",
    "spatial_distractors",
)


def _vocab_dict() -> dict:
    """The VOCABULARY format from the envs tables (colour prototypes: palette sRGB, unrendered)."""
    nouns: dict[str, list[str]] = {"background": []}
    nouns.update({c: list(v) for c, v in CATEGORY_NOUNS.items()})
    nouns.update({c: [n] for c, n in uncommon_nouns().items()})
    nouns.update({c: list(v) for c, v in FURNITURE_NOUNS.items()})
    acc: dict[str, list] = {}
    for pal in (*COLOR_PALETTES.values(), *UNCOMMON_PALETTES.values()):
        for word, rgb in pal.items():
            acc.setdefault(word, []).append(rgb)
    colors = {w: [round(255 * float(x), 1) for x in np.mean(v, axis=0)] for w, v in acc.items()}
    return {
        "classes": list(nouns),
        "nouns": nouns,
        "colors": colors,
        "sizes": {k: list(v) for k, v in SIZE_WORDS.items()},
        "size_reference": {"Mug": 0.1, "Apple": [0.08, 0.08, 0.09]},
        "relations": {k: list(v) for k, v in RELATION_PHRASES.items()},
        "rooms": {k: list(v) for k, v in ROOM_NOUNS.items()},
    }


@pytest.fixture(scope="module")
def vocab() -> Vocabulary:
    return Vocabulary.from_dict(_vocab_dict())


def _episodes(split: str):
    with gzip.open(DATASETS_DIR / "langobjectnav" / f"{split}.jsonl.gz", "rt") as f:
        for line in f:
            yield json.loads(line)


# ----------------------------------------------------------------------------- parsing
def test_parse_real_descriptions_of_each_family(vocab):
    """The first episodes of each split cover colour forms, sizes, on/near/under/inside/in/floor."""
    seen = set()
    for split in (*VAL_SPLITS, "uncommon"):
        for ep in list(_episodes(split))[:40]:
            for text, cl in zip(ep["descriptions"], ep["description_clauses"], strict=True):
                q = parse_description(text, vocab, category_hint=ep["object_type"])
                want = normalize_clauses(cl)
                got = q.as_clauses()
                if want["color"] is None and got["color"] is not None:  # "a red fire extinguisher"
                    assert got["color"] in text
                    got["color"] = None
                if want["color"] is not None and got["color"] is None:  # "with a gold frame"
                    assert q.part_colors and q.part_colors[0][0] == want["color"], text
                    got["color"] = want["color"]
                assert got == want, text
                seen.update(r for r, _ in q.relations)
                seen.update(k for k in ("color", "size") if want[k])
    assert seen >= {"on", "near", "under", "inside", "in", "color", "size"}


def test_parse_agreement_on_val(vocab):
    """Strict agreement on the six generated-grammar val splits; on `uncommon` the only differences
    are a colour the fixed text states ("a yellow rubber duck") or one named on a part."""
    for split in VAL_SPLITS:
        for ep in _episodes(split):
            for text, cl in zip(ep["descriptions"], ep["description_clauses"], strict=True):
                assert parse_description(text, vocab).as_clauses() == normalize_clauses(cl), text
    agree = total = 0
    for ep in _episodes("uncommon"):
        for text, cl in zip(ep["descriptions"], ep["description_clauses"], strict=True):
            q = parse_description(text, vocab, category_hint=ep["object_type"])
            got, want = q.as_clauses(), normalize_clauses(cl)
            total += 1
            if got == want:
                agree += 1
                continue
            assert {k for k in got if got[k] != want[k]} == {"color"}, text
            assert got["color"] in text.split() or want["color"] == q.part_colors[0][0], text
    assert total == 1080 and agree >= 900


def test_parse_plain_noun_hint_case_and_unknown_words(vocab):
    assert parse_description("mug", vocab) == DescriptionQuery("Mug")
    assert parse_description("The Coffee MUG.", vocab) == DescriptionQuery("Mug")
    q = parse_description("The shiny RED-coloured mug, sitting on a wooden Table!", vocab)
    assert (q.category, q.color, q.relations) == ("Mug", "red", (("on", "table"),))
    q = parse_description("the small red apple", vocab)
    assert (q.category, q.color, q.size) == ("Apple", "red", "small")
    q = parse_description("the mug in the kitchen", vocab)
    assert q.relations == (("in", "kitchen"),)
    q = parse_description("the vase in the dresser", vocab)  # a piece of furniture: inside it
    assert q.relations == (("inside", "dresser"),)
    assert parse_description("a toy bath duck", vocab).category is None
    assert parse_description("a toy bath duck", vocab, "RubberDuck").category == "RubberDuck"
    assert parse_description("", vocab, "Mug") == DescriptionQuery("Mug")
    assert parse_description("a desk globe of the Earth", vocab).category == "Globe"
    q = parse_description("an hourglass with a dark red frame", vocab)
    assert (q.color, q.part_colors) == (None, (("dark red", "frame"),))
    assert parse_description("a globe on a tilted stand", vocab) == DescriptionQuery("Globe")
    with pytest.raises(ValueError, match="Unicorn"):
        parse_description("mug", vocab, category_hint="Unicorn")


def test_vocabulary_errors_name_the_field():
    d = _vocab_dict()
    del d["rooms"]
    with pytest.raises(ValueError, match="'rooms'"):
        Vocabulary.from_dict(d)
    d = _vocab_dict()
    d["nouns"]["Vase"] = ["vase", "mug"]
    with pytest.raises(ValueError, match="'mug' names both"):
        Vocabulary.from_dict(d)
    d = _vocab_dict()
    d["colors"]["red"] = [300, 0, 0]
    with pytest.raises(ValueError, match=r"colors\['red'\]"):
        Vocabulary.from_dict(d)
    d = _vocab_dict()
    d["relations"]["on"] = ["{x} on top"]
    with pytest.raises(ValueError, match=r"relations\['on'\]"):
        Vocabulary.from_dict(d)


# ----------------------------------------------------------------------------- synthetic frames
H, W = 60, 100


class Frame:
    """A hand-built frame: class probabilities, colours and 3-D points per pixel region."""

    def __init__(self, vocab: Vocabulary):
        self.classes = list(vocab.classes)
        self.probs = np.zeros((len(self.classes), H, W), np.float32)
        self.probs[0] = 1.0
        self.rgb = np.full((H, W, 3), 128, np.uint8)
        self.points = np.full((H, W, 3), np.nan, np.float32)

    def put(self, cls, rows, cols, rgb, x0, y0, z0, dx=0.0, dy=0.0, dz=0.0):
        """Region (rows, cols) of class ``cls``; its points start at (x0, y0, z0) and step by
        dx per column, dy per row and -dz per row (rows grow downwards)."""
        r, c = np.mgrid[rows, cols]
        r0, c0 = rows.start, cols.start
        self.probs[:, rows, cols] = 0.0
        self.probs[self.classes.index(cls), rows, cols] = 0.9
        self.probs[0, rows, cols] = 0.1
        self.rgb[rows, cols] = rgb
        pts = np.stack([x0 + dx * (c - c0), y0 + dy * (r - r0), z0 - dz * (r - r0)], -1)
        self.points[rows, cols] = pts

    def score(self, text, vocab, **cfg):
        q = parse_description(text, vocab)
        return describe_frame(
            q, self.probs, self.classes, self.rgb, self.points, vocab, DescribeConfig(**cfg)
        )


def _mug(f, rows, cols, rgb, x0, z_top, size=0.1, y=2.0):
    """A vertical mug face ``size`` m wide and tall whose bottom is at z_top - size."""
    n_r, n_c = rows.stop - rows.start, cols.stop - cols.start
    f.put("Mug", rows, cols, rgb, x0, y, z_top, dx=size / (n_c - 1), dz=size / (n_r - 1))


RED, GREEN = (200, 25, 25), (60, 150, 60)


def _two_mugs(vocab, table=True):
    """Mug A (red) on a table top at z = 0.7; mug B (green) on the floor 3 m away."""
    f = Frame(vocab)
    if table:
        f.put("table", slice(30, 37), slice(0, 45), (120, 90, 60), 0.0, 1.9, 0.7, dx=0.02, dy=0.03)
    _mug(f, slice(20, 30), slice(10, 18), RED, 0.2, 0.8)
    _mug(f, slice(45, 55), slice(70, 78), GREEN, 3.2, 0.1)
    return f


def _by_colour(res):
    return {c.median_rgb: c for c in res.components}


def test_colour_keeps_the_named_instance(vocab):
    f = _two_mugs(vocab)
    res = f.score("the red mug", vocab)
    comps = _by_colour(res)
    assert comps[RED].score == 1.0 and comps[GREEN].score == pytest.approx(0.1)
    assert comps[GREEN].checks[0].status == "contradicted"
    assert res.relevance.dtype == np.float32 and res.relevance.shape == (H, W)
    assert res.relevance[25, 14] == pytest.approx(0.9)
    assert res.relevance[50, 74] == pytest.approx(0.09)
    res = f.score("the mug that is green", vocab)
    assert _by_colour(res)[RED].score < 0.2 and _by_colour(res)[GREEN].score == 1.0


def test_on_table_keeps_the_supported_instance(vocab):
    res = _two_mugs(vocab).score("the mug on the table", vocab)
    comps = _by_colour(res)
    assert comps[RED].checks[0].status == "holds"
    assert comps[GREEN].checks[0].status == "contradicted"  # it stands on the floor
    res = _two_mugs(vocab).score("the mug down on the floor", vocab)
    assert _by_colour(res)[RED].score < 0.2 and _by_colour(res)[GREEN].score == 1.0
    f = _two_mugs(vocab, table=False)  # mug A stands on a desk; a table is in view elsewhere
    f.put("desk", slice(30, 37), slice(0, 45), (90, 60, 40), 0.0, 1.9, 0.7, dx=0.02, dy=0.03)
    f.put("table", slice(40, 50), slice(85, 100), (120, 90, 60), 5.0, 1.9, 0.7, dx=0.02, dy=0.03)
    check = _by_colour(f.score("the mug on the table", vocab))[RED].checks[0]
    assert (check.status, check.detail) == ("contradicted", "supported by desk")


def test_anchor_out_of_view_is_neutral(vocab):
    res = _two_mugs(vocab).score("the mug next to the vase", vocab)
    assert all(c.score == 1.0 and c.checks[0].status == "unknown" for c in res.components)
    # the table is out of view: the elevated mug's support is unknown, not disproved
    res = _two_mugs(vocab, table=False).score("the mug on the table", vocab)
    assert _by_colour(res)[RED].checks[0].status == "unknown"
    res = _two_mugs(vocab).score("the mug in the kitchen", vocab)
    assert all(c.score == 1.0 for c in res.components)


def test_near_in_view_decides(vocab):
    f = _two_mugs(vocab)
    f.put("Vase", slice(18, 30), slice(22, 28), (40, 40, 160), 0.6, 2.0, 0.85, dx=0.02, dz=0.012)
    comps = _by_colour(f.score("the mug beside the vase", vocab))
    assert comps[RED].checks[0].status == "holds"
    assert comps[GREEN].checks[0].status == "contradicted"


def test_under_and_inside(vocab):
    f = Frame(vocab)
    f.put("table", slice(5, 15), slice(0, 40), (120, 90, 60), 0.0, 1.8, 0.7, dx=0.02, dy=0.04)
    _mug(f, slice(40, 50), slice(10, 18), RED, 0.3, 0.1)  # on the floor below the table top
    _mug(f, slice(40, 50), slice(80, 88), GREEN, 4.0, 0.1)  # far from any table
    comps = _by_colour(f.score("the mug hidden under the table", vocab))
    assert comps[RED].checks[0].status == "holds"
    assert comps[GREEN].checks[0].status == "contradicted"  # not even near a table
    f = Frame(vocab)
    f.put("shelf", slice(0, 40), slice(40, 70), (90, 70, 50), 1.0, 2.1, 1.6, dx=0.02, dz=0.04)
    _mug(f, slice(25, 33), slice(50, 56), RED, 1.2, 0.5, y=2.05)
    _mug(f, slice(45, 55), slice(80, 88), GREEN, 4.5, 0.1)
    comps = _by_colour(f.score("the mug tucked inside the shelf", vocab))
    assert comps[RED].checks[0].status == "holds"
    assert comps[GREEN].checks[0].status == "contradicted"


def test_size_small_vs_large(vocab):
    f = Frame(vocab)
    _mug(f, slice(20, 30), slice(10, 18), RED, 0.2, 0.77, size=0.07)
    _mug(f, slice(20, 35), slice(60, 72), GREEN, 2.0, 0.83, size=0.13)
    comps = _by_colour(f.score("the small mug", vocab))
    assert comps[RED].score == 1.0 and comps[GREEN].checks[0].status == "contradicted"
    comps = _by_colour(f.score("the big mug", vocab))
    assert comps[GREEN].score == 1.0 and comps[RED].checks[0].status == "contradicted"
    # 0.07 / 0.13 against the reference 0.1: one step off "medium" is within what a mask's extent
    # can tell, two steps are not; with no slack the old rule contradicts both
    comps = _by_colour(f.score("the medium-sized mug", vocab))
    assert [c.status for c in comps[RED].checks + comps[GREEN].checks] == ["unknown"] * 2
    comps = _by_colour(f.score("the medium-sized mug", vocab, size_slack=0))
    assert comps[RED].score < 1.0 and comps[GREEN].score < 1.0
    # cut by the image border, a small-looking mug is only a lower bound: not "not large"
    f = Frame(vocab)
    _mug(f, slice(0, 8), slice(10, 18), RED, 0.2, 0.77, size=0.07)
    assert f.score("the large mug", vocab).components[0].checks[0].status == "unknown"


def test_the_range_gate_drops_mask_bleed_onto_the_wall_behind():
    """A 0.1 m object whose mask bleeds onto a wall 0.6 m behind: without the gate the box is
    mostly depth and reads "large"; with it the object's own points decide."""
    rng = np.random.default_rng(0)
    obj = rng.uniform([1.0, -0.05, 0.7], [1.1, 0.05, 0.8], (80, 3))
    wall = rng.uniform([1.7, -0.05, 0.7], [1.7, 0.05, 0.8], (20, 3))
    pts = np.concatenate([obj, wall])
    ungated = size_extent(pts, 0.1, 5.0, 0.0)
    gated = size_extent(pts, 0.1, 5.0, 0.6)
    assert ungated > 0.5 and gated == pytest.approx(0.1, abs=0.02)
    assert judge_size("small", ungated, 0.1, False, (0.8, 1.0, 1.22))[0] == "contradicted"
    assert judge_size("medium", gated, 0.1, False, (0.8, 1.0, 1.22))[0] == "holds"
    # two surfaces far apart, no point near the median range: too few to judge
    split = np.concatenate([obj[:10], wall[:10] + [2.0, 0, 0]])
    assert size_extent(split, 0.1, 5.0, 0.6) is None


def test_halo_follows_component_and_errors(vocab):
    f = _two_mugs(vocab)
    f.probs[f.classes.index("Mug"), 44, 70:78] = 0.3  # soft edge above the green mug
    rel = score_description(
        parse_description("the red mug", vocab), f.probs, f.classes, f.rgb, f.points, vocab
    )
    assert rel[44, 74] == pytest.approx(0.03)
    assert 0.0 <= rel.min() and rel.max() <= 1.0
    with pytest.raises(ValueError, match="category is None"):
        score_description(DescriptionQuery(None), f.probs, f.classes, f.rgb, f.points, vocab)
    with pytest.raises(ValueError, match="rgb"):
        score_description(
            DescriptionQuery("Mug"), f.probs, f.classes, f.rgb.astype(float), f.points, vocab
        )


def test_lab_reference_values():
    lab = srgb_to_lab(np.array([[255, 255, 255], [0, 0, 0], [255, 0, 0]]))
    assert lab[0] == pytest.approx([100.0, 0.0, 0.0], abs=0.1)
    assert lab[1] == pytest.approx([0.0, 0.0, 0.0], abs=0.1)
    assert lab[2] == pytest.approx([53.24, 80.09, 67.20], abs=0.2)
