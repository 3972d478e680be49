"""Where along each ray the field is evaluated: uniform, depth-guided and importance samples.

All samplers return ray distances t (B, R, S) in metres, sorted along the last axis, and never
carry gradients (the samples are positions to evaluate, not predictions). Randomness comes from an
optional torch.Generator so that tests and evaluation can be reproducible; without `perturb` every
sampler is deterministic.
"""

from __future__ import annotations

import torch


def _rand(shape: tuple[int, ...], device: torch.device | str, dtype: torch.dtype,
          generator: torch.Generator | None) -> torch.Tensor:
    """Draw U[0, 1) of `shape` on `device`, drawn on the generator's device when one is given."""
    gen_device = generator.device if generator is not None else device
    return torch.rand(shape, generator=generator, device=gen_device, dtype=dtype).to(device)


def _randn(shape: tuple[int, ...], device: torch.device | str, dtype: torch.dtype,
           generator: torch.Generator | None) -> torch.Tensor:
    """Draw N(0, 1) of `shape` on `device`, drawn on the generator's device when one is given."""
    gen_device = generator.device if generator is not None else device
    return torch.randn(shape, generator=generator, device=gen_device, dtype=dtype).to(device)


def _check_range(near: float, far: float, num: int) -> None:
    if not 0.0 <= near < far:
        raise ValueError(f'near={near}, far={far}: expected 0 <= near < far')
    if num <= 0:
        raise ValueError(f'num={num} samples: expected > 0')


def uniform_samples(near: float, far: float, num: int, shape: tuple[int, int], *, perturb: bool,
                    device: torch.device | str, generator: torch.Generator | None = None,
                    dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Draw NeRF's stratified samples in [near, far]: (B, R) -> t (B, R, num).

    Without perturb: num evenly spaced t from near to far inclusive. With perturb: one uniform
    draw in each bin between consecutive midpoints of those points (the first bin starts at near,
    the last ends at far), so the samples stay sorted and cover [near, far] without gaps.
    """
    _check_range(near, far, num)
    steps = torch.linspace(0.0, 1.0, num, device=device, dtype=dtype)           # (S,)
    t = (near + (far - near) * steps).expand(*shape, num).contiguous()           # (B, R, S)
    if not perturb:
        return t
    mids = 0.5 * (t[..., 1:] + t[..., :-1])                                      # (B, R, S-1)
    upper = torch.cat([mids, t[..., -1:]], dim=-1)                               # (B, R, S)
    lower = torch.cat([t[..., :1], mids], dim=-1)                                # (B, R, S)
    return lower + (upper - lower) * _rand(t.shape, device, dtype, generator)   # (B, R, S)


def depth_guided_samples(depth: torch.Tensor, num: int, *, std: float, near: float, far: float,
                         perturb: bool = True,
                         generator: torch.Generator | None = None) -> torch.Tensor:
    """Draw N(depth, std^2) samples around a guide depth (B, R) -> t (B, R, num), sorted.

    The guide is the coarse pass's rendered depth or a sensor depth (the paper's depth-guided
    sampling, after ENeRF / pixelNeRF's sample_fine_depth), clamped to [near, far]. Without
    perturb the samples are the Gaussian's num quantiles at (i + 0.5) / num instead of draws, so
    evaluation renders are deterministic.
    """
    _check_range(near, far, num)
    if depth.dim() != 2:
        raise ValueError(f'depth shape {tuple(depth.shape)}: expected (B, R)')
    if std <= 0:
        raise ValueError(f'std={std}: expected > 0 (metres)')
    guide = depth.detach().unsqueeze(-1)                                         # (B, R, 1)
    shape = tuple(depth.shape) + (num,)
    if perturb:
        noise = _randn(shape, depth.device, depth.dtype, generator)              # (B, R, S)
    else:
        q = (torch.arange(num, device=depth.device, dtype=depth.dtype) + 0.5) / num
        noise = (2.0 ** 0.5 * torch.erfinv(2.0 * q - 1.0)).expand(shape)         # (B, R, S)
    t = (guide + std * noise).clamp(near, far)                                   # (B, R, S)
    return torch.sort(t, dim=-1).values


def importance_samples(t: torch.Tensor, weights: torch.Tensor, num: int, *, perturb: bool,
                       generator: torch.Generator | None = None) -> torch.Tensor:
    """Draw num samples (B, R, num) from the piecewise-constant pdf of weights (sample_pdf).

    t (B, R, S) and weights (B, R, S) are a previous pass's samples and compositing weights. The
    bins are the midpoints between consecutive t; bin i (between mid i-1 and mid i) gets the
    weight of the sample t_i inside it, so the end samples (half-bins) are dropped as in NeRF;
    1e-5 is added so an empty ray samples its bins uniformly. Inverse CDF of sorted uniform draws
    (perturb) or of evenly spaced levels (no perturb). The result is detached and sorted.
    """
    if t.dim() != 3 or weights.shape != t.shape:
        raise ValueError(f't {tuple(t.shape)} and weights {tuple(weights.shape)}: expected the '
                         'same (B, R, S) shape')
    if t.shape[-1] < 3:
        raise ValueError(f'importance sampling needs >= 3 samples per ray, got {t.shape[-1]}')
    if num <= 0:
        raise ValueError(f'num={num} samples: expected > 0')
    t, weights = t.detach(), weights.detach()
    bins = 0.5 * (t[..., 1:] + t[..., :-1])                                      # (B, R, S-1)
    w = weights[..., 1:-1] + 1e-5                                                # (B, R, S-2)
    pdf = w / w.sum(dim=-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[..., :1]), torch.cumsum(pdf, dim=-1)], -1)  # (B, R, S-1)
    cdf = cdf.clamp(max=1.0)
    shape = tuple(t.shape[:-1]) + (num,)
    if perturb:
        u = torch.sort(_rand(shape, t.device, t.dtype, generator), dim=-1).values  # (B, R, N)
    else:
        u = torch.linspace(0.0, 1.0, num, device=t.device, dtype=t.dtype).expand(shape)
    u = u.contiguous()
    idx = torch.searchsorted(cdf.contiguous(), u, right=True)                    # (B, R, N)
    below = (idx - 1).clamp(0, cdf.shape[-1] - 1)
    above = idx.clamp(0, cdf.shape[-1] - 1)
    cdf_lo, cdf_hi = torch.gather(cdf, -1, below), torch.gather(cdf, -1, above)  # (B, R, N)
    bin_lo, bin_hi = torch.gather(bins, -1, below), torch.gather(bins, -1, above)
    denom = cdf_hi - cdf_lo
    frac = torch.where(denom < 1e-5, torch.zeros_like(denom), (u - cdf_lo) / denom.clamp(1e-5))
    return torch.sort(bin_lo + frac * (bin_hi - bin_lo), dim=-1).values         # (B, R, N)


def merge_samples(*ts: torch.Tensor) -> torch.Tensor:
    """Concatenate sample sets (B, R, S_i) along the ray, sorted: -> (B, R, sum S_i)."""
    if not ts:
        raise ValueError('merge_samples needs at least one (B, R, S) tensor')
    shapes = {tuple(t.shape[:-1]) for t in ts}
    if len(shapes) != 1 or any(t.dim() != 3 for t in ts):
        raise ValueError(f'merge_samples shapes {[tuple(t.shape) for t in ts]}: expected '
                         '(B, R, S_i) with the same B and R')
    return torch.sort(torch.cat(ts, dim=-1), dim=-1).values
