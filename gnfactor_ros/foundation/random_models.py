"""Randomly initialized language models written to a folder, for offline runs and tests.

No weights can be downloaded here, yet the paper configuration's language tower is CLIP's
(512-wide tokens). The real loading code (transformers' from_pretrained on a folder) then runs on
a CLIP text model of the right width built from a config: what the paper-config benchmark and the
CLIP tests use. Its tokens mean nothing; their shapes and cost are the real ones.
"""

from __future__ import annotations

import os

import torch

LETTERS = 'abcdefghijklmnopqrstuvwxyz'
MERGES = [('t', 'h'), ('th', 'e</w>'), ('r', 'e'), ('re', 'd</w>'), ('b', 'l'), ('bl', 'o')]


def tiny_clip_tokenizer() -> object:
    """A byte-level BPE CLIP tokenizer over lowercase letters (written here, not downloaded)."""
    from transformers import CLIPTokenizer
    vocab = {'<|startoftext|>': 0, '<|endoftext|>': 1}
    for token in [*LETTERS, *(c + '</w>' for c in LETTERS), *(a + b for a, b in MERGES)]:
        vocab.setdefault(token, len(vocab))
    return CLIPTokenizer(vocab=vocab, merges=MERGES)


def write_tiny_clip(folder: str | os.PathLike, *, seed: int = 0, hidden: int = 32,
                    positions: int = 77, subfolder: str = '',
                    tokenizer_subfolder: str | None = None) -> str:
    """Save a randomly initialized 2-layer CLIP text model + tokenizer under folder."""
    from transformers import CLIPTextConfig, CLIPTextModel
    tokenizer = tiny_clip_tokenizer()
    config = CLIPTextConfig(vocab_size=len(tokenizer), hidden_size=hidden,
                            intermediate_size=2 * hidden, num_hidden_layers=2,
                            num_attention_heads=4, max_position_embeddings=positions,
                            projection_dim=hidden, bos_token_id=tokenizer.bos_token_id,
                            eos_token_id=tokenizer.eos_token_id,
                            pad_token_id=tokenizer.pad_token_id)
    torch.manual_seed(seed)
    CLIPTextModel(config).save_pretrained(os.path.join(folder, subfolder))
    tokenizer_dir = subfolder if tokenizer_subfolder is None else tokenizer_subfolder
    tokenizer.save_pretrained(os.path.join(folder, tokenizer_dir))
    return str(folder)
