"""Localizer v2 (``learned``, closed-set): weights file, calibration, noun lookup, class-following
output, geometry, and the ``results localizer`` measurement on a synthetic val set."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from vista_mani.agents.api import TaskSpec
from vista_mani.agents.localizers import (
    Localizer,
    LocalizerError,
    make_localizer,
    register_localizer,
)
from vista_mani.agents.localizers.semantic import (
    ModelConfig,
    SemanticLocalizer,
    SemSegNet,
    calibrate,
    load_weights,
    pixel_points,
    save_weights,
)
from vista_mani.agents.nav.mapping import backproject
from vista_mani.offline import localizer_measure as LM
from vista_mani.offline import semantic_data as sd

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CLASSES = sd.classes()
VOCAB = sd.vocabulary(
    {
        "colors": {"red": [190.0, 50.0, 50.0], "grey": [128.0, 128.0, 128.0]},
        "extents": {"Mug": 0.12, "Laptop": 0.32},
    }
)
THRESHOLDS = {"Mug": 0.3, "Laptop": 0.6}
TINY = ModelConfig(
    num_classes=len(CLASSES), image_size=32, enc_channels=(4, 8, 8, 8), dec_channels=(8, 8, 8, 8)
)


def tiny_net() -> SemSegNet:
    with torch.random.fork_rng():  # seeded init without touching the global generator
        torch.manual_seed(0)
        return SemSegNet(TINY).eval()


@pytest.fixture
def weights(tmp_path):
    net = tiny_net()
    path = tmp_path / "w.pt"
    save_weights(path, net, THRESHOLDS, VOCAB, {"note": "test"})
    return path, net


def _obs(h: int = 24, w: int = 24) -> dict:
    rgb = np.random.default_rng(3).integers(0, 256, (h, w, 3), dtype=np.uint8)
    return {"rgb": rgb}


def _task(cat: str, text: str | None = None) -> TaskSpec:
    return TaskSpec("langobjectnav" if text else "objectnav", cat, text, {}, "t")


# ----------------------------------------------------------------------------- weights file
def test_weights_round_trip_keeps_fp16_weights_thresholds_and_vocabulary(weights):
    path, net = weights
    lw = load_weights(path)
    ref = net.state_dict()
    got = lw.model.state_dict()
    assert set(got) == set(ref)
    for k, v in ref.items():
        want = v.half().float() if v.is_floating_point() else v
        assert torch.equal(got[k], want), k
    assert lw.model.config == TINY
    assert lw.thresholds == THRESHOLDS
    assert lw.vocabulary == VOCAB
    assert lw.classes == CLASSES
    assert lw.meta == {"note": "test"}


def test_load_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(LocalizerError, match="does not exist") as e:
        load_weights(missing)
    assert str(missing) in str(e.value)

    other = tmp_path / "other.pt"
    torch.save({"format": "something-else", "version": 1}, other)
    with pytest.raises(LocalizerError, match="not a semantic-localizer weights file") as e:
        load_weights(other)
    assert str(other) in str(e.value)

    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00not a torch file at all")
    with pytest.raises(LocalizerError) as e:
        load_weights(garbage)
    assert str(garbage) in str(e.value)

    short = tmp_path / "short.pt"
    save_weights(short, tiny_net(), THRESHOLDS, dict(VOCAB, classes=CLASSES[:-1]))
    with pytest.raises(LocalizerError, match="classes") as e:
        load_weights(short)
    assert str(short) in str(e.value)


# ----------------------------------------------------------------------------- calibration
@pytest.mark.parametrize("t", [0.05, 0.3, 0.5, 0.9])
def test_calibrate_maps_the_class_threshold_to_one_half_and_is_monotone(t):
    assert calibrate(np.array([t]), t)[0] == pytest.approx(0.5, abs=1e-6)
    assert calibrate(np.array([0.0, 1.0]), t).tolist() == pytest.approx([0.0, 1.0])
    p = np.linspace(0, 1, 401)
    c = calibrate(p, t)
    assert np.all(np.diff(c) > 0)
    assert np.all(c[p < t] < 0.5) and np.all(c[p > t] > 0.5)


# ----------------------------------------------------------------------------- queries
def test_class_of_picks_the_longest_noun(weights):
    loc = SemanticLocalizer(weights=str(weights[0]))
    assert loc.class_of("a coffee mug") == CLASSES.index("Mug")
    assert loc.class_of("the tv stand") == CLASSES.index("tv_stand")
    assert loc.class_of("the TV") == CLASSES.index("Television")
    assert loc.class_of("a spaceship") is None


def test_relevance_before_reset_raises(weights):
    loc = make_localizer("learned", {"weights": str(weights[0])})
    with pytest.raises(LocalizerError, match="reset"):
        loc.relevance(_obs())


def test_relevance_many_gives_zeros_for_unknown_nouns(weights):
    loc = make_localizer("learned", {"weights": str(weights[0])})
    out = loc.relevance_many(_obs(20, 28), ["mug", "spaceship", "laptop"])
    assert out.shape == (3, 20, 28) and out.dtype == np.float32
    assert not out[1].any()
    assert out[0].max() > 0 and out[2].max() > 0
    assert np.all((out >= 0) & (out <= 1))


@pytest.mark.parametrize("favoured,other", [("Mug", "Laptop"), ("Laptop", "Mug")])
def test_output_follows_the_class_the_head_favours(tmp_path, favoured, other):
    net = tiny_net()
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.bias.zero_()
        net.head.bias[CLASSES.index(favoured)] = 12.0
    path = tmp_path / "biased.pt"
    save_weights(path, net, THRESHOLDS, VOCAB)
    loc = make_localizer("learned", {"weights": str(path)})
    obs = _obs()
    loc.reset(favoured.lower(), _task(favoured))
    hi = loc.relevance(obs)
    loc.reset(other.lower(), _task(other))
    lo = loc.relevance(obs)
    assert hi.shape == lo.shape == (24, 24)
    assert hi.min() > 0.99 and lo.max() < 0.01
    assert (hi >= loc.threshold).all() and not (lo >= loc.threshold).any()


def test_pixel_points_match_mapping_backproject():
    rng = np.random.default_rng(5)
    depth = rng.uniform(0.4, 4.0, (6, 8)).astype(np.float32)
    depth[1, 2] = depth[4, 7] = 0.0
    K = np.array([[5.0, 0, 4.0], [0, 5.5, 3.0], [0, 0, 1]], np.float32)
    h = math.radians(30.0)  # camera (x right, y down, z forward) -> body, tilted down 30 degrees
    R = np.array(
        [[0, -math.sin(h), math.cos(h)], [-1, 0, 0], [0, -math.cos(h), -math.sin(h)]], np.float32
    )
    T = np.eye(4, dtype=np.float32)
    T[:3, :3], T[:3, 3] = R, (0.05, 0.0, 0.88)
    pts = pixel_points(depth, K, T)
    ref, pix = backproject(depth, K, T)
    assert pts.shape == (6, 8, 3)
    np.testing.assert_allclose(pts[pix[:, 0], pix[:, 1]], ref, atol=1e-5)
    assert np.isnan(pts[1, 2]).all() and np.isnan(pts[4, 7]).all()
    assert np.isfinite(pts).all(axis=-1).sum() == len(ref) == 46


# ----------------------------------------------------------------------------- measurement
S = 16
MUG, LAPTOP, TABLE = (CLASSES.index(c) for c in ("Mug", "Laptop", "table"))
DESCRIPTIONS = {
    "1": [["appearance", "the red mug"], ["spatial", "the mug on the table"]],
    "3": [["appearance", "the grey laptop"]],
}


def synthetic_val(root) -> dict:
    """Two frames of one version: instance 1 and 2 are mugs, 3 a laptop, 4 a table. Frame 0 shows
    both mugs (0.8 m and 1.5 m) and the table, frame 1 only the laptop (4 m)."""
    v_class = np.zeros((1, 256), np.uint8)
    v_kind = np.zeros((1, 256), np.uint8)
    for inst, cls, kind in ((1, MUG, 2), (2, MUG, 2), (3, LAPTOP, 2), (4, TABLE, 1)):
        v_class[0, inst + 1], v_kind[0, inst + 1] = cls, kind
    seg = np.ones((2, S, S), np.uint8)
    depth = np.full((2, S, S), 3.0, np.float16)
    seg[0, 0:4, 0:4], depth[0, 0:4, 0:4] = 2, 0.8
    seg[0, 0:4, 8:12], depth[0, 0:4, 8:12] = 3, 1.5
    seg[0, 10:16, :], depth[0, 10:16, :] = 5, 2.5
    seg[1, 4:10, 4:10], depth[1, 4:10, 4:10] = 4, 4.0
    rgb = np.stack([np.full((S, S, 3), 10, np.uint8), np.full((S, S, 3), 20, np.uint8)])
    data = {
        "rgb_full": rgb,
        "seg_full": seg,
        "depth": depth,
        "intrinsics": np.tile(np.array([[8.0, 0, 8], [0, 8, 8], [0, 0, 1]], np.float32), (2, 1, 1)),
        "camera_pose": np.tile(np.eye(4, dtype=np.float32), (2, 1, 1)),
        "frame_pose": np.array([[1, 1, 0, 0, 0], [2, 1, 0, 90, 30]], np.float32),
        "frame_version": np.zeros(2, np.int32),
        "versions": np.array(["val_000"]),
        "v_class": v_class,
        "v_kind": v_kind,
        "v_descriptions": np.array([json.dumps(DESCRIPTIONS)]),
    }
    np.savez(root / "val.npz", **data)
    (root / "manifest.json").write_text(json.dumps({"classes": CLASSES, "hash": "abc123"}))
    return data


def oracle_class(data: dict, seen: list, everywhere: bool = False) -> type[Localizer]:
    """A ``gt``-like localizer: the frame's true mask of the goal, found through a closure."""
    by_text = {t: int(i) for i, rows in DESCRIPTIONS.items() for _, t in rows}

    class Oracle(Localizer):
        threshold = 0.5

        def relevance(self, observation: dict) -> np.ndarray:
            rgb = observation["rgb"]
            i = next(k for k in range(2) if np.array_equal(data["rgb_full"][k], rgb))
            seen.append(
                (i, {k: (np.asarray(v).dtype, np.shape(v)) for k, v in observation.items()})
            )
            assert float(observation["horizon"]) == data["frame_pose"][i][4]
            if everywhere:
                return np.ones(rgb.shape[:2], np.float32)
            seg = data["seg_full"][i]
            if self.task.instruction:
                return (seg == by_text[self.goal] + 1).astype(np.float32)
            labels = data["v_class"][0][seg]
            return (labels == CLASSES.index(self.task.target_category)).astype(np.float32)

    return Oracle


