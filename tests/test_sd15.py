"""The ``sd15`` imagination backend, run end to end on a tiny random Stable Diffusion pipeline.

No weights can be downloaded here, so the test builds every component (UNet, VAE, CLIP text encoder,
an offline byte-level CLIP tokenizer, DDIM scheduler) at toy size, saves it with ``save_pretrained``
and loads it back through the real diffusers code path, exactly as real SD 1.5 weights would be.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
diffusers = pytest.importorskip("diffusers")
pytest.importorskip("peft")

from vista_mani.agents.vista.imagination.base import ImaginationError, make_imaginer  # noqa: E402
from vista_mani.agents.vista.imagination.sd15 import SD15Imaginer  # noqa: E402

SIZE = 32


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _bytes_to_unicode() -> dict[int, str]:
    """GPT-2/CLIP's byte -> printable character table (the alphabet of byte-level BPE)."""
    bs = [*range(ord("!"), ord("~") + 1), *range(ord("¡"), ord("¬") + 1), *range(ord("®"), 256)]
    cs = bs[:]
    n = 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return dict(zip(bs, map(chr, cs), strict=True))


def _tiny_tokenizer():
    """A CLIP tokenizer without merges: every byte is a token, with and without ``</w>``."""
    from transformers import CLIPTokenizer

    chars = sorted(set(_bytes_to_unicode().values()))
    tokens = [*chars, *(c + "</w>" for c in chars), "<|startoftext|>", "<|endoftext|>"]
    return CLIPTokenizer(vocab={t: i for i, t in enumerate(tokens)}, merges=[], model_max_length=16)


@pytest.fixture(scope="module")
def sd_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from diffusers import (
        AutoencoderKL,
        DDIMScheduler,
        StableDiffusionPipeline,
        UNet2DConditionModel,
    )
    from transformers import CLIPTextConfig, CLIPTextModel

    torch.manual_seed(0)
    tokenizer = _tiny_tokenizer()
    unet = UNet2DConditionModel(
        sample_size=16,
        in_channels=4,
        out_channels=4,
        block_out_channels=(8, 16),
        layers_per_block=1,
        down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"),
        cross_attention_dim=16,
        attention_head_dim=4,
        norm_num_groups=4,
    )
    vae = AutoencoderKL(
        in_channels=3,
        out_channels=3,
        block_out_channels=(8, 16),
        down_block_types=("DownEncoderBlock2D",) * 2,
        up_block_types=("UpDecoderBlock2D",) * 2,
        latent_channels=4,
        norm_num_groups=4,
        sample_size=SIZE,
    )
    eos = tokenizer.convert_tokens_to_ids("<|endoftext|>")
    text_encoder = CLIPTextModel(
        CLIPTextConfig(
            vocab_size=len(tokenizer),
            hidden_size=16,
            intermediate_size=32,
            projection_dim=16,
            num_hidden_layers=1,
            num_attention_heads=2,
            max_position_embeddings=16,
            bos_token_id=tokenizer.convert_tokens_to_ids("<|startoftext|>"),
            eos_token_id=eos,
            pad_token_id=eos,
        )
    )
    scheduler = DDIMScheduler(
        beta_start=0.00085,
        beta_end=0.012,
        beta_schedule="scaled_linear",
        clip_sample=False,
        set_alpha_to_one=False,
        steps_offset=1,
    )
    pipe = StableDiffusionPipeline(
        unet=unet,
        vae=vae,
        text_encoder=text_encoder,
        tokenizer=tokenizer,
        scheduler=scheduler,
        safety_checker=None,
        feature_extractor=None,
        requires_safety_checker=False,
    )
    path = tmp_path_factory.mktemp("sd15") / "sd"
    pipe.save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def lora_path(sd_path: Path) -> Path:
    """A diffusers-format LoRA on the UNet's attention projections, with random non-zero weights."""
    from diffusers import StableDiffusionPipeline, UNet2DConditionModel
    from diffusers.utils import convert_state_dict_to_diffusers
    from peft import LoraConfig
    from peft.utils import get_peft_model_state_dict

    unet = UNet2DConditionModel.from_pretrained(sd_path / "unet")
    unet.add_adapter(
        LoraConfig(r=4, lora_alpha=4, target_modules=["to_q", "to_k", "to_v", "to_out.0"])
    )
    torch.manual_seed(1)
    with torch.no_grad():
        for name, param in unet.named_parameters():
            if "lora_" in name:  # lora_B starts at zero, which would make the adapter a no-op
                param.normal_(0.0, 0.5)
    layers = convert_state_dict_to_diffusers(get_peft_model_state_dict(unet))
    assert layers, "peft produced no LoRA weights"
    out = sd_path.parent / "lora"
    StableDiffusionPipeline.save_lora_weights(out, unet_lora_layers=layers)
    return out


@pytest.fixture(scope="module")
def imaginer(sd_path: Path) -> SD15Imaginer:
    return SD15Imaginer(path=str(sd_path), steps=2, size=SIZE, device="cpu")


def _observation(h: int = 40, w: int = 48) -> tuple[np.ndarray, np.ndarray]:
    obs = np.random.default_rng(0).integers(0, 256, (h, w, 3), dtype=np.uint8)
    mask = np.zeros((h, w), bool)
    mask[10:30, 12:36] = True
    return obs, mask


