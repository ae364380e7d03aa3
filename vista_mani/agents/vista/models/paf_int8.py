"""int8 inference of the Perceptual Alignment Filter: its convolution stages on x86 (fbgemm).

Why: on the 2-core CPU the filter's convolutions were the largest per-step cost after inpainting
(about 38 ms a decision with two workers). Static int8 quantization (PyTorch FX, per-channel
weights, histogram-calibrated activations) runs them about twice as fast. The trained model stays
the fp32 ``paf.pt``; ``paf_int8.pt`` holds the quantized **encoder** (ResNet-18 stages), **decoder**
blocks and **head**, calibrated by :mod:`vista_mani.offline.paf_quantize` on train frames and
imaginations made as the agent makes them. The card beside it (``paf_int8.json``) records the
fidelity to fp32 on held-out train frames. The token projection, attention, LayerNorm, FiLM and the
text encoder stay fp32: they are a small share of the cost and carry the goal conditioning.

The int8 file is tied to one fp32 file by its SHA-256; a mismatch raises instead of mixing models.
"""

from __future__ import annotations

import copy
import hashlib
import warnings
from collections.abc import Callable
from pathlib import Path

import torch

from vista_mani.agents.vista.models.paf import PerceptualAlignmentFilter
from vista_mani.paths import model_file

DEFAULT_INT8 = model_file("paf_int8.pt")
FORMAT = "vista_mani.paf_int8/1"
ENGINE = "fbgemm"
"""The quantized kernels (x86 with AVX2); other machines use ``filter_precision=fp32``."""


class QuantizationError(ValueError):
    """An int8 filter that cannot be built or loaded (the message names the file and field)."""


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _use_engine() -> None:
    if ENGINE not in torch.backends.quantized.supported_engines:
        raise QuantizationError(
            f"int8 filter: this torch has no {ENGINE!r} quantized engine (supported: "
            f"{torch.backends.quantized.supported_engines}); use the option filter_precision=fp32"
        )
    torch.backends.quantized.engine = ENGINE


def _examples(model: PerceptualAlignmentFilter) -> dict[str, tuple[torch.Tensor, ...]]:
    """Example inputs of each quantized part (shapes only matter for tracing)."""
    side = model.cfg.image_size
    ch = model.encoder.out_channels
    out = {"encoder": (torch.zeros(1, 3, side, side),)}
    s = side // 2 ** (model.cfg.stages + 1)
    c_in = model.cfg.embed + ch[-1]
    for i, c_skip in enumerate(reversed(ch[:-1])):
        out[f"dec.{i}"] = (torch.zeros(1, c_in, s, s), torch.zeros(1, c_skip, 2 * s, 2 * s))
        c_in, s = c_skip, 2 * s
    out["head"] = (torch.zeros(1, c_in, s, s),)
    return out


def _parts(model: PerceptualAlignmentFilter) -> dict[str, torch.nn.Module]:
    parts = {"encoder": model.encoder, "head": model.head}
    parts.update({f"dec.{i}": m for i, m in enumerate(model.dec)})
    return parts


def _set_part(model: PerceptualAlignmentFilter, name: str, module: torch.nn.Module) -> None:
    if name.startswith("dec."):
        model.dec[int(name.split(".")[1])] = module
    else:
        setattr(model, name, module)


def _prepared(model: PerceptualAlignmentFilter) -> PerceptualAlignmentFilter:
    """A copy of ``model`` whose quantized parts carry observers (FX ``prepare_fx``)."""
    from torch.ao.quantization import get_default_qconfig_mapping
    from torch.ao.quantization.quantize_fx import prepare_fx

    _use_engine()
    q = copy.deepcopy(model).eval()
    mapping = get_default_qconfig_mapping(ENGINE)
    examples = _examples(q)
    with warnings.catch_warnings():  # torch's notice that FX quantization moves to torchao
        warnings.simplefilter("ignore")
        for name, part in _parts(q).items():
            _set_part(q, name, prepare_fx(part.eval(), mapping, examples[name]))
    return q


def _converted(prepared: PerceptualAlignmentFilter) -> PerceptualAlignmentFilter:
    from torch.ao.quantization.quantize_fx import convert_fx

    with warnings.catch_warnings():  # as in _prepared; and unobserved parts when loading
        warnings.simplefilter("ignore")
        for name, part in _parts(prepared).items():
            _set_part(prepared, name, convert_fx(part))
    return prepared.eval()


def quantize(
    model: PerceptualAlignmentFilter, calibrate: Callable[[PerceptualAlignmentFilter], None]
) -> PerceptualAlignmentFilter:
    """An int8 copy of ``model``; ``calibrate(copy)`` runs the forward passes the observers see
    (the agent's kind of inputs: frames, I_SD and I_inpaint through the encoder, the full filter)."""
    prepared = _prepared(model)
    with torch.no_grad():
        calibrate(prepared)
    return _converted(prepared)


def save_int8(path: str | Path, qmodel: PerceptualAlignmentFilter, fp32_sha: str, meta: dict):
    """The quantized parts' state, the fp32 file's SHA-256 and ``meta``; returns the file's bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {name: part.state_dict() for name, part in _parts(qmodel).items()}
    blob = {"format": FORMAT, "engine": ENGINE, "fp32_sha256": fp32_sha, "parts": state}
    blob["meta"] = meta
    tmp = path.with_suffix(".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)
    return path.stat().st_size


def load_int8(
    path: str | Path, model: PerceptualAlignmentFilter, fp32_sha: str
) -> PerceptualAlignmentFilter:
    """The int8 filter of ``model`` (the fp32 filter loaded from the file with ``fp32_sha``)."""
    p = Path(path)
    if not p.is_file():
        raise QuantizationError(
            f"int8 filter: {p} does not exist (make it: `python -m vista_mani.offline.paf_quantize`,"
            " or use the option filter_precision=fp32)"
        )
    with warnings.catch_warnings():  # quantized tensors' storage notice
        warnings.simplefilter("ignore")
        blob = torch.load(p, map_location="cpu", weights_only=False)
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise QuantizationError(f"int8 filter: {p} is not a {FORMAT} file")
    if blob.get("fp32_sha256") != fp32_sha:
        raise QuantizationError(
            f"int8 filter: {p} field fp32_sha256={str(blob.get('fp32_sha256'))[:12]}... was "
            f"calibrated for another fp32 filter (this one: {fp32_sha[:12]}...); re-run "
            "`python -m vista_mani.offline.paf_quantize` or use filter_precision=fp32"
        )
    q = _converted(_prepared(model))  # uncalibrated: the saved state replaces the observers'
    parts = _parts(q)
    if set(blob["parts"]) != set(parts):
        raise QuantizationError(
            f"int8 filter: {p} field parts={sorted(blob['parts'])} does not match this filter's "
            f"{sorted(parts)}"
        )
    for name, part in parts.items():
        part.load_state_dict(blob["parts"][name])
    return q


def read_meta(path: str | Path = DEFAULT_INT8) -> dict:
    """The ``meta`` of an int8 file ({} when absent)."""
    p = Path(path)
    if not p.is_file():
        return {}
    return dict(torch.load(p, map_location="cpu", weights_only=False).get("meta", {}))
