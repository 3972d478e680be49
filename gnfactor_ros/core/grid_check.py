"""What the policy accepts as a voxel grid: finite, in range, inside the scene, not empty.

The grid is the model's only view of the cell, and the network turns any tensor into a
keyframe: NaN, absurd values or an empty scene give one anywhere (issue 13: one at z = -0.02).
One set of rules, two entry points:

- check_voxels(xyz, rgb, scene): the occupied voxels' mean points and colours as decoded from
  the grid message. data.clouds.cloud_to_grid calls it before its own containment check, so
  garbage is named as garbage and not as a grid of another scene config ('grid_mismatch').
- check_grid(grid, scene): the dense (10, N, N, N) tensor the model gets, whoever built it
  (the policy runner calls it on every grid): also occupancy 0 or 1, empty voxels all zero,
  index channels = index / N, and at least one occupied voxel.

Causes (Rejected, counted per cause on /diagnostics by the node):
  grid_not_finite      a NaN or inf value
  grid_out_of_range    a colour outside [-1, 1], occupancy not 0/1, an index channel that is not
                       the voxel's index / N, or features in an empty voxel
  grid_out_of_bounds   a mean point farther outside the scene bounds than the scene is large
                       (no voxelizer of this cell puts one there; a grid made for somewhat
                       other bounds stays 'grid_mismatch')
  empty_grid           no occupied voxel: nothing to act on (a covered camera, a dark room)
"""

from __future__ import annotations

import numpy as np
import torch

from gnfactor_ros.core.scene import SceneConfig
from gnfactor_ros.core.rejection import Rejected

# Float32 rounding of a mean of values in [-1, 1] (the voxelizer's colours) and of index / N.
COLOUR_TOLERANCE = 1e-5
INDEX_TOLERANCE = 1e-6


def channel_names(scene: SceneConfig) -> tuple[str, ...]:
    """The 10 grid channels by name, in the scene's channel order (core.voxelizer)."""
    xyz, rgb = ('x', 'y', 'z'), ('r', 'g', 'b')
    first, second = (xyz, rgb) if scene.channel_order == 'peract' else (rgb, xyz)
    return (*first, *second, 'i/N', 'j/N', 'k/N', 'occupancy')


def _at(ijk: np.ndarray | None, row: int) -> str:
    return f'voxel {ijk[row].tolist()}' if ijk is not None else f'occupied voxel #{row}'


def check_voxels(xyz: np.ndarray, rgb: np.ndarray, scene: SceneConfig,
                 ijk: np.ndarray | None = None) -> None:
    """Rejected unless every mean point (K, 3) and colour (K, 3) is finite and plausible.

    ijk: (K, 3) voxel indices, only to name the bad voxel in the message.
    """
    columns = {'x': xyz[:, 0], 'y': xyz[:, 1], 'z': xyz[:, 2],
               'r': rgb[:, 0], 'g': rgb[:, 1], 'b': rgb[:, 2]}
    for name, values in columns.items():
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.argmax(bad))
            raise Rejected('grid_not_finite', f'voxel grid {name} = {values[row]} at '
                           f'{_at(ijk, row)} ({int(bad.sum())} of {len(values)} voxels): '
                           'expected finite values')
    for name in 'rgb':
        values = columns[name]
        bad = np.abs(values) > 1.0 + COLOUR_TOLERANCE
        if bad.any():
            row = int(np.argmax(bad))
            raise Rejected('grid_out_of_range', f'voxel grid colour {name} = '
                           f'{float(values[row]):g} at {_at(ijk, row)} ({int(bad.sum())} '
                           'voxels): expected [-1, 1]')
    lo, hi = np.asarray(scene.bounds_min), np.asarray(scene.bounds_max)
    size = hi - lo
    for axis, name in enumerate('xyz'):
        values = columns[name]
        bad = (values < lo[axis] - size[axis]) | (values > hi[axis] + size[axis])
        if bad.any():
            row = int(np.argmax(bad))
            raise Rejected('grid_out_of_bounds', f'voxel grid {name} = {float(values[row]):g} '
                           f'm at {_at(ijk, row)} ({int(bad.sum())} voxels) is far outside the '
                           f'scene bounds {lo[axis]:g}..{hi[axis]:g} m: expected a mean point '
                           'inside its voxel')