def test_measurement_of_a_perfect_localizer_and_its_page(tmp_path):
    data = synthetic_val(tmp_path)
    seen: list = []
    register_localizer("test_oracle_mask")(oracle_class(data, seen))
    from vista_mani.cli import main

    page, out = tmp_path / "docs" / "localizer.md", tmp_path / "m.json"
    argv = ["results", "localizer", "--localizer", "test_oracle_mask", "--data", str(tmp_path)]
    assert main([*argv, "--out", str(page), "--json", str(out), "--no-progress"]) == 0
    res = json.loads(out.read_text())
    p = res["provenance"]
    assert res["schema_version"] == LM.SCHEMA_VERSION
    assert p["frames"] == 2 and p["queries"] == 2 * 12 + 2 * 3
    assert p["data"]["manifest_hash"] == "abc123" and len(p["data"]["val_sha256"]) == 64
    assert p["thresholds"]["threshold"] == 0.5
    assert p["command"].startswith("vista-mani results localizer")
    obs = seen[0][1]
    assert obs["rgb"] == (np.uint8, (S, S, 3)) and obs["depth"] == (np.float32, (S, S))
    assert set(obs) == {"rgb", "depth", "intrinsics", "camera_pose", "horizon"}

    cats, splits, o = res["categories"], res["pasture"], res["overall"]
    assert cats["Mug"]["iou"] == 1.0 and cats["Mug"]["tp"] == 32  # both mugs are the truth
    assert cats["Laptop"]["iou"] == 1.0 and cats["Laptop"]["present"] == 1
    assert cats["Vase"]["present"] == 0 and cats["Vase"]["absent"] == 2
    assert all(c["absent_fired"] == 0 for c in cats.values())
    assert splits["appearance"]["iou"] == 1.0 and splits["spatial"]["iou"] == 1.0
    assert (splits["appearance"]["present"], splits["appearance"]["absent"]) == (2, 2)
    assert (splits["spatial"]["present"], splits["spatial"]["absent"]) == (1, 1)
    assert splits["hidden"]["present"] == 0 and splits["hidden"]["iou"] is None
    assert o["mean_iou"] == 1.0 and o["absent_fpr"] == 0.0 and o["all_absent_fpr"] == 0.0
    assert o["acceptance"]["met"] is True
    d = res["distance"]
    assert d["1-2 m"]["category"]["present"] == 1  # mugs: median of 0.8 m and 1.5 m pixels
    assert d[">= 3.5 m"]["category"]["present"] == 1
    assert d["< 1 m"]["description"]["present"] == 2 and d["< 1 m"]["description"]["iou"] == 1.0

    text = page.read_text()
    for section in (
        "# Localizer measurements",
        "## Overall",
        "## ObjectNav categories",
        "## Pasture splits",
        "## Distance bands",
        "## Provenance",
    ):
        assert section in text
    assert "| Mug | 1.000 | 1.000 | 1.000 | 1 | 0.0 % | 1 |" in text
    assert "**met**" in text and str(out) in text


