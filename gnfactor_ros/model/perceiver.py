"""PerAct's Perceiver IO over the voxel volume, proprioception and language tokens.

v (B, C, N, N, N) -> Conv3d k=s=patch + ReLU -> (B, P, G, G, G), G = N / patch, flattened to G^3
tokens; proprio -> Linear + ReLU -> P, broadcast and concatenated per token -> token_dim = 2P;
language (B, L, lang_dim) -> Linear -> token_dim; the sequence [language, voxels]
(B, L + G^3, token_dim) gets a learned positional encoding. Latents (num_latents, latent_dim)
cross-attend to the sequence (+ GEGLU FF), run `depth` self-attention blocks, and the sequence
cross-attends back to them.
The language part is dropped, the rest reshaped to (B, token_dim, G, G, G), projected to
out_channels, trilinearly upsampled to N^3 and passed through ReLU: v_PT (B, out_channels, N^3).

Where the paper (REFERENCE section 2) is silent we follow PerAct's PerceiverVoxelLangEncoder:
- language tokens come FIRST in the sequence and the first L outputs are dropped (the paper's text
  says "remove the last 77"; only the positional-encoding index differs, the model is the same);
- residuals around the encoder cross-attention, every FF and every self-attention, but NOT around
  the decoder cross-attention: its output replaces the input sequence (PerAct does the same);
- dropout (config.dropout) on the attention weights of the encoder cross-attention and of the
  self-attention blocks; the decoder cross-attention has none (PerAct's decoder_dropout = 0);
- the positional encoding and latents start as standard normal noise, as in PerAct.
The output stage differs from PerAct's Conv3DUpsampleBlock (conv k5 at G^3, upsample, conv k5 at
N^3, 6.2M parameters and ~2 TFLOP at 100^3): the paper only asks for a trilinear upsample to
128 channels, so we project with a 1x1 conv. Trilinear weights sum to one, so a 1x1 conv (bias
included) commutes with the upsample and we apply it on the G^3 grid, 125x cheaper than at N^3.

Parameter count at load_config('paper').perceiver: 33,889,920. REFERENCE (paper appendix) quotes
25.2M "as PerAct": that is exactly the 6 latent self-attention blocks (6 x 4,201,472 = 25,208,832).
The rest is the encoder cross-attention + its FF (3.25M), the latents (1.05M), the positional
encoding over 8077 tokens (2.07M), the patchify conv (2.05M) and the small projections (0.16M).
"""

from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

from gnfactor_ros.model.attention import Attention, GEGLUFeedForward, PreNorm, _check_impl
from gnfactor_ros.model.config import PerceiverConfig


def linear_interpolation_matrix(n_in: int, n_out: int, *, device: torch.device,
                                dtype: torch.dtype) -> torch.Tensor:
    """(n_out, n_in) weights of 1-D linear upsampling, align_corners=False (torch's rule)."""
    source = ((torch.arange(n_out, device=device, dtype=torch.float64) + 0.5) * n_in / n_out
              - 0.5).clamp(min=0.0)                                   # (n_out,)
    low = source.floor().long().clamp(max=n_in - 1)
    high = (low + 1).clamp(max=n_in - 1)
    weight = source - low
    matrix = torch.zeros(n_out, n_in, device=device, dtype=torch.float64)
    rows = torch.arange(n_out, device=device)
    matrix.index_put_((rows, low), 1.0 - weight, accumulate=True)
    matrix.index_put_((rows, high), weight, accumulate=True)
    return matrix.to(dtype)


def trilinear_upsample(volume: torch.Tensor, size: int) -> torch.Tensor:
    """F.interpolate(mode='trilinear', align_corners=False) to size^3, as 3 separable matmuls.

    Trilinear interpolation is a product of three 1-D linear maps; applied one axis at a time it
    is three GEMMs, 3x faster on this CPU than torch's fused kernel at 128 x 20^3 -> 100^3.
    (B, C, G, G, G) -> (B, C, size, size, size).
    """
    g = volume.shape[-1]
    matrix = linear_interpolation_matrix(g, size, device=volume.device, dtype=volume.dtype)
    out = torch.matmul(volume, matrix.t())                            # (B, C, G, G, N) along z
    out = torch.matmul(matrix, out)                                   # (B, C, G, N, N) along y
    return torch.einsum('xi,bcijk->bcxjk', matrix, out)               # (B, C, N, N, N) along x


