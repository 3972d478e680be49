"""The scene the policy sees: an axis-aligned box in the robot base frame cut into N^3 voxels.

Bounds are per cell (config), never constants; the voxelizer, the action coding, the neural field
and the policy all read them from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class ConfigError(ValueError):
    """A configuration value or key is not what the component expects."""


def require(condition: bool, message: str) -> None:
    """Raise ConfigError(message) unless condition holds."""
    if not condition:
        raise ConfigError(message)


@dataclass(frozen=True)
class SceneConfig:
    """The voxel grid over the cell: N^3 voxels over an axis-aligned box (metres, base frame)."""

    voxel_size: int = 100
    bounds_min: tuple[float, float, float] = (-0.3, -0.5, 0.6)
    bounds_max: tuple[float, float, float] = (0.7, 0.5, 1.6)
    # 'peract' = [xyz, rgb, idx, occ]; 'gnfactor' = [rgb, xyz, idx, occ] (official code).
    channel_order: str = 'peract'
    # Where a keyframe may be sent (the executor's workspace box, metres): the policy picks its
    # translation voxel only among voxels whose centre lies inside. None = the whole grid.
    keyframe_min: tuple[float, float, float] | None = None
    keyframe_max: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        require(self.voxel_size >= 2, f'scene.voxel_size={self.voxel_size}: expected >= 2')
        require(len(self.bounds_min) == 3 and len(self.bounds_max) == 3,
                f'scene bounds {self.bounds_min}, {self.bounds_max}: expected 3 numbers each')
        for axis, (lo, hi) in enumerate(zip(self.bounds_min, self.bounds_max)):
            require(lo < hi, f'scene bounds axis {"xyz"[axis]}: min {lo} >= max {hi}; '
                             'expected min < max')
        require((self.keyframe_min is None) == (self.keyframe_max is None),
                f'scene keyframe_min={self.keyframe_min}, keyframe_max={self.keyframe_max}: '
                'expected both or neither')
        if self.keyframe_min is not None:
            require(len(self.keyframe_min) == 3 and len(self.keyframe_max) == 3 and all(
                math.isfinite(lo) and math.isfinite(hi) and lo < hi
                for lo, hi in zip(self.keyframe_min, self.keyframe_max)),
                f'scene keyframe box {self.keyframe_min}, {self.keyframe_max}: expected 3 '
                'finite numbers each, min < max')
        require(self.channel_order in ('peract', 'gnfactor'),
                f"scene.channel_order={self.channel_order!r}: expected 'peract' or 'gnfactor'")

    @property
    def grid_channels(self) -> int:
        """Channels of the voxelized observation: xyz 3, rgb 3, index 3, occupancy 1."""
        return 10

    @property
    def resolution(self) -> tuple[float, float, float]:
        """Voxel edge length per axis in metres: (max - min) / N."""
        lo, hi, n = self.bounds_min, self.bounds_max, self.voxel_size
        return ((hi[0] - lo[0]) / n, (hi[1] - lo[1]) / n, (hi[2] - lo[2]) / n)

    def keyframe_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(min (3,), max (3,)) metres: where this scene's policy can put a keyframe, the
        bounds cut by the keyframe box (voxel centres lie inside both)."""
        lo, hi = np.array(self.bounds_min, float), np.array(self.bounds_max, float)
        if self.keyframe_min is None:
            return lo, hi
        return np.maximum(lo, self.keyframe_min), np.minimum(hi, self.keyframe_max)

    def keyframe_voxel_mask(self) -> np.ndarray:
        """(N, N, N) bool: voxels whose centre lies in the keyframe box (all True without one)."""
        n = self.voxel_size
        if self.keyframe_min is None:
            return np.ones((n, n, n), dtype=bool)
        inside = []
        for axis in range(3):
            centres = self.bounds_min[axis] + self.resolution[axis] * (np.arange(n) + 0.5)
            inside.append((centres >= self.keyframe_min[axis])
                          & (centres <= self.keyframe_max[axis]))           # (N,)
        return inside[0][:, None, None] & inside[1][None, :, None] & inside[2][None, None, :]
