"""core.grid_check: the policy never acts on a NaN, absurd or empty voxel grid.

The dense tensor check (check_grid) and the message path (data.clouds.cloud_to_grid): every
garbage case is Rejected with its own cause and a message naming the bad value.
"""

import dataclasses

import numpy as np
import pytest
import torch

from gnfactor_ros.core.camera import CameraIntrinsics, deproject_depth
from gnfactor_ros.core.scene import SceneConfig
from gnfactor_ros.core.synthetic_scene import render_tabletop
from gnfactor_ros.core.voxelizer import Voxelizer
from gnfactor_ros.data import clouds
from gnfactor_ros.core import grid_check
from gnfactor_ros.core.grid_check import channel_names, check_grid
from gnfactor_ros.core.rejection import Rejected

# A small scene of its own (not a model config another change may move): 24^3 voxels.
SCENE = SceneConfig(voxel_size=24, bounds_min=(0.1, -0.3, -0.05), bounds_max=(0.7, 0.3, 0.55))


def _voxelized(scene=SCENE):
    frame = render_tabletop(48, 48, seed=0, scene=scene)
    cloud = deproject_depth(frame.depth, CameraIntrinsics.from_matrix(frame.intrinsics, 48, 48),
                            frame.camera_to_base, colors=frame.rgb)
    grid = Voxelizer(scene).voxelize(cloud.points, cloud.colors).grid
    assert int(grid[9].sum()) > 50
    return grid


@pytest.fixture(scope='module')
def grid():
    return _voxelized()


def _occupied(grid):
    return tuple(int(v) for v in torch.nonzero(grid[9])[0])       # the first occupied voxel


def _edited(grid, channel, value, voxel=None):
    out = grid.clone()
    i, j, k = voxel or _occupied(grid)
    out[channel, i, j, k] = value
    return out


def _cause(grid, scene=SCENE):
    with pytest.raises(Rejected) as error:
        check_grid(grid, scene)
    return error.value.cause, str(error.value)


@pytest.mark.parametrize('order', ['peract', 'gnfactor'])
def test_a_voxelizer_grid_passes(order):
    scene = dataclasses.replace(SCENE, channel_order=order)
    check_grid(_voxelized(scene), scene)


@pytest.mark.parametrize('channel', range(10))
@pytest.mark.parametrize('value', [float('nan'), float('inf'), -float('inf')])
def test_nan_or_inf_anywhere_is_not_finite(grid, channel, value):
    cause, text = _cause(_edited(grid, channel, value))
    assert cause == 'grid_not_finite'
    assert channel_names(SCENE)[channel] in text and str(list(_occupied(grid))) in text


@pytest.mark.parametrize('value', [0.5, 2.0, -1.0])
def test_occupancy_must_be_0_or_1(grid, value):
    cause, text = _cause(_edited(grid, 9, value))
    assert cause == 'grid_out_of_range' and f'occupancy = {value:g}' in text


@pytest.mark.parametrize('channel, value', [(3, 1.5), (4, -3.0), (5, 255.0)])
def test_a_colour_outside_minus_one_one_is_out_of_range(grid, channel, value):
    cause, text = _cause(_edited(grid, channel, value))
    assert cause == 'grid_out_of_range' and f'{value:g}' in text and '[-1, 1]' in text


def test_features_in_an_empty_voxel_are_out_of_range(grid):
    empty = tuple(int(v) for v in torch.nonzero(grid[9] == 0)[0])
    cause, text = _cause(_edited(grid, 2, 0.3, voxel=empty))
    assert cause == 'grid_out_of_range' and 'EMPTY voxel' in text and 'z = 0.3' in text


def test_a_wrong_index_channel_is_out_of_range(grid):
    cause, text = _cause(_edited(grid, 7, 0.9))
    assert cause == 'grid_out_of_range' and 'index channels' in text


@pytest.mark.parametrize('channel, value', [(0, 1e6), (1, -40.0), (2, 3.0)])
def test_a_point_far_outside_the_scene_is_out_of_bounds(grid, channel, value):
    cause, text = _cause(_edited(grid, channel, value))
    assert cause == 'grid_out_of_bounds' and f'{value:g}' in text and 'scene bounds' in text


