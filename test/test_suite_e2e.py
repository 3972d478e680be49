"""The whole suite over real DDS, each node its own process on a private ROS_DOMAIN_ID:
bag_play -> camera_ingest -> voxelizer -> policy -> linear_motion_executor -> xarm7_sim.

The executor runs the steps as on a real cell (`request_steps`); the shipped bag plays the
camera, instruction and calibration topics while the stand-in publishes the arm's state. The
policy runs the shipped checkpoint (the node's default), so the chain executes real motions.
"""

import os
import signal
import time

import numpy as np
import pytest

from gnfactor_ros.data import messages, topics
from gnfactor_ros.sim.camera_load_bag import write_camera_load_bag
from gnfactor_ros.ros import qos
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.health import DIAGNOSTIC_ARRAY, diagnostic_values
from ros_probe import Probe, start_node, wait_for

pytestmark = [pytest.mark.dds, pytest.mark.slow]   # node processes over DDS; minutes

# The instruction comes once from the test: the bag loops, and every new /instruction message
# starts a new episode for the executor's step runner.
CAMERA_TOPICS = [topics.color_topic('front'), topics.color_info_topic('front'),
                 topics.depth_topic('front'), topics.depth_info_topic('front'),
                 topics.CALIBRATION]


def _statuses(probe):
    return [protocol.MotionStatus.from_msg(m) for m in probe.messages(protocol.MOTION_STATUS)]


def _finished(probe):
    return {s.step: s for s in _statuses(probe) if s.finished and s.state != 'rejected'}


def _keyframes(probe):
    return [protocol.KeyframeCommand.from_msg(m) for m in probe.messages(protocol.KEYFRAME)]


def test_bag_drives_the_suite_to_arm_motions_and_survives_a_policy_restart(tmp_path, dds_domain):
    domain = dds_domain
    nodes = {}
    probe = Probe()
    try:
        probe.subscribe(protocol.KEYFRAME, messages.JOINT_STATE, qos.STATE)
        probe.subscribe(protocol.MOTION_STATUS, messages.STRING, qos.STATUS)
        probe.subscribe(topics.TCP_POSE, messages.POSE_STAMPED, qos.STATE)
        probe.publisher(topics.INSTRUCTION, messages.STRING, qos.LATCHED)(
            messages.string('push the red button'))
        nodes['xarm7_sim'] = start_node('xarm7_sim', domain, tmp_path)
        nodes['executor'] = start_node('linear_motion_executor', domain, tmp_path,
                                       request_steps=True, max_steps=4)
        nodes['camera_ingest'] = start_node('camera_ingest', domain, tmp_path)
        nodes['voxelizer'] = start_node('voxelizer', domain, tmp_path)
        nodes['policy'] = start_node('policy', domain, tmp_path)
        nodes['bag_play'] = start_node('bag_play', domain, tmp_path, bag='push_button_v00_s0000',
                                       restamp=True, loop=True, topics=CAMERA_TOPICS,
                                       start_delay_s=1.0)
        running = tuple(nodes.values())
        wait_for(lambda: 0 in _finished(probe), 90, 'step 0 finished', running)
        first = _keyframes(probe)[0]
        assert (first.episode, first.step) == (0, 0)
        # The keyframe came from a frame played just now (bag_play restamps): a live stamp.
        assert 0 < (probe.now_ns() - first.source_stamp_ns) / 1e9 < 30

        # Kill the policy mid-episode, start a new one: it answers the latched request.
        os.kill(nodes['policy'].pid, signal.SIGKILL)
        nodes['policy'].process.wait(10)
        nodes['policy'] = start_node('policy', domain, tmp_path)
        running = tuple(nodes.values())
        wait_for(lambda: {1, 2} <= set(_finished(probe)), 120, 'steps 1 and 2 finished',
                 running)
        steps = sorted({k.step for k in _keyframes(probe)})
        assert steps[:3] == [0, 1, 2]
        finished = _finished(probe)
        # A step ends done, refused by the planner, or stopped when this 2-core machine starves
        # a process for more than 0.25 s: by the executor's stale-state guard, or as a
        # goal_timeout after the stand-in refused the late trajectory (stale_trajectory) or
        # halted it for its own stall; the stand-in's log must then say which.
        standin_log = nodes['xarm7_sim'].output()
        starved = 'stale_trajectory' in standin_log or 'stalled for' in standin_log
        assert all(s.state in ('done', 'refused') or (s.state, s.reason) == (
            'stopped', 'joint_states_stale') or (starved and (s.state, s.reason) == (
                'stopped', 'goal_timeout')) for s in finished.values()), (finished, standin_log)
        done = [s for s in finished.values() if s.state == 'done']
        assert done, f'no keyframe was executed: {finished}'
        # The arm is at the last executed keyframe (the stand-in's TCP, within 1 mm).
        last = max(done, key=lambda s: s.step)
        target = next(k for k in _keyframes(probe) if k.step == last.step)
        wait_for(lambda: np.linalg.norm(messages.pose_arrays(
            probe.messages(topics.TCP_POSE)[-1])[0] - target.position) < 1e-3 or
            max(_finished(probe)) > last.step, 10, 'the TCP at the executed keyframe',
            running)
    finally:
        probe.close()
        codes = {name: node.stop() for name, node in nodes.items()}
    assert all(code == 0 for code in codes.values()), {
        name: (code, nodes[name].output()[-1500:]) for name, code in codes.items() if code}


