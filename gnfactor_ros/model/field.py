"""The generalizable neural feature field (GNF): point, view, voxel feature -> rgb, sigma, feature.

Paper appendix "Generalizable Neural Field": input = xyz (3) + positional encoding (6 L = 36) +
view direction (3) + voxel feature v_x (128) = 170 -> Linear 512 -> 5 ResnetFC blocks -> ReLU ->
Linear 516 = rgb 3 (sigmoid) + density 1 (ReLU or softplus) + feature 512 (raw).

Parameters: paper config (170 -> 512, 5 blocks, 512 features) 2,978,820; CPU config (74 -> 128, 2
blocks, 384 features) 125,700.

Conventions: the volume is (B, C, X, Y, Z), volume[b, :, i, j, k] the voxel with x-index i,
y-index j, z-index k; points are metres in the robot base frame. The xyz the MLP sees (and the
positional encoding of it) is the point normalized by the scene box to [-1, 1] per axis, so the
field is independent of where the cell's box sits in the base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from gnfactor_ros.model.config import FieldConfig

Bounds = torch.Tensor | Sequence[float]


def _bounds(bounds: Bounds, like: torch.Tensor, name: str) -> torch.Tensor:
    """Return a scene bound as a (3,) tensor on `like`'s device and dtype."""
    value = torch.as_tensor(bounds, dtype=like.dtype, device=like.device)
    if value.shape != (3,):
        raise ValueError(f'{name} has shape {tuple(value.shape)}: expected (3,) (x, y, z)')
    return value


def normalize_points(points: torch.Tensor, bounds_min: Bounds,
                     bounds_max: Bounds) -> torch.Tensor:
    """Map base-frame points into the scene box's [-1, 1]^3: (..., 3) -> (..., 3)."""
    lo = _bounds(bounds_min, points, 'bounds_min')
    hi = _bounds(bounds_max, points, 'bounds_max')
    if not bool(torch.all(hi > lo)):
        raise ValueError(f'scene bounds min {lo.tolist()} max {hi.tolist()}: expected min < max')
    return (points - lo) / (hi - lo) * 2.0 - 1.0


def sample_volume(volume: torch.Tensor, points: torch.Tensor, bounds_min: Bounds,
                  bounds_max: Bounds) -> torch.Tensor:
    """Sample trilinear voxel features at base-frame points (B, ..., 3) -> (B, ..., C).

    volume is (B, C, X, Y, Z); bounds_min / bounds_max are the scene box corners (3,) in metres.

    align_corners=True: bounds_min lands on the centre of voxel 0 and bounds_max on the centre of
    voxel N-1 (as in the official code; the voxelizer's voxel i covers [min + i res, min + (i+1)
    res), so this stretches the grid by N / (N - 1), half a voxel at the borders). Points outside
    the box read zeros (padding 'zeros'), blending towards zero over the last half voxel.
    """
    if volume.dim() != 5:
        raise ValueError(f'volume shape {tuple(volume.shape)}: expected (B, C, X, Y, Z)')
    if points.dim() < 2 or points.shape[-1] != 3 or points.shape[0] != volume.shape[0]:
        raise ValueError(f'points shape {tuple(points.shape)}: expected (B, ..., 3) with '
                         f'B = {volume.shape[0]} (the volume batch)')
    batch, channels = volume.shape[:2]
    norm = normalize_points(points, bounds_min, bounds_max)               # (B, ..., 3)
    # grid_sample's last grid axis is ordered (W, H, D); our (X, Y, Z) layout puts x on D and z
    # on W, so the coordinate order is reversed to (z, y, x).
    grid = norm.flip(-1).reshape(batch, -1, 1, 1, 3).to(volume.dtype)    # (B, P, 1, 1, 3)
    out = F.grid_sample(volume, grid, mode='bilinear', padding_mode='zeros',
                        align_corners=True)                              # (B, C, P, 1, 1)
    out = out.reshape(batch, channels, -1).transpose(1, 2)               # (B, P, C)
    return out.reshape(*points.shape[:-1], channels)                     # (B, ..., C)


class PositionalEncoding(nn.Module):
    """NeRF gamma(p): sin and cos of 2^k * freq_factor * pi * p for k < L, per coordinate.

    Output order (pixelNeRF's): for each frequency k, the sines of all coordinates then the cosines
    of all coordinates, i.e. out[..., (2 k + s) D + d] with s = 0 sin, 1 cos and d the coordinate;
    for 3-D input the width is 6 L (36 at the paper's L = 6). The raw coordinates are not included
    here: the field concatenates them itself.
    """

    def __init__(self, num_frequencies: int, freq_factor: float = 1.0) -> None:
        super().__init__()
        if num_frequencies < 0 or freq_factor <= 0:
            raise ValueError(f'PositionalEncoding num_frequencies={num_frequencies}, '
                             f'freq_factor={freq_factor}: expected >= 0 and > 0')
        self.num_frequencies = num_frequencies
        freqs = freq_factor * math.pi * 2.0 ** torch.arange(num_frequencies)  # (L,)
        self.register_buffer('freqs', freqs, persistent=False)

    def out_dim(self, in_dim: int = 3) -> int:
        """Return the width of the encoding of an in_dim-vector: 2 L in_dim."""
        return 2 * self.num_frequencies * in_dim

    def forward(self, p: torch.Tensor) -> torch.Tensor:
        """Encode p: (..., D) -> (..., 2 L D)."""
        scaled = p.unsqueeze(-2) * self.freqs.to(p.dtype).unsqueeze(-1)    # (..., L, D)
        enc = torch.stack([torch.sin(scaled), torch.cos(scaled)], dim=-2)  # (..., L, 2, D)
        return enc.flatten(-3)                                             # (..., 2 L D)


