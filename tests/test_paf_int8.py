"""The int8 alignment filter: quantized convolutions, a file tied to its fp32 filter, the option."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from vista_mani.agents.api import PolicyOptionError  # noqa: E402
from vista_mani.agents.vista.components import build_filter  # noqa: E402
from vista_mani.agents.vista.models import paf, paf_int8  # noqa: E402

pytestmark = pytest.mark.skipif(
    paf_int8.ENGINE not in torch.backends.quantized.supported_engines,
    reason="no fbgemm quantized engine on this machine",
)


def _tiny(tmp_path, seed: int = 0):
    torch.manual_seed(seed)
    m = paf.PerceptualAlignmentFilter(paf.PAFConfig(image_size=32, out_size=16), vocab=("mug",))
    path = tmp_path / "paf.pt"
    paf.save_weights(path, m.eval(), 0.5, {})
    return paf.load_weights(path)[0], path


def _calibrate(model) -> None:
    g = model.encode_goal("mug")
    gen = torch.Generator().manual_seed(1)
    for _ in range(4):
        x = torch.rand(3, 3, 32, 32, generator=gen)
        model(x[:1], goal=g, imagined_features=model.encode_imagined(x[1:2], x[2:3]))


def _out(model, x):
    with torch.no_grad():
        feats = model.encode_imagined(x, x)
        return torch.sigmoid(model(x, goal=model.encode_goal("mug"), imagined_features=feats))


def test_int8_runs_quantized_convolutions_close_to_fp32_and_reloads_exactly(tmp_path):
    fp32, path = _tiny(tmp_path)
    q = paf_int8.quantize(fp32, _calibrate)
    # conv1 + bn1 + relu became one int8 module; the fp32 filter it was copied from is untouched
    assert type(q.encoder.conv1).__name__ == "ConvReLU2d"
    assert "quantized" in type(q.encoder.conv1).__module__
    assert type(fp32.encoder.conv1) is torch.nn.Conv2d
    x = torch.rand(1, 3, 32, 32, generator=torch.Generator().manual_seed(2))
    a, b = _out(fp32, x), _out(q, x)
    assert not torch.equal(a, b)  # it is a different computation ...
    assert float((a - b).abs().max()) < 0.1  # ... of nearly the same map
    sha = paf_int8.file_sha256(path)
    paf_int8.save_int8(tmp_path / "q.pt", q, sha, {"note": 1})
    again = paf_int8.load_int8(tmp_path / "q.pt", paf.load_weights(path)[0], sha)
    assert torch.equal(_out(again, x), b)
    assert paf_int8.read_meta(tmp_path / "q.pt") == {"note": 1}


def test_an_int8_file_of_another_fp32_filter_or_none_names_the_file(tmp_path):
    fp32, path = _tiny(tmp_path)
    q = paf_int8.quantize(fp32, _calibrate)
    paf_int8.save_int8(tmp_path / "q.pt", q, "0" * 64, {})
    with pytest.raises(paf_int8.QuantizationError, match=r"q\.pt field fp32_sha256=000000000000"):
        paf_int8.load_int8(tmp_path / "q.pt", fp32, paf_int8.file_sha256(path))
    with pytest.raises(paf_int8.QuantizationError, match=r"nothing\.pt does not exist"):
        paf_int8.load_int8(tmp_path / "nothing.pt", fp32, "x")


def test_the_filter_precision_option(tmp_path):
    fp32, path = _tiny(tmp_path)
    with pytest.raises(PolicyOptionError, match="filter_precision='int4'"):
        build_filter(str(path), "int4")
    model, threshold = build_filter(str(path), "fp32")
    assert threshold == 0.5 and isinstance(model.encoder.conv1, torch.nn.Conv2d)
    q = paf_int8.quantize(fp32, _calibrate)
    paf_int8.save_int8(tmp_path / "q.pt", q, paf_int8.file_sha256(path), {})
    model, _ = build_filter(str(path), "int8", str(tmp_path / "q.pt"))
    assert any("quantized" in type(m).__module__ for m in model.encoder.modules())
    other, _ = _tiny(tmp_path / "other", seed=1)
    paf_int8.save_int8(tmp_path / "other.pt", paf_int8.quantize(other, _calibrate), "1" * 64, {})
    with pytest.raises(
        PolicyOptionError, match="filter_precision=int8: int8 filter: .*fp32_sha256"
    ):
        build_filter(str(path), "int8", str(tmp_path / "other.pt"))


@pytest.mark.skipif(not paf_int8.DEFAULT_INT8.is_file(), reason="paf_int8.pt not shipped")
def test_the_shipped_int8_filter_belongs_to_the_shipped_fp32_filter():
    model, _ = build_filter(None, "int8")
    assert any("quantized" in type(m).__module__ for m in model.encoder.modules())
    meta = paf_int8.read_meta()
    assert meta["fidelity_heldout_train"]["mask_iou_mean"] > 0.8