def test_a_localizer_firing_everywhere_is_caught(tmp_path):
    data = synthetic_val(tmp_path)
    register_localizer("test_everywhere")(oracle_class(data, [], everywhere=True))
    cfg = LM.MeasureConfig(data=str(tmp_path), localizer="test_everywhere", progress=False)
    res = LM.measure(cfg)
    mug, o = res["categories"]["Mug"], res["overall"]
    assert mug["recall"] == 1.0 and mug["precision"] == 32 / S**2
    assert mug["absent_fpr"] == 1.0 and o["absent_fpr"] == 1.0
    assert o["mean_iou"] < 0.2 and o["acceptance"]["met"] is False
    page = LM.render_page(res)
    assert "**not met**" in page


def test_bare_description_texts_get_their_split_from_the_val_episodes(tmp_path):
    from vista_mani.envs.episodes.io import load_split

    ep = load_split("appearance", "langobjectnav").episodes[0]
    data = {
        "versions": np.array([ep["scene"]]),
        "v_class": np.full((1, 256), MUG, np.uint8),
        "v_descriptions": np.array([json.dumps({"7": [ep["descriptions"][0]]})]),
    }
    (queries,) = LM.description_queries(data, CLASSES, tmp_path / "val.npz")
    assert ("appearance", ep["descriptions"][0], 7) in [
        (q.group, q.text, q.instance) for q in queries
    ]
    data["v_descriptions"] = np.array([json.dumps({"7": ["a description no episode uses"]})])
    with pytest.raises(ValueError, match="val.npz.*no val language split"):
        LM.description_queries(data, CLASSES, tmp_path / "val.npz")


