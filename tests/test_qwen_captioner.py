"""The Qwen2-VL captioner, run end to end on a tiny random Qwen2-VL built and saved by the test.

No weights can be downloaded, so the test makes a toy model (2 text layers, 1 vision block), a
word-level fast tokenizer with Qwen2-VL's special tokens and a minimal chat template, saves them
with ``save_pretrained`` and loads them back through the real transformers code path.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from vista_mani.agents.vista.captions.qwen import (  # noqa: E402
    CaptionerError,
    ImageOnlyQwen2VLProcessor,
    QwenVLCaptioner,
)

SPECIAL = [
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
]
WORDS = (
    "[UNK] a an the room kitchen bedroom with and mug red chair table bed sofa lamp plant you are "
    "helping robot find describe this view in one short phrase form < > ' . , : user assistant"
).split()
# What Qwen2-VL's own template emits for an image content item, kept to the essentials.
CHAT_TEMPLATE = (
    "{% for m in messages %}<|im_start|>{{ m['role'] }}\n"
    "{% if m['content'] is string %}{{ m['content'] }}{% else %}{% for c in m['content'] %}"
    "{% if c['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif c['type'] == 'text' %}{{ c['text'] }}{% endif %}{% endfor %}{% endif %}"
    "<|im_end|>\n{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _tokenizer():
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {t: i for i, t in enumerate(SPECIAL + WORDS)}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tok.decoder = decoders.WordPiece()  # joins words with spaces
    tok.add_special_tokens(SPECIAL)
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        unk_token="[UNK]",
        eos_token="<|im_end|>",
        pad_token="<|endoftext|>",
    )


def _model(tokenizer, zero_head: bool = False):
    from transformers import Qwen2VLConfig, Qwen2VLForConditionalGeneration

    ids = dict(zip(SPECIAL, tokenizer.convert_tokens_to_ids(SPECIAL), strict=True))
    config = Qwen2VLConfig(
        text_config={
            "vocab_size": len(tokenizer),
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "num_key_value_heads": 2,
            "max_position_embeddings": 256,
            # head_dim 16 -> 8 rotary frequencies split over (temporal, height, width)
            "rope_parameters": {
                "rope_type": "default",
                "rope_theta": 10000.0,
                "mrope_section": [2, 3, 3],
            },
            "bos_token_id": ids["<|endoftext|>"],
            "eos_token_id": ids["<|im_end|>"],
            "pad_token_id": ids["<|endoftext|>"],
        },
        vision_config={
            "depth": 1,
            "embed_dim": 32,
            "hidden_size": 32,  # the patch merger projects into the text model's hidden size
            "num_heads": 2,
            "mlp_ratio": 2,
            "patch_size": 14,
            "spatial_merge_size": 2,
            "temporal_patch_size": 2,
        },
        image_token_id=ids["<|image_pad|>"],
        video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"],
        vision_end_token_id=ids["<|vision_end|>"],
    )
    torch.manual_seed(0)
    model = Qwen2VLForConditionalGeneration(config).eval()
    if zero_head:  # all logits equal -> argmax is token 0, a special token -> empty caption
        with torch.no_grad():
            model.lm_head.weight.zero_()
    return model


def _image_processor():
    # The PIL backend: the default Qwen2VLImageProcessor is the torchvision one.
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import (
        Qwen2VLImageProcessorPil,
    )

    return Qwen2VLImageProcessorPil(min_pixels=56 * 56, max_pixels=56 * 56)  # 4 image tokens


def _save(path: Path, zero_head: bool = False, hub_layout: bool = False) -> Path:
    tokenizer = _tokenizer()
    _model(tokenizer, zero_head).save_pretrained(path)
    if hub_layout:  # how Qwen's own repos ship it: no processor_config.json
        tokenizer.save_pretrained(path)
        _image_processor().save_pretrained(path)
        (path / "chat_template.json").write_text(json.dumps({"chat_template": CHAT_TEMPLATE}))
    else:
        ImageOnlyQwen2VLProcessor(
            image_processor=_image_processor(), tokenizer=tokenizer, chat_template=CHAT_TEMPLATE
        ).save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def qwen_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _save(tmp_path_factory.mktemp("qwen2vl") / "model")


@pytest.fixture(scope="module")
def captioner(qwen_path: Path) -> QwenVLCaptioner:
    return QwenVLCaptioner(path=str(qwen_path), max_new_tokens=6, device="cpu")


def _view(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (64, 64, 3), dtype=np.uint8)


def test_dynamic_caption_is_deterministic(captioner: QwenVLCaptioner) -> None:
    a = captioner.dynamic("a red mug", _view())
    assert isinstance(a, str) and a and "\n" not in a and a == a.strip()
    assert captioner.dynamic("a red mug", _view()) == a
    assert captioner.empty_outputs == 0
    assert all(t not in a for t in SPECIAL)  # no control tokens
    assert len(a.split()) <= 6  # at most max_new_tokens words: the prompt is not echoed back


def test_static_caption_needs_no_model(captioner: QwenVLCaptioner) -> None:
    assert captioner.static("a red mug") == "a room with a red mug"
    assert captioner.static("red mug") == "a room with a red mug"
    assert captioner.static("  the  sofa ") == "a room with the sofa"
    assert captioner.static("An apple") == "a room with An apple"
    assert captioner.static("apple") == "a room with an apple"


def test_empty_generation_falls_back_visibly(tmp_path: Path) -> None:
    cap = QwenVLCaptioner(path=str(_save(tmp_path / "m", zero_head=True)), max_new_tokens=3)
    assert cap.dynamic("a red mug", _view()) == cap.static("a red mug")
    assert cap.empty_outputs == 1
    assert cap.describe()["empty_outputs"] == 1


def test_hub_layout_loads_the_same(tmp_path: Path, captioner: QwenVLCaptioner) -> None:
    cap = QwenVLCaptioner(path=str(_save(tmp_path / "m", hub_layout=True)), max_new_tokens="6")
    assert cap.max_new_tokens == 6
    assert cap.dynamic("a chair", _view(1)) == captioner.dynamic("a chair", _view(1))


def test_bad_inputs_raise(tmp_path: Path, captioner: QwenVLCaptioner) -> None:
    with pytest.raises(CaptionerError, match="no_such_qwen"):
        QwenVLCaptioner(path=str(tmp_path / "no_such_qwen"))
    broken = tmp_path / "broken_qwen"
    broken.mkdir()
    (broken / "config.json").write_text("{}")
    with pytest.raises(CaptionerError, match="broken_qwen"):
        QwenVLCaptioner(path=str(broken))
    with pytest.raises(CaptionerError, match="path"):
        QwenVLCaptioner()
    with pytest.raises(CaptionerError, match="max_new_tokens"):
        QwenVLCaptioner(path=str(tmp_path), max_new_tokens="many")
    with pytest.raises(CaptionerError, match="uint8"):
        captioner.dynamic("a red mug", _view().astype(np.float32))
    assert issubclass(CaptionerError, ValueError)
