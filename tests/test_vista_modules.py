"""VISTA's learned modules: ResNet-18 layout, the Perceptual Alignment Filter, the diffusion and
retrieval imaginers, the captioner, the cache, and both trainers end to end on synthetic data.

The trainers' tests also pin reproducibility: a run interrupted and resumed must give bit-identical
weights to an uninterrupted one, and two runs with one seed must agree.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")

from vista_mani.agents.vista.imagination import diffusion  # noqa: E402
from vista_mani.agents.vista.imagination.base import (  # noqa: E402
    CachedImaginer,
    ImaginationError,
    make_imaginer,
)
from vista_mani.agents.vista.models import paf  # noqa: E402
from vista_mani.agents.vista.models.resnet import ResNet18, load_torchvision_weights  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ----------------------------------------------------------------------------- ResNet-18
TORCHVISION_KEYS = [  # a sample of torchvision.models.resnet18().state_dict() names
    "conv1.weight",
    "bn1.running_mean",
    "layer1.0.conv1.weight",
    "layer1.1.bn2.num_batches_tracked",
    "layer2.0.downsample.0.weight",
    "layer2.0.downsample.1.running_var",
    "layer3.1.conv2.weight",
    "layer4.0.downsample.1.weight",
    "layer4.1.bn2.bias",
]


def test_resnet18_has_torchvision_layout_and_size():
    m = ResNet18(4)
    sd = m.state_dict()
    for k in TORCHVISION_KEYS:
        assert k in sd, k
    # torchvision's resnet18 has 11,689,512 parameters, 513,000 of them in fc
    assert sum(p.numel() for p in m.parameters()) == 11_689_512 - 513_000
    feats = m(torch.rand(1, 3, 112, 112))
    assert [f.shape[1:] for f in feats] == [(64, 28, 28), (128, 14, 14), (256, 7, 7), (512, 4, 4)]


def test_torchvision_weights_load_strictly(tmp_path):
    src = ResNet18(4)
    for p in src.parameters():
        torch.nn.init.normal_(p, std=0.05)
    sd = dict(src.state_dict())
    sd["fc.weight"], sd["fc.bias"] = torch.randn(1000, 512), torch.randn(1000)
    path = tmp_path / "resnet18.pth"
    torch.save(sd, path)
    dst = ResNet18(3)
    skipped = load_torchvision_weights(dst, path)
    assert "fc.weight" in skipped and any(k.startswith("layer4.") for k in skipped)
    x = torch.rand(2, 3, 64, 64)
    src.eval(), dst.eval()
    with torch.no_grad():
        assert torch.equal(src(x)[2], dst(x)[2])
    torch.save({"conv1.weight": torch.zeros(3)}, tmp_path / "bad.pth")
    with pytest.raises(Exception, match="bad.pth"):
        load_torchvision_weights(ResNet18(3), tmp_path / "bad.pth")
    with pytest.raises(FileNotFoundError, match="nope.pth"):
        load_torchvision_weights(ResNet18(3), tmp_path / "nope.pth")


def test_matches_torchvision_when_installed():
    tv = pytest.importorskip("torchvision")
    ref = tv.models.resnet18().eval()
    ours = ResNet18(4).eval()
    ours.load_state_dict({k: v for k, v in ref.state_dict().items() if not k.startswith("fc.")})
    x = torch.rand(1, 3, 96, 96)
    with torch.no_grad():
        r = ref.layer4(
            ref.layer3(ref.layer2(ref.layer1(ref.maxpool(ref.relu(ref.bn1(ref.conv1(x)))))))
        )
        assert torch.allclose(ours(x)[3], r, atol=1e-5)


# ----------------------------------------------------------------------------- PAF
def test_paf_shapes_loss_and_roundtrip(tmp_path):
    torch.manual_seed(0)
    m = paf.PerceptualAlignmentFilter()
    x = torch.rand(2, 3, 112, 112)
    out = m(x, x, x)
    assert out.shape == (2, 1, 56, 56)
    assert m.embed(x).shape == (2, 256)
    # the imagined inputs matter: blanking them changes the map
    m.eval()
    with torch.no_grad():
        a, b = m(x, x, x), m(x, torch.zeros_like(x), torch.zeros_like(x))
    assert not torch.allclose(a, b)
    size = paf.save_weights(tmp_path / "paf.pt", m, 0.4, {"note": "test"})
    assert size < 8e6  # fp16
    m2, thr = paf.load_weights(tmp_path / "paf.pt")
    assert thr == 0.4
    with torch.no_grad():
        assert torch.allclose(torch.sigmoid(m2(x, x, x)), torch.sigmoid(a), atol=2e-2)
    with pytest.raises(ValueError, match="does not exist"):
        paf.load_weights(tmp_path / "missing.pt")


def test_paf_cached_imagined_features_match_the_full_forward():
    """The agent encodes I_SD / I_inpaint once per refresh; the map and embeddings must not change."""
    torch.manual_seed(1)
    m = paf.PerceptualAlignmentFilter().eval()
    o, sd, inp = torch.rand(3, 1, 3, 112, 112)
    with torch.no_grad():
        full, e_o, e_sd = m(o, sd, inp, return_embeddings=True)
        feat = m.encode_imagined(sd, inp)
        cached, c_o, c_sd = m(o, return_embeddings=True, imagined_features=feat)
        blank = m.encode_imagined(torch.zeros_like(sd), torch.zeros_like(inp))
        other = m(o, imagined_features=blank)
    assert torch.allclose(full, cached, atol=1e-5)
    assert torch.allclose(e_o, c_o, atol=1e-6) and torch.allclose(e_sd, c_sd, atol=1e-6)
    assert not torch.allclose(full, other, atol=1e-3)  # the features are really used
    with pytest.raises(ValueError, match="imagined_features"):
        m(o)


def test_paf_loss_prefers_the_right_mask():
    t = torch.zeros(1, 1, 8, 8)
    t[..., 2:5, 2:5] = 1
    good = (t * 2 - 1) * 8
    assert paf.loss_fn(good, t) < 0.1 < paf.loss_fn(-good, t)
    empty = torch.zeros(1, 1, 8, 8)
    assert paf.loss_fn(torch.full_like(empty, 5.0), empty) > paf.loss_fn(
        torch.full_like(empty, -5.0), empty
    )


def test_mask_metrics():
    from vista_mani.offline.paf_train import mask_metrics

    true = np.zeros((3, 4, 4), bool)
    true[0, :2, :2] = True  # 4 px
    true[1, 0, 0] = True
    prob = np.zeros((3, 4, 4), np.float32)
    prob[0, :2, :1] = 0.9  # 2 of 4 px: IoU 0.5, F1 2/3
    prob[2, :3, :4] = 0.9  # 12 px on an empty frame: a false alarm
    m = mask_metrics(prob, true, 0.5)
    assert m["n_positive"] == 2 and m["n_negative"] == 1
    assert m["iou"] == pytest.approx((0.5 + 0.0) / 2)
    assert m["f1"] == pytest.approx((2 / 3 + 0.0) / 2)
    assert m["false_alarm_rate"] == 1.0


# ----------------------------------------------------------------------------- diffusion
TINY = diffusion.DiffusionConfig(image_size=16, block_out_channels=(16, 32), attention_head_dim=8)


def test_caption_phrases():
    assert diffusion.caption_phrases("a kitchen with an oak counter and a red mug") == [
        "a kitchen with an oak counter and a red mug",
        "a kitchen",
        "an oak counter",
        "a red mug",
    ]
    assert diffusion.caption_phrases("  a  red mug ") == ["a red mug"]
    with pytest.raises(ImaginationError, match="empty"):
        diffusion.caption_phrases("   ")


@pytest.fixture(scope="module")
def tiny_diffusion(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    unet = diffusion.build_unet(TINY)
    path = tmp_path_factory.mktemp("diff") / "tiny.pt"
    diffusion.save_weights(path, unet, TINY, {"note": "random"})
    return path


def test_diffusion_imaginer_is_deterministic_and_inpaints(tiny_diffusion):
    im = make_imaginer("diffusion", weights=str(tiny_diffusion), steps="2", guidance="2.0")
    a = im.imagine("a kitchen with a red mug", seed=1)
    assert a.shape == (16, 16, 3) and a.dtype == np.uint8
    assert np.array_equal(a, im.imagine("a kitchen with a red mug", seed=1))
    assert not np.array_equal(a, im.imagine("a kitchen with a red mug", seed=2))
    obs = np.random.default_rng(0).integers(0, 256, (40, 40, 3), dtype=np.uint8)
    mask = diffusion.inpaint_mask(obs.shape[:2])
    out = im.inpaint(obs, mask, "a red mug", seed=0)
    assert out.shape == obs.shape
    assert np.array_equal(out[~mask], obs[~mask])
    assert not np.array_equal(out[mask], obs[mask])
    with pytest.raises(ImaginationError, match="shape"):
        im.inpaint(obs, mask[:10], "a red mug")
    with pytest.raises(ImaginationError, match="does not exist"):
        make_imaginer("diffusion", weights="/nonexistent/w.pt")
    with pytest.raises(ImaginationError, match="unknown imagination backend"):
        make_imaginer("dalle")


def test_the_traced_unet_gives_the_modules_numbers_exactly(tiny_diffusion):
    im = make_imaginer("diffusion", weights=str(tiny_diffusion), steps=3, guidance=2.0)
    captions = ["a kitchen with a red mug", "a bedroom with a bed and a blue vase"]
    ctx, valid = diffusion.encode_captions(captions, im.embedder)
    for seeds in ([1, 2], [7, 3]):
        traced = diffusion.sample(im.denoiser, TINY, ctx, valid, seeds, 3, 2.0)
        module = diffusion.sample(im.unet, TINY, ctx, valid, seeds, 3, 2.0)
        assert torch.equal(traced, module)
    obs = np.random.default_rng(1).integers(0, 256, (40, 40, 3), dtype=np.uint8)
    mask = diffusion.inpaint_mask(obs.shape[:2])
    out = im.inpaint(obs, mask, "a red mug", seed=4)
    known = diffusion.to_unit(obs[None], 16)
    m_small = torch.nn.functional.interpolate(
        torch.from_numpy(mask[None, None].astype(np.float32)), size=(16, 16), mode="area"
    )
    keep = 1 - (m_small > 0).float()
    c1, v1 = diffusion.encode_captions(["a red mug"], im.embedder)
    ref = diffusion.sample(im.unet, TINY, c1, v1, [4], 3, 2.0, known, keep)
    ref = diffusion.to_uint8(
        torch.nn.functional.interpolate(ref, size=(40, 40), mode="bilinear", align_corners=False)
    )[0]
    ref[~mask] = obs[~mask]
    assert np.array_equal(out, ref)
    assert len(im.denoiser._traces) == 2  # one trace per batch shape, reused


def test_cache_hits_on_rerun(tiny_diffusion, tmp_path):
    inner = make_imaginer("diffusion", weights=str(tiny_diffusion), steps=2)
    c = CachedImaginer(inner, tmp_path / "cache")
    a = c.imagine("a bedroom with a bed", 3)
    b = c.imagine("a bedroom with a bed", 3)
    assert np.array_equal(a, b) and (c.hits, c.misses) == (1, 1)
    obs = np.zeros((16, 16, 3), np.uint8)
    m = diffusion.inpaint_mask((16, 16))
    c.inpaint(obs, m, "a bed", 0)
    c.inpaint(obs, m, "a bed", 0)
    assert (c.hits, c.misses) == (2, 2)


# ----------------------------------------------------------------------------- synthetic data
def synthetic_data(n_scenes: int = 10, size: int = 32) -> dict[str, np.ndarray]:
    """Imagination data of the real layout: a coloured square (the goal) on a grey room."""
    rng = np.random.default_rng(0)
    colors = {"red": (220, 30, 30), "blue": (30, 30, 220), "green": (30, 200, 30)}
    goals, obs = [], []
    for s in range(n_scenes):
        for name, rgb in colors.items():
            img = np.full((size, size, 3), 120, np.uint8)
            img[8:20, 8:20] = rgb
            goals.append((f"a kitchen with a counter and a {name} mug", img, f"train_{s:03d}"))
            gi = len(goals) - 1
            o = np.full((size, size, 3), 100, np.uint8)
            r, c = rng.integers(0, size - 8, 2)
            o[r : r + 8, c : c + 8] = rgb
            m = np.zeros((size, size), bool)
            m[r : r + 8, c : c + 8] = True
            obs.append((o, m, gi))
    return {
        "goal_rgb": np.stack([g[1] for g in goals]),
        "goal_caption": np.asarray([g[0] for g in goals]),
        "goal_kind": np.asarray(["object"] * len(goals)),
        "goal_label": np.asarray(["Mug"] * len(goals)),
        "goal_room": np.asarray(["kitchen"] * len(goals)),
        "goal_scene": np.asarray([g[2] for g in goals]),
        "goal_instance": np.asarray(["Mug_00"] * len(goals)),
        "obs_rgb": np.stack([o[0] for o in obs]),
        "obs_depth": np.full((len(obs), size, size), 1500, np.uint16),
        "obs_mask": np.stack([o[1] for o in obs]),
        "obs_goal": np.asarray([o[2] for o in obs], np.int32),
        "obs_pose": np.zeros((len(obs), 4), np.float32),
    }


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("imdata")
    np.savez_compressed(d / "train.npz", **synthetic_data())
    (d / "manifest.json").write_text(json.dumps({"hash": "synthetic", "splits": {}}))
    return d


def _weights(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=False)["state"]


def test_diffusion_training_resumes_bit_exactly(data_dir, tmp_path):
    from vista_mani.offline import diffusion_train

    base = diffusion_train.TrainConfig(
        data=str(data_dir),
        steps=4,
        batch=4,
        eval_every=2,
        threads=1,
        image_size=16,
        block_out_channels=(16, 32),
        time_limit_min=0,
    )

    def run(name: str, **kw) -> Path:
        cfg = diffusion_train.replace(
            base,
            out=str(tmp_path / name / "imagination_diffusion.pt"),
            work=str(tmp_path / name),
            **kw,
        )
        diffusion_train.train(cfg, progress=False)
        return Path(cfg.out)

    straight = run("a")
    card = json.loads(straight.with_suffix(".json").read_text())
    assert card["steps"] == 4 and card["data"]["holdout_goals"] == 3
    assert (straight.parent / "imagination_retrieval.npz").is_file()
    priors = json.loads((straight.parent / "caption_priors.json").read_text())
    assert priors["room_of_goal"]["Mug"] == "kitchen"
    # interrupted after 2 steps (stop_at keeps the 4-step schedule), then resumed
    cfg_b = diffusion_train.replace(
        base, out=str(tmp_path / "b" / "w.pt"), work=str(tmp_path / "b"), stop_at=2
    )
    diffusion_train.train(cfg_b, progress=False)
    diffusion_train.train(diffusion_train.replace(cfg_b, stop_at=0), resume=True, progress=False)
    wa, wb = _weights(straight), _weights(Path(cfg_b.out))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    # the trained weights load as a backend
    im = make_imaginer("diffusion", weights=str(straight), steps=2)
    assert im.imagine("a kitchen with a red mug").shape == (16, 16, 3)


def test_retrieval_backend(data_dir, tmp_path):
    from vista_mani.agents.localizers.learned import TextEmbedder
    from vista_mani.agents.vista.imagination.retrieval import build_index

    data = dict(np.load(data_dir / "train.npz"))
    build_index(data, tmp_path / "idx.npz", 16, TextEmbedder())
    im = make_imaginer("retrieval", index=str(tmp_path / "idx.npz"))
    k = im.nearest("a blue mug in a kitchen")
    assert "blue" in im.captions[k]
    img = im.imagine("a kitchen with a counter and a green mug")
    assert img.shape == (16, 16, 3) and img[6, 6, 1] > 150  # the green square
    obs = np.zeros((32, 32, 3), np.uint8)
    m = diffusion.inpaint_mask((32, 32))
    out = im.inpaint(obs, m, "a red mug")
    assert np.array_equal(out[~m], obs[~m]) and out[m].any()


def test_paf_training_runs_and_resumes(data_dir, tmp_path):
    from vista_mani.agents.localizers.learned import TextEmbedder
    from vista_mani.agents.vista.imagination.retrieval import build_index
    from vista_mani.offline import paf_train

    data = dict(np.load(data_dir / "train.npz"))
    idx = tmp_path / "idx.npz"
    build_index(data, idx, 16, TextEmbedder())
    from vista_mani.agents.vista.imagination import base as imagination

    imagination.register_imaginer(
        "retrieval_test", lambda: make_imaginer("retrieval", index=str(idx))
    )
    base = paf_train.TrainConfig(
        data=str(data_dir),
        imagination="retrieval_test",
        steps=4,
        batch=2,
        eval_every=2,
        threads=1,
        time_limit_min=0,
    )
    a = paf_train.replace(base, out=str(tmp_path / "a" / "paf.pt"), work=str(tmp_path / "a"))
    card = paf_train.train(a, progress=False)
    assert card["steps"] == 4 and 0.0 < card["threshold"] < 1.0
    assert set(card["holdout_train"]) == {"full", "observation_only"}
    b = paf_train.replace(
        base, out=str(tmp_path / "b" / "paf.pt"), work=str(tmp_path / "b"), stop_at=2
    )
    paf_train.train(b, progress=False)
    paf_train.train(paf_train.replace(b, stop_at=0), resume=True, progress=False)
    wa, wb = _weights(Path(a.out)), _weights(Path(b.out))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


# ----------------------------------------------------------------------------- captions
def test_template_captioner(tmp_path):
    from vista_mani.agents.vista.captions.template import TemplateCaptioner, build_priors

    caps = [
        "a kitchen with an oak counter and a red mug",
        "a kitchen with a white counter and a blue mug",
        "a bedroom with a pine dresser and a blue alarm clock",
        "a bedroom with a beige bed and a pine dresser",
    ]
    pri = build_priors(caps, ["Mug", "Mug", "AlarmClock", "bedroom"], ["object"] * 3 + ["room"])
    assert pri["furniture_of_goal"] == {"AlarmClock": "dresser", "Mug": "counter"}
    assert pri["room_of_furniture"]["bed"] == "bedroom"
    p = tmp_path / "priors.json"
    p.write_text(json.dumps(pri))
    cap = TemplateCaptioner(priors=str(p))
    assert cap.static("red mug", "Mug") == "a kitchen with a counter and a red mug"
    assert cap.static("the blue alarm clock near the bed") == (
        "a bedroom with a dresser and the blue alarm clock near the bed"
    )
    assert cap.static("a globe") == "a room with a globe"
    # no localizer: nothing is seen, so dynamic falls back to static and counts it
    assert cap.dynamic("red mug", np.zeros((8, 8, 3), np.uint8), "Mug") == cap.static(
        "red mug", "Mug"
    )
    assert cap.fallbacks == 1
    with pytest.raises(FileNotFoundError, match="caption priors"):
        TemplateCaptioner(priors=str(tmp_path / "none.json"))
