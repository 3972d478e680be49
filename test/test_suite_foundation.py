"""The node suite's shared pieces: parameters, health, the step protocol, processes."""

from dataclasses import dataclass

import numpy as np
import pytest
from rclpy.serialization import deserialize_message

from gnfactor_ros.data import messages
from gnfactor_ros.launch.process import node_command, ros_environment
from gnfactor_ros.ros.node import message_class
from gnfactor_ros.data import protocol
from gnfactor_ros.suite.health import diagnostic_values, Health, OK, WARN
from gnfactor_ros.core.params import (build_config, load_node_config, node_defaults,
                                      node_file, param)


@dataclass(frozen=True)
class ExampleConfig:
    rate: float = param('a rate')
    names: tuple[str, ...] = param('some names')
    flag: bool = param('a flag')

    def __post_init__(self) -> None:
        if self.rate <= 0:
            raise ValueError(f'rate={self.rate}: expected > 0')


def test_build_config_coerces_ints_and_lists_and_names_bad_values():
    config = build_config(ExampleConfig, {'rate': 2, 'names': ['a', 'b'], 'flag': True})
    assert config == ExampleConfig(rate=2.0, names=('a', 'b'), flag=True)
    with pytest.raises(ValueError, match=r"flag='yes'.*expected bool"):
        build_config(ExampleConfig, {'rate': 1.0, 'names': [], 'flag': 'yes'})
    with pytest.raises(ValueError, match=r"unknown parameters \['speed'\], missing \['flag'\]"):
        build_config(ExampleConfig, {'rate': 1.0, 'names': [], 'speed': 1})
    with pytest.raises(ValueError, match='rate=-1.0: expected > 0'):
        build_config(ExampleConfig, {'rate': -1, 'names': [], 'flag': False})


def test_node_defaults_reads_ros_params_files(tmp_path):
    path = tmp_path / 'example.yaml'
    path.write_text('example:\n  ros__parameters:\n    rate: 3\n    names: [x]\n    flag: false\n')
    assert node_defaults('example', path) == {'rate': 3, 'names': ['x'], 'flag': False}
    config = load_node_config(ExampleConfig, 'example', {'flag': True}, path)
    assert config == ExampleConfig(rate=3.0, names=('x',), flag=True)
    path.write_text('other: {}\n')
    with pytest.raises(ValueError, match='expected "example: ros__parameters'):
        node_defaults('example', path)
    with pytest.raises(FileNotFoundError, match='missing.yaml'):
        node_defaults('example', tmp_path / 'missing.yaml')


@dataclass(frozen=True)
class FloatsConfig:
    rate: float = param('a rate')
    box: tuple[float, ...] = param('a box')


@pytest.mark.parametrize('values, match', [
    ({'rate': 1.0, 'box': [0.0], 'rat': 2.0},
     r"unknown parameters \['rat'\] \(known: box, rate\)"),
    ({'rate': 1.0}, r"missing \['box'\] \(known: box, rate\)"),
    ({'rate': float('inf'), 'box': []}, r'FloatsConfig.rate=inf: expected a finite number'),
    ({'rate': -float('inf'), 'box': []}, r'rate=-inf: expected a finite number'),
    ({'rate': float('nan'), 'box': []}, r'rate=nan: expected a finite number'),
    ({'rate': 1.0, 'box': [0.0, float('nan')]}, r'box\[1\]=nan: expected a finite number'),
])
def test_build_config_refuses_unknown_names_and_non_finite_floats(values, match):
    with pytest.raises(ValueError, match=match):
        build_config(FloatsConfig, values)