def test_missing_arrays_are_named(tmp_path):
    np.savez(tmp_path / "val.npz", rgb_full=np.zeros((1, 4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match=r"val\.npz: missing arrays .*seg_full"):
        LM.load_val(tmp_path)
    with pytest.raises(FileNotFoundError, match="data semantic"):
        LM.load_val(tmp_path / "nothing")


def test_distance_bands_use_the_median_valid_depth_and_half_open_bounds():
    true = np.ones((2, 2), bool)
    band = LM.distance_band
    assert band(np.full((2, 2), 1.0, np.float32), true) == "1-2 m"
    assert band(np.full((2, 2), 3.5, np.float32), true) == ">= 3.5 m"
    assert band(np.array([[0.0, 0.0], [0.0, 0.5]], np.float32), true) == "< 1 m"  # 0 = no depth
    assert band(np.zeros((2, 2), np.float32), true) is None
    assert band(np.full((2, 2), 2.0, np.float32), np.zeros((2, 2), bool)) is None


# ----------------------------------------------------------------------------- zoom
def test_zoom_adds_what_the_centre_crop_shows_and_nothing_outside_it(weights, monkeypatch):
    """A goal that the full frame's pass misses but the 2x look at the centre finds becomes evidence
    there (and only there); without ``zoom`` the same frame gives none."""
    from vista_mani.agents.localizers.zoom import centre_box, merge_zoomed

    assert centre_box(224, 224) == (56, 168, 56, 168)
    full = np.zeros((4, 4), np.float32)
    merged = merge_zoomed(full, np.full((2, 2), 0.7, np.float32), centre_box(4, 4))
    assert merged[1:3, 1:3].min() == pytest.approx(0.7) and merged.sum() == pytest.approx(2.8)
    with pytest.raises(ValueError, match="does not match"):
        merge_zoomed(full, np.zeros((3, 3), np.float32), centre_box(4, 4))

    obs = _obs(32, 32)
    out = {}
    for name in ("learned", "learned_zoom"):
        loc = make_localizer(name, {"weights": str(weights[0])})
        mug = CLASSES.index("Mug")
        k, s = len(CLASSES), TINY.image_size // 2
        miss = torch.zeros((k, s, s))
        miss[0] = 1.0  # background everywhere
        seen = miss.clone()
        seen[0, 6:10, 6:10], seen[mug, 6:10, 6:10] = 0.0, 1.0  # a mug in the zoomed crop's middle
        monkeypatch.setattr(loc, "probabilities", lambda rgb, m=miss: m)
        monkeypatch.setattr(loc, "zoomed_probabilities", lambda rgb, m=seen: m)
        loc.reset("mug", _task("Mug"))
        out[name] = loc.relevance(obs) >= loc.threshold
    assert not out["learned"].any()
    ys, xs = np.nonzero(out["learned_zoom"])
    y0, y1, x0, x1 = centre_box(32, 32)
    assert len(ys) > 0 and ys.min() >= y0 and ys.max() < y1 and xs.min() >= x0 and xs.max() < x1
