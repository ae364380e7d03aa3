"""CoW's CLIP / OWL-ViT localizers, end to end through make_localizer, on tiny random models.

The checkpoints (model + a character-level CLIP tokenizer) are built and saved offline here, so these
tests check plumbing (loading, preprocessing, shapes, ranges, determinism, option handling), not
localisation quality, which needs real weights.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tiny_clip import VISION, save_tiny_clip, text_config, tokenizer

from vista_mani.agents.localizers import LocalizerError, hf_util, make_localizer


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory):
    return save_tiny_clip(tmp_path_factory.mktemp("clip"))


@pytest.fixture(scope="module")
def owl_dir(tmp_path_factory):
    from transformers import OwlViTConfig, OwlViTForObjectDetection

    tok, vocab = tokenizer()
    cfg = OwlViTConfig(
        text_config=text_config(vocab, 16),  # OWL-ViT's real text length: prompts get truncated
        vision_config=dict(VISION, image_size=32),
        projection_dim=32,  # OWL-ViT's class head needs projection_dim == text hidden size
    )
    torch.manual_seed(0)
    d = tmp_path_factory.mktemp("owl")
    OwlViTForObjectDetection(cfg).save_pretrained(d)
    tok.save_pretrained(d)
    return d


def _structured(h: int = 224, w: int = 224) -> np.ndarray:
    """Noise on the left, a flat dark-grey right half and a bright red square: regions differ."""
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    img[:, w // 2 :] = 40
    img[h // 8 : h // 3, w // 2 + w // 8 : w // 2 + w // 3] = (230, 20, 20)
    return img


def _dir(name, clip_dir, owl_dir):
    return owl_dir if name == "owl" else clip_dir


def _check_map(rel, shape):
    assert rel.shape == shape
    assert rel.dtype == np.float32
    assert np.all(np.isfinite(rel))
    assert rel.min() >= 0.0 and rel.max() <= 1.0


@pytest.mark.parametrize("name", ["clip_ref", "clip_patch", "clip_grad", "owl"])
def test_end_to_end(name, clip_dir, owl_dir):
    loc = make_localizer(name, {"model_path": str(_dir(name, clip_dir, owl_dir))})
    assert loc.name == name and not loc.privileged
    assert 0.0 < loc.threshold < 1.0
    with pytest.raises(LocalizerError, match="reset"):
        loc.relevance({"rgb": _structured()})
    loc.reset("alarm clock")
    rng = np.random.default_rng(1)
    noise = {"rgb": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8)}
    _check_map(loc.relevance(noise), (224, 224))

    obs = {"rgb": _structured()}
    a, b = loc.relevance(obs), loc.relevance(obs)
    _check_map(a, (224, 224))
    np.testing.assert_array_equal(a, b)
    assert float(a.max() - a.min()) > 1e-6, f"{name}: constant map {a.min()}"

    # a full description (long prompt: truncated for OWL-ViT) and a non-square frame
    loc.reset("the small red apple on the wooden desk next to the window")
    _check_map(loc.relevance({"rgb": _structured(120, 160)}), (120, 160))


def test_missing_model_path_names_the_option():
    for name in ("clip_ref", "clip_patch", "clip_grad", "owl"):
        with pytest.raises(LocalizerError, match="localizer_path"):
            make_localizer(name, {})
        with pytest.raises(LocalizerError, match="localizer_path"):
            make_localizer(name, {"model_path": "none"})  # the CLI spelling of None


def test_bad_model_path_is_named(tmp_path, clip_dir):
    missing = tmp_path / "no_such_checkpoint"
    for name in ("clip_patch", "owl"):
        with pytest.raises(LocalizerError, match="no_such_checkpoint"):
            make_localizer(name, {"model_path": str(missing)})
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    with pytest.raises(LocalizerError, match="empty_dir"):
        make_localizer("clip_ref", {"model_path": str(empty)})
    with pytest.raises(LocalizerError, match=str(clip_dir.name)):  # a CLIP checkpoint is no OWL-ViT
        make_localizer("owl", {"model_path": str(clip_dir)})


def test_options_are_coerced_and_change_the_map(clip_dir):
    obs = {"rgb": _structured()}
    base = make_localizer("clip_patch", {"model_path": str(clip_dir)})
    cow = make_localizer(
        "clip_patch",
        {"model_path": str(clip_dir), "normalize": "patches", "grid": "4", "overlap": "0.5"},
    )
    assert cow.grid == 4 and cow.overlap == 0.5 and cow.threshold == 0.875
    for loc in (base, cow):
        loc.reset("mug")
    s = cow.window_scores(obs)
    assert s.shape == (16,) and abs(float(s.sum()) - 1.0) < 1e-5  # CoW: softmax over windows
    assert base.window_scores(obs).shape == (9,)
    _check_map(cow.relevance(obs), (224, 224))

    grad = make_localizer(
        "clip_grad", {"model_path": str(clip_dir), "normalize": "minmax", "layers": "0"}
    )
    assert grad.layers == 2 and grad.threshold == 0.5
    grad.reset("mug")
    rel = grad.relevance(obs)
    _check_map(rel, (224, 224))
    assert rel.max() > 0.99 and rel.min() < 0.01

    ref = make_localizer("clip_ref", {"model_path": str(clip_dir), "gate": "false"})
    assert ref.threshold == 0.25
    ref.reset("mug")
    assert ref.cell_scores(obs).max() == pytest.approx(1.0)  # CoW's directional softmax, max-scaled
    flat = make_localizer("clip_ref", {"model_path": str(clip_dir), "spatial": "no"})
    flat.reset("mug")
    rel = flat.relevance(obs)
    assert np.ptp(rel) == 0.0 and 0.0 < rel[0, 0] < 1.0
    with pytest.raises(LocalizerError, match="overlap"):
        make_localizer("clip_patch", {"model_path": str(clip_dir), "overlap": "1.5"})


def test_patch_windows_tile_the_image(clip_dir, monkeypatch):
    loc = make_localizer("clip_patch", {"model_path": str(clip_dir)})
    loc.reset("vase")
    monkeypatch.setattr(loc, "window_scores", lambda obs: np.arange(9, dtype=np.float32) / 8)
    rel = loc.relevance({"rgb": _structured(90, 120)})
    assert rel[0, 0] == 0.0 and rel[-1, -1] == 1.0 and rel[45, 60] == pytest.approx(0.5)
    assert rel[0, 39] == 0.0 and rel[0, 40] == pytest.approx(1 / 8)  # nearest: 120 / 3 = 40 px
    loc.overlap = 0.5  # windows of 60 px at stride 30: pixel 45 is in windows 0 and 1
    rel = loc.relevance({"rgb": _structured(90, 120)})
    assert rel[0, 45] == pytest.approx(0.5 * (0 + 1 / 8))


def test_owl_map_is_max_over_boxes(owl_dir, monkeypatch):
    loc = make_localizer("owl", {"model_path": str(owl_dir), "min_score": "0.05"})
    loc.reset("mug")
    scores = np.array([0.9, 0.3, 0.01, 0.6])
    boxes = np.array(
        [[10, 10, 20, 20], [0, 0, 50, 50], [0, 0, 100, 100], [15.2, 15.2, 30.5, 40.0]], float
    )
    monkeypatch.setattr(loc, "detect", lambda obs: (scores, boxes))
    rel = loc.relevance({"rgb": _structured(60, 80)})
    assert rel[12, 12] == pytest.approx(0.9)  # inside boxes 0, 1 -> max
    assert rel[35, 25] == pytest.approx(0.6)  # inside boxes 1 and 3 (floor/ceil bounds)
    assert rel[45, 45] == pytest.approx(0.3)
    assert rel[55, 70] == 0.0  # only the 0.01 box (below min_score)


def test_prompts():
    assert hf_util.prompt("alarm clock") == "a photo of a alarm clock."
    assert hf_util.prompt(" The red apple on the desk. ") == "a photo of The red apple on the desk."
    refs = hf_util.reference_prompts("the apple on the desk by the window")
    assert "a photo of a apple." not in refs and "a photo of a window." not in refs
    assert "a photo of a mug." in refs and "a photo of nothing." in refs
    assert hf_util.reference_prompts("mug", "cup, mug ,plate")[:2] == [
        "a photo of a cup.",
        "a photo of a plate.",
    ]
