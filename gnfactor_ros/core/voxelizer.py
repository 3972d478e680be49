"""PerAct voxelization: a coloured point cloud in the base frame -> a (10, N, N, N) grid.

Semantics (REFERENCE section 1, PerAct's VoxelGrid):
- Each point goes to the voxel floor((p - (min - res)) / res) of an (N+2)^3 grid, clamped to
  [0, N+1] per axis, so the outer layer catches every out-of-bounds point; the grid is then
  cropped to the inner N^3. A point exactly on the max bound lands in the outer layer.
- Per voxel: mean xyz (3), mean rgb in [-1, 1] (3), voxel index / N (3, the index in the
  cropped grid, 0..N-1), occupancy (1). 'peract' order is [xyz, rgb, idx, occ], 'gnfactor' is
  [rgb, xyz, idx, occ] (SceneConfig.channel_order).
- Empty voxels are all zero, index channels included. (PerAct writes the index channels into
  every voxel; REFERENCE and this package zero them in empty voxels, so that the occupancy
  channel alone says where the scene is.)
- Dims are (C, X, Y, Z): grid[:, i, j, k] is the voxel with x-index i, y-index j, z-index k.

Colour dtypes: uint8 (0..255) -> c / 255 * 2 - 1; floating (float16/32/64, already in [0, 1])
-> c * 2 - 1. Anything else raises ValueError. An empty cloud gives an all-zero grid and a
logged warning, not an error: a camera that sees nothing for one frame should not crash a node.
"""

from __future__ import annotations

from dataclasses import dataclass
import logging
from typing import Sequence

import numpy as np
import torch

from gnfactor_ros.core.scene import SceneConfig

_LOG = logging.getLogger(__name__)

ArrayLike = np.ndarray | torch.Tensor


@dataclass(frozen=True)
class VoxelGrid:
    """One voxelized cloud and what happened to its points."""

    grid: torch.Tensor  # (10, N, N, N) float32, dims (C, X, Y, Z)
    num_points: int
    num_out_of_bounds: int  # points that landed in the padding layer (not in the crop)
    num_occupied: int  # occupied voxels of the cropped grid


