"""PointCloud2 conversions: coloured points and voxel grids, both ways, and rclpy agrees."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from gnfactor_ros.core.camera import deproject_depth, depth_from_millimetres
from gnfactor_ros.core.voxelizer import Voxelizer
from gnfactor_ros.data import clouds, messages, topics
from gnfactor_ros.data.bag_reader import read_messages
from gnfactor_ros.data.calibration import Calibration
from gnfactor_ros.model.config import load_config
from gnfactor_ros.core.rejection import Rejected

BAG = Path(__file__).resolve().parents[1] / 'bags' / 'push_button_v00_s0000'


@pytest.fixture(scope='module')
def bag_cloud():
    """Points (M, 3) and colours (M, 3) of the first front frame of a shipped bag."""
    wanted = {topics.color_topic('front'), topics.depth_topic('front'),
              topics.depth_info_topic('front'), topics.CALIBRATION}
    found = {}
    for item in read_messages(BAG, wanted):
        found.setdefault(item.topic, item.msg)
        if len(found) == len(wanted):
            break
    camera = Calibration.from_yaml(found[topics.CALIBRATION].data).cameras['front']
    depth = depth_from_millimetres(messages.image_array(found[topics.depth_topic('front')]))
    result = deproject_depth(
        depth, messages.intrinsics_from_camera_info(found[topics.depth_info_topic('front')]),
        camera.camera_to_base, colors=messages.image_array(found[topics.color_topic('front')]))
    return result.points, result.colors


def _through_cdr(msg):
    return messages.deserialize(messages.serialize(msg), clouds.POINT_CLOUD2)


def test_rgb_is_packed_as_pcl_does():
    packed = clouds.pack_rgb(np.array([[255, 128, 1], [0, 0, 0]], dtype=np.uint8))
    assert packed.dtype == np.float32
    assert packed.view(np.uint32).tolist() == [0x00FF8001, 0]
    assert clouds.unpack_rgb(packed).tolist() == [[255, 128, 1], [0, 0, 0]]


def test_points_round_trip_exactly(bag_cloud):
    points, colors = bag_cloud
    msg = _through_cdr(clouds.points_to_cloud(points, colors, 1_234_000_000_567))
    assert [(f.name, f.offset, f.datatype) for f in msg.fields] == [
        ('x', 0, 7), ('y', 4, 7), ('z', 8, 7), ('rgb', 12, 7)]
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, len(points), 16,
                                                                     16 * len(points))
    assert msg.header.frame_id == 'base' and messages.stamp_ns(msg) == 1_234_000_000_567
    back_points, back_colors = clouds.cloud_to_points(msg)
    assert np.array_equal(back_points, points) and np.array_equal(back_colors, colors)


def test_reading_points_handles_padding_nan_and_missing_fields(bag_cloud):
    points, colors = bag_cloud
    msg = clouds.points_to_cloud(points[:4], colors[:4], 0)
    # Re-lay the 4 points as 2 rows of 2 with 8 bytes of row padding and one NaN point.
    data = np.frombuffer(bytes(msg.data), np.uint8).reshape(2, 32)
    rows = np.concatenate([data, np.zeros((2, 8), np.uint8)], axis=1)
    rows[0, 0:4] = np.frombuffer(np.float32(np.nan).tobytes(), np.uint8)
    msg.height, msg.width, msg.row_step, msg.is_dense = 2, 2, 40, False
    msg.data = rows.reshape(-1)
    got_points, got_colors = clouds.cloud_to_points(msg)
    assert np.array_equal(got_points, points[1:4]) and np.array_equal(got_colors, colors[1:4])
    fields, msg.fields = msg.fields, msg.fields[:3]
    with pytest.raises(Rejected, match='lack') as error:
        clouds.cloud_to_points(msg)
    assert error.value.cause == 'bad_cloud'
    msg.fields = fields
    msg.data = rows.reshape(-1)[:-1]
    with pytest.raises(Rejected) as error:
        clouds.cloud_to_points(msg)
    assert error.value.cause == 'size_mismatch' and '79 data bytes' in str(error.value)


@pytest.mark.parametrize('order', ['peract', 'gnfactor'])
def test_grid_round_trip_is_exact(bag_cloud, order):
    scene = dataclasses.replace(load_config('cpu').scene, channel_order=order)
    voxels = Voxelizer(scene).voxelize(*bag_cloud)
    assert voxels.num_occupied > 500
    msg = _through_cdr(clouds.grid_to_cloud(voxels.grid, scene, 42))
    assert msg.width == voxels.num_occupied and msg.point_step == 36
    assert [f.name for f in msg.fields] == ['x', 'y', 'z', 'r', 'g', 'b', 'rgb', 'i', 'j', 'k']
    grid = clouds.cloud_to_grid(msg, scene)
    assert grid.dtype == torch.float32 and torch.equal(grid, voxels.grid)
    # The voxelizer node's path (no dense grid) writes the same bytes.
    sparse = Voxelizer(scene).voxelize_sparse(*bag_cloud)
    assert bytes(clouds.sparse_to_cloud(sparse, scene, 42).data) == bytes(
        clouds.grid_to_cloud(voxels.grid, scene, 42).data)
    with pytest.raises(ValueError, match='N=40 with 10 channels: expected N=80'):
        clouds.sparse_to_cloud(sparse, dataclasses.replace(scene, voxel_size=80), 42)


def test_grid_of_other_bounds_or_size_is_a_mismatch(bag_cloud):
    scene = load_config('cpu').scene
    shifted = dataclasses.replace(scene, bounds_min=(0.0, -0.4, -0.05),
                                  bounds_max=(0.8, 0.4, 0.75))
    msg = clouds.grid_to_cloud(Voxelizer(shifted).voxelize(*bag_cloud).grid, shifted, 0)
    with pytest.raises(Rejected, match='do not contain their mean point') as error:
        clouds.cloud_to_grid(msg, scene)
    assert error.value.cause == 'grid_mismatch' and f'({scene.bounds_min[0]}, ' in str(error.value)
    finer = dataclasses.replace(scene, voxel_size=80)
    msg = clouds.grid_to_cloud(Voxelizer(finer).voxelize(*bag_cloud).grid, finer, 0)
    with pytest.raises(Rejected, match='N=40') as error:
        clouds.cloud_to_grid(msg, scene)
    assert error.value.cause == 'grid_mismatch'


def test_rclpy_reads_our_bytes_with_the_same_layout(bag_cloud):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2
    scene = load_config('cpu').scene
    grid = Voxelizer(scene).voxelize(*bag_cloud).grid
    for ours in (clouds.points_to_cloud(*bag_cloud, 5), clouds.grid_to_cloud(grid, scene, 5)):
        theirs = deserialize_message(messages.serialize(ours), PointCloud2)
        assert [(f.name, f.offset, f.datatype, f.count) for f in theirs.fields] == \
            [(f.name, f.offset, f.datatype, f.count) for f in ours.fields]
        assert (theirs.height, theirs.width, theirs.point_step, theirs.row_step,
                theirs.is_dense, theirs.is_bigendian) == \
            (ours.height, ours.width, ours.point_step, ours.row_step, True, False)
        assert bytes(theirs.data) == bytes(ours.data)
        assert theirs.header.frame_id == 'base'


def test_voxelizer_stage_keeps_the_latest_cloud_and_its_stamp(bag_cloud):
    from gnfactor_ros.core.params import load_node_config
    from gnfactor_ros.suite.voxelizer_node import VoxelizerConfig, VoxelizerStage
    stage = VoxelizerStage(load_node_config(VoxelizerConfig, 'voxelizer', {'model_config': 'cpu'}))
    for stamp in (1, 2, 3):
        stage.on_cloud(_through_cdr(clouds.points_to_cloud(*bag_cloud, stamp)))
    grid_msg = stage.step()
    assert messages.stamp_ns(grid_msg) == 3 and grid_msg.header.frame_id == 'base'
    assert stage.health.counts['frames_dropped'] == 2 and stage.step() is None
    expected = Voxelizer(stage.scene).voxelize(*bag_cloud).grid
    assert torch.equal(clouds.cloud_to_grid(_through_cdr(grid_msg), stage.scene), expected)
    camera_frame = clouds.points_to_cloud(*bag_cloud, 4, frame_id='front_color_optical_frame')
    with pytest.raises(Rejected, match='front_color_optical_frame') as error:
        stage.voxelize(camera_frame)
    assert error.value.cause == 'bad_frame'
