"""The keyframe pipeline: the nodes' message path and the direct path give the same keyframe,
the depth clip has one home, an empty frame is refused, and evaluation acts through it."""

import dataclasses
import inspect

import numpy as np
import pytest
import torch

from gnfactor_ros.core.camera import CameraIntrinsics, deproject_depth, depth_from_millimetres
from gnfactor_ros.core.synthetic_scene import render_tabletop
from gnfactor_ros.data import clouds, messages, topics
from gnfactor_ros.data.calibration import Calibration, CameraCalibration
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.core.rejection import Rejected
from gnfactor_ros.suite.camera_ingest import CameraIngest, CameraIngestConfig
from gnfactor_ros.suite.keyframe_pipeline import (CloudToGrid, DepthClip, FrameToCloud,
                                                  KeyframePipeline, KeyframeQuery)
from gnfactor_ros.core.params import load_node_config
from gnfactor_ros.suite.policy_runner import PolicyConfig, PolicyRunner
from gnfactor_ros.data.protocol import StepRequest
from gnfactor_ros.suite.voxelizer_node import VoxelizerConfig, VoxelizerStage
from gnfactor_ros.training.evaluate import CheckpointPolicy

CPU = load_config('cpu')
FRAME_ID = 'front_color_optical_frame'
STAMP = 1_000_000_000
SIZE = 96
INSTRUCTION = 'push the red button'
FINGERS = (0.04, 0.04)


@pytest.fixture(scope='module')
def runner(language):
    """The policy node's logic with a tiny random cpu policy (checkpoint '': seeded weights)."""
    return PolicyRunner(load_node_config(PolicyConfig, 'policy', {'checkpoint': ''}),
                        language=language)


@pytest.fixture(scope='module')
def frame():
    """A tabletop RGB-D frame as the camera driver sends it: rgb8, 16UC1 mm, camera_info, and
    the calibration as the latched YAML; plus the same frame as a KeyframeQuery."""
    scene = render_tabletop(SIZE, SIZE, seed=1, scene=CPU.scene)
    intrinsics = CameraIntrinsics.from_matrix(scene.intrinsics, SIZE, SIZE)
    millimetres = np.round(scene.depth * 1000).astype(np.uint16)                  # (H, W)
    calibration = Calibration({'front': CameraCalibration(FRAME_ID, intrinsics,
                                                          scene.camera_to_base)}).to_yaml()
    camera = dataclasses.replace(Calibration.from_yaml(calibration).cameras['front'],
                                 intrinsics=intrinsics)             # K as camera_info has it
    query = KeyframeQuery(scene.rgb, depth_from_millimetres(millimetres), camera, INSTRUCTION,
                          bool(topics.gripper_open(0.0)), FINGERS, 0)
    msgs = {'colour': messages.image(scene.rgb, 'rgb8', STAMP, FRAME_ID),
            'depth': messages.image(millimetres, '16UC1', STAMP, FRAME_ID),
            'info': messages.camera_info(intrinsics, STAMP, FRAME_ID),
            'calibration': messages.string(calibration)}
    return query, msgs


def _ingest(**overrides):
    return CameraIngest(load_node_config(CameraIngestConfig, 'camera_ingest',
                                         {'max_age_s': 0.0, **overrides}))


def _cloud_msg(msgs, ingest=None):
    ingest = ingest or _ingest()
    ingest.on_calibration(msgs['calibration'])
    ingest.on_camera_info(msgs['info'])
    ingest.on_color(msgs['colour'], STAMP)
    ingest.on_depth(msgs['depth'], STAMP)
    return ingest.step()


def _through_cdr(msg, msgtype=clouds.POINT_CLOUD2):
    return messages.deserialize(messages.serialize(msg), msgtype)


