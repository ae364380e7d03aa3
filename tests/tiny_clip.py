"""A tiny random CLIP checkpoint with a character-level tokenizer, saved offline (the real loaders'
tests: CoW's CLIP / OWL-ViT localizers, VISTA's CLIP crop verifier)."""

from __future__ import annotations

import torch

BOS, EOS = "<|startoftext|>", "<|endoftext|>"


def tokenizer():
    """CLIP's BPE tokenizer over byte-level characters, no merges: one token per character."""
    from tokenizers import pre_tokenizers
    from transformers import CLIPTokenizer

    chars = sorted(pre_tokenizers.ByteLevel.alphabet())
    vocab = {c: i for i, c in enumerate(chars)}
    vocab.update({c + "</w>": len(chars) + i for i, c in enumerate(chars)})
    vocab[BOS] = len(vocab)
    vocab[EOS] = len(vocab)  # the highest id: OWL-ViT pools at argmax(input_ids)
    return CLIPTokenizer(vocab=vocab, merges=[]), vocab


def text_config(vocab: dict, max_len: int) -> dict:
    return dict(
        vocab_size=len(vocab),
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=2,
        max_position_embeddings=max_len,
        bos_token_id=vocab[BOS],
        eos_token_id=vocab[EOS],
        pad_token_id=vocab[EOS],
    )


VISION = dict(
    hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2, patch_size=8
)


def save_tiny_clip(d):
    """Save a seeded tiny CLIPModel and its tokenizer to the folder ``d``; returns ``d``."""
    from transformers import CLIPConfig, CLIPModel

    tok, vocab = tokenizer()
    cfg = CLIPConfig(
        text_config=text_config(vocab, 77),
        vision_config=dict(VISION, image_size=32),
        projection_dim=16,
    )
    torch.manual_seed(0)
    CLIPModel(cfg).save_pretrained(d)
    tok.save_pretrained(d)
    return d
