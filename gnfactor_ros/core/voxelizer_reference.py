"""References of the PerAct voxelization, for tests and benchmarks.

reference_voxelize: a plain loop per point. DenseScatterVoxelizer: PerAct's own algorithm (a
dense scatter over the whole padded grid), the peer the voxelizer bench times Voxelizer against.

reference_voxelize is deliberately slow and obvious: every point is binned into a Python dict
keyed by its voxel in the (N+2)^3 padded grid, then each voxel's mean is written into the
cropped N^3 output. The fast voxelizer (voxelizer.py) must agree with it to float32 rounding.

The bin index uses the same float32 arithmetic as the fast path, floor((p - (min - res)) / res)
with p, min and res in float32, so that points within rounding distance of a voxel face fall on
the same side in both implementations.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from gnfactor_ros.core.scene import SceneConfig


def reference_voxelize(points: np.ndarray, colors: np.ndarray,
                       scene: SceneConfig) -> np.ndarray:
    """The (10, N, N, N) float32 grid of a cloud, dims (C, X, Y, Z), channels per scene order.

    points: (M, 3) base-frame metres. colors: (M, 3) uint8 (0..255) or float in [0, 1].
    """
    pts = np.asarray(points, dtype=np.float32)
    cols = np.asarray(colors)
    if cols.dtype == np.uint8:
        rgb = cols.astype(np.float64) / 255.0 * 2.0 - 1.0
    else:
        rgb = cols.astype(np.float64) * 2.0 - 1.0
    n = scene.voxel_size
    res = np.asarray(scene.resolution, dtype=np.float32)
    shifted_min = np.asarray(scene.bounds_min, dtype=np.float32) - res

    bins: dict[tuple[int, int, int], list[int]] = {}
    for m in range(len(pts)):
        key = []
        for axis in range(3):
            raw = math.floor(float((pts[m, axis] - shifted_min[axis]) / res[axis]))
            key.append(min(max(raw, 0), n + 1))
        bins.setdefault((key[0], key[1], key[2]), []).append(m)

    grid = np.zeros((10, n, n, n), dtype=np.float64)
    xyz_slot, rgb_slot = (slice(0, 3), slice(3, 6)) if scene.channel_order == 'peract' \
        else (slice(3, 6), slice(0, 3))
    for (i, j, k), members in bins.items():
        inside = all(1 <= idx <= n for idx in (i, j, k))
        if not inside:
            continue  # the padding layer: counted by the caller, cropped away here
        ci, cj, ck = i - 1, j - 1, k - 1  # index in the cropped grid
        grid[xyz_slot, ci, cj, ck] = pts[members].astype(np.float64).mean(axis=0)
        grid[rgb_slot, ci, cj, ck] = rgb[members].mean(axis=0)
        grid[6:9, ci, cj, ck] = (ci / n, cj / n, ck / n)
        grid[9, ci, cj, ck] = 1.0
    return grid.astype(np.float32)


class DenseScatterVoxelizer:
    """PerAct's VoxelGrid algorithm, written again here as the voxelizer bench's peer reference.

    Every point's 7 values (xyz, rgb, 1) are scatter-added into a dense channel-last (N+2)^3 x 7
    grid, a second dense scatter of ones counts them per element, every element is divided by
    its count (clamped to 1), the padding layer is cropped, and the occupancy and the index
    grid are concatenated for all N^3 voxels: passes over the whole dense grid where Voxelizer
    touches only the occupied voxels. The index grid is built once, as PerAct registers it.

    The same float32 bins and sums in point order as Voxelizer, so the grids agree bit for bit
    except that this one, as PerAct's, writes the index channels into empty voxels too.
    """

    def __init__(self, scene: SceneConfig, device: str | torch.device = 'cpu') -> None:
        n = scene.voxel_size
        self.scene, self.device, self._padded = scene, torch.device(device), n + 2
        self._res = torch.tensor(scene.resolution, dtype=torch.float32, device=self.device)
        self._shifted_min = torch.tensor(scene.bounds_min, dtype=torch.float32,
                                         device=self.device) - self._res           # (3,)
        axis = torch.arange(n, device=self.device).to(torch.float32) / n           # (N,)
        self._index_grid = torch.stack(torch.meshgrid(axis, axis, axis, indexing='ij'),
                                       dim=-1)                                     # (N, N, N, 3)
        self._channel = torch.arange(7, device=self.device)                        # (7,)

    def voxelize(self, points: torch.Tensor, colors: torch.Tensor) -> torch.Tensor:
        """points (M, 3) float32 metres, colors (M, 3) uint8 -> (10, N, N, N), a permuted view
        of the channel-last grid (as PerAct's agent permutes it), channels in scene order."""
        n, p = self.scene.voxel_size, self._padded
        rgb = colors.to(torch.float32) / 255.0 * 2.0 - 1.0                         # (M, 3)
        ijk = torch.floor((points - self._shifted_min) / self._res).to(torch.int64)
        ijk = ijk.clamp_(0, n + 1)                                                 # (M, 3)
        cell = (ijk[:, 0] * p + ijk[:, 1]) * p + ijk[:, 2]                         # (M,)
        flat = (cell[:, None] * 7 + self._channel).reshape(-1)                     # (7M,)
        values = torch.cat([points, rgb, torch.ones_like(rgb[:, :1])], dim=1)      # (M, 7)
        sums = torch.zeros(p ** 3 * 7, device=self.device).scatter_add_(
            0, flat, values.reshape(-1))                                           # (7 P^3,)
        count = torch.zeros(p ** 3 * 7, device=self.device).scatter_add_(
            0, flat, torch.ones_like(values).reshape(-1))
        mean = (sums / count.clamp_(min=1)).view(p, p, p, 7)[1:-1, 1:-1, 1:-1]     # (N,N,N,7)
        occupied = (mean[..., 6:] > 0).to(torch.float32)                           # (N,N,N,1)
        xyz, colour = mean[..., :3], mean[..., 3:6]
        first, second = (xyz, colour) if self.scene.channel_order == 'peract' else (colour, xyz)
        grid = torch.cat([first, second, self._index_grid, occupied], dim=-1)      # (N,N,N,10)
        return grid.permute(3, 0, 1, 2)                                            # (10,N,N,N)
