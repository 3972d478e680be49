"""Attention building blocks of PerAct's Perceiver IO (after lucidrains/perceiver-pytorch).

`Attention` keeps perceiver-pytorch's parameter layout (to_q without bias, one to_kv for keys and
values, to_out with bias) so parameter counts match PerAct, and offers two implementations of the
same math: 'fused' calls torch's scaled_dot_product_attention (flash / memory-efficient kernels
where the device has them; never materialises the (B, h, N, L) score matrix on those), 'einsum'
spells it out with einsum + softmax exactly as perceiver-pytorch does. The einsum path stays for
the benchmark and as the test oracle for the fused one.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
import torch.nn.functional as F

ATTENTION_IMPLS = ('fused', 'einsum')


def _check_impl(impl: str) -> None:
    if impl not in ATTENTION_IMPLS:
        raise ValueError(f'attention impl={impl!r}: expected one of {ATTENTION_IMPLS}')


class Attention(nn.Module):
    """Multi-head (cross-)attention: queries from x, keys and values from context (default x)."""

    def __init__(self, *, query_dim: int, context_dim: int | None = None, heads: int,
                 dim_head: int, dropout: float = 0.0, impl: str = 'fused') -> None:
        super().__init__()
        _check_impl(impl)
        for name, value in (('query_dim', query_dim), ('heads', heads), ('dim_head', dim_head)):
            if value <= 0:
                raise ValueError(f'Attention {name}={value}: expected a positive integer')
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f'Attention dropout={dropout}: expected in [0, 1)')
        context_dim = query_dim if context_dim is None else context_dim
        inner = heads * dim_head
        self.query_dim, self.context_dim = query_dim, context_dim
        self.heads, self.dim_head = heads, dim_head
        self.scale = dim_head ** -0.5
        self.dropout = dropout
        self.impl = impl
        self.to_q = nn.Linear(query_dim, inner, bias=False)
        self.to_kv = nn.Linear(context_dim, 2 * inner, bias=False)
        self.to_out = nn.Linear(inner, query_dim)

    def _split_heads(self, t: torch.Tensor) -> torch.Tensor:
        b, n, _ = t.shape
        return t.view(b, n, self.heads, self.dim_head).transpose(1, 2)  # (B, h, n, d)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None,
                key_mask: torch.Tensor | None = None) -> torch.Tensor:
        """Attend from x (B, N, query_dim) to context (B, L, context_dim): (B, N, query_dim).

        key_mask (B, L) bool: True = this key takes part. Every row must keep at least one key
        (checking that here would force a device sync on every call).
        """
        context = x if context is None else context
        if x.dim() != 3 or x.shape[-1] != self.query_dim:
            raise ValueError(f'Attention x shape {tuple(x.shape)}: expected (B, N, '
                             f'{self.query_dim})')
        if context.dim() != 3 or context.shape[-1] != self.context_dim \
                or context.shape[0] != x.shape[0]:
            raise ValueError(f'Attention context shape {tuple(context.shape)}: expected '
                             f'({x.shape[0]}, L, {self.context_dim})')
        if key_mask is not None and (key_mask.dtype != torch.bool
                                     or tuple(key_mask.shape) != tuple(context.shape[:2])):
            raise ValueError(f'Attention key_mask {key_mask.dtype} {tuple(key_mask.shape)}: '
                             f'expected torch.bool {tuple(context.shape[:2])}')
        q = self._split_heads(self.to_q(x))                          # (B, h, N, d)
        k, v = self.to_kv(context).chunk(2, dim=-1)
        k, v = self._split_heads(k), self._split_heads(v)             # (B, h, L, d) each
        mask = None if key_mask is None else key_mask[:, None, None, :]  # (B, 1, 1, L)
        p = self.dropout if self.training else 0.0
        if self.impl == 'fused':
            out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p,
                                                 scale=self.scale)    # (B, h, N, d)
        else:
            sim = torch.einsum('bhid,bhjd->bhij', q, k) * self.scale  # (B, h, N, L)
            if mask is not None:
                # perceiver-pytorch fills with -finfo.max rather than -inf: identical softmax
                # while one key survives, and no NaN from exp(-inf - -inf) on a masked row.
                sim = sim.masked_fill(~mask, -torch.finfo(sim.dtype).max)
            attn = F.dropout(sim.softmax(dim=-1), p=p, training=self.training)
            out = torch.einsum('bhij,bhjd->bhid', attn, v)            # (B, h, N, d)
        b, _, n, _ = out.shape
        out = out.transpose(1, 2).reshape(b, n, self.heads * self.dim_head)  # (B, N, h d)
        return self.to_out(out)                                       # (B, N, query_dim)


class PreNorm(nn.Module):
    """LayerNorm the input (and the context, when context_dim is given), then apply fn."""

    def __init__(self, dim: int, fn: nn.Module, *, context_dim: int | None = None) -> None:
        super().__init__()
        self.fn = fn
        self.norm = nn.LayerNorm(dim)
        self.norm_context = None if context_dim is None else nn.LayerNorm(context_dim)

    def forward(self, x: torch.Tensor, **kwargs: Any) -> torch.Tensor:
        """Return fn(norm(x), context=norm_context(context), ...): the shape fn gives, (B, N, dim).

        The context is normalised only when this block was built with a context_dim, as in
        perceiver-pytorch (self-attention blocks see the already-normalised x as their context).
        """
        if self.norm_context is not None:
            if kwargs.get('context') is None:
                raise ValueError('PreNorm built with context_dim needs a context= tensor')
            kwargs['context'] = self.norm_context(kwargs['context'])
        return self.fn(self.norm(x), **kwargs)


class GEGLU(nn.Module):
    """Gated GELU: split the last dimension in half, value * gelu(gate)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Map (..., 2 D) -> (..., D)."""
        value, gate = x.chunk(2, dim=-1)
        return value * F.gelu(gate)


class GEGLUFeedForward(nn.Module):
    """perceiver-pytorch's FeedForward: Linear(dim, 2 dim mult), GEGLU, Linear(dim mult, dim)."""

    def __init__(self, dim: int, mult: int = 4) -> None:
        super().__init__()
        if dim <= 0 or mult <= 0:
            raise ValueError(f'GEGLUFeedForward dim={dim}, mult={mult}: expected positive')
        self.net = nn.Sequential(nn.Linear(dim, dim * mult * 2), GEGLU(),
                                 nn.Linear(dim * mult, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Map (..., dim) -> (..., dim)."""
        return self.net(x)
