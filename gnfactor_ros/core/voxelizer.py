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

voxelize_sparse gives the same voxels without the dense grid (SparseVoxels: the occupied cells
and their 10 channels), which is what the voxelizer node publishes: one point per voxel.

Colour dtypes: uint8 (0..255) -> c / 255 * 2 - 1; floating (float16/32/64, already in [0, 1])
-> c * 2 - 1. Anything else raises ValueError. An empty cloud gives an all-zero grid and a
logged warning, not an error: a camera that sees nothing for one frame should not crash a node.

Two backends give bit-identical grids (test_voxelizer compares them): 'numpy' on the CPU, 'torch'
on any device. Both sum each voxel's float32 xyz and rgb in point order (index_add_) and divide by
the count, so they agree bit for bit with each other and with the grids of earlier versions; the
loop reference (voxelizer_reference.py) averages in float64 and agrees to one float32 ulp. Why a
numpy path on the CPU (measured on the 2-core machine, 188k points at 100^3, issue 15):
- torch's intra-op threads: with both cores busy (trainings at nice 19) every parallel op waits
  for its second thread; the torch path took 10x longer at 2 threads than at 1. numpy ops run on
  the calling thread only.
- torch.zeros of the 40 MB (10, 100^3) grid took 28-37 ms (page faults + a fill); np.zeros
  (calloc) took about 8 with runtime.keep_freed_memory (one memset of reused heap memory), and
  that memset is now the largest single cost at 100^3.
- numpy broadcasting (M, 3) - (3,) runs an inner loop of length 3; the bins are computed on the
  flat (3M,) coordinates against tiled constants instead (SIMD loops, 5x faster).
"""

from __future__ import annotations

from dataclasses import dataclass
import logging
import math
from typing import Literal, Sequence

import numpy as np
import torch

from gnfactor_ros.core.scene import SceneConfig

_LOG = logging.getLogger(__name__)

ArrayLike = np.ndarray | torch.Tensor
Backend = Literal['auto', 'numpy', 'torch']


@dataclass(frozen=True)
class VoxelGrid:
    """One voxelized cloud and what happened to its points."""

    grid: torch.Tensor  # (10, N, N, N) float32, dims (C, X, Y, Z)
    num_points: int
    num_out_of_bounds: int  # points that landed in the padding layer (not in the crop)
    num_occupied: int  # occupied voxels of the cropped grid


@dataclass(frozen=True)
class SparseVoxels:
    """One voxelized cloud's occupied voxels: the grid without its empty (all-zero) voxels.

    What the voxelizer node publishes (one point per occupied voxel), so it never builds the
    dense grid: at 100^3 that is 40 MB to zero and write, a third of the dense voxelize time.
    dense() gives the VoxelGrid's tensor bit for bit (the dense path writes these same values).
    """

    cells: torch.Tensor     # (K,) int64 flat voxel index (i N + j) N + k, ascending
    features: torch.Tensor  # (10, K) float32: the grid's channels of those voxels, in order
    voxel_size: int         # N
    num_points: int
    num_out_of_bounds: int

    @property
    def num_occupied(self) -> int:
        return int(self.cells.shape[0])

    def ijk(self) -> torch.Tensor:
        """(K, 3) int64 voxel indices (i, j, k) of the occupied voxels, row-major order."""
        n = self.voxel_size
        return torch.stack([self.cells // (n * n), (self.cells // n) % n, self.cells % n],
                           dim=1)

    def dense(self) -> torch.Tensor:
        """The (10, N, N, N) grid: these voxels' features, zero elsewhere."""
        n = self.voxel_size
        out = torch.zeros((10, n ** 3), dtype=torch.float32, device=self.features.device)
        out[:, self.cells] = self.features
        return out.view(10, n, n, n)