class Voxelizer:
    """Scatter-mean voxelizer over a SceneConfig's bounds, on any torch device."""

    def __init__(self, scene: SceneConfig, *, device: str | torch.device = 'cpu') -> None:
        """Precompute the float32 bin origin and edge lengths on `device`."""
        self.scene = scene
        self.device = torch.device(device)
        n = scene.voxel_size
        res = torch.tensor(scene.resolution, dtype=torch.float32, device=self.device)  # (3,)
        lo = torch.tensor(scene.bounds_min, dtype=torch.float32, device=self.device)  # (3,)
        self._res = res
        # The padded grid starts one voxel below the bounds (the out-of-bounds layer).
        self._shifted_min = lo - res  # (3,)
        self._padded = n + 2

    def voxelize(self, points: ArrayLike, colors: ArrayLike) -> VoxelGrid:
        """Voxelize one cloud: points (M, 3) metres, colors (M, 3) uint8 or float in [0, 1].

        Returns the (10, N, N, N) grid with point and voxel counts.
        """
        pts, rgb = self._prepare(points, colors, 0)
        cell, inside = self._cells(pts, 0)
        grid = self._scatter(pts[inside], rgb[inside], cell, batch=1)[0]  # (10, N, N, N)
        return VoxelGrid(grid=grid, num_points=int(pts.shape[0]),
                         num_out_of_bounds=int(pts.shape[0] - cell.shape[0]),
                         num_occupied=int(grid[9].sum().item()))

    def voxelize_batch(self, clouds: Sequence[tuple[ArrayLike, ArrayLike]]) -> torch.Tensor:
        """Voxelize B clouds [(points (M_b, 3), colors (M_b, 3)), ...] -> (B, 10, N, N, N).

        All clouds share one scatter: cloud b's cells are offset by b N^3.
        """
        if len(clouds) == 0:
            raise ValueError('voxelize_batch got 0 clouds: expected at least one')
        all_pts, all_rgb, all_cells = [], [], []
        for b, cloud in enumerate(clouds):
            if len(cloud) != 2:
                raise ValueError(f'cloud {b} has {len(cloud)} parts: expected (points, colors)')
            pts, rgb = self._prepare(cloud[0], cloud[1], b)
            cell, inside = self._cells(pts, b)
            all_pts.append(pts[inside])
            all_rgb.append(rgb[inside])
            all_cells.append(cell)
        return self._scatter(torch.cat(all_pts), torch.cat(all_rgb), torch.cat(all_cells),
                             batch=len(clouds))  # (B, 10, N, N, N)

    def _prepare(self, points: ArrayLike, colors: ArrayLike,
                 which: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Validate one cloud; return float32 points (M, 3) and rgb in [-1, 1] (M, 3)."""
        pts = self._to_tensor(points)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f'cloud {which}: points shape {tuple(pts.shape)}: expected (M, 3)')
        if pts.dtype == torch.bool or pts.is_complex():
            raise ValueError(f'cloud {which}: points dtype {pts.dtype}: expected real numbers')
        pts = pts.to(torch.float32)
        finite = torch.isfinite(pts).all(dim=1)  # (M,)
        if not bool(finite.all()):
            bad = torch.nonzero(~finite).flatten()
            raise ValueError(f'cloud {which}: {bad.numel()} point(s) contain NaN/inf (first at '
                             f'index {int(bad[0])}): expected finite base-frame coordinates')
        col = self._to_tensor(colors)
        if col.ndim != 2 or col.shape[1] != 3 or col.shape[0] != pts.shape[0]:
            raise ValueError(f'cloud {which}: colors shape {tuple(col.shape)} does not match '
                             f'points shape {tuple(pts.shape)}: expected ({pts.shape[0]}, 3)')
        if col.dtype == torch.uint8:
            rgb = col.to(torch.float32) / 255.0 * 2.0 - 1.0
        elif col.is_floating_point():
            rgb = col.to(torch.float32)
            if rgb.numel() and not bool(((rgb >= 0.0) & (rgb <= 1.0)).all()):
                raise ValueError(f'cloud {which}: float colors span [{float(rgb.min())}, '
                                 f'{float(rgb.max())}]: expected [0, 1] (or uint8 0..255)')
            rgb = rgb * 2.0 - 1.0
        else:
            raise ValueError(f'cloud {which}: colors dtype {col.dtype}: expected uint8 (0..255) '
                             'or floating point in [0, 1]')
        if pts.shape[0] == 0:
            _LOG.warning('cloud %d is empty: its voxel grid is all zero', which)
        return pts, rgb

    def _to_tensor(self, value: ArrayLike) -> torch.Tensor:
        # Arrays viewing a ROS message buffer are read-only; torch warns on those, so copy once.
        if isinstance(value, np.ndarray) and not value.flags.writeable:
            value = value.copy()
        return torch.as_tensor(value, device=self.device)

    def _cells(self, pts: torch.Tensor, batch_index: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Cell index in the batch's cropped B N^3 grid (M',) of the points inside, and the mask
        (M,) of those points (the others land in the padding layer of the (N+2)^3 grid).

        PerAct's bin floor((p - (min - res)) / res) clamped to [0, N+1] is inside iff it lies in
        1..N on every axis; computed once in int32 (cells < 2^31 for any realistic batch).
        """
        n = self.scene.voxel_size
        ijk = torch.floor((pts - self._shifted_min) / self._res)            # (M, 3) float32
        ijk = ijk.clamp_(0, n + 1).to(torch.int32) - 1                       # (M, 3) in -1..N
        inside = ((ijk >= 0) & (ijk < n)).all(dim=1)                         # (M,)
        ijk = ijk[inside]                                                    # (M', 3)
        base = batch_index * n ** 3
        if base + n ** 3 >= 2 ** 31:
            ijk = ijk.to(torch.int64)
        cell = (ijk[:, 0] * n + ijk[:, 1]) * n + ijk[:, 2] + base            # (M',)
        return cell, inside

    def _scatter(self, pts: torch.Tensor, rgb: torch.Tensor, cell: torch.Tensor,
                 batch: int) -> torch.Tensor:
        """Scatter-mean [xyz, rgb] of the inside points by cell; the (B, 10, N, N, N) grid.

        Sparse: only the K occupied voxels are averaged ((K, 7) index_add) and written into a
        zeroed grid. The occupied cells come from a B N^3 bool map (nonzero gives them sorted,
        as torch.unique did) and a slot map gives each point its row, so no sort of the M
        points (torch.unique's sort was most of the time at 640x480). Sums accumulate in point
        order, as before, so the grid is bit-identical.
        """
        n = self.scene.voxel_size
        occupied_map = torch.zeros(batch * n ** 3, dtype=torch.bool, device=self.device)
        occupied_map[cell] = True
        cells = occupied_map.nonzero().squeeze(1)                            # (K,) sorted
        slot = torch.empty(batch * n ** 3, dtype=torch.int64, device=self.device)
        slot[cells] = torch.arange(cells.shape[0], device=self.device)
        inverse = slot[cell]                                                 # (M',)
        ones = torch.ones((pts.shape[0], 1), dtype=torch.float32, device=self.device)
        values = torch.cat([pts, rgb, ones], dim=1)                          # (M', 7)
        sums = torch.zeros((cells.shape[0], 7), dtype=torch.float32, device=self.device)
        sums.index_add_(0, inverse, values)                                  # (K, 7)
        mean = sums[:, :6] / sums[:, 6:7]                                    # (K, 6), count >= 1
        voxel = cells % n ** 3                                               # (K,)
        index = torch.stack([voxel // (n * n), (voxel // n) % n, voxel % n], dim=1)  # (K, 3)
        xyz, colour = mean[:, :3], mean[:, 3:]
        first, second = (xyz, colour) if self.scene.channel_order == 'peract' else (colour, xyz)
        occupied = torch.ones((cells.shape[0], 1), dtype=torch.float32, device=self.device)
        features = torch.cat([first, second, index.to(torch.float32) / n, occupied], dim=1)
        out = torch.zeros((batch, 10, n ** 3), dtype=torch.float32, device=self.device)
        out[cells // n ** 3, :, voxel] = features                            # (K, 10) scattered
        return out.view(batch, 10, n, n, n)  # (B, 10, N, N, N); empty voxels all zero
