"""A plain, loop-per-point reference of the PerAct voxelization, for tests and benchmarks.

Deliberately slow and obvious: every point is binned into a Python dict keyed by its voxel in the
(N+2)^3 padded grid, then each voxel's mean is written into the cropped N^3 output. The fast
torch implementation (voxelizer.py) must agree with this to float32 rounding.

The bin index uses the same float32 arithmetic as the fast path, floor((p - (min - res)) / res)
with p, min and res in float32, so that points within rounding distance of a voxel face fall on
the same side in both implementations.
"""

from __future__ import annotations

import math

import numpy as np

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
