"""The four Q heads of PerAct / GNFactor on the fused volume u = (v, v_PT).

Paper (appendix, REFERENCE 2): Q_trans is "a 3D convolutional layer": Conv3d k3 (u) -> 1 channel,
one logit per voxel (B, X, Y, Z). Q_rot, Q_open and Q_collide share one MLP on [global max pool
of u (B, C), 3D spatial softmax of u (B, 3 C)], Linear -> mlp_hidden -> ReLU -> Linear ->
mlp_hidden -> ReLU -> Linear -> 3 R + 2 + 2 (PerAct's dense0, dense1, rot_grip_collision_ff).

heads.action_features 'local' adds to the MLP's input the features of u at the translation
voxel (B, C) and the proprioception (B, 4): global pooling alone gives every keyframe of one
scene the same rotation (measured: one roll for every open_drawer sample, 65 degrees off). The
voxel is the label's in training (teacher forcing, as the target is known) and the argmax of
Q_trans at inference, so the two heads agree on where the gripper goes.

heads.fuse_channels > 0 first applies PerAct's `final` block, u = ReLU(Conv3d k3 (u) -> fuse);
heads.fuse_kernel_size 1 makes it a per-voxel layer, 27x cheaper, still non-linear.
The official GNFactor code has it (256 -> 128): at 100^3 that one conv is 1.8 TFLOP per sample,
about 7x the rest of the network, so the paper's single conv (fuse_channels 0) is the default.

The global and local read-outs run as one autograd function (model/volume_pool.py: one
gradient volume instead of four); spatial_softmax_3d below is its reference. The spatial softmax
follows PerAct's SpatialSoftmax3D (fixed temperature 0.01, coordinates
linspace(-1, 1, n) per axis) with one fix: PerAct builds its grids with np.meshgrid's default 'xy'
indexing, which swaps the first two axes of the expected coordinate; ours reads x from axis 2,
y from axis 3, z from axis 4 of (B, C, X, Y, Z).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn
import torch.nn.functional as F

from gnfactor_ros.model.config import HeadsConfig
from gnfactor_ros.model.volume_pool import volume_readout

SPATIAL_SOFTMAX_TEMPERATURE = 0.01  # PerAct's constant: sharp enough to track a single peak
GRIPPER_CLASSES = 2
COLLISION_CLASSES = 2


def _check_volume(name: str, volume: torch.Tensor, dims: int) -> None:
    if volume.dim() != dims:
        expected = '(B, C, X, Y, Z)' if dims == 5 else '(B, X, Y, Z)'
        raise ValueError(f'{name} shape {tuple(volume.shape)}: expected {expected}')


class OneChannelConv3d(nn.Conv3d):
    """Conv3d(C -> 1, k3, pad 1) computed as one matmul to the 27 taps and a shifted sum.

    Same parameters (state_dict-compatible) and same result as nn.Conv3d; oneDNN runs a
    single-output-channel 3D conv far below its matmul speed (about 6x slower at 256 x 100^3 on
    2 cores), while (27, C) @ (C, X Y Z) is one large GEMM.
    """

    def __init__(self, in_channels: int) -> None:
        super().__init__(in_channels, 1, kernel_size=3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, X, Y, Z) -> (B, 1, X, Y, Z)."""
        b, c, nx, ny, nz = x.shape
        taps = self.weight.reshape(c, 27).t()                        # (27, C), (dx, dy, dz) order
        # bmm, not matmul: matmul folds (27, C) @ (B, C, N) into one (B N, C) GEMM whose input
        # gradient comes back transposed, and adding that to the read-out's contiguous gradient
        # of the same volume cost 73 ms of a 470 ms training step at 40^3 (strided add). bmm at
        # inference too: oneDNN's 1x1 conv to 27 channels tied at 40^3 and made the paper
        # forward 1.22x slower (3.63 vs 2.97 s, 2 threads, 2-core AVX2 VM).
        y = torch.bmm(taps.expand(b, 27, c), x.reshape(b, c, -1))     # (B, 27, X Y Z)
        out = _ShiftedTapSum.apply(y.reshape(b, 27, nx, ny, nz))      # (B, X, Y, Z)
        return (out + self.bias.view(1, 1, 1, 1)).unsqueeze(1)


def _tap_windows(nx: int, ny: int, nz: int):
    """The 27 (dx, dy, dz) windows of a 1-padded (X+2, Y+2, Z+2) grid, in weight order."""
    for k in range(27):
        dx, dy, dz = k // 9, (k // 3) % 3, k % 3
        yield k, (slice(dx, dx + nx), slice(dy, dy + ny), slice(dz, dz + nz))


