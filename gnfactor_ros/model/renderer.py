"""Volume rendering of the neural feature field: NeRF quadrature and the coarse-to-fine passes.

`composite` turns per-sample densities, colours and features into per-ray rgb, feature, depth and
opacity; `NeuralRenderer` wires the samplers and the field into the paper's two passes:

- coarse: num_coarse uniform (stratified in training) samples in [near, far];
- fine: num_fine_depth depth-guided samples around a guide depth (config.depth_guide: 'coarse' =
  the coarse pass's rendered depth, detached, as the official code; 'sensor' = the target view's
  depth) + num_fine_extra samples, fresh 'uniform' ones (paper) or 'importance' ones from the
  coarse weights (official code); the fine pass evaluates the field on these MERGED with the
  coarse samples (64 + 32 + 32 = 128 at the paper config), as NeRF and pixelNeRF, on which the
  official GNFactor renderer is built, do. One field serves both passes (the paper has one GNF).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from gnfactor_ros.model.config import RenderConfig
from gnfactor_ros.model.field import Bounds, NeuralFeatureField
from gnfactor_ros.model.rays import Rays
from gnfactor_ros.model.samplers import (depth_guided_samples, importance_samples,
                                         merge_samples, uniform_samples)

LAST_DELTA = 1e10


@dataclass(frozen=True)
class RenderOutput:
    """One rendering pass over a batch of rays."""

    rgb: torch.Tensor               # (B, R, 3)
    feature: torch.Tensor | None    # (B, R, F)
    depth: torch.Tensor             # (B, R) expected t given termination, see composite
    opacity: torch.Tensor           # (B, R) sum of weights, in [0, 1]
    weights: torch.Tensor           # (B, R, S)
    t: torch.Tensor                 # (B, R, S) sample distances along the rays


@dataclass(frozen=True)
class RenderPasses:
    """The coarse pass and, when the config has fine samples, the fine pass."""

    coarse: RenderOutput
    fine: RenderOutput | None

    @property
    def final(self) -> RenderOutput:
        """The best available pass: fine when rendered, else coarse."""
        return self.fine if self.fine is not None else self.coarse


def composite(density: torch.Tensor, rgb: torch.Tensor, feature: torch.Tensor | None,
              t: torch.Tensor, direction_norm: torch.Tensor | None = None, *,
              last_delta: float = LAST_DELTA) -> RenderOutput:
    """NeRF quadrature of density (B, R, S), rgb (B, R, S, 3), feature (B, R, S, F) at t (B, R, S).

    delta_i = t_{i+1} - t_i (times |direction| when direction_norm (B, R) is given, for rays whose
    t is not metres), alpha_i = 1 - exp(-sigma_i delta_i), T_i = exp(-sum_{j<i} sigma_j delta_j)
    = prod_{j<i} (1 - alpha_j), w_i = T_i alpha_i. The last delta is `last_delta` = 1e10
    (NeRF, pixelNeRF and the official code): the last sample absorbs whatever light is left, so a
    positive density there acts as a learned background beyond `far`; pass a finite value to
    integrate over [t_0, t_last + last_delta] only. rgb = sum w c, feature = sum w f (no background
    colour: unabsorbed light is black), opacity = sum w. depth is the expected termination
    distance GIVEN termination, sum w t / opacity (the official code reports the unnormalized
    sum w t = depth * opacity, which is biased towards 0 on faint rays and makes a poor guide for
    depth-guided sampling); an empty ray (opacity < 1e-10) gets the last sample's t.
    """
    if t.dim() != 3 or density.shape != t.shape or rgb.shape != t.shape + (3,):
        raise ValueError(f'composite shapes density {tuple(density.shape)}, rgb '
                         f'{tuple(rgb.shape)}, t {tuple(t.shape)}: expected (B, R, S), '
                         '(B, R, S, 3), (B, R, S)')
    if feature is not None and (feature.dim() != 4 or feature.shape[:3] != t.shape):
        raise ValueError(f'composite feature shape {tuple(feature.shape)}: expected '
                         f'{tuple(t.shape)} + (F,)')
    deltas = torch.cat([t[..., 1:] - t[..., :-1],
                        torch.full_like(t[..., :1], last_delta)], dim=-1)       # (B, R, S)
    if direction_norm is not None:
        deltas = deltas * direction_norm.unsqueeze(-1)                          # (B, R, S)
    tau = density * deltas                                                      # (B, R, S)
    alpha = -torch.expm1(-tau)                                                  # (B, R, S)
    # Exclusive cumulative optical depth: exact transmittance without NeRF's 1e-10 cumprod fudge.
    before = torch.cat([torch.zeros_like(tau[..., :1]),
                        torch.cumsum(tau[..., :-1], dim=-1)], dim=-1)           # (B, R, S)
    weights = torch.exp(-before) * alpha                                        # (B, R, S)
    opacity = weights.sum(dim=-1)                                               # (B, R)
    raw_depth = (weights * t).sum(dim=-1)                                       # (B, R)
    hit = opacity > 1e-10
    depth = torch.where(hit, raw_depth / opacity.clamp_min(1e-10), t[..., -1])  # (B, R)
    rgb_out = (weights.unsqueeze(-1) * rgb).sum(dim=-2)                         # (B, R, 3)
    feature_out = None
    if feature is not None:
        feature_out = (weights.unsqueeze(-1) * feature).sum(dim=-2)             # (B, R, F)
    return RenderOutput(rgb=rgb_out, feature=feature_out, depth=depth, opacity=opacity,
                        weights=weights, t=t)


class NeuralRenderer(nn.Module):
    """Coarse-to-fine rendering of a NeuralFeatureField along camera rays (module docstring)."""

    def __init__(self, *, field: NeuralFeatureField, config: RenderConfig) -> None:
        super().__init__()
        self.field = field
        self.config = config

    def _render(self, volume: torch.Tensor, rays: Rays, t: torch.Tensor, bounds_min: Bounds,
                bounds_max: Bounds, language: torch.Tensor | None) -> RenderOutput:
        points = (rays.origins.unsqueeze(2)
                  + t.unsqueeze(-1) * rays.directions.unsqueeze(2))             # (B, R, S, 3)
        out = self.field(points, rays.directions, volume, bounds_min, bounds_max,
                         language=language)                                     # (B, R, S, .)
        return composite(out.density, out.rgb, out.feature, t)

    def _guide(self, coarse: RenderOutput, sensor_depth: torch.Tensor | None) -> torch.Tensor:
        """Pick the depth the fine pass concentrates around: (B, R), detached."""
        if self.config.depth_guide == 'coarse':
            return coarse.depth.detach()
        if sensor_depth is None:
            raise ValueError("render.depth_guide='sensor' needs sensor_depth (B, R) ray t-depth; "
                             'got None')
        if sensor_depth.shape != coarse.depth.shape:
            raise ValueError(f'sensor_depth shape {tuple(sensor_depth.shape)}: expected '
                             f'{tuple(coarse.depth.shape)} (B, R)')
        # Rays without a sensor reading (0, negative or NaN: RayBatch marks them 0) fall back to
        # the coarse pass's own depth instead of piling samples at `near`.
        sensor = sensor_depth.detach().to(coarse.depth.dtype)
        valid = torch.isfinite(sensor) & (sensor > 0)
        return torch.where(valid, sensor, coarse.depth.detach())

    def forward(self, volume: torch.Tensor, rays: Rays, bounds_min: Bounds, bounds_max: Bounds,
                *, sensor_depth: torch.Tensor | None = None,
                generator: torch.Generator | None = None,
                language: torch.Tensor | None = None) -> RenderPasses:
        """Render rays (B, R) through volume (B, C, X, Y, Z) over the scene box.

        sensor_depth (B, R) is the ray distance t of the target view's depth (RayBatch.depth); it
        is read only when config.depth_guide is 'sensor'. language (B, D) goes to a
        language-conditioned field (field.language_dim > 0). Samples are jittered only in training
        mode with config.perturb; in eval mode every sampler is deterministic.
        """
        cfg = self.config
        if rays.origins.dim() != 3 or rays.origins.shape[0] != volume.shape[0]:
            raise ValueError(f'rays origins {tuple(rays.origins.shape)} and volume '
                             f'{tuple(volume.shape)}: expected (B, R, 3) and (B, C, X, Y, Z)')
        batch, num_rays = rays.origins.shape[:2]
        perturb = self.training and cfg.perturb
        dtype, device = rays.origins.dtype, rays.origins.device
        interval = (ray_box_interval(rays, bounds_min, bounds_max, cfg.near, cfg.far)
                    if cfg.clip_to_scene else None)

        def uniform(num: int) -> torch.Tensor:                                  # (B, R, num)
            if interval is None:
                return uniform_samples(cfg.near, cfg.far, num, (batch, num_rays),
                                       perturb=perturb, device=device, generator=generator,
                                       dtype=dtype)
            unit = uniform_samples(0.0, 1.0, num, (batch, num_rays), perturb=perturb,
                                   device=device, generator=generator, dtype=dtype)
            near, far = interval
            return near.unsqueeze(-1) + (far - near).unsqueeze(-1) * unit

        t_coarse = uniform(cfg.num_coarse)                                      # (B, R, Sc)
        coarse = self._render(volume, rays, t_coarse, bounds_min, bounds_max, language)
        if cfg.num_fine == 0:
            return RenderPasses(coarse=coarse, fine=None)
        samples = [t_coarse]
        if cfg.num_fine_depth > 0:
            guide = self._guide(coarse, sensor_depth)                           # (B, R)
            samples.append(depth_guided_samples(guide, cfg.num_fine_depth, std=cfg.depth_std,
                                                near=cfg.near, far=cfg.far, perturb=perturb,
                                                generator=generator))          # (B, R, Sd)
        if cfg.num_fine_extra > 0:
            if cfg.fine_extra == 'uniform':
                extra = uniform(cfg.num_fine_extra)                             # (B, R, Se)
            else:
                extra = importance_samples(t_coarse, coarse.weights, cfg.num_fine_extra,
                                           perturb=perturb, generator=generator)
            samples.append(extra)
        t_fine = merge_samples(*samples)                                        # (B, R, Sc+Sf)
        fine = self._render(volume, rays, t_fine, bounds_min, bounds_max, language)
        return RenderPasses(coarse=coarse, fine=fine)


def ray_box_interval(rays: Rays, bounds_min: Bounds, bounds_max: Bounds, near: float,
                     far: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each ray crosses the scene box, within [near, far]: t_near, t_far (B, R) each.

    Slab test per axis. A ray that misses the box keeps [near, far] (its pixel shows something
    outside the box, which no sample inside could render anyway).
    """
    lo = torch.as_tensor(bounds_min, dtype=rays.origins.dtype, device=rays.origins.device)
    hi = torch.as_tensor(bounds_max, dtype=rays.origins.dtype, device=rays.origins.device)
    direction = rays.directions
    safe = torch.where(direction.abs() < 1e-9, torch.full_like(direction, 1e-9), direction)
    t0 = (lo - rays.origins) / safe                                     # (B, R, 3)
    t1 = (hi - rays.origins) / safe
    t_enter = torch.minimum(t0, t1).amax(dim=-1).clamp_min(near)        # (B, R)
    t_exit = torch.maximum(t0, t1).amin(dim=-1).clamp_max(far)
    hit = t_exit > t_enter
    return (torch.where(hit, t_enter, torch.full_like(t_enter, near)),
            torch.where(hit, t_exit, torch.full_like(t_exit, far)))
