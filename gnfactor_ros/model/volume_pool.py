"""The heads' global (and local) read-out of the volume u, as one autograd function.

The MLP of Q_rot / Q_open / Q_collide reads [max over voxels of u (B, C), 3D spatial softmax of u
(B, 3 C)] and, for 'local' heads, u at the translation voxel (B, C). Written as three autograd
ops on a (B, C, X, Y, Z) volume, the backward allocates a full-volume gradient per op (the max's
tie mask, the softmax's marginal sums, the gather's zero-filled scatter) and adds them up: at
40^3 that was about 60% of a cpu-config training step. Here the forward keeps the softmax
probabilities and the max's argmax, and the backward writes ONE gradient volume in place:

    dL/du = p * (g_E . c - g_E . E) / T  (+ g_max at the argmax)  (+ g_local at the voxel)

with p the softmax, E its expected coordinates, c the voxel coordinates and T the temperature.
Same values as heads.spatial_softmax_3d and torch.amax (a tie in the max sends its gradient to
one of the tied voxels, torch.amax splits it; both are subgradients).

Without autograd (inference), the softmax probabilities are never stored: `_streamed_readout`
walks the voxels in cache-sized chunks, exp((u - max) / T) of a chunk feeds its sums and its
coordinate moments while it is in cache, and E = moments / sums. The same value up to float32
summation order (test_volume_pool). Why: at the paper's 256 x 100^3 the stored path writes and
re-reads a 1 GB probability volume several times (the softmax, its division by T, the matmul);
it was 40% of the paper forward (profile on this machine, issue 15).
"""

from __future__ import annotations

import torch


# exp() arguments are clamped here first. At temperature 0.01, (u - max) / T lies far below
# -87 for most voxels, where exp's result is a denormal float or underflows to 0, and x86 takes
# a microcode assist per such element: exp_ on 64 x 8192 values of -200 took 15.8 ms, clamped
# 0.77 ms (1 thread, bench/RESULTS.md). exp(-80) = 1.8e-35 is still a normal float, and 100^3
# voxels of it add < 2e-29 to a sum whose largest term is exp(0) = 1.
EXP_FLOOR = -80.0


def _softmax_no_denormals(flat: torch.Tensor, temperature: float) -> torch.Tensor:
    """softmax(flat / T) over the last dim, with every exp argument >= EXP_FLOOR: (..., N)."""
    shifted = (flat - flat.amax(dim=-1, keepdim=True)).div_(temperature)
    probs = shifted.clamp_min_(EXP_FLOOR).exp_()
    return probs.div_(probs.sum(dim=-1, keepdim=True))


def voxel_coordinates(shape: tuple[int, int, int], device: torch.device) -> torch.Tensor:
    """(X Y Z, 3) float32 coordinates, linspace(-1, 1, n) per axis (-1 when n == 1), row-major."""
    axes = [torch.linspace(-1.0, 1.0, n, device=device) if n > 1 else
            torch.full((1,), -1.0, device=device) for n in shape]
    grid = torch.meshgrid(*axes, indexing='ij')
    return torch.stack([g.reshape(-1) for g in grid], dim=1)          # (N, 3)


class _VolumeReadout(torch.autograd.Function):
    """(B, C, X, Y, Z), (B, 3) int64 or None -> (B, 4 C [+ C]) (module docstring)."""

    @staticmethod
    def forward(ctx, volume: torch.Tensor, target_index: torch.Tensor | None,  # noqa: ANN001
                temperature: float) -> torch.Tensor:
        b, c, nx, ny, nz = volume.shape
        flat = volume.reshape(b, c, -1)                                # (B, C, N)
        peak, peak_index = flat.max(dim=2)                             # (B, C) each
        probs = _softmax_no_denormals(flat.float(), temperature)       # (B, C, N) fp32
        coords = voxel_coordinates((nx, ny, nz), volume.device)        # (N, 3)
        expected = torch.matmul(probs, coords)                         # (B, C, 3)
        parts = [peak.float(), expected.reshape(b, 3 * c)]
        flat_target = None
        if target_index is not None:
            x, y, z = target_index.long().unbind(dim=1)                # (B,) each
            flat_target = (x * ny + y) * nz + z                        # (B,)
            parts.append(flat.gather(2, flat_target.view(b, 1, 1).expand(b, c, 1))
                         .squeeze(2).float())                          # (B, C)
        ctx.save_for_backward(probs, coords, expected, peak_index, flat_target)
        ctx.temperature = temperature
        ctx.volume_shape, ctx.volume_dtype = volume.shape, volume.dtype
        return torch.cat(parts, dim=1)

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):  # noqa: ANN001, ANN205 - autograd context
        probs, coords, expected, peak_index, flat_target = ctx.saved_tensors
        b, c = probs.shape[:2]
        grad_out = grad_out.float()
        grad_peak = grad_out[:, :c]                                    # (B, C)
        grad_expected = grad_out[:, c:4 * c].reshape(b, c, 3)          # (B, C, 3)
        # Softmax backward through E = p @ coords: dL/dlogit = p * (g.c - g.E) / T.
        grad = torch.matmul(grad_expected, coords.t())                 # (B, C, N)
        grad.sub_((grad_expected * expected).sum(dim=2, keepdim=True))
        grad.mul_(probs).div_(ctx.temperature)
        grad.scatter_add_(2, peak_index.unsqueeze(2), grad_peak.unsqueeze(2))
        if flat_target is not None:
            grad_local = grad_out[:, 4 * c:5 * c]                      # (B, C)
            grad.scatter_add_(2, flat_target.view(b, 1, 1).expand(b, c, 1),
                              grad_local.unsqueeze(2))
        return grad.reshape(ctx.volume_shape).to(ctx.volume_dtype), None, None