def test_imagine_shape_and_determinism(imaginer: SD15Imaginer) -> None:
    a = imaginer.imagine("a kitchen with a red mug", seed=3)
    assert a.shape == (SIZE, SIZE, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, imaginer.imagine("a kitchen with a red mug", seed=3))
    assert not np.array_equal(a, imaginer.imagine("a kitchen with a red mug", seed=4))


def test_imagine_many_matches_single(imaginer: SD15Imaginer) -> None:
    many = imaginer.imagine_many(["a bed", "a sofa"], [0, 1])
    assert len(many) == 2
    for got, (caption, seed) in zip(many, [("a bed", 0), ("a sofa", 1)], strict=True):
        single = imaginer.imagine(caption, seed)
        # batched and single runs may differ by float rounding only
        assert np.abs(got.astype(int) - single.astype(int)).max() <= 2
    with pytest.raises(ImaginationError):
        imaginer.imagine_many(["a bed"], [0, 1])


def test_inpaint_keeps_unmasked_pixels(imaginer: SD15Imaginer) -> None:
    obs, mask = _observation()
    out = imaginer.inpaint(obs, mask, "a red mug", seed=0)
    assert out.shape == obs.shape and out.dtype == np.uint8
    np.testing.assert_array_equal(out[~mask], obs[~mask])
    assert not np.array_equal(out[mask], obs[mask])
    np.testing.assert_array_equal(out, imaginer.inpaint(obs, mask, "a red mug", seed=0))
    np.testing.assert_array_equal(imaginer.inpaint(obs, np.zeros_like(mask), "a mug"), obs)
    with pytest.raises(ImaginationError, match="mask"):
        imaginer.inpaint(obs, mask[:-1], "a red mug")


def test_describe_says_where_inpainting_comes_from(imaginer: SD15Imaginer, sd_path: Path) -> None:
    d = imaginer.describe()
    assert d["backend"] == "sd15" and d["path"] == str(sd_path) and d["lora"] is None
    assert d["inpaint_path"] == "from text-to-image components"
    assert (d["steps"], d["guidance"], d["size"]) == (2, 7.5, SIZE)


def test_separate_inpaint_path(sd_path: Path) -> None:
    im = SD15Imaginer(path=str(sd_path), inpaint_path=str(sd_path), steps=2, size=SIZE)
    assert im.describe()["inpaint_path"] == str(sd_path)
    obs, mask = _observation(32, 32)
    out = im.inpaint(obs, mask, "a chair", seed=5)
    np.testing.assert_array_equal(out[~mask], obs[~mask])


def test_bad_paths_name_option_and_path(tmp_path: Path, sd_path: Path) -> None:
    missing = tmp_path / "no_such_sd"
    with pytest.raises(ImaginationError, match="path=.*no_such_sd"):
        SD15Imaginer(path=str(missing))
    broken = tmp_path / "broken_sd"
    broken.mkdir()
    (broken / "model_index.json").write_text("{not json")
    with pytest.raises(ImaginationError, match="path=.*broken_sd"):
        SD15Imaginer(path=str(broken))
    with pytest.raises(ImaginationError, match="inpaint_path=.*no_such_sd"):
        SD15Imaginer(path=str(sd_path), inpaint_path=str(missing))
    with pytest.raises(ImaginationError, match="lora=.*no_such_lora"):
        SD15Imaginer(path=str(sd_path), lora=str(tmp_path / "no_such_lora"))
    with pytest.raises(ImaginationError, match="path"):
        SD15Imaginer()


def test_lora_changes_the_image(imaginer: SD15Imaginer, sd_path: Path, lora_path: Path) -> None:
    with_lora = SD15Imaginer(path=str(sd_path), lora=str(lora_path), steps=2, size=SIZE)
    assert with_lora.describe()["lora"] == str(lora_path)
    caption = "a kitchen with a red mug"
    a = with_lora.imagine(caption, seed=0)
    np.testing.assert_array_equal(a, with_lora.imagine(caption, seed=0))
    assert not np.array_equal(a, imaginer.imagine(caption, seed=0))
    # the inpainting pipeline shares the adapted UNet
    obs, mask = _observation()
    assert not np.array_equal(
        with_lora.inpaint(obs, mask, caption, seed=0), imaginer.inpaint(obs, mask, caption, seed=0)
    )


def test_make_imaginer_with_string_options(imaginer: SD15Imaginer, sd_path: Path) -> None:
    im = make_imaginer("sd15", path=str(sd_path), steps="2", guidance="7.5", size="32", lora="none")
    assert isinstance(im, SD15Imaginer) and im.describe() == imaginer.describe()
    np.testing.assert_array_equal(im.imagine("a bed", 1), imaginer.imagine("a bed", 1))
    with pytest.raises(ImaginationError, match="bad options"):
        make_imaginer("sd15", path=str(sd_path), no_such_option=1)
    with pytest.raises(ImaginationError, match="steps"):
        make_imaginer("sd15", path=str(sd_path), steps="two")
    with pytest.raises(ImaginationError, match="size"):
        make_imaginer("sd15", path=str(sd_path), size="30")
