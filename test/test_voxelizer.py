"""The torch scatter-mean voxelizer against the loop reference and hand-computed cases."""

import logging
import warnings

import numpy as np
import pytest
import torch

from gnfactor_ros.core.scene import SceneConfig
from gnfactor_ros.core.voxelizer import Voxelizer
from gnfactor_ros.core.voxelizer_reference import DenseScatterVoxelizer, reference_voxelize

DEVICES = ['cpu'] + (['cuda'] if torch.cuda.is_available() else [])
# Binary-exact bounds so hand-computed indices have no rounding: res = (0.25, 0.5, 1.0).
SMALL = SceneConfig(voxel_size=4, bounds_min=(0.0, 0.0, 0.0), bounds_max=(1.0, 2.0, 4.0))


def _random_cloud(scene, count, seed, margin=0.3):
    rng = np.random.default_rng(seed)
    lo, hi = np.array(scene.bounds_min), np.array(scene.bounds_max)
    span = hi - lo
    pts = rng.uniform(lo - margin * span, hi + margin * span, size=(count, 3))
    colors = rng.integers(0, 256, size=(count, 3), dtype=np.uint8)
    return pts.astype(np.float32), colors


@pytest.mark.parametrize('order', ['peract', 'gnfactor'])
@pytest.mark.parametrize('n, bounds_min, bounds_max', [
    (4, (-0.3, -0.5, 0.6), (0.7, 0.5, 1.6)),
    (7, (-0.3, -0.2, 0.0), (0.5, 0.9, 0.35)),
    (16, (0.1, -1.0, -0.25), (0.6, 1.0, 0.5)),
])
def test_matches_reference(order, n, bounds_min, bounds_max):
    scene = SceneConfig(voxel_size=n, bounds_min=bounds_min, bounds_max=bounds_max,
                        channel_order=order)
    pts, colors = _random_cloud(scene, 3000, seed=n)
    result = Voxelizer(scene).voxelize(pts, colors)
    expected = reference_voxelize(pts, colors, scene)
    assert result.grid.shape == (10, n, n, n) and result.grid.dtype == torch.float32
    np.testing.assert_allclose(result.grid.numpy(), expected, atol=1e-5)
    lo, hi = np.array(bounds_min), np.array(bounds_max)
    outside = ((pts < lo) | (pts >= hi)).any(axis=1)
    assert 0 < result.num_out_of_bounds == int(outside.sum()) < 3000
    assert result.num_points == 3000
    assert result.num_occupied == int(expected[9].sum()) > 0


def test_single_point_lands_in_the_hand_computed_voxel():
    point = np.array([[0.3, 1.2, 3.5]])
    # x: floor(0.3 / 0.25) = 1, y: floor(1.2 / 0.5) = 2, z: floor(3.5 / 1.0) = 3.
    result = Voxelizer(SMALL).voxelize(point, np.array([[255, 0, 51]], dtype=np.uint8))
    grid = result.grid
    assert result.num_occupied == 1 and result.num_out_of_bounds == 0
    assert torch.nonzero(grid[9]).tolist() == [[1, 2, 3]]
    voxel = grid[:, 1, 2, 3].tolist()
    np.testing.assert_allclose(voxel[0:3], [0.3, 1.2, 3.5], rtol=1e-6)
    np.testing.assert_allclose(voxel[3:6], [1.0, -1.0, 51 / 255 * 2 - 1], rtol=1e-6)
    np.testing.assert_allclose(voxel[6:10], [0.25, 0.5, 0.75, 1.0])
    # Every other voxel is entirely zero.
    grid[:, 1, 2, 3] = 0.0
    assert not grid.any()


def test_two_points_in_one_voxel_average():
    points = np.array([[0.05, 0.1, 0.2], [0.15, 0.3, 0.6]])
    colors = np.array([[255, 0, 0], [0, 0, 255]], dtype=np.uint8)
    result = Voxelizer(SMALL).voxelize(points, colors)
    assert result.num_occupied == 1 and result.num_points == 2
    voxel = result.grid[:, 0, 0, 0].tolist()
    np.testing.assert_allclose(voxel[0:3], [0.1, 0.2, 0.4], rtol=1e-6)
    np.testing.assert_allclose(voxel[3:6], [0.0, -1.0, 0.0], atol=1e-6)
    assert voxel[6:10] == [0.0, 0.0, 0.0, 1.0]


