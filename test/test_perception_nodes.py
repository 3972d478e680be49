"""camera_ingest -> voxelizer -> policy as real processes over DDS, fed a shipped bag's frame.

A keyframe answers the step request with the right episode, step and source stamp, markers
arrive; bad messages are rejected and counted on /diagnostics while the nodes keep working; a
policy started with a missing checkpoint exits 1 naming it.
"""

import copy
import time
from pathlib import Path

import numpy as np
import pytest

from gnfactor_ros.data import messages, topics
from gnfactor_ros.data.bag_reader import read_messages
from gnfactor_ros.ros import qos
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
from gnfactor_ros.suite.qmap import MARKER_ARRAY
from ros_probe import Probe, start_node, wait_for

pytestmark = pytest.mark.dds       # starts node processes that talk over DDS

BAG = Path(__file__).resolve().parents[1] / 'bags' / 'push_button_v00_s0000'
COLOUR, DEPTH = topics.color_topic('front'), topics.depth_topic('front')
INFO = topics.depth_info_topic('front')
WANTED = (COLOUR, DEPTH, INFO, topics.CALIBRATION, topics.INSTRUCTION, topics.GRIPPER_STATES)


def _first_messages():
    found = {}
    for item in read_messages(BAG, set(WANTED)):
        found.setdefault(item.topic, item.msg)
        if len(found) == len(WANTED):
            break
    return found


def _stamped(msg, stamp_ns):
    out = copy.deepcopy(msg)
    out.header = messages.header(stamp_ns, msg.header.frame_id)
    return out


def _rejected(probe, node, cause):
    for msg in reversed(probe.messages(protocol.DIAGNOSTICS)):
        values = diagnostic_values(msg).get(f'gnfactor_ros: {node}')
        if values is not None:
            return int(values.get(f'rejected.{cause}', 0))
    return 0