class _ShiftedTapSum(torch.autograd.Function):
    """out[p] = sum_k taps[k, p + d_k - 1] over the 27 neighbours (zero outside the grid).

    (B, 27, X, Y, Z) -> (B, X, Y, Z). Autograd through 27 slices of a padded tensor allocates a
    full padded gradient per slice (27 x 16 MB at 40^3, most of a training step's head time);
    the backward here gathers the 27 windows of ONE padded gradient instead.
    """

    @staticmethod
    def forward(ctx, taps: torch.Tensor) -> torch.Tensor:  # noqa: ANN001 - autograd context
        b, _, nx, ny, nz = taps.shape
        padded = F.pad(taps, (1, 1, 1, 1, 1, 1))                      # (B, 27, X+2, Y+2, Z+2)
        out = taps.new_zeros(b, nx, ny, nz)
        for k, (sx, sy, sz) in _tap_windows(nx, ny, nz):
            out += padded[:, k, sx, sy, sz]
        return out

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor) -> torch.Tensor:  # noqa: ANN001
        _, nx, ny, nz = grad_out.shape
        # Tap k at voxel q feeds out[q - d_k + 1]: read the grad at the mirrored window.
        padded = F.pad(grad_out, (1, 1, 1, 1, 1, 1))                  # (B, X+2, Y+2, Z+2)
        grads = []
        for k in range(27):
            dx, dy, dz = k // 9, (k // 3) % 3, k % 3
            grads.append(padded[:, 2 - dx:2 - dx + nx, 2 - dy:2 - dy + ny, 2 - dz:2 - dz + nz])
        return torch.stack(grads, dim=1)                               # (B, 27, X, Y, Z)


def spatial_softmax_3d(features: torch.Tensor,
                       temperature: float = SPATIAL_SOFTMAX_TEMPERATURE) -> torch.Tensor:
    """Return the softmax-weighted mean normalised (x, y, z) per channel: (B, C, ...) -> (B, 3 C).

    Layout [c0 x, c0 y, c0 z, c1 x, ...] as PerAct's; voxel index i on an axis of n voxels has
    coordinate -1 + 2 i / (n - 1) (-1 when n == 1).
    """
    _check_volume('spatial_softmax_3d features', features, 5)
    if temperature <= 0:
        raise ValueError(f'spatial_softmax_3d temperature={temperature}: expected > 0')
    b, c, nx, ny, nz = features.shape
    probs = F.softmax(features.flatten(2) / temperature, dim=-1)  # (B, C, X Y Z)
    probs = probs.view(b, c, nx, ny, nz)                           # (B, C, X, Y, Z)

    def expect(marginal: torch.Tensor) -> torch.Tensor:
        n = marginal.shape[-1]
        coords = torch.linspace(-1.0, 1.0, n, device=marginal.device, dtype=marginal.dtype)
        return (marginal * coords).sum(-1)                         # (B, C)

    # Marginalise before weighting: three small reductions instead of three (X, Y, Z) grids.
    ex = expect(probs.sum(dim=(3, 4)))
    ey = expect(probs.sum(dim=(2, 4)))
    ez = expect(probs.sum(dim=(2, 3)))
    return torch.stack([ex, ey, ez], dim=-1).reshape(b, 3 * c)     # (B, 3 C)