def test_points_outside_the_bounds_are_counted_not_kept():
    points = np.array([[-0.1, 1.0, 1.0],  # just below min x: the padding layer
                       [100.0, -50.0, 9.0],  # far away: clamped into the padding layer
                       [1.0, 1.0, 1.0],  # exactly on max x: padding layer too (PerAct)
                       [0.0, 0.0, 0.0]])  # exactly on min: the first voxel
    colors = np.full((4, 3), 128, dtype=np.uint8)
    result = Voxelizer(SMALL).voxelize(points, colors)
    assert result.num_out_of_bounds == 3 and result.num_occupied == 1
    assert torch.nonzero(result.grid[9]).tolist() == [[0, 0, 0]]
    assert result.grid[:3].abs().sum() == 0.0  # only the origin point contributes, and it is 0


def test_gnfactor_order_puts_rgb_first():
    scene = SceneConfig(voxel_size=4, bounds_min=(0.0, 0.0, 0.0), bounds_max=(1.0, 2.0, 4.0),
                        channel_order='gnfactor')
    point, color = np.array([[0.3, 1.2, 3.5]]), np.array([[255, 0, 51]], dtype=np.uint8)
    peract = Voxelizer(SMALL).voxelize(point, color).grid
    gnfactor = Voxelizer(scene).voxelize(point, color).grid
    assert torch.equal(gnfactor[0:3], peract[3:6]) and torch.equal(gnfactor[3:6], peract[0:3])
    assert torch.equal(gnfactor[6:], peract[6:])


def test_empty_voxels_are_all_zero_including_index_channels():
    scene = SceneConfig(voxel_size=7, bounds_min=(-0.3, -0.2, 0.0), bounds_max=(0.5, 0.9, 0.35))
    pts, colors = _random_cloud(scene, 200, seed=1)
    grid = Voxelizer(scene).voxelize(pts, colors).grid
    empty = grid[9] == 0
    assert empty.any() and not empty.all()
    assert not grid[:, empty].any()
    # Occupied voxels carry index / N along each axis of the (C, X, Y, Z) layout.
    i, j, k = torch.nonzero(~empty)[0].tolist()
    assert grid[6:9, i, j, k].tolist() == pytest.approx([i / 7, j / 7, k / 7])


def test_official_bounds_at_100_cubed():
    scene = SceneConfig()
    result = Voxelizer(scene).voxelize(np.array([[0.205, 0.005, 1.105]]),
                                       np.zeros((1, 3), dtype=np.uint8))
    assert result.grid.shape == (10, 100, 100, 100)
    assert torch.nonzero(result.grid[9]).tolist() == [[50, 50, 50]]


def test_empty_cloud_gives_zero_grid_and_warns(caplog):
    with caplog.at_level(logging.WARNING, logger='gnfactor_ros.core.voxelizer'):
        result = Voxelizer(SMALL).voxelize(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint8))
    assert result.num_points == 0 and result.num_occupied == 0
    assert result.grid.shape == (10, 4, 4, 4) and not result.grid.any()
    assert 'empty' in caplog.text


def test_torch_and_float_inputs_agree_with_numpy_uint8():
    pts, colors = _random_cloud(SMALL, 500, seed=3)
    vox = Voxelizer(SMALL)
    base = vox.voxelize(pts, colors).grid
    from_torch = vox.voxelize(torch.from_numpy(pts), torch.from_numpy(colors)).grid
    assert torch.equal(base, from_torch)
    # Float colours in [0, 1] mean c / 255 for the same image.
    as_float = vox.voxelize(pts, colors.astype(np.float64) / 255.0).grid
    torch.testing.assert_close(as_float, base, atol=1e-6, rtol=0.0)


@pytest.mark.parametrize('device', DEVICES)
def test_batch_equals_single_clouds(device):
    vox = Voxelizer(SMALL, device=device)
    clouds = [_random_cloud(SMALL, count, seed=count) for count in (300, 1, 50)]
    clouds.insert(1, (np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint8)))
    batch = vox.voxelize_batch(clouds)
    assert batch.shape == (4, 10, 4, 4, 4) and batch.device.type == device
    for b, (pts, colors) in enumerate(clouds):
        torch.testing.assert_close(batch[b], vox.voxelize(pts, colors).grid, atol=1e-6,
                                   rtol=0.0)
    assert not batch[1].any() and batch[0].any()