class PerceiverIO(nn.Module):
    """Perceiver IO: voxel patches + proprio + language in, a voxel feature volume v_PT out."""

    def __init__(self, config: PerceiverConfig, *, volume_channels: int, voxel_size: int,
                 attention_impl: str = 'fused') -> None:
        super().__init__()
        _check_impl(attention_impl)
        if volume_channels <= 0:
            raise ValueError(f'PerceiverIO volume_channels={volume_channels}: expected > 0')
        if voxel_size <= 0 or voxel_size % config.patch_size != 0:
            raise ValueError(f'PerceiverIO voxel_size={voxel_size}: expected a positive multiple '
                             f'of perceiver.patch_size={config.patch_size}')
        self.config = config
        self.volume_channels = volume_channels
        self.voxel_size = voxel_size
        self.grid = voxel_size // config.patch_size                  # G (paper: 20)
        c, p, d = config, config.patch_channels, config.token_dim
        self.patchify = nn.Conv3d(volume_channels, p, kernel_size=c.patch_size,
                                  stride=c.patch_size)
        self.proprio_proj = nn.Linear(c.proprio_dim, p)
        self.lang_proj = nn.Linear(c.lang_dim, d)
        self.pos_encoding = nn.Parameter(torch.randn(1, self.num_tokens, d))
        self.latents = nn.Parameter(torch.randn(c.num_latents, c.latent_dim))

        def ff() -> PreNorm:
            return PreNorm(c.latent_dim, GEGLUFeedForward(c.latent_dim, c.ff_mult))

        self.encoder_attn = PreNorm(
            c.latent_dim,
            Attention(query_dim=c.latent_dim, context_dim=d, heads=c.cross_heads,
                      dim_head=c.cross_dim_head, dropout=c.dropout, impl=attention_impl),
            context_dim=d)
        self.encoder_ff = ff()
        self.layers = nn.ModuleList([
            nn.ModuleList([
                PreNorm(c.latent_dim,
                        Attention(query_dim=c.latent_dim, heads=c.self_heads,
                                  dim_head=c.self_dim_head, dropout=c.dropout,
                                  impl=attention_impl)),
                ff(),
            ]) for _ in range(c.depth)])
        self.decoder_attn = PreNorm(
            d,
            Attention(query_dim=d, context_dim=c.latent_dim, heads=c.cross_heads,
                      dim_head=c.cross_dim_head, dropout=0.0, impl=attention_impl),
            context_dim=c.latent_dim)
        self.out_proj = nn.Conv3d(d, c.out_channels, kernel_size=1)

    @property
    def num_tokens(self) -> int:
        """Input sequence length: language tokens + voxel patches (paper: 77 + 8000)."""
        return self.config.lang_tokens + self.grid ** 3

    def _check_inputs(self, volume: torch.Tensor, proprio: torch.Tensor,
                      lang_tokens: torch.Tensor, lang_mask: torch.Tensor | None) -> None:
        c, n = self.config, self.voxel_size
        if volume.dim() != 5 or volume.shape[1] != self.volume_channels \
                or tuple(volume.shape[2:]) != (n, n, n):
            raise ValueError(f'PerceiverIO volume shape {tuple(volume.shape)}: expected '
                             f'(B, {self.volume_channels}, {n}, {n}, {n}) (voxel_size={n}, the '
                             'size this module was built for)')
        b = volume.shape[0]
        if tuple(proprio.shape) != (b, c.proprio_dim):
            raise ValueError(f'PerceiverIO proprio shape {tuple(proprio.shape)}: expected '
                             f'({b}, {c.proprio_dim}) (perceiver.proprio_dim)')
        if lang_tokens.dim() != 3 or lang_tokens.shape[0] != b:
            raise ValueError(f'PerceiverIO lang_tokens shape {tuple(lang_tokens.shape)}: '
                             f'expected ({b}, {c.lang_tokens}, {c.lang_dim})')
        if lang_tokens.shape[1] != c.lang_tokens:
            raise ValueError(f'PerceiverIO lang_tokens count {lang_tokens.shape[1]}: expected '
                             f'{c.lang_tokens} (perceiver.lang_tokens)')
        if lang_tokens.shape[2] != c.lang_dim:
            raise ValueError(f'PerceiverIO lang_tokens width {lang_tokens.shape[2]}: expected '
                             f'lang_dim={c.lang_dim} (perceiver.lang_dim)')
        if lang_mask is not None and (lang_mask.dtype != torch.bool
                                      or tuple(lang_mask.shape) != (b, c.lang_tokens)):
            raise ValueError(f'PerceiverIO lang_mask {lang_mask.dtype} '
                             f'{tuple(lang_mask.shape)}: expected torch.bool '
                             f'({b}, {c.lang_tokens}), True = real token')

    def tokens(self, volume: torch.Tensor, proprio: torch.Tensor,
               lang_tokens: torch.Tensor) -> torch.Tensor:
        """Build the input sequence with positional encoding: (B, L + G^3, token_dim)."""
        g = self.grid
        vox = F.relu(self.patchify(volume))                           # (B, P, G, G, G)
        b, p = vox.shape[:2]
        vox = vox.flatten(2).transpose(1, 2)                          # (B, G^3, P)
        prop = F.relu(self.proprio_proj(proprio))                     # (B, P)
        prop = prop[:, None, :].expand(b, g ** 3, p)                  # (B, G^3, P)
        lang = self.lang_proj(lang_tokens.to(vox.dtype))              # (B, L, token_dim)
        seq = torch.cat([lang, torch.cat([vox, prop], dim=-1)], dim=1)  # (B, L + G^3, 2P)
        return seq + self.pos_encoding

    def forward(self, volume: torch.Tensor, proprio: torch.Tensor, lang_tokens: torch.Tensor,
                lang_mask: torch.Tensor | None = None) -> torch.Tensor:
        """Map v (B, C, N, N, N), proprio (B, p), language (B, L, l) -> v_PT (B, out, N, N, N).

        lang_mask (B, L) bool, True = real token: padded tokens are not keys of the latents'
        cross-attention, so their content cannot reach the output.
        """
        self._check_inputs(volume, proprio, lang_tokens, lang_mask)
        c, g, n = self.config, self.grid, self.voxel_size
        seq = self.tokens(volume, proprio, lang_tokens)               # (B, L + G^3, D)
        b = seq.shape[0]
        key_mask = None
        if lang_mask is not None:
            voxels_on = torch.ones(b, g ** 3, dtype=torch.bool, device=seq.device)
            key_mask = torch.cat([lang_mask, voxels_on], dim=1)       # (B, L + G^3)
        x = self.latents[None].expand(b, -1, -1)                      # (B, M, latent_dim)
        x = self.encoder_attn(x, context=seq, key_mask=key_mask) + x
        x = self.encoder_ff(x) + x
        for self_attn, self_ff in self.layers:
            x = self_attn(x) + x
            x = self_ff(x) + x
        out = self.decoder_attn(seq, context=x)                       # (B, L + G^3, D)
        out = out[:, c.lang_tokens:]                                  # (B, G^3, D)
        out = out.transpose(1, 2).reshape(b, c.token_dim, g, g, g)    # (B, D, G, G, G)
        out = self.out_proj(out)                                      # (B, out, G, G, G)
        out = trilinear_upsample(out, n)                              # (B, out, N, N, N)
        return F.relu(out, inplace=True)                               # fresh tensor: no copy