def check_grid(grid: torch.Tensor, scene: SceneConfig, *, short_proof: bool = True) -> None:
    """Rejected unless `grid` (10, N, N, N) is a grid the voxelizer could have made.

    short_proof False: the detailed checks only (the previous check_grid, the bench's reference).
    """
    n = scene.voxel_size
    if tuple(grid.shape) != (scene.grid_channels, n, n, n):
        raise Rejected('grid_mismatch', f'voxel grid shape {tuple(grid.shape)}: expected '
                       f'({scene.grid_channels}, {n}, {n}, {n})')
    cpu = grid.detach().to('cpu', torch.float32)
    # Two passes prove a sound grid sound (3.5 -> 1.5 ms at 40^3, 40 -> 10 ms at 100^3); the
    # detailed checks run when the proof fails, to name the fault. They accept exactly the same
    # grids (test_grid_check), so a grid they pass is used as they return it.
    occupied = _plainly_sound(cpu, n) if short_proof else None
    ijk, values = occupied if occupied is not None else _checked_structure(cpu, scene)
    xyz, rgb = ((values[:, 0:3], values[:, 3:6]) if scene.channel_order == 'peract'
                else (values[:, 3:6], values[:, 0:3]))
    check_voxels(xyz.numpy(), rgb.numpy(), scene, ijk.numpy())


def _wrong_index(values: torch.Tensor, ijk: torch.Tensor, n: int) -> torch.Tensor:
    """(K,) True where an occupied voxel's index channels (K, 6:9) are not its index / N."""
    return (values[:, 6:9] - ijk.to(torch.float32) / n).abs().amax(dim=1) > INDEX_TOLERANCE


def _plainly_sound(cpu: torch.Tensor, n: int) -> tuple[torch.Tensor, torch.Tensor] | None:
    """(ijk (K, 3), values (K, 10)) of the occupied voxels if the grid's structure is sound,
    else None: two passes over the dense grid instead of _checked_structure's eight.

    Sound: at least one voxel with occupancy exactly 1, every nonzero value of the grid in
    such a voxel (so occupancy is 0 or 1 and empty voxels are all zero: a NaN or a feature in
    an empty voxel is a nonzero value outside them), and those voxels' values finite with
    index channels = index / N. It accepts exactly the grids _checked_structure passes
    (test_grid_check checks both on the same faults).
    """
    ijk = torch.nonzero(cpu[9] == 1)                                  # (K, 3)
    if len(ijk) == 0:
        return None
    values = cpu[:, ijk[:, 0], ijk[:, 1], ijk[:, 2]].T                # (K, 10)
    if int(torch.count_nonzero(cpu)) != int(torch.count_nonzero(values)):
        return None
    if not bool(torch.isfinite(values).all()) or bool(_wrong_index(values, ijk, n).any()):
        return None
    return ijk, values


def _checked_structure(cpu: torch.Tensor, scene: SceneConfig
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """(ijk (K, 3), values (K, 10)) of the occupied voxels, or Rejected naming the first fault:
    a non-finite value, occupancy not 0/1, a value in an empty voxel, no occupied voxel, or a
    wrong index channel (in that order)."""
    n = scene.voxel_size
    names = channel_names(scene)
    finite = torch.isfinite(cpu)
    if not bool(finite.all()):
        c, i, j, k = (int(v) for v in torch.nonzero(~finite)[0])
        raise Rejected('grid_not_finite', f'voxel grid {names[c]} = {float(cpu[c, i, j, k])} '
                       f'at voxel {[i, j, k]} ({int((~finite).sum())} values): expected finite '
                       'values')
    occupancy = cpu[9]
    odd = (occupancy != 0) & (occupancy != 1)
    if bool(odd.any()):
        i, j, k = (int(v) for v in torch.nonzero(odd)[0])
        raise Rejected('grid_out_of_range', f'voxel grid occupancy = '
                       f'{float(occupancy[i, j, k]):g} at voxel {[i, j, k]} '
                       f'({int(odd.sum())} voxels): expected 0 or 1')
    empty = occupancy == 0
    stray = (cpu[:9] != 0) & empty                                    # (9, N, N, N)
    if bool(stray.any()):
        c, i, j, k = (int(v) for v in torch.nonzero(stray)[0])
        raise Rejected('grid_out_of_range', f'voxel grid {names[c]} = '
                       f'{float(cpu[c, i, j, k]):g} in the EMPTY voxel {[i, j, k]}: expected '
                       'all channels 0 where occupancy is 0')
    ijk = torch.nonzero(~empty)                                       # (K, 3)
    if len(ijk) == 0:
        raise Rejected('empty_grid', f'voxel grid has no occupied voxel (0 of {n}^3): nothing '
                       'to act on; expected the scene in the cameras\' view')
    values = cpu[:, ijk[:, 0], ijk[:, 1], ijk[:, 2]].T                # (K, 10)
    wrong = _wrong_index(values, ijk, n)                              # (K,)
    if bool(wrong.any()):
        row = int(torch.nonzero(wrong)[0])
        raise Rejected('grid_out_of_range', f'voxel grid index channels '
                       f'{values[row, 6:9].tolist()} at voxel {ijk[row].tolist()}: expected '
                       f'index / N = {(ijk[row].to(torch.float32) / n).tolist()}')
    return ijk, values