def test_bad_inputs_name_the_problem():
    vox = Voxelizer(SMALL)
    colors = np.zeros((5, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match=r'points shape \(5, 2\)'):
        vox.voxelize(np.zeros((5, 2)), colors)
    with pytest.raises(ValueError, match=r'colors shape \(4, 3\).*points shape \(5, 3\)'):
        vox.voxelize(np.zeros((5, 3)), colors[:4])
    bad = np.zeros((5, 3))
    bad[3, 1] = np.nan
    bad[4, 0] = -np.inf
    with pytest.raises(ValueError, match='2 point.*first at index 3'):
        vox.voxelize(bad, colors)
    too_bright = np.zeros((5, 3))
    too_bright[2, 2] = 2.0
    with pytest.raises(ValueError, match=r'float colors span \[0.0, 2.0\]'):
        vox.voxelize(np.zeros((5, 3)), too_bright)
    with pytest.raises(ValueError, match='colors dtype torch.int32'):
        vox.voxelize(np.zeros((5, 3)), np.zeros((5, 3), dtype=np.int32))
    with pytest.raises(ValueError, match='0 clouds'):
        vox.voxelize_batch([])
    with pytest.raises(ValueError, match=r'cloud 1: points shape \(2,\)'):
        vox.voxelize_batch([(np.zeros((5, 3)), colors), (np.zeros(2), colors)])


def test_read_only_arrays_are_accepted_without_warnings():
    pts, colors = _random_cloud(SMALL, 50, seed=7)
    expected = Voxelizer(SMALL).voxelize(pts, colors).grid
    pts.flags.writeable = False  # as np.frombuffer over a ROS message gives
    colors.flags.writeable = False
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        grid = Voxelizer(SMALL).voxelize(pts, colors).grid
    assert torch.equal(grid, expected)


def _float32_oracle(points, colors, scene):
    """The grid both backends must give bit for bit: the reference's bins, each voxel's float32
    sums in point order (np.add.at is unbuffered, in index order), divided by the count."""
    pts = np.asarray(points).astype(np.float32)                              # (M, 3)
    cols = np.asarray(colors)
    rgb = (cols.astype(np.float32) / np.float32(255.0) if cols.dtype == np.uint8
           else cols.astype(np.float32)) * np.float32(2.0) - np.float32(1.0)  # (M, 3)
    n = scene.voxel_size
    res = np.asarray(scene.resolution, dtype=np.float32)
    lo = np.asarray(scene.bounds_min, dtype=np.float32) - res
    ijk = np.clip(np.floor((pts - lo) / res), 0, n + 1).astype(np.int64) - 1  # (M, 3)
    inside = ((ijk >= 0) & (ijk < n)).all(axis=1)                            # (M,)
    cell = (ijk[inside, 0] * n + ijk[inside, 1]) * n + ijk[inside, 2]        # (M',)
    sums = np.zeros((n ** 3, 6), dtype=np.float32)
    np.add.at(sums, cell, np.concatenate([pts, rgb], axis=1)[inside])        # (N^3, 6)
    count = np.bincount(cell, minlength=n ** 3).astype(np.float32)           # (N^3,)
    hit = count > 0
    grid = np.zeros((10, n ** 3), dtype=np.float32)
    mean = sums[hit] / count[hit, None]                                      # (K, 6)
    xyz, colour = (slice(0, 3), slice(3, 6)) if scene.channel_order == 'peract' \
        else (slice(3, 6), slice(0, 3))
    grid[xyz, hit], grid[colour, hit] = mean[:, :3].T, mean[:, 3:].T
    voxel = np.flatnonzero(hit)
    for axis, index in enumerate((voxel // (n * n), (voxel // n) % n, voxel % n)):
        grid[6 + axis, hit] = index.astype(np.float32) / np.float32(n)
    grid[9, hit] = 1.0
    return grid.reshape(10, n, n, n), int((~inside).sum())


def _face_cloud(scene, count, seed):
    """Points on voxel faces and bounds (where float32 rounding decides the bin), plus noise."""
    rng = np.random.default_rng(seed)
    n = scene.voxel_size
    lo, res = np.array(scene.bounds_min), np.array(scene.resolution)
    on_faces = lo + rng.integers(-1, n + 2, size=(count, 3)) * res            # (count, 3)
    return np.concatenate([on_faces, _random_cloud(scene, count, seed)[0]]).astype(np.float32)


BIT_SCENES = [
    SceneConfig(voxel_size=4, bounds_min=(-0.3, -0.5, 0.6), bounds_max=(0.7, 0.5, 1.6)),
    SceneConfig(voxel_size=7, bounds_min=(-0.3, -0.2, 0.0), bounds_max=(0.5, 0.9, 0.35),
                channel_order='gnfactor'),
    SceneConfig(voxel_size=40, bounds_min=(0.12, -0.32, -0.04), bounds_max=(0.76, 0.32, 0.56)),
    SceneConfig(),  # the paper's 100^3
]


@pytest.mark.parametrize('scene', BIT_SCENES, ids=lambda s: f'{s.voxel_size}-{s.channel_order}')
@pytest.mark.parametrize('colour', ['uint8', 'float32', 'float64', 'float16'])
def test_backends_are_bit_identical_to_the_float32_oracle(scene, colour):
    pts = _face_cloud(scene, 4000, seed=scene.voxel_size)                    # (8000, 3)
    rng = np.random.default_rng(1)
    colors = rng.integers(0, 256, size=(pts.shape[0], 3), dtype=np.uint8)
    if colour != 'uint8':
        colors = (colors / 255.0).astype(colour)
    expected, outside = _float32_oracle(pts, colors, scene)
    assert 0 < outside < pts.shape[0]
    results = {backend: Voxelizer(scene, backend=backend).voxelize(pts, colors)
               for backend in ('numpy', 'torch')}
    assert Voxelizer(scene).backend == 'numpy'                                # the CPU default
    for backend, result in results.items():
        assert torch.equal(result.grid, torch.from_numpy(expected)), backend
        assert result.grid.is_contiguous() and result.grid.dtype == torch.float32
        assert result.num_out_of_bounds == outside and result.num_points == pts.shape[0]
        assert result.num_occupied == int(expected[9].sum())
        # The sparse form (the voxelizer node's): the same voxels, ascending, bit for bit.
        sparse = Voxelizer(scene, backend=backend).voxelize_sparse(pts, colors)
        assert torch.equal(sparse.dense(), result.grid), backend
        occupied = torch.nonzero(result.grid[9])                              # (K, 3) row-major
        assert torch.equal(sparse.ijk(), occupied)
        assert sparse.features.shape == (10, occupied.shape[0])
        assert sparse.cells.dtype == torch.int64 and sparse.features.dtype == torch.float32
        assert (sparse.num_out_of_bounds, sparse.num_points, sparse.num_occupied) == (
            outside, pts.shape[0], result.num_occupied)
    # The float64 loop reference agrees to float32 rounding.
    np.testing.assert_allclose(results['numpy'].grid.numpy(),
                               reference_voxelize(pts, colors, scene), atol=1e-6, rtol=0.0)


@pytest.mark.parametrize('scene', BIT_SCENES, ids=lambda s: f'{s.voxel_size}-{s.channel_order}')
def test_the_benchs_peract_algorithm_reference_gives_the_same_grid(scene):
    """The bench's peer (PerAct's dense scatter) computes the same grid, so its time is a fair
    reference: bit for bit, but for the index channels it writes into empty voxels too."""
    pts = _face_cloud(scene, 10 * scene.voxel_size, seed=3)                 # (20 N, 3): sparse
    colors = np.random.default_rng(2).integers(0, 256, size=(pts.shape[0], 3), dtype=np.uint8)
    expected = Voxelizer(scene).voxelize(pts, colors).grid                   # (10, N, N, N)
    dense = DenseScatterVoxelizer(scene).voxelize(torch.from_numpy(pts), torch.from_numpy(colors))
    assert dense.shape == expected.shape and dense.dtype == torch.float32
    occupied = dense[9] > 0                                                  # (N, N, N)
    assert torch.equal(dense[9], expected[9]) and 0 < int(occupied.sum()) < occupied.numel()
    assert torch.equal(torch.where(occupied, dense, torch.zeros(())), expected)
    n = scene.voxel_size
    empty = torch.nonzero(~occupied)[-1]                                     # (3,) an empty voxel
    assert torch.equal(dense[6:9, empty[0], empty[1], empty[2]], empty.to(torch.float32) / n)


@pytest.mark.parametrize('backend', ['numpy', 'torch'])
def test_backends_agree_on_a_tabletop_frame_and_torch_inputs(backend):
    from gnfactor_ros.core.camera import CameraIntrinsics
    from gnfactor_ros.core.synthetic_scene import render_tabletop
    from gnfactor_ros.suite.keyframe_pipeline import FrameToCloud
    scene = BIT_SCENES[2]
    frame = render_tabletop(96, 72, scene=scene)
    intrinsics = CameraIntrinsics.from_matrix(frame.intrinsics, width=96, height=72)
    cloud = FrameToCloud().deproject(frame.rgb, frame.depth, intrinsics, frame.camera_to_base)
    expected, outside = _float32_oracle(cloud.points, cloud.colors, scene)
    result = Voxelizer(scene, backend=backend).voxelize(torch.from_numpy(cloud.points),
                                                        torch.from_numpy(cloud.colors))
    assert torch.equal(result.grid, torch.from_numpy(expected))
    assert result.num_out_of_bounds == outside and result.num_occupied > 100


def test_backends_agree_on_empty_clouds_and_batches():
    scene = BIT_SCENES[1]
    clouds = [(_face_cloud(scene, count, seed=count),
               np.random.default_rng(count).integers(0, 256, (2 * count, 3), dtype=np.uint8))
              for count in (500, 1, 30)]
    clouds.insert(2, (np.zeros((0, 3), dtype=np.float32), np.zeros((0, 3))))  # float, empty
    numpy_vox, torch_vox = Voxelizer(scene, backend='numpy'), Voxelizer(scene, backend='torch')
    batch = numpy_vox.voxelize_batch(clouds)                                  # (4, 10, 7, 7, 7)
    assert torch.equal(batch, torch_vox.voxelize_batch(clouds))
    for b, (pts, colors) in enumerate(clouds):
        single = numpy_vox.voxelize(pts, colors)
        assert torch.equal(batch[b], single.grid)
        assert torch.equal(batch[b], torch.from_numpy(_float32_oracle(pts, colors, scene)[0]))
    assert not batch[2].any() and batch[0].any()
    empty = numpy_vox.voxelize(*clouds[2])
    assert (empty.num_points, empty.num_occupied, empty.num_out_of_bounds) == (0, 0, 0)
    for voxelizer in (numpy_vox, torch_vox):
        sparse = voxelizer.voxelize_sparse(*clouds[2])
        assert sparse.num_occupied == 0 and sparse.features.shape == (10, 0)
        assert torch.equal(sparse.dense(), empty.grid)


def test_points_that_overflow_the_finite_check_sum_are_accepted():
    # float32 sum of these is inf although every coordinate is finite: the mask decides.
    pts = np.array([[3e38, 0.0, 0.0], [3e38, 0.0, 0.0], [0.3, 1.2, 3.5]], dtype=np.float32)
    colors = np.zeros((3, 3), dtype=np.uint8)
    for backend in ('numpy', 'torch'):
        result = Voxelizer(SMALL, backend=backend).voxelize(pts, colors)
        assert result.num_out_of_bounds == 2 and result.num_occupied == 1
        assert torch.nonzero(result.grid[9]).tolist() == [[1, 2, 3]]


def test_float_colours_are_not_modified_in_place_and_bad_backends_are_named():
    pts, colors = _random_cloud(SMALL, 100, seed=5)
    as_float = colors.astype(np.float32) / 255.0
    before = as_float.copy()
    Voxelizer(SMALL).voxelize(pts, as_float)
    assert np.array_equal(as_float, before)
    with pytest.raises(ValueError, match="backend 'jax'"):
        Voxelizer(SMALL, backend='jax')
    with pytest.raises(ValueError, match="'numpy' runs on the CPU only"):
        Voxelizer(SMALL, device='meta', backend='numpy')
