"""Building VISTA's pluggable parts from policy options: the reasoner and the imagination backend.

Why apart from the agent: the options are checked here (a missing path is a PolicyOptionError that
names the option) and the agent module stays about the per-step loop.
"""

from __future__ import annotations

from typing import Any

from vista_mani.agents.api import PolicyOptionError
from vista_mani.agents.vista.imagination.base import Imaginer, make_imaginer
from vista_mani.agents.vista.reasoning.base import Reasoner, ReasonerError


def make_reasoner(name: str, **options: Any) -> Reasoner:
    """A reasoner backend by name (``rules``, ``hf``, ``openai``); imported on first use."""
    if name == "rules":
        from vista_mani.agents.vista.reasoning.rules import RulesReasoner

        return RulesReasoner(**options)
    if name == "hf":
        from vista_mani.agents.vista.reasoning.hf import HFReasoner

        return HFReasoner(**options)
    if name == "openai":
        from vista_mani.agents.vista.reasoning.openai_client import OpenAIReasoner

        return OpenAIReasoner(**options)
    raise ReasonerError(f"unknown reasoner {name!r}; known: rules, hf, openai")


def build_reasoner(
    name: str,
    path: str | None,
    lora: str | None,
    url: str | None,
    model: str,
    reject_support: float | None = None,
    **levels: float | None,
) -> Reasoner:
    """The reasoner the policy options ask for; a missing or bad option is a PolicyOptionError.
    ``reject_support`` and ``levels`` (``verifier_accept``, ``verifier_reject``): the ``rules``
    backend's stage-2 levels, in [0, 1] (None: its default)."""
    opts: dict[str, Any] = {}
    for key, value in {"reject_support": reject_support, **levels}.items():
        if value is None:
            continue
        if name != "rules":
            raise PolicyOptionError(f"option {key}: only for reasoner=rules, not {name}")
        if not 0.0 <= float(value) <= 1.0:
            raise PolicyOptionError(f"option {key}={value}: must be in [0, 1]")
        opts[key] = float(value)
    if name == "hf":
        if not path:
            raise PolicyOptionError("reasoner=hf needs reasoner_path=DIR (a local causal LM)")
        opts = {"path": path, **({"lora": lora} if lora else {})}
    elif name == "openai":
        if not url:
            raise PolicyOptionError("reasoner=openai needs reasoner_url=http://HOST:PORT/v1")
        opts = {"url": url, "model": model}
    try:
        return make_reasoner(name, **opts)
    except ReasonerError as e:
        raise PolicyOptionError(str(e)) from e


def build_imaginer(backend: str, path: str | None, steps: int) -> Imaginer:
    """The imagination backend; ``path`` is the diffusion weights, or another backend's model."""
    options: dict[str, Any] = {"path": path} if path else {}
    if backend == "diffusion":
        options = {"steps": int(steps)}
        if path:
            options["weights"] = path
    return make_imaginer(backend, **options)


FILTER_PRECISIONS = ("int8", "fp32")


def build_filter(weights: str | None, precision: str | None, int8_weights: str | None = None):
    """(alignment filter, pixel threshold): the fp32 filter from ``weights`` (default the shipped
    ``paf.pt``), run in ``precision``: ``int8`` loads the quantized convolutions calibrated for
    exactly that fp32 file (:mod:`vista_mani.agents.vista.models.paf_int8`). ``None`` (the
    option's default): int8 for the shipped filter, fp32 for ``weights=PATH`` (a filter of one's
    own has no calibration until ``paf_quantize`` makes one)."""
    from vista_mani.agents.vista.models.paf import DEFAULT_WEIGHTS, load_weights

    if precision is None:
        precision = "fp32" if weights else "int8"
    if precision not in FILTER_PRECISIONS:
        raise PolicyOptionError(
            f"option filter_precision={precision!r}: must be one of {', '.join(FILTER_PRECISIONS)}"
        )
    path = weights or DEFAULT_WEIGHTS
    paf, threshold = load_weights(path)
    if precision == "int8":
        from vista_mani.agents.vista.models import paf_int8

        try:
            paf = paf_int8.load_int8(
                int8_weights or paf_int8.DEFAULT_INT8, paf, paf_int8.file_sha256(path)
            )
        except paf_int8.QuantizationError as e:
            raise PolicyOptionError(f"option filter_precision=int8: {e}") from e
    return paf, threshold


VERIFIERS = ("learned", "clip", "none")


def build_verifier(name: str, path: str | None):
    """Stage 2's crop verifier (:mod:`vista_mani.agents.vista.models.crop_verifier`), or None for
    ``none``; a bad name or file is a PolicyOptionError naming the option."""
    if name not in VERIFIERS:
        raise PolicyOptionError(f"option verifier={name!r}: must be one of {', '.join(VERIFIERS)}")
    if name == "none":
        return None
    if name == "clip" and not path:
        raise PolicyOptionError("verifier=clip needs verifier_path=DIR (a local CLIP checkpoint)")
    from vista_mani.agents.vista.models.crop_verifier import make_verifier

    try:
        return make_verifier(name, path)
    except Exception as e:  # VerifierError, or a local checkpoint failing in its own way
        raise PolicyOptionError(f"option verifier={name} (verifier_path={path!r}): {e}") from e