def test_message_path_through_the_nodes_equals_the_direct_path(frame, runner, language):
    query, msgs = frame
    # top_k (the Q-map markers shown) is the node's parameter; the same keyframe either way.
    pipeline = KeyframePipeline(runner.policy, encoder=language, top_k=runner.config.top_k)
    direct = pipeline.run(query)
    assert direct.voxels.num_occupied > 100 and direct.voxels.num_out_of_bounds > 0
    # camera_ingest -> PointCloud2 -> voxelizer -> grid PointCloud2 -> policy, as over DDS.
    cloud_msg = _through_cdr(_cloud_msg(msgs))
    points, colors = clouds.cloud_to_points(cloud_msg)                 # (M, 3), (M, 3)
    np.testing.assert_array_equal(points, direct.cloud.points)
    np.testing.assert_array_equal(colors, direct.cloud.colors)
    voxelizer = VoxelizerStage(load_node_config(VoxelizerConfig, 'voxelizer',
                                                {'model_config': 'cpu'}))
    grid_msg = _through_cdr(voxelizer.voxelize(cloud_msg))
    runner.on_scene(_through_cdr(voxelizer.scene_msg(), messages.STRING))   # the latched scene
    assert torch.equal(clouds.cloud_to_grid(grid_msg, CPU.scene), direct.voxels.grid)
    assert voxelizer.health.counts['points_out_of_bounds'] == direct.voxels.num_out_of_bounds
    runner.on_instruction(messages.string(INSTRUCTION))
    runner.on_gripper(messages.joint_state(topics.GRIPPER_JOINTS, np.array([0.0, *FINGERS]),
                                           None, 0))
    runner.on_step_request(StepRequest(0, 0, 0).to_msg())
    runner.on_grid(grid_msg)
    node = runner.step(STAMP + 1).prediction
    expected = direct.prediction
    np.testing.assert_array_equal(node.position, expected.position)
    np.testing.assert_array_equal(node.quaternion_xyzw, expected.quaternion_xyzw)
    assert (node.gripper_open, node.ignore_collision, node.step) == \
        (expected.gripper_open, expected.ignore_collision, 0)
    for name in ('translation_index', 'rotation_index', 'gripper_open', 'ignore_collision'):
        np.testing.assert_array_equal(getattr(node.discrete, name),
                                      getattr(expected.discrete, name))
    np.testing.assert_array_equal(node.top_voxel_scores, expected.top_voxel_scores)
    np.testing.assert_array_equal(node.top_voxel_centres, expected.top_voxel_centres)


def test_the_depth_clip_has_one_home(runner, language):
    clip = DepthClip()
    config = load_node_config(CameraIngestConfig, 'camera_ingest')
    assert (config.min_depth_m, config.max_depth_m) == (clip.min_depth_m, clip.max_depth_m)
    assert CameraIngest(config).frame_to_cloud.clip == clip
    assert KeyframePipeline(runner.policy, encoder=language).frame_to_cloud.clip == clip
    defaults = inspect.signature(deproject_depth).parameters
    assert (defaults['min_depth'].default, defaults['max_depth'].default) == \
        (clip.min_depth_m, clip.max_depth_m)
    # camera_ingest's parameters build its stage; a bad pair is refused by the clip's check.
    assert _ingest(max_depth_m=2.0).frame_to_cloud.clip == DepthClip(0.01, 2.0)
    with pytest.raises(ValueError, match='expected 0 < min < max'):
        _ingest(min_depth_m=3.0, max_depth_m=2.0)


def test_an_empty_frame_is_refused_empty_depth(frame, runner, language):
    query, msgs = frame
    pipeline = KeyframePipeline(runner.policy, encoder=language)
    for depth in (np.zeros_like(query.depth_m), query.depth_m + 20.0):     # none / all too far
        with pytest.raises(Rejected, match='no depth pixel within') as error:
            pipeline.predict(dataclasses.replace(query, depth_m=depth))
        assert error.value.cause == 'empty_depth'
    # The node refuses a frame whose depth is all beyond its clip the same way.
    with pytest.raises(Rejected, match=f'frame {STAMP} ns: no depth pixel') as error:
        _cloud_msg(msgs, _ingest(max_depth_m=0.1))
    assert error.value.cause == 'empty_depth'
    # The training extraction keeps such a frame as an empty sample (allow_empty).
    camera = query.camera
    empty = FrameToCloud().deproject(query.rgb, np.zeros_like(query.depth_m), camera.intrinsics,
                                     camera.camera_to_base, allow_empty=True)
    assert empty.points.shape == (0, 3)


def test_a_cloud_the_voxelizer_cannot_read_is_refused_bad_cloud():
    with pytest.raises(Rejected) as error:
        CloudToGrid(CPU.scene).voxelize(np.zeros((4, 3)), np.zeros((4, 2), np.uint8))
    assert error.value.cause == 'bad_cloud'


def test_checkpoint_policy_acts_through_the_pipeline(frame, monkeypatch):
    query, _ = frame
    torch.manual_seed(0)
    policy = CheckpointPolicy(GNFactorPolicy(dataclasses.replace(CPU, use_neural_field=False)),
                              'cpu')
    assert isinstance(policy.pipeline, KeyframePipeline)
    reference = KeyframePipeline(policy.policy).predict(query)
    calls = []
    run = KeyframePipeline.run
    monkeypatch.setattr(KeyframePipeline, 'run', lambda self, q: calls.append(q) or run(self, q))
    policy.reset(INSTRUCTION)
    action = policy.predict(query)
    assert calls == [query]
    np.testing.assert_array_equal(action.position, reference.position)
    np.testing.assert_array_equal(action.quaternion_xyzw, reference.quaternion_xyzw)
    assert (action.gripper_open, action.ignore_collision) == \
        (reference.gripper_open, reference.ignore_collision)