def test_bag_frame_to_keyframe_with_bad_messages_in_between(tmp_path, dds_domain):
    domain = dds_domain
    bag = _first_messages()
    missing = tmp_path / 'missing.pt'
    refused = start_node('policy', domain, tmp_path / 'refused', checkpoint=str(missing))
    # A 600 s backstop never fires here: every point cloud, grid, keyframe and rejection of
    # this test comes from the nodes processing on input (SuiteNode.process_on_input).
    nodes = (start_node('camera_ingest', domain, tmp_path, process_period_s=600.0),
             start_node('voxelizer', domain, tmp_path, process_period_s=600.0),
             start_node('policy', domain, tmp_path, torch_threads=1, process_period_s=600.0))
    probe = Probe()
    try:
        keyframes = probe.subscribe(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        probe.subscribe(protocol.QMAP_MARKERS, MARKER_ARRAY, qos.STATE)
        probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        publish = {topic: probe.publisher(topic, msgtype, profile) for topic, msgtype, profile in (
            (COLOUR, messages.IMAGE, qos.SENSOR), (DEPTH, messages.IMAGE, qos.SENSOR),
            (INFO, messages.CAMERA_INFO, qos.SENSOR),
            (topics.CALIBRATION, messages.STRING, qos.LATCHED),
            (topics.INSTRUCTION, messages.STRING, qos.LATCHED),
            (topics.GRIPPER_STATES, messages.JOINT_STATE, qos.STATE),
            (protocol.STEP_REQUEST, messages.STRING, qos.LATCHED))}
        publish[topics.CALIBRATION](bag[topics.CALIBRATION])
        publish[topics.INSTRUCTION](bag[topics.INSTRUCTION])
        sent: list[int] = []

        def frame(colour=None, depth=None, info=None):
            """One frame stamped now (the ingest's max_age_s stays on)."""
            stamp = probe.now_ns()
            publish[topics.GRIPPER_STATES](_stamped(bag[topics.GRIPPER_STATES], stamp))
            publish[INFO](_stamped(info or bag[INFO], stamp))
            publish[DEPTH](_stamped(depth or bag[DEPTH], stamp))
            publish[COLOUR](_stamped(colour or bag[COLOUR], stamp))
            sent.append(stamp)
            time.sleep(0.1)

        def keyframe_for(step):
            for msg in [m for _, m in keyframes]:
                keyframe = protocol.KeyframeCommand.from_msg(msg)
                if (keyframe.episode, keyframe.step) == (5, step):
                    return keyframe
            frame()
            return None

        publish[protocol.STEP_REQUEST](protocol.StepRequest(5, 0, probe.now_ns()).to_msg())
        first = wait_for(lambda: keyframe_for(0), 45, 'keyframe of episode 5 step 0', nodes)
        assert first.source_stamp_ns in sent
        markers = wait_for(lambda: probe.messages(protocol.QMAP_MARKERS), 5, 'Q-map markers')
        assert markers[-1].markers[0].type == 6 and len(markers[-1].markers[0].points) == 20

        def says_shipped_checkpoint() -> bool:
            statuses = [diagnostic_values(m).get('gnfactor_ros: policy')
                        for m in probe.messages(protocol.DIAGNOSTICS)]
            return any(v and v.get('untrained') == 'false' and v.get('checkpoint', '').endswith(
                'models/cpu/gnfactor.pt') and v.get('voxel_scene') == 'matches the checkpoint'
                for v in statuses)
        # The default config runs the shipped checkpoint, and says which on its next
        # diagnostics (periodic: under load the first may come after the keyframe), and that
        # the voxelizer's latched scene matched it.
        wait_for(says_shipped_checkpoint, 15, 'policy diagnostics naming the checkpoint', nodes)
        refused.process.wait(30)
        assert refused.poll() == 1 and str(missing) in refused.output()

        wrong = copy.deepcopy(bag[COLOUR])
        wrong.encoding = 'bgra8'
        nan = np.full((bag[DEPTH].height, bag[DEPTH].width), np.nan, np.float32)
        nan_depth = messages.image(nan.view(np.uint8).reshape(nan.shape[0], -1), 'mono8', 0,
                                   bag[DEPTH].header.frame_id)
        nan_depth.encoding, nan_depth.width, nan_depth.step = '32FC1', nan.shape[1], \
            nan.shape[1] * 4
        zero_info = copy.deepcopy(bag[INFO])
        zero_info.k = np.zeros(9)
        publish[topics.INSTRUCTION](messages.string(''))
        causes = {('camera_ingest', 'bad_encoding'): dict(colour=wrong),
                  ('camera_ingest', 'nan_depth'): dict(depth=nan_depth),
                  ('camera_ingest', 'zero_camera_info'): dict(info=zero_info),
                  ('policy', 'empty_instruction'): {}}

        def all_rejected():
            todo = [key for key in causes if not _rejected(probe, *key)]
            for key in todo:
                frame(**causes[key])
            return not todo
        wait_for(all_rejected, 20, f'rejections {list(causes)} on /diagnostics', nodes)

        publish[protocol.STEP_REQUEST](protocol.StepRequest(5, 1, probe.now_ns()).to_msg())
        second = wait_for(lambda: keyframe_for(1), 20, 'keyframe of step 1 after bad input',
                          nodes)
        assert second.source_stamp_ns > first.source_stamp_ns
        assert sum(protocol.KeyframeCommand.from_msg(m).step == 0 for _, m in keyframes) == 1
    finally:
        probe.close()
        codes = [node.stop() for node in nodes]
        refused.stop()
    assert codes == [0, 0, 0], '\n'.join(node.output()[-2000:] for node in nodes)


def _tabletop_grid(scene):
    from gnfactor_ros.core.camera import CameraIntrinsics, deproject_depth
    from gnfactor_ros.core.synthetic_scene import render_tabletop
    from gnfactor_ros.core.voxelizer import Voxelizer
    frame = render_tabletop(64, 64, seed=0, scene=scene)
    cloud = deproject_depth(frame.depth, CameraIntrinsics.from_matrix(frame.intrinsics, 64, 64),
                            frame.camera_to_base, colors=frame.rgb)
    return Voxelizer(scene).voxelize(cloud.points, cloud.colors).grid


def test_the_policy_node_refuses_garbage_grids_and_keeps_working(tmp_path, dds_domain):
    import torch

    from gnfactor_ros.data import clouds
    from gnfactor_ros.model.config import load_config
    scene = load_config('cpu').scene              # the policy's model_config (config/policy.yaml)
    grid = _tabletop_grid(scene)
    domain = dds_domain
    # Untrained: the check is about the node's input, not the shipped checkpoint's skill.
    policy = start_node('policy', domain, tmp_path, checkpoint='', torch_threads=1)
    probe = Probe('garbage_probe')
    try:
        keyframes = probe.subscribe(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        grids = probe.publisher(protocol.VOXEL_GRID, clouds.POINT_CLOUD2, qos.SENSOR)
        gripper = probe.publisher(topics.GRIPPER_STATES, messages.JOINT_STATE, qos.STATE)
        # A voxelizer of the paper config first: the policy (cpu) must refuse its grids.
        voxel_scene = probe.publisher(protocol.VOXEL_SCENE, messages.STRING, qos.LATCHED)
        voxel_scene(messages.string(clouds.scene_text(load_config('paper').scene)))
        probe.publisher(topics.INSTRUCTION, messages.STRING, qos.LATCHED)(
            messages.string('push the red button'))
        probe.publisher(protocol.STEP_REQUEST, messages.STRING, qos.LATCHED)(
            protocol.StepRequest(5, 0, probe.now_ns()).to_msg())
        wait_for(lambda: grids.publisher.get_subscription_count(), 120, 'the policy up',
                 (policy,))

        def send(msg_of_stamp):
            stamp = probe.now_ns()
            gripper(messages.joint_state(topics.GRIPPER_JOINTS, np.array([0.0, 0.04, 0.04]),
                                         None, stamp))
            grids(msg_of_stamp(stamp))
            time.sleep(0.2)

        def garbage(field, value):
            def build(stamp):
                if field == 'empty':
                    return clouds.grid_to_cloud(torch.zeros_like(grid), scene, stamp)
                msg = clouds.grid_to_cloud(grid, scene, stamp)
                if field == 'good':
                    return msg
                records = np.frombuffer(bytes(msg.data), dtype=clouds._structured(
                    clouds.GRID_FIELDS)).copy()
                records[field][0] = value
                msg.data = np.frombuffer(records.tobytes(), dtype=np.uint8)
                return msg
            return build
        # The paper voxelizer's latched scene is refused on arrival, and so is a grid then.
        wait_for(lambda: _rejected(probe, 'policy', 'scene_mismatch'), 60,
                 'policy to reject the paper scene on /diagnostics', (policy,))
        gripper(messages.joint_state(topics.GRIPPER_JOINTS, np.array([0.0, 0.04, 0.04]), None,
                                     probe.now_ns()))
        time.sleep(0.5)                      # the gripper state first: the grid is then judged

        def grid_refused():
            if _rejected(probe, 'policy', 'scene_mismatch') >= 2:
                return True
            send(garbage('good', None))
            return False
        wait_for(grid_refused, 60, 'policy to refuse a grid under the paper scene', (policy,))
        voxel_scene(messages.string(clouds.scene_text(scene)))   # the right voxelizer
        for field, value, cause in (('z', np.nan, 'grid_not_finite'),
                                    ('r', 5.0, 'grid_out_of_range'),
                                    ('x', 1e6, 'grid_out_of_bounds'),
                                    ('empty', None, 'empty_grid')):
            def counted(field=field, value=value, cause=cause):
                if _rejected(probe, 'policy', cause):
                    return True
                send(garbage(field, value))             # best effort: resend until counted
                return False
            wait_for(counted, 60, f'policy to reject [{cause}] on /diagnostics', (policy,))
        assert keyframes == [], 'a garbage grid became a keyframe'
        assert policy.poll() is None

        def answered():
            if keyframes:
                return protocol.KeyframeCommand.from_msg(keyframes[-1][1])
            send(lambda stamp: clouds.grid_to_cloud(grid, scene, stamp))
            return None
        keyframe = wait_for(answered, 60, 'a keyframe from a good grid', (policy,))
        assert (keyframe.episode, keyframe.step) == (5, 0)
        assert 'rejected [grid_not_finite]' in policy.output()      # logged with its cause
    finally:
        probe.close()
        code = policy.stop()
    assert code == 0, policy.output()[-3000:]


def test_images_of_another_frame_are_rejected_counted_and_logged_throttled(tmp_path, dds_domain):
    """camera_ingest alone: a stream of the wrong camera's frames (or unaligned depth) is
    refused 'wrong_frame' on /diagnostics, logged with both frame ids at most once per
    throttle window, while the configured camera's frames still become clouds."""
    domain = dds_domain
    bag = _first_messages()
    ingest = start_node('camera_ingest', domain, tmp_path)
    probe = Probe()
    try:
        clouds = probe.subscribe(protocol.POINTS, 'sensor_msgs/msg/PointCloud2', qos.SENSOR)
        probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        publish = {topic: probe.publisher(topic, msgtype, profile) for topic, msgtype, profile in (
            (COLOUR, messages.IMAGE, qos.SENSOR), (DEPTH, messages.IMAGE, qos.SENSOR),
            (INFO, messages.CAMERA_INFO, qos.SENSOR),
            (topics.CALIBRATION, messages.STRING, qos.LATCHED))}
        publish[topics.CALIBRATION](bag[topics.CALIBRATION])

        def frame(colour_frame=None, depth_frame=None):
            stamp = probe.now_ns()
            colour, depth = _stamped(bag[COLOUR], stamp), _stamped(bag[DEPTH], stamp)
            colour.header.frame_id = colour_frame or colour.header.frame_id
            depth.header.frame_id = depth_frame or depth.header.frame_id
            publish[INFO](_stamped(bag[INFO], stamp))
            publish[DEPTH](depth)
            publish[COLOUR](colour)
            time.sleep(0.05)

        def good_cloud():
            frame()
            return clouds

        wait_for(good_cloud, 30, 'a cloud of the configured camera', (ingest,))
        before = len(clouds)
        sent = 0

        def rejected_enough():
            nonlocal sent
            frame(colour_frame='left_color_optical_frame')
            frame(depth_frame='front_depth_optical_frame')
            sent += 2
            return sent >= 20 and _rejected(probe, 'camera_ingest', 'wrong_frame') >= 20
        wait_for(rejected_enough, 40, '20 wrong_frame rejections on /diagnostics', (ingest,))
        wrong_only = len(clouds)
        wait_for(good_cloud, 20, 'clouds again after the wrong frames', (ingest,))
    finally:
        probe.close()
        code = ingest.stop()
    output = ingest.output()
    assert code == 0, output[-3000:]
    # A wrong colour frame makes no cloud (a wrong depth leaves its colour without a partner).
    assert wrong_only - before <= 2, (before, wrong_only)
    logged = [line for line in output.splitlines() if 'rejected [wrong_frame]' in line]
    assert logged and len(logged) < sent / 2, output[-3000:]           # throttled
    assert any("frame_id 'left_color_optical_frame': expected 'front_color_optical_frame'"
               in line for line in logged), logged
    assert any('more of' in line for line in logged[1:]) or len(logged) == 1, logged