class ResnetFCBlock(nn.Module):
    """pixelNeRF's ResnetBlockFC (pre-activation): x + fc_1(relu(fc_0(relu(x)))).

    Initialised as pixelNeRF: fc_0 Kaiming (fan in), fc_1 weights ZERO, biases zero, so every block
    starts as the identity and the deep MLP trains like a shallow one at first.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.fc_0 = nn.Linear(dim, dim)
        self.fc_1 = nn.Linear(dim, dim)
        self.activation = nn.ReLU()
        nn.init.kaiming_normal_(self.fc_0.weight, a=0.0, mode='fan_in')
        nn.init.zeros_(self.fc_0.bias)
        nn.init.zeros_(self.fc_1.weight)
        nn.init.zeros_(self.fc_1.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., dim) -> (..., dim)."""
        return x + self.fc_1(self.activation(self.fc_0(self.activation(x))))


@dataclass(frozen=True)
class FieldOutput:
    """What the field predicts at each sample point."""

    rgb: torch.Tensor       # (B, R, S, 3) in [0, 1]
    density: torch.Tensor   # (B, R, S) >= 0, per metre
    feature: torch.Tensor   # (B, R, S, F) raw (the teacher's feature space)


class NeuralFeatureField(nn.Module):
    """The GNF MLP over (normalized xyz, its PE, view direction, trilinear voxel feature)."""

    def __init__(self, config: FieldConfig, *, volume_channels: int) -> None:
        super().__init__()
        if volume_channels <= 0:
            raise ValueError(f'NeuralFeatureField volume_channels={volume_channels}: expected > 0')
        self.config = config
        self.volume_channels = volume_channels
        self.encoding = PositionalEncoding(config.pe_frequencies, config.pe_freq_factor)
        self.in_dim = (3 + self.encoding.out_dim(3) + (3 if config.use_view_dirs else 0)
                       + volume_channels + config.language_dim)
        self.lin_in = nn.Linear(self.in_dim, config.hidden_dim)
        self.blocks = nn.ModuleList(ResnetFCBlock(config.hidden_dim)
                                    for _ in range(config.num_blocks))
        self.activation = nn.ReLU()
        self.lin_out = nn.Linear(config.hidden_dim, 3 + 1 + config.feature_dim)
        for layer in (self.lin_in, self.lin_out):
            nn.init.kaiming_normal_(layer.weight, a=0.0, mode='fan_in')
            nn.init.zeros_(layer.bias)

    def forward(self, points: torch.Tensor, view_dirs: torch.Tensor | None, volume: torch.Tensor,
                bounds_min: Bounds, bounds_max: Bounds, *,
                language: torch.Tensor | None = None) -> FieldOutput:
        """Evaluate the field at points (B, R, S, 3) seen along view_dirs (B, R, 3).

        view_dirs are normalized here (any non-zero length works); they may be None only when
        the config has use_view_dirs false. language (B, language_dim) is required exactly when
        config.language_dim > 0 (the official code's language-conditioned field). Returns rgb
        (B, R, S, 3), density (B, R, S) and feature (B, R, S, F).
        """
        if points.dim() != 4 or points.shape[-1] != 3:
            raise ValueError(f'points shape {tuple(points.shape)}: expected (B, R, S, 3)')
        if volume.dim() != 5 or volume.shape[1] != self.volume_channels:
            raise ValueError(f'volume shape {tuple(volume.shape)}: expected (B, '
                             f'{self.volume_channels}, X, Y, Z)')
        xyz = normalize_points(points, bounds_min, bounds_max)            # (B, R, S, 3)
        parts = [xyz, self.encoding(xyz)]
        if self.config.use_view_dirs:
            if view_dirs is None or view_dirs.shape != points.shape[:2] + (3,):
                got = None if view_dirs is None else tuple(view_dirs.shape)
                raise ValueError(f'view_dirs shape {got}: expected '
                                 f'{tuple(points.shape[:2]) + (3,)} (B, R, 3)')
            dirs = F.normalize(view_dirs, dim=-1).unsqueeze(2)             # (B, R, 1, 3)
            parts.append(dirs.expand_as(points))                           # (B, R, S, 3)
        parts.append(sample_volume(volume, points, bounds_min, bounds_max).to(points.dtype))
        width = self.config.language_dim
        if width > 0:
            if language is None or language.shape != (points.shape[0], width):
                got = None if language is None else tuple(language.shape)
                raise ValueError(f'field language {got}: expected ({points.shape[0]}, {width}) '
                                 '(field.language_dim > 0)')
            parts.append(language[:, None, None, :].expand(*points.shape[:3], width))
        elif language is not None:
            raise ValueError('field got a language embedding but field.language_dim is 0')
        x = self.lin_in(torch.cat(parts, dim=-1))                          # (B, R, S, hidden)
        for block in self.blocks:
            x = block(x)                                                   # (B, R, S, hidden)
        out = self.lin_out(self.activation(x))                             # (B, R, S, 4 + F)
        sigma = out[..., 3]                                                # (B, R, S)
        if self.config.density_activation == 'relu':
            density = F.relu(sigma)
        else:
            density = F.softplus(sigma)
        return FieldOutput(rgb=torch.sigmoid(out[..., :3]), density=density,
                           feature=out[..., 4:])