def masked_token_mean(tokens: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of (B, L, D) tokens over the real ones (mask (B, L) bool, None = all): (B, D)."""
    if mask is None:
        return tokens.mean(dim=1)
    weights = mask.to(tokens.dtype).unsqueeze(-1)                    # (B, L, 1)
    return (tokens * weights).sum(dim=1) / weights.sum(dim=1).clamp_min(1.0)


class LanguageFiLM(nn.Module):
    """u -> u * (1 + gamma(l)) + beta(l) per channel, l the instruction's mean token (B, D).

    Why: without it the instruction reaches Q_trans only through v_PT, a linear term at the
    Perceiver's patch scale (8 cm in the cpu config). At 10000 steps the PerAct baseline still
    sent 38% of its OWN training demos' first keyframes > 3 cm off (top drawer -> middle, left
    tap -> right), while later keyframes, which can follow the gripper, were 0-5%: the first
    keyframe is where the instruction alone decides. A multiplicative gate lets "red" or "top"
    select the volume's channels. Zero-initialized: training starts from the unconditioned heads.
    """

    def __init__(self, language_dim: int, channels: int, whitened: bool = False) -> None:
        super().__init__()
        self.channels = channels
        self.whitened = whitened
        # whitened: the projection also reads the pooled instruction whitened over the training
        # instructions (set_instruction_statistics; both buffers travel in the checkpoint).
        # Why: one task's instructions have mean-token cosines of 0.93-0.98 (left vs right tap),
        # so a linear map of the raw mean gives them FiLM outputs 10x closer than two tasks'
        # (1.2-1.5 vs 14-17). With these buffers at zero (never set) the extra input is zero.
        if whitened:
            self.register_buffer('instruction_mean', torch.zeros(language_dim))
            self.register_buffer('instruction_whitening', torch.zeros(language_dim, language_dim))
        self.project = nn.Linear(language_dim * (2 if whitened else 1), 2 * channels)
        nn.init.zeros_(self.project.weight)
        nn.init.zeros_(self.project.bias)

    @torch.no_grad()
    def set_instruction_statistics(self, pooled: torch.Tensor) -> int:
        """pooled (I, D): the masked mean tokens of the I distinct training instructions.

        Sets the whitening x -> W (x - mean): W's rows are the principal directions of the
        centred instructions scaled to unit variance; directions with a singular value below
        1e-4 of the largest are left at zero (they carry no instruction, only float noise).
        Returns the number of directions kept (at most I - 1).
        """
        if not self.whitened:
            raise RuntimeError('set_instruction_statistics needs heads.film_input whitened')
        features = self.instruction_mean.shape[0]
        if pooled.dim() != 2 or pooled.shape[1] != features or pooled.shape[0] < 2:
            raise ValueError(f'instruction embeddings {tuple(pooled.shape)}: expected (I, '
                             f'{features}) with I >= 2 distinct instructions')
        pooled = pooled.double().cpu()
        mean = pooled.mean(dim=0)                                              # (D,)
        _, singular, directions = torch.linalg.svd(pooled - mean, full_matrices=False)
        keep = singular > 1e-4 * singular[0]                                   # (K,)
        scale = (pooled.shape[0] ** 0.5) / singular[keep]                      # (K,) 1 / std
        whitening = torch.zeros(features, features, dtype=torch.float64)
        whitening[:int(keep.sum())] = directions[keep] * scale[:, None]        # (K, D) rows
        self.instruction_mean.copy_(mean)
        self.instruction_whitening.copy_(whitening)
        return int(keep.sum())

    def film_input(self, pooled: torch.Tensor) -> torch.Tensor:
        """pooled (B, D) -> the projection's input (B, D), or (B, 2 D) with its whitened copy."""
        if not self.whitened:
            return pooled
        centred = pooled - self.instruction_mean.to(pooled.dtype)
        return torch.cat([pooled, centred @ self.instruction_whitening.to(pooled.dtype).T], dim=1)

    def forward(self, volume: torch.Tensor | Sequence[torch.Tensor], lang_tokens: torch.Tensor,
                lang_mask: torch.Tensor | None) -> torch.Tensor:
        """volume (B, C, X, Y, Z), or its channel blocks [(B, C_i, X, Y, Z), ...] in channel
        order; lang_tokens (B, L, D), lang_mask (B, L) -> (B, C, X, Y, Z).

        Without autograd the blocks are written straight into the output (the policy passes
        v and v_PT): the cat before the FiLM was a second pass over the fused volume and a
        second fresh allocation (6.3 -> 2.6 ms at 64 x 40^3, 1 thread).
        """
        parts = [volume] if isinstance(volume, torch.Tensor) else list(volume)
        for part in parts:
            _check_volume('LanguageFiLM volume', part, 5)
        channels = sum(part.shape[1] for part in parts)
        if channels != self.channels:
            raise ValueError(f'LanguageFiLM volume has {channels} channels '
                             f'({[tuple(p.shape) for p in parts]}); expected {self.channels}')
        pooled = masked_token_mean(lang_tokens.to(parts[0].dtype), lang_mask)  # (B, D)
        gamma, beta = self.project(self.film_input(pooled)).chunk(2, dim=1)  # (B, C) each
        scale, shift = (1.0 + gamma)[:, :, None, None, None], beta[:, :, None, None, None]
        if torch.is_grad_enabled() and (self.project.weight.requires_grad
                                        or any(part.requires_grad for part in parts)):
            fused = parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)
            return torch.addcmul(shift, fused, scale)
        out = parts[0].new_empty((parts[0].shape[0], channels, *parts[0].shape[2:]))
        start = 0
        for part in parts:                                  # out= has no autograd: no_grad only
            end = start + part.shape[1]
            torch.addcmul(shift[:, start:end], part, scale[:, start:end], out=out[:, start:end])
            start = end
        return out