def test_load_node_config_refuses_unknown_or_non_finite_overrides_of_a_node(tmp_path):
    from gnfactor_ros.suite.executor import ExecutorConfig
    good = load_node_config(ExecutorConfig, 'linear_motion_executor')
    assert good.stale_after_s > 0
    with pytest.raises(ValueError, match=r"unknown parameters \['stale_after'\] \(known: .*"
                                         r"stale_after_s"):
        load_node_config(ExecutorConfig, 'linear_motion_executor', {'stale_after': 1.0})
    with pytest.raises(ValueError, match='stale_after_s=inf: expected a finite number'):
        load_node_config(ExecutorConfig, 'linear_motion_executor',
                         {'stale_after_s': float('inf')})
    with pytest.raises(ValueError, match='monitor_hz=0.0: expected > 0'):     # __post_init__
        load_node_config(ExecutorConfig, 'linear_motion_executor', {'monitor_hz': 0})
    path = tmp_path / 'linear_motion_executor.yaml'
    path.write_text(node_file('linear_motion_executor').read_text() + '    top_kk: 5\n')
    with pytest.raises(ValueError, match=r"unknown parameters \['top_kk'\]"):
        load_node_config(ExecutorConfig, 'linear_motion_executor', path=path)


@pytest.mark.parametrize('args, match', [
    (['-p', 'finish_grac_s:=1.0'], r"unknown parameters \['finish_grac_s'\] \(known: bag, "),
    (['-p', 'finish_grace_s:=.inf'], 'finish_grace_s=inf: expected a finite number'),
    (['-p', 'finish_grace_s:=-1.0'], r'finish_grace_s=-1.0: expected >= 0'),
])
def test_a_node_refuses_unknown_and_bad_ros_args_parameters(tmp_path, monkeypatch, args, match):
    import rclpy
    from gnfactor_ros.ros.node import StartupError, SuiteNode
    from gnfactor_ros.suite.monitor import SuiteMonitorConfig
    monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path))
    rclpy.init(args=['node', '--ros-args', '--params-file',
                     str(node_file('suite_monitor')), *args])
    try:
        with pytest.raises(StartupError, match=match):
            SuiteNode('suite_monitor', SuiteMonitorConfig)
        rclpy.shutdown()
        rclpy.init(args=['node', '--ros-args', '--params-file', str(node_file('suite_monitor')),
                         '-p', 'mode:=sim'])
        node = SuiteNode('suite_monitor', SuiteMonitorConfig)      # declared names: accepted
        assert node.config.mode == 'sim'
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_health_counts_and_reports_through_real_diagnostic_msgs():
    health = Health('ingest')
    assert health.level() == OK
    for _ in range(3):
        health.reject('nan_depth')
    health.count('frames_dropped', 2)
    for ms in range(1, 101):
        health.latency('deproject', ms / 1000)
    msg = health.diagnostic_array(123)
    values = diagnostic_values(msg)['gnfactor_ros: ingest']
    assert values['rejected.nan_depth'] == '3' and values['frames_dropped'] == '2'
    assert float(values['latency.deproject.median_ms']) == pytest.approx(50.5)
    assert float(values['latency.deproject.p95_ms']) == pytest.approx(95.05)
    ros = deserialize_message(messages.serialize(msg), message_class(
        'diagnostic_msgs/msg/DiagnosticArray'))
    assert ros.status[0].level == bytes([WARN]) and 'nan_depth' in ros.status[0].message
    # The warning clears once reported, the counts stay.
    assert health.level() == OK and health.values()['rejected.nan_depth'] == '3'


def _keyframe(**changes):
    fields = dict(episode=2, step=5, position=np.array([0.4, -0.1, 0.2]),
                  quaternion_xyzw=np.array([1.0, 0.0, 0.0, 0.0]), gripper_open=False,
                  ignore_collision=True, source_stamp_ns=1_700_000_000_123_456_789)
    fields.update(changes)
    return protocol.KeyframeCommand(**fields)


def test_keyframe_command_round_trips_through_rclpy_bytes():
    keyframe = _keyframe()
    raw = messages.serialize(keyframe.to_msg())
    ros = deserialize_message(raw, message_class(messages.JOINT_STATE))
    assert list(ros.name) == list(protocol.KEYFRAME_FIELDS)
    back = protocol.KeyframeCommand.from_msg(messages.deserialize(raw, messages.JOINT_STATE))
    flags = (back.episode, back.step, back.gripper_open, back.ignore_collision)
    assert flags == (2, 5, False, True)
    assert back.source_stamp_ns == keyframe.source_stamp_ns
    np.testing.assert_array_equal(back.position, keyframe.position)


