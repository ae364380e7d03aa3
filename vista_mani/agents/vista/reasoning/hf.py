"""The ``hf`` reasoner: a local LLaMA-family causal LM (optionally with a LoRA adapter).

The model writes the three-stage navigational CoT greedily (so a prompt always gets the same
answer), and the choice distribution comes from the model itself, not from the parsed text: the
generated text is teacher-forced up to "Answer:" and the next-token log-probabilities of the
candidate keys are renormalised over the candidates. That distribution's entropy is what the
imagination scheduler reads as uncertainty, so it must reflect the LM, not a one-hot.

:func:`render_chat` and :func:`encode_prompt` are shared with the trainer
(:mod:`vista_mani.offline.reasoner_lora`), so a fine-tuned model sees exactly the prompt text at
run time that it was trained on; this module only loads and runs a model.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

from vista_mani.agents.vista.reasoning.base import (
    SYSTEM,
    Reasoner,
    ReasonerError,
    ReasoningInput,
    ReasoningOutput,
    build_prompt,
    parse_response,
)

ANSWER_CUE = "Answer:"
# Same cue parse_response accepts, so teacher forcing stops where the parser reads the key.
_CUE = re.compile(r"answer\s*[:\-]", re.I)
_DTYPES = ("float32", "bfloat16", "float16")


def render_chat(tokenizer: Any, system: str, user: str) -> str:
    """The prompt text the model continues, identical at fine-tuning and inference time.

    The tokenizer's chat template is used when it has one (templates without a system role get
    the system text prepended to the user turn); otherwise a plain three-line format.
    """
    if getattr(tokenizer, "chat_template", None):
        msgs = [{"role": "system", "content": system}, {"role": "user", "content": user}]
        try:
            return tokenizer.apply_chat_template(msgs, tokenize=False, add_generation_prompt=True)
        except Exception:  # e.g. "System role not supported"
            msgs = [{"role": "user", "content": f"{system}\n\n{user}"}]
            return tokenizer.apply_chat_template(msgs, tokenize=False, add_generation_prompt=True)
    return f"System: {system}\nUser: {user}\nAssistant:"


def encode_prompt(tokenizer: Any, text: str) -> list[int]:
    """Token ids of a rendered prompt, with BOS exactly once (chat templates often write it)."""
    bos = getattr(tokenizer, "bos_token", None)
    add = not (bos and text.startswith(bos))
    return list(tokenizer(text, add_special_tokens=add).input_ids)


def _key_continuations(tokenizer: Any, keys: list[str]) -> dict[str, list[int]]:
    """Ids of each key as the tokenizer writes it right after "Answer:" (" B" etc.)."""
    head = tokenizer(ANSWER_CUE, add_special_tokens=False).input_ids
    out = {}
    for k in keys:
        full = tokenizer(f"{ANSWER_CUE} {k}", add_special_tokens=False).input_ids
        tail = full[len(head) :] if full[: len(head)] == head else []
        if not tail:  # merges across the cue: fall back to the key on its own
            tail = tokenizer(f" {k}", add_special_tokens=False).input_ids
        out[k] = list(tail)
    return out


def _softmax(logps: dict[str, float]) -> dict[str, float]:
    m = max(logps.values())
    ex = {k: math.exp(v - m) for k, v in logps.items()}
    z = sum(ex.values())
    return {k: v / z for k, v in ex.items()}


def _resolve_dtype(name: str) -> Any:
    import torch

    if name not in _DTYPES:
        raise ReasonerError(f"hf: option dtype={name!r}; expected one of {', '.join(_DTYPES)}")
    return getattr(torch, name)


class HFReasoner(Reasoner):
    """Local causal LM at ``path`` (+ optional peft ``lora``), greedy CoT, model-derived probs.

    Options (strings accepted, as from ``--agent-opt``): ``path`` (required), ``lora``,
    ``max_new_tokens`` (96), ``device`` (cpu), ``dtype`` (float32).
    """

    name = "hf"

    def __init__(
        self,
        path: str | None = None,
        lora: str | None = None,
        max_new_tokens: int | str = 96,
        device: str = "cpu",
        dtype: str = "float32",
    ):
        import torch
        from transformers import AutoModelForCausalLM, AutoTokenizer

        if path is None or not str(path).strip():
            raise ReasonerError("hf: option path (a local causal LM folder) is required")
        self.path = str(path)
        self.lora = str(lora) if lora not in (None, "") else None
        try:
            self.max_new_tokens = int(max_new_tokens)
        except (TypeError, ValueError) as e:
            raise ReasonerError(f"hf: option max_new_tokens={max_new_tokens!r}") from e
        if self.max_new_tokens < 1:
            raise ReasonerError(f"hf: option max_new_tokens={max_new_tokens!r} must be >= 1")
        self.device = str(device)
        self.dtype = str(dtype)
        torch_dtype = _resolve_dtype(self.dtype)
        if not Path(self.path).is_dir():
            raise ReasonerError(f"hf: option path={self.path!r} is not a local model folder")
        try:
            self.tokenizer = AutoTokenizer.from_pretrained(self.path, local_files_only=True)
            model = AutoModelForCausalLM.from_pretrained(
                self.path, local_files_only=True, dtype=torch_dtype
            )
        except Exception as e:  # any load failure is a bad option to the user
            raise ReasonerError(f"hf: option path={self.path!r}: cannot load model ({e})") from e
        if self.lora is not None:
            if not Path(self.lora).is_dir():
                raise ReasonerError(f"hf: option lora={self.lora!r} is not a local adapter folder")
            try:
                from peft import PeftModel

                model = PeftModel.from_pretrained(model, self.lora, is_trainable=False)
            except Exception as e:
                raise ReasonerError(f"hf: option lora={self.lora!r}: cannot load ({e})") from e
        try:
            self.model = model.to(self.device).eval()
        except Exception as e:  # e.g. cuda requested on a CPU machine
            raise ReasonerError(f"hf: option device={self.device!r}: {e}") from e
        tok = self.tokenizer
        self.pad_id = tok.pad_token_id if tok.pad_token_id is not None else tok.eos_token_id
        self._torch = torch
        self._cont_cache: dict[tuple[str, ...], dict[str, list[int]]] = {}

    def describe(self) -> dict:
        return {
            "backend": self.name,
            "path": self.path,
            "lora": self.lora,
            "max_new_tokens": self.max_new_tokens,
            "device": self.device,
            "dtype": self.dtype,
        }

    def _generate(self, prompt_ids: list[int]) -> str:
        torch = self._torch
        ids = torch.tensor([prompt_ids], device=self.device)
        with torch.no_grad():
            out = self.model.generate(
                input_ids=ids,
                attention_mask=torch.ones_like(ids),
                max_new_tokens=self.max_new_tokens,
                do_sample=False,
                temperature=None,
                top_p=None,
                top_k=None,
                pad_token_id=self.pad_id,
                eos_token_id=self.tokenizer.eos_token_id,
            )
        return self.tokenizer.decode(out[0, len(prompt_ids) :], skip_special_tokens=True)

    def _logprobs_after(self, ctx: list[int], keys: list[str]) -> tuple[dict[str, float], str]:
        """Log-prob of each key after ``ctx``: first token, or the whole key if first tokens
        collide (a tokenizer that splits e.g. "STOP" and "SIT" into a shared first piece)."""
        torch = self._torch
        cache_key = tuple(keys)
        if cache_key not in self._cont_cache:
            self._cont_cache[cache_key] = _key_continuations(self.tokenizer, keys)
        cont = self._cont_cache[cache_key]
        firsts = [cont[k][0] for k in keys]
        with torch.no_grad():
            if len(set(firsts)) == len(firsts):
                logits = self.model(input_ids=torch.tensor([ctx], device=self.device)).logits
                lp = torch.log_softmax(logits[0, -1].float(), dim=-1)
                return {k: float(lp[t]) for k, t in zip(keys, firsts, strict=True)}, ""
            out = {}
            for k in keys:
                seq = torch.tensor([ctx + cont[k]], device=self.device)
                lp = torch.log_softmax(self.model(input_ids=seq).logits[0].float(), dim=-1)
                pos = range(len(ctx) - 1, len(ctx) - 1 + len(cont[k]))
                out[k] = float(sum(lp[p, t] for p, t in zip(pos, cont[k], strict=True)))
            return out, "whole-key log-probs: candidate keys share a first token"

    def reason(self, inp: ReasoningInput, cot: bool = True) -> ReasoningOutput:
        keys = inp.keys
        if not keys:
            raise ReasonerError("hf: ReasoningInput has no candidates")
        prompt_ids = encode_prompt(
            self.tokenizer, render_chat(self.tokenizer, SYSTEM, build_prompt(inp, cot))
        )
        text = self._generate(prompt_ids)
        trace, choice = parse_response(text, keys)
        cues = list(_CUE.finditer(text))
        prefix = text[: cues[-1].end()] if cues else text.rstrip() + "\n" + ANSWER_CUE
        ctx = prompt_ids + list(self.tokenizer(prefix, add_special_tokens=False).input_ids)
        logps, note = self._logprobs_after(ctx, keys)
        probs = _softmax(logps)
        if note:
            trace["probs"] = note
        if choice is None:
            choice = max(keys, key=lambda k: probs[k])
            trace["parse"] = "fallback: argmax"
        return ReasoningOutput(
            choice=choice, probs=probs, trace=trace, text=text, backend=self.name
        )
