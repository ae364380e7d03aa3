"""The ``hf`` reasoner: a local LLaMA-family causal LM (optionally with a LoRA adapter).

The model writes the three-stage navigational CoT greedily (so a prompt always gets the same
answer), and the choice distribution comes from the model itself, not from the parsed text: the
generated text is teacher-forced up to "Answer:" and the next-token log-probabilities of the
candidate keys are renormalised over the candidates. That distribution's entropy is what the
imagination scheduler reads as uncertainty, so it must reflect the LM, not a one-hot.

Fine-tuning (:func:`finetune_lora`) uses the same :func:`render_chat` prompt and the shared
:func:`~vista_mani.agents.vista.reasoning.base.format_response` answers, so the adapter is trained on
exactly the text it must produce at run time. :func:`build_tiny_llama` makes the small offline
LLaMA the project trains on its own traces (and the tests use).
"""

from __future__ import annotations

import math
import random
import re
import time
from pathlib import Path
from typing import Any

from vista_mani.agents.vista.reasoning.base import (
    STOP,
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
SPECIAL_TOKENS = ("<unk>", "<s>", "</s>", "<pad>")
KEYS = ("A", "B", "C", "D", STOP)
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


def sft_train(
    model: Any,
    tok: Any,
    examples: list[dict],
    steps: int,
    lr: float,
    seed: int,
    batch: int,
    desc: str = "train",
    progress: bool = True,
    device: str = "cpu",
) -> list[float]:
    """Supervised steps on (prompt, response) pairs over the model's trainable parameters; the
    loss covers only the response (+ EOS). Batches cycle through a seeded shuffle. Returns the
    per-step losses. Shared by :func:`finetune_lora` and full fine-tuning of a tiny base."""
    import torch
    from tqdm import tqdm

    pad = tok.pad_token_id if tok.pad_token_id is not None else tok.eos_token_id
    seqs = []
    for ex in examples:
        p = encode_prompt(tok, render_chat(tok, SYSTEM, ex["prompt"]))
        eos = [tok.eos_token_id] if tok.eos_token_id is not None else []
        r = list(tok(ex["response"], add_special_tokens=False).input_ids) + eos
        seqs.append((p + r, [-100] * len(p) + r))
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=lr)
    rng = random.Random(seed)
    order: list[int] = []
    losses: list[float] = []
    bar = tqdm(range(steps), desc=desc, disable=not progress)
    for _ in bar:
        idx = []
        while len(idx) < min(batch, len(seqs)):
            if not order:
                order = list(range(len(seqs)))
                rng.shuffle(order)
            idx.append(order.pop())
        n = max(len(seqs[i][0]) for i in idx)
        ids = torch.full((len(idx), n), pad, dtype=torch.long)
        labels = torch.full((len(idx), n), -100, dtype=torch.long)
        mask = torch.zeros((len(idx), n), dtype=torch.long)
        for row, i in enumerate(idx):
            s, lab = seqs[i]
            ids[row, : len(s)] = torch.tensor(s)
            labels[row, : len(s)] = torch.tensor(lab)
            mask[row, : len(s)] = 1
        loss = model(
            input_ids=ids.to(device), attention_mask=mask.to(device), labels=labels.to(device)
        ).loss
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        losses.append(loss.item())
        bar.set_postfix(loss=f"{losses[-1]:.3f}")
    return losses