def test_an_empty_grid_is_refused(grid):
    cause, text = _cause(torch.zeros_like(grid))
    assert cause == 'empty_grid' and 'no occupied voxel' in text


def test_a_grid_of_another_shape_is_a_mismatch(grid):
    assert _cause(grid[:, :10])[0] == 'grid_mismatch'


def _message(grid, edit):
    """The grid's message with one value of the first voxel's record edited."""
    msg = clouds.grid_to_cloud(grid, SCENE, 7)
    records = np.frombuffer(bytes(msg.data), dtype=clouds._structured(clouds.GRID_FIELDS)).copy()
    edit(records)
    msg.data = np.frombuffer(records.tobytes(), dtype=np.uint8)
    return msg


@pytest.mark.parametrize('field, value, cause', [
    ('z', np.nan, 'grid_not_finite'), ('x', np.inf, 'grid_not_finite'),
    ('g', np.nan, 'grid_not_finite'), ('r', 3.0, 'grid_out_of_range'),
    ('b', -1.5, 'grid_out_of_range'), ('x', 1e6, 'grid_out_of_bounds'),
    ('z', -5.0, 'grid_out_of_bounds')])
def test_garbage_in_a_grid_message_is_named_as_garbage(grid, field, value, cause):
    def edit(records):
        records[field][0] = value
    with pytest.raises(Rejected) as error:
        clouds.cloud_to_grid(_message(grid, edit), SCENE)
    assert error.value.cause == cause, str(error.value)
    assert f'{field} = ' in str(error.value)


def test_a_grid_message_without_voxels_decodes_to_an_empty_grid_that_is_refused(grid):
    decoded = clouds.cloud_to_grid(clouds.grid_to_cloud(torch.zeros_like(grid), SCENE, 1), SCENE)
    assert _cause(decoded)[0] == 'empty_grid'


def test_a_good_grid_message_still_decodes_bit_for_bit(grid):
    decoded = clouds.cloud_to_grid(clouds.grid_to_cloud(grid, SCENE, 1), SCENE)
    assert torch.equal(decoded, grid)
    check_grid(decoded, SCENE)


# One edit per case: a value (NaN, inf, odd occupancy, a feature, a far point, a zero, a signed
# zero) written to one channel of an occupied or an empty voxel.
_FAULT_VALUES = (float('nan'), float('inf'), -float('inf'), 0.5, 2.0, -1.0, 0.3, 1e6, 0.0, -0.0)


@pytest.mark.parametrize('order', ['peract', 'gnfactor'])
def test_the_short_proof_accepts_exactly_the_grids_the_detailed_checks_pass(order):
    scene = dataclasses.replace(SCENE, channel_order=order)
    grid = _voxelized(scene)
    sound = grid_check._plainly_sound(grid, scene.voxel_size)
    assert sound is not None                      # the voxelizer's own grids take the short way
    occupied, empty = torch.nonzero(grid[9] == 1), torch.nonzero(grid[9] == 0)
    generator = torch.Generator().manual_seed(0)
    accepted = refused = 0
    for case in range(400):
        voxels = occupied if case % 2 else empty
        voxel = tuple(int(v) for v in voxels[int(torch.randint(len(voxels), (1,),
                                                               generator=generator))])
        channel = int(torch.randint(10, (1,), generator=generator))
        edited = _edited(grid, channel, _FAULT_VALUES[case // 2 % len(_FAULT_VALUES)], voxel)
        short = grid_check._plainly_sound(edited, scene.voxel_size)
        try:
            detailed = grid_check._checked_structure(edited, scene)
        except Rejected:
            assert short is None, f'case {case}: {channel=} {voxel=} accepted, checks refuse'
            refused += 1
            continue
        assert short is not None, f'case {case}: {channel=} {voxel=} sound, not proven'
        assert all(torch.equal(a, b) for a, b in zip(short, detailed))
        accepted += 1
    assert refused > 150 and accepted > 20            # both sides of the proof were exercised
