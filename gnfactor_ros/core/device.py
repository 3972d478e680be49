"""The torch device a component runs on, from its config string (one rule for every node,
teacher and command)."""

from __future__ import annotations

import torch


def resolve_device(name: str) -> torch.device:
    """'auto' -> the first CUDA device when there is one, else the CPU; 'cpu', 'cuda[:n]' as
    given, or ValueError naming the value when CUDA is asked for but absent (a node refuses
    at start-up instead of failing on its first tensor)."""
    if name == 'auto':
        return torch.device('cuda' if torch.cuda.is_available() else 'cpu')
    if name.startswith('cuda') and not torch.cuda.is_available():
        raise ValueError(f'device={name!r}: CUDA is not available here (use cpu or auto)')
    try:
        return torch.device(name)
    except RuntimeError as error:
        raise ValueError(f"device={name!r}: expected 'cpu', 'cuda[:n]' or 'auto' "
                         f'({error})') from None