def _rss_mb(pid):
    with open(f'/proc/{pid}/status') as status:
        line = next(line for line in status if line.startswith('VmRSS:'))
    return int(line.split()[1]) / 1024


def test_three_640x480_cameras_at_30hz_ingest_keeps_up_or_drops_counted(tmp_path, dds_domain):
    """bag_play -> camera_ingest under the load of a real cell's three RealSense streams."""
    bag = tmp_path / 'load'
    write_camera_load_bag(bag, seconds=3.0)
    domain = dds_domain
    probe = Probe()
    nodes = []
    try:
        probe.subscribe(protocol.POINTS, 'sensor_msgs/msg/PointCloud2', qos.SENSOR)
        probe.subscribe(protocol.DIAGNOSTICS, DIAGNOSTIC_ARRAY, qos.STATE)
        ingest = start_node('camera_ingest', domain, tmp_path)
        nodes.append(ingest)
        nodes.append(start_node('bag_play', domain, tmp_path, bag=str(bag), restamp=True,
                                loop=True, start_delay_s=1.0))
        wait_for(lambda: len(probe.messages(protocol.POINTS)) >= 5, 60, 'first clouds',
                 tuple(nodes))
        early = _rss_mb(ingest.pid)
        started, clouds_before = time.monotonic(), len(probe.messages(protocol.POINTS))
        time.sleep(8.0)
        # Liveness, not speed (speed is the benchmark's): clouds keep coming under the load,
        # however slowly a loaded CI machine makes them.
        wait_for(lambda: len(probe.messages(protocol.POINTS)) >= clouds_before + 3, 120,
                 'clouds to keep coming', tuple(nodes))
        rate = (len(probe.messages(protocol.POINTS)) - clouds_before) / (
            time.monotonic() - started)
        late = _rss_mb(ingest.pid)
        values = wait_for(lambda: next((diagnostic_values(m).get('gnfactor_ros: camera_ingest')
                                        for m in reversed(probe.messages(
                                            protocol.DIAGNOSTICS))
                                        if 'gnfactor_ros: camera_ingest' in
                                        diagnostic_values(m)), None), 5,
                          'camera_ingest diagnostics', tuple(nodes))
    finally:
        probe.close()
        codes = [node.stop() for node in nodes]
    assert codes == [0, 0], [n.output()[-1500:] for n in nodes]
    clouds = int(values['clouds'])
    dropped = int(values.get('frames_dropped', '0'))
    received, missed = int(values['frames_in']), int(values.get('frames_missed_upstream', '0'))
    rejected = sum(int(v) for k, v in values.items() if k.startswith('rejected.'))
    # Every colour frame that arrived became a cloud, was superseded, rejected or still waits.
    assert abs(received - clouds - dropped - rejected) <= 6, values
    # Either it keeps up with 30 Hz or it drops old frames by design, and counts every one
    # (a quiet run here gives 4.7-13.6 clouds/s; two evaluations beside it, 0.1/s).
    assert clouds > 0 and (rate > 25.0 or dropped > 0), values
    assert late - early < 60.0, f'ingest memory grew {early:.0f} -> {late:.0f} MB'
    print(f'load: {rate:.1f} clouds/s; frames in {received}, clouds {clouds}, dropped '
          f'{dropped}, rejected {rejected}, missed upstream {missed}; RSS {early:.0f} -> '
          f'{late:.0f} MB')
