"""Names of the tensors in a training batch and an observation, in one place.

Batch keys are constants so that the dataset, the policy and the tests can never disagree on a
spelling. Shapes (B = batch, N = voxels per axis, L = language tokens, R = rays):
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gnfactor_ros.model.config import GNFactorConfig


class BatchKey:
    """Keys of the dict that `GNFactorPolicy.forward` takes."""

    GRID = 'grid'                                   # (B, 10, N, N, N) float32 voxelized cloud
    PROPRIO = 'proprio'                             # (B, 4) gripper open, fingers, time
    LANG_TOKENS = 'lang_tokens'                     # (B, L, D_lang) float32
    LANG_MASK = 'lang_mask'                         # (B, L) bool, True = real token
    TRANSLATION_INDEX = 'translation_index'         # (B, 3) int64 voxel index of the keyframe
    ROTATION_INDEX = 'rotation_index'               # (B, 3) int64 Euler-xyz bins
    GRIPPER_OPEN = 'gripper_open'                   # (B,) int64 0 = closed, 1 = open
    IGNORE_COLLISION = 'ignore_collision'           # (B,) int64 0 / 1
    # Neural-field supervision (only with use_neural_field): rays of one target view per sample.
    RAY_ORIGINS = 'ray_origins'                     # (B, R, 3) base frame, metres
    RAY_DIRECTIONS = 'ray_directions'               # (B, R, 3) unit vectors, base frame
    RAY_RGB = 'ray_rgb'                             # (B, R, 3) float in [0, 1]
    RAY_FEATURE = 'ray_feature'                     # (B, R, F) teacher features
    RAY_DEPTH = 'ray_depth'                         # (B, R) distance along the ray (optional)
    # (B,) 1.0 where the sample has target views, 0.0 where its rays are placeholders (a demo-
    # augmented frame has no views); optional, absent = every sample supervises the field.
    RAY_VALID = 'ray_valid'

    ACTION_KEYS = (TRANSLATION_INDEX, ROTATION_INDEX, GRIPPER_OPEN, IGNORE_COLLISION)
    RAY_KEYS = (RAY_ORIGINS, RAY_DIRECTIONS, RAY_RGB, RAY_FEATURE)


@dataclass(frozen=True)
class PolicyObservation:
    """What the policy needs at one keyframe step (one sample, no batch dimension)."""

    grid: torch.Tensor                    # (10, N, N, N) voxelized front-camera cloud
    lang_tokens: torch.Tensor             # (L, D_lang) instruction token features
    lang_mask: torch.Tensor               # (L,) bool
    gripper_open: bool
    finger_positions: tuple[float, float]  # metres, left and right finger (clipped to [0, 0.04])
    step: int | None = None               # keyframe step, 0-based; None = policy counts


def make_proprio(gripper_open: bool, finger_positions: tuple[float, float], step: int,
                 episode_keyframes: int) -> torch.Tensor:
    """The official code's 4-number proprioception.  # (4,)

    time = (1 - t / (L - 1)) * 2 - 1 runs from 1 at the first keyframe to -1 at the L-th; steps
    past L keep going below -1 rather than wrapping, so a long episode stays distinguishable.
    """
    if step < 0:
        raise ValueError(f'keyframe step {step}: expected >= 0')
    left, right = (min(max(float(f), 0.0), 0.04) for f in finger_positions)
    time = (1.0 - step / (episode_keyframes - 1)) * 2.0 - 1.0
    return torch.tensor([float(gripper_open), left, right, time], dtype=torch.float32)


def random_batch(config: GNFactorConfig, batch_size: int, device: torch.device,
                 num_rays: int | None = None) -> dict[str, torch.Tensor]:
    """A synthetic training batch of the config's shapes (benchmarks, tests, `info`)."""
    n, p = config.scene.voxel_size, config.perceiver
    rays = num_rays or config.render.rays_per_step
    gen = torch.Generator().manual_seed(0)
    grid = torch.zeros(batch_size, config.scene.grid_channels, n, n, n)
    occupied = torch.rand(batch_size, 1, n, n, n, generator=gen) < 0.05
    grid = torch.where(occupied, torch.rand(grid.shape, generator=gen) * 2 - 1, grid)
    grid[:, -1:] = occupied.float()
    directions = torch.nn.functional.normalize(torch.randn(batch_size, rays, 3, generator=gen),
                                               dim=-1)
    centre = (torch.tensor(config.scene.bounds_min) + torch.tensor(config.scene.bounds_max)) / 2
    batch = {
        BatchKey.GRID: grid,
        BatchKey.PROPRIO: torch.rand(batch_size, p.proprio_dim, generator=gen),
        BatchKey.LANG_TOKENS: torch.randn(batch_size, p.lang_tokens, p.lang_dim, generator=gen),
        BatchKey.LANG_MASK: torch.arange(p.lang_tokens).expand(batch_size, -1) < 8,
        BatchKey.TRANSLATION_INDEX: torch.randint(0, n, (batch_size, 3), generator=gen),
        BatchKey.ROTATION_INDEX: torch.randint(0, config.heads.rotation_bins, (batch_size, 3),
                                               generator=gen),
        BatchKey.GRIPPER_OPEN: torch.randint(0, 2, (batch_size,), generator=gen),
        BatchKey.IGNORE_COLLISION: torch.randint(0, 2, (batch_size,), generator=gen),
        BatchKey.RAY_ORIGINS: centre - 1.2 * directions,                 # rays through the box
        BatchKey.RAY_DIRECTIONS: directions,
        BatchKey.RAY_RGB: torch.rand(batch_size, rays, 3, generator=gen),
        BatchKey.RAY_FEATURE: torch.randn(batch_size, rays, config.field.feature_dim,
                                          generator=gen),
    }
    return {k: v.to(device) for k, v in batch.items()}