class Voxelizer:
    """Scatter-mean voxelizer over a SceneConfig's bounds, on any torch device."""

    def __init__(self, scene: SceneConfig, *, device: str | torch.device = 'cpu',
                 backend: Backend = 'auto') -> None:
        """Precompute the float32 bin origin and edge lengths on `device`.

        backend: 'numpy' (CPU only), 'torch' (any device) or 'auto' (numpy on the CPU, torch
        elsewhere); the grids are bit-identical, only the speed differs.
        """
        self.scene = scene
        self.device = torch.device(device)
        if backend not in ('auto', 'numpy', 'torch'):
            raise ValueError(f"backend {backend!r}: expected 'auto', 'numpy' or 'torch'")
        if backend == 'numpy' and self.device.type != 'cpu':
            raise ValueError(f"backend 'numpy' runs on the CPU only: device is {self.device}")
        self.backend = backend if backend != 'auto' else \
            ('numpy' if self.device.type == 'cpu' else 'torch')
        n = scene.voxel_size
        res = torch.tensor(scene.resolution, dtype=torch.float32, device=self.device)  # (3,)
        lo = torch.tensor(scene.bounds_min, dtype=torch.float32, device=self.device)  # (3,)
        self._res = res
        # The padded grid starts one voxel below the bounds (the out-of-bounds layer).
        self._shifted_min = lo - res  # (3,)
        self._padded = n + 2
        if self.backend == 'numpy':
            self._init_numpy()

    def _init_numpy(self) -> None:
        """Tables of the numpy path, each computed with the very ops the torch path runs."""
        n, p = self.scene.voxel_size, self._padded
        self._np_min = self._shifted_min.cpu().numpy()                        # (3,) float32
        self._np_res = self._res.cpu().numpy()                                # (3,) float32
        # Grown on demand to 3M: the bin constants repeated per point, for flat SIMD loops.
        self._tiled_min = np.empty(0, dtype=np.float32)                       # (3M,)
        self._tiled_res = np.empty(0, dtype=np.float32)                       # (3M,)
        axis = (np.arange(p) >= 1) & (np.arange(p) <= n)                      # (N+2,) inner
        inner = axis[:, None, None] & axis[None, :, None] & axis[None, None, :]
        self._inner = inner.reshape(-1)                                       # ((N+2)^3,) bool
        # uint8 colour -> [-1, 1] exactly as _prepare's torch ops compute it, one gather a point.
        self._rgb_of_byte = (torch.arange(256, dtype=torch.uint8).to(torch.float32)
                             / 255.0 * 2.0 - 1.0).numpy()                     # (256,) float32
        self._index_of = (torch.arange(n).to(torch.float32) / n).numpy()      # (N,) index / N

    def voxelize(self, points: ArrayLike, colors: ArrayLike) -> VoxelGrid:
        """Voxelize one cloud: points (M, 3) metres, colors (M, 3) uint8 or float in [0, 1].

        Returns the (10, N, N, N) grid with point and voxel counts.
        """
        n = self.scene.voxel_size
        pts, rgb = self._prepare(points, colors, 0)
        if self.backend == 'numpy':
            cells, features, outside = self._sparse_numpy(pts, rgb)
            out = np.zeros((10, n ** 3), dtype=np.float32)                   # calloc: see top
            out[:, cells] = features                                         # (10, K) scattered
            grid = torch.from_numpy(out).view(10, n, n, n)                   # (10, N, N, N)
            return VoxelGrid(grid=grid, num_points=int(pts.shape[0]),
                             num_out_of_bounds=outside, num_occupied=int(cells.shape[0]))
        cell, inside = self._cells(pts, 0)
        grid, occupied = self._scatter(pts[inside], rgb[inside], cell, batch=1)
        return VoxelGrid(grid=grid[0], num_points=int(pts.shape[0]),
                         num_out_of_bounds=int(pts.shape[0] - cell.shape[0]),
                         num_occupied=occupied)

    def voxelize_sparse(self, points: ArrayLike, colors: ArrayLike) -> SparseVoxels:
        """voxelize() without the dense grid: the occupied voxels' cells and features.

        Same validation and arithmetic, so SparseVoxels.dense() equals voxelize().grid.
        """
        pts, rgb = self._prepare(points, colors, 0)
        if self.backend == 'numpy':
            cells, features, outside = self._sparse_numpy(pts, rgb)
            return SparseVoxels(cells=torch.from_numpy(cells),
                                features=torch.from_numpy(features),
                                voxel_size=self.scene.voxel_size, num_points=int(pts.shape[0]),
                                num_out_of_bounds=outside)
        cell, inside = self._cells(pts, 0)
        cells, features = self._sparse_torch(pts[inside], rgb[inside], cell)
        return SparseVoxels(cells=cells, features=features.T.contiguous(),
                            voxel_size=self.scene.voxel_size, num_points=int(pts.shape[0]),
                            num_out_of_bounds=int(pts.shape[0] - cell.shape[0]))

    def voxelize_batch(self, clouds: Sequence[tuple[ArrayLike, ArrayLike]]) -> torch.Tensor:
        """Voxelize B clouds [(points (M_b, 3), colors (M_b, 3)), ...] -> (B, 10, N, N, N).

        torch: all clouds share one scatter (cloud b's cells are offset by b N^3); numpy: each
        cloud fills its slice of one zeroed buffer. Per voxel both sum the same points in the
        same order, so batch[b] is bit-identical to voxelize(cloud b).grid.
        """
        if len(clouds) == 0:
            raise ValueError('voxelize_batch got 0 clouds: expected at least one')
        n = self.scene.voxel_size
        prepared = []
        for b, cloud in enumerate(clouds):
            if len(cloud) != 2:
                raise ValueError(f'cloud {b} has {len(cloud)} parts: expected (points, colors)')
            prepared.append(self._prepare(cloud[0], cloud[1], b))
        if self.backend == 'numpy':
            out = np.zeros((len(clouds), 10, n ** 3), dtype=np.float32)      # (B, 10, N^3)
            for b, (pts, rgb) in enumerate(prepared):
                cells, features, _ = self._sparse_numpy(pts, rgb)
                out[b][:, cells] = features
            return torch.from_numpy(out).view(len(clouds), 10, n, n, n)      # (B, 10, N, N, N)
        all_pts, all_rgb, all_cells = [], [], []
        for b, (pts, rgb) in enumerate(prepared):
            cell, inside = self._cells(pts, b)
            all_pts.append(pts[inside])
            all_rgb.append(rgb[inside])
            all_cells.append(cell)
        grid, _ = self._scatter(torch.cat(all_pts), torch.cat(all_rgb), torch.cat(all_cells),
                                batch=len(clouds))
        return grid  # (B, 10, N, N, N)

    def _prepare(self, points: ArrayLike, colors: ArrayLike,
                 which: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Validate one cloud; return float32 points (M, 3) and rgb in [-1, 1] (M, 3).

        The numpy backend's reductions and colour table run in numpy (single-threaded, see
        the module docstring) on the same float32 values.
        """
        pts = self._to_tensor(points)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f'cloud {which}: points shape {tuple(pts.shape)}: expected (M, 3)')
        if pts.dtype == torch.bool or pts.is_complex():
            raise ValueError(f'cloud {which}: points dtype {pts.dtype}: expected real numbers')
        pts = pts.to(torch.float32)
        if self.backend == 'numpy':
            pts = pts.detach()  # its grid is no function of autograd inputs in torch either
        # One reduction instead of a (M, 3) mask: any NaN/inf makes the sum non-finite (so can
        # an overflow of huge finite coordinates: then the mask decides).
        with np.errstate(over='ignore'):
            total = float(pts.numpy().sum()) if self.backend == 'numpy' else float(pts.sum())
        if not math.isfinite(total):
            finite = torch.isfinite(pts).all(dim=1)  # (M,)
            if not bool(finite.all()):
                bad = torch.nonzero(~finite).flatten()
                raise ValueError(f'cloud {which}: {bad.numel()} point(s) contain NaN/inf (first '
                                 f'at index {int(bad[0])}): expected finite base-frame '
                                 'coordinates')
        col = self._to_tensor(colors).detach()
        if col.ndim != 2 or col.shape[1] != 3 or col.shape[0] != pts.shape[0]:
            raise ValueError(f'cloud {which}: colors shape {tuple(col.shape)} does not match '
                             f'points shape {tuple(pts.shape)}: expected ({pts.shape[0]}, 3)')
        if col.dtype == torch.uint8 and self.backend == 'numpy':
            byte = col.numpy().reshape(-1)                                     # (3M,) uint8
            rgb = torch.from_numpy(np.take(self._rgb_of_byte, byte).reshape(-1, 3))  # (M, 3)
        elif col.dtype == torch.uint8:
            rgb = col.to(torch.float32) / 255.0 * 2.0 - 1.0
        elif col.is_floating_point():
            rgb = col.to(torch.float32)
            if rgb.numel():
                lo, hi = (rgb.numpy().min(), rgb.numpy().max()) if self.backend == 'numpy' \
                    else (rgb.min(), rgb.max())
                if not (bool(lo >= 0.0) and bool(hi <= 1.0)):  # NaN fails both
                    raise ValueError(f'cloud {which}: float colors span [{float(lo)}, '
                                     f'{float(hi)}]: expected [0, 1] (or uint8 0..255)')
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
                 batch: int) -> tuple[torch.Tensor, int]:
        """Scatter-mean [xyz, rgb] of the inside points by cell; the (B, 10, N, N, N) grid and
        its number of occupied voxels.

        Sparse: only the K occupied voxels are averaged ((K, 7) index_add) and written into a
        zeroed grid. The occupied cells come from a B N^3 bool map (nonzero gives them sorted,
        as torch.unique did) and a slot map gives each point its row, so no sort of the M
        points (torch.unique's sort was most of the time at 640x480). Sums accumulate in point
        order, as before, so the grid is bit-identical.
        """
        n = self.scene.voxel_size
        cells, features = self._sparse_torch(pts, rgb, cell, batch)
        out = torch.zeros((batch, 10, n ** 3), dtype=torch.float32, device=self.device)
        out[cells // n ** 3, :, cells % n ** 3] = features                   # (K, 10) scattered
        # (B, 10, N, N, N); empty voxels all zero
        return out.view(batch, 10, n, n, n), int(cells.shape[0])

    def _sparse_torch(self, pts: torch.Tensor, rgb: torch.Tensor, cell: torch.Tensor,
                      batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """_scatter's occupied voxels: their cells (K,) int64 in the B N^3 batch grid,
        ascending, and their features (K, 10) in the scene's channel order."""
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
        return cells, features                                               # (K,), (K, 10)

    def _sparse_numpy(self, pts: torch.Tensor,
                      rgb: torch.Tensor) -> tuple[np.ndarray, np.ndarray, int]:
        """Scatter-mean one cloud: its occupied cells (K,) int64 in N^3 (ascending), their
        features (10, K) float32 and the number of points outside the bounds.

        The bins are computed once for all M points in the padded (N+2)^3 grid, the occupied
        cells come from a bool map of it (flatnonzero: sorted), and a slot map sends each
        point to its voxel's row, or to one spare row K when it lies in the padding layer, so
        no (M,) mask selects the inside points and nothing sorts the M points.
        """
        n, p = self.scene.voxel_size, self._padded
        xyz = pts.numpy()                                                     # (M, 3) float32
        m = xyz.shape[0]
        if self._tiled_min.shape[0] < 3 * m:
            self._tiled_min = np.tile(self._np_min, m)                        # (3M,)
            self._tiled_res = np.tile(self._np_res, m)                        # (3M,)
        # floor((p - (min - res)) / res) clamped to [0, N+1]: the torch path's float32 ops on
        # the flat coordinates; clamping first is the same, and then truncation is the floor.
        with np.errstate(over='ignore'):  # huge coordinates: inf, clamped to N+1 as in torch
            bins = np.subtract(xyz.reshape(-1), self._tiled_min[:3 * m])      # (3M,) float32
            np.divide(bins, self._tiled_res[:3 * m], out=bins)
        np.clip(bins, 0, n + 1, out=bins)
        ijk = bins.astype(np.int32).reshape(m, 3)                             # (M, 3) 0..N+1
        cell = ijk[:, 0] * p                                                  # (M,) int32
        cell += ijk[:, 1]
        cell *= p
        cell += ijk[:, 2]                                  # padded cell, < (N+2)^3 < 2^31
        hit = np.zeros(p ** 3, dtype=bool)                                    # ((N+2)^3,)
        hit[cell] = True
        cells = np.flatnonzero(hit)                                           # (K_all,) sorted
        inner = self._inner[cells]                                            # (K_all,)
        occupied = int(np.count_nonzero(inner))                               # K
        rows = np.full(cells.shape[0], occupied, dtype=np.int64)              # padding -> K
        rows[inner] = np.arange(occupied)
        slot = np.empty(p ** 3, dtype=np.int64)                  # only hit cells are read
        slot[cells] = rows
        inverse = slot[cell]                                                  # (M,) int64
        row = torch.from_numpy(inverse)                                       # (M,) shared
        # Per voxel, float32 sums in point order (index_add_ is sequential): the torch path's
        # arithmetic. Two (M, 3) sources instead of one (M, 7) save building the (M, 7) copy;
        # the counts are exact integers (bincount) and exact in float32 (< 2^24).
        sum_xyz = torch.zeros((occupied + 1, 3)).index_add_(0, row, pts).numpy()  # (K+1, 3)
        sum_rgb = torch.zeros((occupied + 1, 3)).index_add_(0, row, rgb).numpy()  # (K+1, 3)
        count = np.bincount(inverse, minlength=occupied + 1)               # (K+1,) int64
        per = count[:occupied, None].astype(np.float32)                       # (K, 1)
        inside = cells[inner]                                                 # (K,) padded
        i, j, k = inside // (p * p) - 1, (inside // p) % p - 1, inside % p - 1  # (K,) each
        features = np.empty((10, occupied), dtype=np.float32)                 # (10, K)
        xyz_rows, rgb_rows = (slice(0, 3), slice(3, 6)) if self.scene.channel_order == 'peract' \
            else (slice(3, 6), slice(0, 3))
        features[xyz_rows] = (sum_xyz[:occupied] / per).T
        features[rgb_rows] = (sum_rgb[:occupied] / per).T
        features[6], features[7], features[8] = self._index_of[i], self._index_of[j], \
            self._index_of[k]
        features[9] = 1.0
        return (i * n + j) * n + k, features, int(count[occupied])