@dataclass(frozen=True)
class QOutput:
    """Logits of the four Q heads."""

    translation: torch.Tensor   # (B, X, Y, Z): one logit per voxel
    rotation: torch.Tensor      # (B, 3, rotation_bins): Euler x, y, z bins
    gripper: torch.Tensor       # (B, 2): closed / open
    collision: torch.Tensor     # (B, 2): avoid / ignore collisions


@dataclass(frozen=True)
class TopVoxels:
    """The k highest translation logits per batch element, best first."""

    indices: torch.Tensor       # (B, k, 3) int64 voxel index (x, y, z)
    values: torch.Tensor        # (B, k) logits


class QHeads(nn.Module):
    """Translation, rotation, gripper and collision Q heads on the fused volume (v, v_PT)."""

    def __init__(self, config: HeadsConfig, *, in_channels: int, proprio_dim: int = 4) -> None:
        super().__init__()
        if in_channels < 2:
            raise ValueError(f'QHeads in_channels={in_channels}: expected >= 2 (v and v_PT)')
        self.config = config
        self.in_channels = in_channels
        fused = config.fuse_channels or in_channels
        kernel = config.fuse_kernel_size
        self.fuse = (nn.Sequential(nn.Conv3d(in_channels, fused, kernel_size=kernel,
                                             padding=kernel // 2),
                                   nn.ReLU()) if config.fuse_channels else nn.Identity())
        self.translation = OneChannelConv3d(fused)
        hidden = config.mlp_hidden
        self.num_logits = 3 * config.rotation_bins + GRIPPER_CLASSES + COLLISION_CLASSES
        self.local = config.action_features == 'local'
        mlp_in = 4 * fused + (fused + proprio_dim if self.local else 0)
        self.proprio_dim = proprio_dim
        self.mlp = nn.Sequential(
            nn.Linear(mlp_in, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, self.num_logits))

    def forward(self, volume: torch.Tensor, proprio: torch.Tensor | None = None,
                target_index: torch.Tensor | None = None,
                voxel_mask: torch.Tensor | None = None) -> QOutput:
        """Map (v, v_PT) (B, C, X, Y, Z) to QOutput (translation (B, X, Y, Z), ...).

        'local' heads also take proprio (B, 4) and target_index (B, 3) int64, the voxel whose
        features they read; None reads the argmax of the translation logits, restricted to
        voxel_mask (X, Y, Z) bool when given.
        """
        _check_volume('QHeads volume', volume, 5)
        if volume.shape[1] != self.in_channels:
            raise ValueError(f'QHeads volume channels {volume.shape[1]}: expected '
                             f'in_channels={self.in_channels}')
        b = volume.shape[0]
        u = self.fuse(volume)                                         # (B, C_u, X, Y, Z)
        translation = self.translation(u).squeeze(1)                  # (B, X, Y, Z)
        if self.local:
            if proprio is None or proprio.shape != (b, self.proprio_dim):
                raise ValueError(f"'local' QHeads need proprio ({b}, {self.proprio_dim}); got "
                                 f'{None if proprio is None else tuple(proprio.shape)}')
            if target_index is None:
                masked = translation if voxel_mask is None else translation.masked_fill(
                    ~voxel_mask, float('-inf'))
                target_index = translation_argmax(masked.detach())   # (B, 3)
            if target_index.shape != (b, 3):
                raise ValueError(f'target_index shape {tuple(target_index.shape)}: expected '
                                 f'({b}, 3)')
        # [max (B, C_u), spatial softmax (B, 3 C_u), u at the voxel (B, C_u) when local]
        readout = volume_readout(u, target_index if self.local else None,
                                 SPATIAL_SOFTMAX_TEMPERATURE)
        parts = [readout, proprio.to(readout.dtype)] if self.local else [readout]
        logits = self.mlp(torch.cat(parts, dim=1))                    # (B, 3 R + 4)
        bins = self.config.rotation_bins
        rotation = logits[:, :3 * bins].reshape(b, 3, bins)           # (B, 3, R)
        gripper = logits[:, 3 * bins:3 * bins + GRIPPER_CLASSES]      # (B, 2)
        collision = logits[:, 3 * bins + GRIPPER_CLASSES:]            # (B, 2)
        return QOutput(translation=translation, rotation=rotation, gripper=gripper,
                       collision=collision)


def translation_argmax(translation_logits: torch.Tensor) -> torch.Tensor:
    """Return the voxel index (x, y, z) of the highest logit: (B, X, Y, Z) -> (B, 3) int64."""
    return top_voxels(translation_logits, 1).indices[:, 0]           # (B, 3)


def top_voxels(translation_logits: torch.Tensor, k: int) -> TopVoxels:
    """Return the k best voxels: indices (B, k, 3) int64, (x, y, z) order, logits (B, k)."""
    _check_volume('translation_logits', translation_logits, 4)
    _, nx, ny, nz = translation_logits.shape
    if not 1 <= k <= nx * ny * nz:
        raise ValueError(f'top_voxels k={k}: expected 1 <= k <= {nx * ny * nz} voxels')
    values, flat = translation_logits.flatten(1).topk(k, dim=1)     # (B, k) each
    # Row-major unravel of the flat (X, Y, Z) index.
    x = torch.div(flat, ny * nz, rounding_mode='floor')
    y = torch.div(flat, nz, rounding_mode='floor') % ny
    z = flat % nz
    return TopVoxels(indices=torch.stack([x, y, z], dim=-1), values=values)  # (B, k, 3)


def subvoxel_offset(translation_logits: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """The softmax-weighted mean offset (voxels) of the 3 x 3 x 3 logits around each argmax.

    translation_logits (B, X, Y, Z), -inf where a voxel may not be chosen; index (B, 3) int64,
    the argmax voxel. Returns (B, 3) float32 in (-1, 1): where in its neighbourhood the Q
    distribution puts the keyframe. Neighbours outside the grid or at -inf weigh nothing, so
    the offset never points into a voxel the argmax was not allowed to pick.
    """
    _check_volume('translation_logits', translation_logits, 4)
    b = translation_logits.shape[0]
    padded = F.pad(translation_logits.float(), (1, 1, 1, 1, 1, 1), value=float('-inf'))
    batch = torch.arange(b, device=index.device)
    steps = torch.arange(3, device=index.device)
    x = index[:, 0, None, None, None] + steps[None, :, None, None]         # (B, 3, 1, 1)
    y = index[:, 1, None, None, None] + steps[None, None, :, None]         # (B, 1, 3, 1)
    z = index[:, 2, None, None, None] + steps[None, None, None, :]         # (B, 1, 1, 3)
    window = padded[batch[:, None, None, None], x, y, z]                   # (B, 3, 3, 3)
    weights = torch.softmax(window.reshape(b, 27), dim=1).reshape(b, 3, 3, 3)
    delta = steps.float() - 1.0                                            # (3,) -1, 0, 1
    return torch.stack([(weights.sum(dim=(2, 3)) * delta).sum(dim=1),
                        (weights.sum(dim=(1, 3)) * delta).sum(dim=1),
                        (weights.sum(dim=(1, 2)) * delta).sum(dim=1)], dim=1)  # (B, 3)


def rotation_candidates(rotation_logits: torch.Tensor,
                        per_axis: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The per_axis ** 3 most likely rotations of the factorized rotation head, best first.

    rotation_logits (B, 3, bins), one softmax per Euler axis. Returns indices (B, K, 3) int64
    and their joint log-probabilities (B, K), K = per_axis ** 3, sorted descending; the first
    is the per-axis argmax. The heads are trained as independent softmaxes, so the sum of the
    three log-probabilities is the model's own ranking of a whole rotation.
    """
    shape = tuple(rotation_logits.shape)
    if len(shape) != 3 or shape[1] != 3 or not 1 <= per_axis <= shape[2]:
        raise ValueError(f'rotation_logits shape {shape}, per_axis={per_axis}: expected '
                         '(B, 3, bins) and 1 <= per_axis <= bins')
    b = shape[0]
    log_p, index = torch.log_softmax(rotation_logits.float(), dim=2).topk(per_axis, dim=2)
    joint = (log_p[:, 0, :, None, None] + log_p[:, 1, None, :, None]
             + log_p[:, 2, None, None, :]).reshape(b, -1)                   # (B, K)
    grid = torch.stack(torch.meshgrid(*(torch.arange(per_axis, device=index.device),) * 3,
                                      indexing='ij'), dim=-1).reshape(-1, 3)  # (K, 3)
    combos = torch.stack([index[:, axis, grid[:, axis]] for axis in range(3)], dim=-1)
    order = joint.argsort(dim=1, descending=True, stable=True)              # (B, K)
    return (combos.gather(1, order[..., None].expand(-1, -1, 3)),           # (B, K, 3)
            joint.gather(1, order))
