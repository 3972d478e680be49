"""The instruction as a per-voxel filter on the observed grid: extra input channels of the encoder.

encoder.language_query_channels = K > 0 appends K channels to the voxel grid before the 3D UNet:

    q_k(p) = occupancy(p) * LeakyReLU(w_k(l) . x(p) + b_k(l))        k < K

x(p) (10,) is the voxel's own grid vector (mean xyz in metres, rgb in [-1, 1], index / N,
occupancy) and w_k(l), b_k(l) come from one Linear on the instruction code l (the heads' FiLM
input: the mean token, and its whitened copy with heads.film_input whitened). So each channel is
a half-space in colour and position that the instruction chooses: "red" -> rgb . (1, -1, -1) > t,
"left" -> y > t. Empty voxels stay zero, as in the grid.

Why (measured on the shipped cpu pair, bench/learning_grounding/): the encoder sees no language,
and the FiLM only scales the heads' channels, so choosing "the red button" among 12 colours
needed the language-blind UNet to carry a "which colour is below me" code for every colour to the
air voxel of the pre-press keyframe, 4-5 voxels above the cap. Both policies sent every colour
instruction of a layout to the same button or block (the named one 24-36 of 72 first keyframes).
With the query, the UNet only has to carry ONE channel "the named thing is here" upwards, the
same for every colour. The paper's encoder has no such input (K = 0 there).
"""

from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

OCCUPANCY_CHANNEL = -1   # the last grid channel in both channel orders (core/voxelizer.py)


class LanguageVoxelQuery(nn.Module):
    """(grid (B, C, X, Y, Z), instruction code (B, D)) -> K query channels (B, K, X, Y, Z)."""

    def __init__(self, grid_channels: int, code_dim: int, channels: int,
                 slope: float = 0.02) -> None:
        super().__init__()
        if grid_channels < 1 or code_dim < 1 or channels < 1:
            raise ValueError(f'LanguageVoxelQuery grid_channels={grid_channels}, code_dim='
                             f'{code_dim}, channels={channels}: expected all >= 1')
        self.grid_channels = grid_channels
        self.code_dim = code_dim
        self.channels = channels
        self.slope = slope
        # Default init, not zero: at q = 0 the LeakyReLU passes back only slope x the gradient.
        self.hyper = nn.Linear(code_dim, channels * (grid_channels + 1))

    def forward(self, grid: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        """grid (B, C, X, Y, Z), code (B, D) -> (B, K, X, Y, Z), zero where the grid is empty."""
        if grid.dim() != 5 or grid.shape[1] != self.grid_channels:
            raise ValueError(f'LanguageVoxelQuery grid shape {tuple(grid.shape)}: expected '
                             f'(B, {self.grid_channels}, X, Y, Z)')
        if code.shape != (grid.shape[0], self.code_dim):
            raise ValueError(f'LanguageVoxelQuery code shape {tuple(code.shape)}: expected '
                             f'({grid.shape[0]}, {self.code_dim})')
        b, c = grid.shape[:2]
        params = self.hyper(code.to(grid.dtype)).view(b, self.channels, c + 1)   # (B, K, C+1)
        weight, bias = params[..., :c], params[..., c]                           # (B,K,C), (B,K)
        flat = grid.reshape(b, c, -1)                                            # (B, C, P)
        query = torch.baddbmm(bias.unsqueeze(-1), weight, flat)                  # (B, K, P)
        query = F.leaky_relu(query, self.slope) * flat[:, OCCUPANCY_CHANNEL:]    # (B, K, P)
        return query.view(b, self.channels, *grid.shape[2:])                     # (B,K,X,Y,Z)