@pytest.mark.parametrize('index, value, match', [
    (0, float('nan'), r"fields \['x'\] are NaN"),
    (3, 0.5, 'expected a unit quaternion'),
    (7, 0.5, 'expected 0/1'),
])
def test_bad_keyframes_are_rejected_naming_the_value(index, value, match):
    msg = _keyframe().to_msg()
    msg.position[index] = value
    with pytest.raises(ValueError, match=match):
        protocol.KeyframeCommand.from_msg(msg)
    msg = _keyframe().to_msg()
    msg.name[0] = 'px'
    with pytest.raises(ValueError, match="keyframe names"):
        protocol.KeyframeCommand.from_msg(msg)


def test_step_request_and_motion_status_round_trip_and_validate():
    request = protocol.StepRequest(3, 1, 1_700_000_000_000_000_001)
    assert protocol.StepRequest.from_msg(request.to_msg()) == request
    status = protocol.MotionStatus(3, 1, 'refused', 'ik_failed', 'no IK: pose 0.9 m away')
    assert protocol.MotionStatus.from_msg(status.to_msg()) == status and status.finished
    with pytest.raises(ValueError, match="state='flying'"):
        protocol.MotionStatus(0, 0, 'flying')
    with pytest.raises(ValueError, match='expected a mapping with keys'):
        protocol.StepRequest.from_msg(messages.string('step: 1'))
    with pytest.raises(ValueError, match='step=-1'):
        protocol.StepRequest.from_msg(messages.string(
            '{episode: 0, step: -1, observe_after_ns: 0}'))


def test_node_command_and_environment(tmp_path):
    command = node_command('policy', params={'trigger': 'every_frame', 'top_k': 5,
                                             'flag': True, 'names': ['a', 'b']})
    assert command[1:5] == ['-P', '-m', 'gnfactor_ros.nodes.policy', '--ros-args']
    assert 'flag:=true' in command and 'names:=["a","b"]' in command and 'top_k:=5' in command
    assert 'trigger:="every_frame"' in command
    with pytest.raises(ValueError, match="node 'planner'"):
        node_command('planner')
    env = ros_environment(42, tmp_path)
    assert env['ROS_DOMAIN_ID'] == '42' and env['ROS_LOG_DIR'] == str(tmp_path)
    with pytest.raises(ValueError, match='ROS_DOMAIN_ID 300'):
        ros_environment(300, tmp_path)


def test_messages_serialized_by_rclpy_decode_like_a_driver_would_send_them():
    """rclpy (like a C++ driver) can end a JointState with 8 bytes rosbags calls a mismatch."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    state = JointState(name=[f'joint{i}' for i in range(1, 8)], position=[0.1] * 7,
                       velocity=[0.0] * 7)
    raw = serialize_message(state)
    decoded = messages.deserialize(raw, messages.JOINT_STATE)
    assert list(decoded.name) == list(state.name)
    np.testing.assert_array_equal(decoded.position, state.position)
    trajectory = JointTrajectory(joint_names=['joint1'], points=[JointTrajectoryPoint(
        positions=[0.5], velocities=[0.0])])
    decoded = messages.deserialize(serialize_message(trajectory),
                                   'trajectory_msgs/msg/JointTrajectory')
    assert decoded.points[0].positions.tolist() == [0.5]
    with pytest.raises(ValueError, match='bytes after the message'):
        messages.deserialize(raw + bytes(16), messages.JOINT_STATE)
    with pytest.raises(ValueError, match='cannot deserialize'):
        messages.deserialize(raw[:20], messages.JOINT_STATE)
    with pytest.raises(ValueError, match='without a CDR encapsulation header'):
        messages.deserialize(b'\x07\x07abc', messages.JOINT_STATE)