STREAM_CHUNK = 8192          # voxels per chunk: C x 8192 x 4 B = 8 MB at C = 256 (in L3)


def _streamed_readout(volume: torch.Tensor, target_index: torch.Tensor | None,
                      temperature: float, exp_floor: float = EXP_FLOOR,
                      coords_first: bool = True) -> torch.Tensor:
    """The forward of _VolumeReadout without storing the probabilities (no autograd).

    exp_floor: the clamp before exp (EXP_FLOOR; -inf = none, the bench's previous path).
    coords_first: the moments as [c, 1]^T (4, n) @ chunk^T (n, B C) into a (4, B C) output;
    False: chunk (B C, n) @ [c, 1] (n, 4) into a contiguous (B C, 4), the bench's previous
    path. The same products (float32 sums may differ in the last bits: the shipped pair's
    keyframes on the shipped bags' 102 steps all agree); BLAS runs the second 3.5x slower
    (0.71 vs 0.19 ms at 64 x 8192, 2.87 vs 0.82 at 256 x 8192, one thread): the output's
    layout decides it (a transposed view of a (4, B C) output is as fast).

    Three ops a chunk (few: on a loaded 2-core machine every parallel op waits for its second
    thread): (u / T - max / T), exp in place, and one GEMM against [c, 1] that accumulates the
    coordinate moments and the sums together.
    """
    b, c, nx, ny, nz = volume.shape
    flat = volume.reshape(b * c, -1)                                   # (B C, N)
    peak = flat.amax(dim=1).float()                                    # (B C,)
    coords = voxel_coordinates((nx, ny, nz), volume.device)            # (N, 3)
    coords_one = torch.cat([coords, torch.ones_like(coords[:, :1])], dim=1)   # (N, 4)
    coords_one_t = coords_one.t().contiguous()                         # (4, N)
    shift = (peak / temperature).neg_().unsqueeze(1)                   # (B C, 1)
    # Written as (4, B C) rows, or (previous) as a contiguous (B C, 4).
    shape = (4, b * c) if coords_first else (b * c, 4)
    accumulator = torch.zeros(shape, dtype=torch.float32, device=volume.device)
    for start in range(0, flat.shape[1], STREAM_CHUNK):
        end = start + STREAM_CHUNK
        # A new (B C, n) tensor: u / T - max / T (out of place, the volume stays as it is).
        chunk = torch.add(shift, flat[:, start:end].float(), alpha=1.0 / temperature)
        chunk.clamp_min_(exp_floor).exp_()
        if coords_first:
            accumulator.addmm_(coords_one_t[:, start:end], chunk.t())  # (4, B C)
        else:
            accumulator.addmm_(chunk, coords_one[start:end])           # (B C, 4)
    moments = accumulator.t() if coords_first else accumulator           # (B C, 4)
    expected = (moments[:, :3] / moments[:, 3:]).reshape(b, c, 3)      # (B, C, 3)
    peak = peak.reshape(b, c)
    parts = [peak, expected.reshape(b, 3 * c)]
    if target_index is not None:
        x, y, z = target_index.long().unbind(dim=1)                    # (B,) each
        flat_target = (x * ny + y) * nz + z                            # (B,)
        index = flat_target.view(b, 1, 1).expand(b, c, 1)              # (B, C, 1)
        parts.append(volume.reshape(b, c, -1).gather(2, index).squeeze(2).float())  # (B, C)
    return torch.cat(parts, dim=1)


def volume_readout(volume: torch.Tensor, target_index: torch.Tensor | None,
                   temperature: float) -> torch.Tensor:
    """[max (B, C), spatial softmax (B, 3 C) as [c0 x, c0 y, c0 z, ...], u at target (B, C)].

    volume (B, C, X, Y, Z); target_index (B, 3) int64 voxel (x, y, z) or None (no local part).
    Returns float32 (B, 4 C) or (B, 5 C).
    """
    if volume.dim() != 5:
        raise ValueError(f'volume_readout volume shape {tuple(volume.shape)}: expected '
                         '(B, C, X, Y, Z)')
    if target_index is not None and target_index.shape != (volume.shape[0], 3):
        raise ValueError(f'target_index shape {tuple(target_index.shape)}: expected '
                         f'({volume.shape[0]}, 3)')
    if not (torch.is_grad_enabled() and volume.requires_grad):
        return _streamed_readout(volume, target_index, float(temperature))
    return _VolumeReadout.apply(volume, target_index, float(temperature))
