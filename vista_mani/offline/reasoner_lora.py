"""Fine-tuning of the ``hf`` reasoner: a tiny LLaMA built here, full and LoRA supervised training
on (prompt, response) pairs, and the held-out comparison of backends.

Run by ``vista-mani train reasoner`` (:mod:`vista_mani.offline.reasoner_traces` makes the pairs and
ships the result). Writes model folders only: :func:`build_tiny_llama` a base model + tokenizer,
:func:`train_full` that base again in place, :func:`finetune_lora` a peft adapter. Training uses the
runtime's own :func:`~vista_mani.agents.vista.reasoning.hf.render_chat` prompt and
:func:`~vista_mani.agents.vista.reasoning.base.format_response` answers, so the model is trained on
exactly the text it must produce at run time.
"""

from __future__ import annotations

import math
import random
import time
from pathlib import Path
from typing import Any

from vista_mani.agents.vista.reasoning.base import STOP, SYSTEM, Reasoner, ReasoningInput
from vista_mani.agents.vista.reasoning.hf import ANSWER_CUE, encode_prompt, render_chat

SPECIAL_TOKENS = ("<unk>", "<s>", "</s>", "<pad>")
KEYS = ("A", "B", "C", "D", STOP)
"""Every answer key; the tokenizer is trained so each is one token after the answer cue."""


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
    per-step losses. Shared by :func:`finetune_lora` and :func:`train_full`."""
    import torch
    from tqdm import tqdm

    pad = tok.pad_token_id if tok.pad_token_id is not None else tok.eos_token_id
    seqs = []
    for ex in examples:
        prompt = encode_prompt(tok, render_chat(tok, SYSTEM, ex["prompt"]))
        eos = [tok.eos_token_id] if tok.eos_token_id is not None else []
        response = list(tok(ex["response"], add_special_tokens=False).input_ids) + eos
        seqs.append((prompt + response, [-100] * len(prompt) + response))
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
            seq, lab = seqs[i]
            ids[row, : len(seq)] = torch.tensor(seq)
            labels[row, : len(seq)] = torch.tensor(lab)
            mask[row, : len(seq)] = 1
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


def train_full(
    examples: list[dict],
    base: str | Path,
    steps: int,
    lr: float,
    seed: int,
    batch: int,
    progress: bool = True,
) -> dict:
    """Train every weight of the tiny base on the pairs (response-only loss) and save it in place.

    Why: a random-init 64-wide LLaMA has no language to steer, so a LoRA adapter on its attention
    projections alone learns the answer format slowly; a short full pass first gives it one.
    """
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer

    t0 = time.time()
    torch.manual_seed(seed)
    tok = AutoTokenizer.from_pretrained(str(base), local_files_only=True)
    model = AutoModelForCausalLM.from_pretrained(str(base), local_files_only=True)
    model.train()
    losses = sft_train(model, tok, examples, steps, lr, seed, batch, "full", progress)
    model.save_pretrained(str(base))
    return {
        "steps": steps,
        "lr": lr,
        "batch": batch,
        "first_loss": losses[0] if losses else None,
        "final_loss": losses[-1] if losses else None,
        "minutes": (time.time() - t0) / 60,
    }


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