def finetune_lora(
    examples: list[dict],
    base: str,
    out: str,
    steps: int = 200,
    lr: float = 2e-4,
    rank: int = 8,
    seed: int = 0,
    batch: int = 4,
    progress: bool = True,
    device: str = "cpu",
) -> dict:
    """Train a LoRA adapter on (prompt, response) pairs and save it to ``out``.

    Each example is ``{"prompt": build_prompt text, "response": format_response text}``. The loss
    covers only the response (+ EOS), so the adapter learns to answer, not to echo prompts.
    Batches cycle through a seeded shuffle; the same inputs give the same adapter.
    """
    import torch
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForCausalLM, AutoTokenizer

    if not examples:
        raise ValueError("finetune_lora: no examples")
    for i, ex in enumerate(examples):
        if not isinstance(ex.get("prompt"), str) or not isinstance(ex.get("response"), str):
            raise ValueError(f"finetune_lora: example {i} needs str 'prompt' and 'response'")
    t0 = time.time()
    random.seed(seed)
    torch.manual_seed(seed)
    tok = AutoTokenizer.from_pretrained(base, local_files_only=True)
    model = AutoModelForCausalLM.from_pretrained(base, local_files_only=True, dtype=torch.float32)
    cfg = LoraConfig(
        task_type="CAUSAL_LM",
        r=rank,
        lora_alpha=2 * rank,
        lora_dropout=0.0,
        target_modules=["q_proj", "k_proj", "v_proj", "o_proj"],
    )
    model = get_peft_model(model, cfg).to(device)
    model.train()
    losses = sft_train(model, tok, examples, steps, lr, seed, batch, "lora", progress, device)
    Path(out).mkdir(parents=True, exist_ok=True)
    model.save_pretrained(out)
    return {
        "steps": steps,
        "examples": len(examples),
        "first_loss": losses[0] if losses else None,
        "final_loss": losses[-1] if losses else None,
        "minutes": (time.time() - t0) / 60,
        "rank": rank,
        "lr": lr,
        "seed": seed,
        "out": str(out),
    }


def evaluate_choices(
    reasoner: Reasoner, items: list[tuple[ReasoningInput, str]], cot: bool = True
) -> dict:
    """Accuracy against the expert key and mean log-prob the backend gives it (how ``hf`` and
    ``rules`` are compared on train-split validation); fallbacks counts unparsed answers."""
    if not items:
        raise ValueError("evaluate_choices: no items")
    hits, logp, fallbacks = 0, 0.0, 0
    for inp, expert in items:
        out = reasoner.reason(inp, cot=cot)
        hits += out.choice == expert
        logp += math.log(max(out.probs.get(expert, 0.0), 1e-12))
        fallbacks += "parse" in out.trace
    n = len(items)
    return {
        "backend": reasoner.name,
        "n": n,
        "accuracy": hits / n,
        "mean_logprob_expert": logp / n,
        "fallbacks": fallbacks,
    }


def build_tiny_llama(
    path: str | Path, vocab_texts: list[str], seed: int = 0, init_range: float = 0.1
) -> None:
    """Save a small random LLaMA (hidden 64, 2 layers) and a byte-level BPE tokenizer to ``path``.

    Byte-level BPE round-trips any text (newlines included, which the stage parser needs), and is
    trained on ``vocab_texts`` plus every "Answer: <key>" so each key is one token after the cue.
    Everything is built locally, so it works with no network. ``init_range`` is larger than
    LLaMA's 0.02: at hidden size 64 that default caps every logit near 1, so no adapter on the
    attention projections could ever make the model confident in an answer.
    """
    import torch
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
    from transformers import LlamaConfig, LlamaForCausalLM, PreTrainedTokenizerFast

    unk, bos, eos, pad = SPECIAL_TOKENS
    tk = Tokenizer(models.BPE(unk_token=unk))
    tk.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tk.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=2048,
        min_frequency=1,
        special_tokens=list(SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    cues = [" ".join(f"{ANSWER_CUE} {k}" for k in KEYS)] * 8
    tk.train_from_iterator([*vocab_texts, *cues], trainer)
    tk.post_processor = processors.TemplateProcessing(
        single=f"{bos} $A", pair=f"{bos} $A {bos} $B", special_tokens=[(bos, tk.token_to_id(bos))]
    )
    tok = PreTrainedTokenizerFast(
        tokenizer_object=tk, bos_token=bos, eos_token=eos, pad_token=pad, unk_token=unk
    )
    cfg = LlamaConfig(
        vocab_size=tk.get_vocab_size(),
        hidden_size=64,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=4,
        intermediate_size=128,
        max_position_embeddings=2048,
        bos_token_id=tok.bos_token_id,
        eos_token_id=tok.eos_token_id,
        pad_token_id=tok.pad_token_id,
        tie_word_embeddings=False,
        initializer_range=init_range,
    )
    torch.manual_seed(seed)
    model = LlamaForCausalLM(cfg)
    Path(path).mkdir(parents=True, exist_ok=True)
    model.save_pretrained(path)
    tok.save_pretrained(path)
