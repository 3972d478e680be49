"""JointTrajectoryPlan <-> trajectory_msgs/JointTrajectory, gripper commands and arm states."""

import numpy as np
import pytest

from gnfactor_ros.data import messages, topics
from gnfactor_ros.data import trajectory_messages as tm
from gnfactor_ros.motion.config import load_motion_config
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.core.rejection import Rejected


@pytest.fixture(scope='module')
def plan():
    planner = LinearMotionPlanner(load_motion_config())
    home = planner.model.home
    result = planner.plan(home, np.array([0.4, 0.1, 0.25]), planner.model.fk(home).quaternion,
                          gripper_open=False)
    assert result.ok, result.message
    return result.plan


def test_plan_to_message_and_back_is_the_same_plan(plan):
    msg = tm.trajectory_msg(plan)
    assert messages.stamp_ns(msg) == 0 and msg.joint_names == list(topics.ARM_JOINTS)
    back = tm.plan_from_msg(messages.deserialize(messages.serialize(msg), tm.JOINT_TRAJECTORY),
                            topics.ARM_JOINTS, plan.gripper)
    assert back.joint_names == plan.joint_names and back.gripper == plan.gripper
    assert len(back.points) == len(plan.points)
    for a, b in zip(back.points, plan.points):
        assert a.positions == b.positions and a.velocities == b.velocities
        assert a.accelerations == b.accelerations
        assert a.time_from_start == pytest.approx(b.time_from_start, abs=1e-9)   # ns on the wire


def test_rclpy_reads_our_bytes_as_a_joint_trajectory(plan):
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import JointTrajectory
    ours = messages.serialize(tm.trajectory_msg(plan))
    theirs = deserialize_message(ours, JointTrajectory)
    assert list(theirs.joint_names) == list(plan.joint_names)
    assert len(theirs.points) == len(plan.points)
    last, point = theirs.points[-1], plan.points[-1]
    assert tuple(last.positions) == point.positions
    assert tuple(last.velocities) == point.velocities
    assert tuple(last.accelerations) == point.accelerations
    assert last.time_from_start.sec + last.time_from_start.nanosec * 1e-9 == pytest.approx(
        point.time_from_start, abs=1e-9)


def test_joint_order_of_the_message_is_kept_for_the_arm_to_map(plan):
    msg = tm.trajectory_msg(plan)
    msg.joint_names = list(reversed(msg.joint_names))
    back = tm.plan_from_msg(msg, topics.ARM_JOINTS, plan.gripper)
    assert back.joint_names == tuple(reversed(topics.ARM_JOINTS))


@pytest.mark.parametrize('names, cause, named', [
    (['joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6', 'wrist_roll'],
     'unknown_joint_names', 'wrist_roll'),
    (['joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6'], 'missing_joint_names',
     'joint7'),
    (['joint1', 'joint1', 'joint3', 'joint4', 'joint5', 'joint6', 'joint7'],
     'duplicate_joint_names', 'joint1')])
def test_bad_joint_names_are_rejected_by_name(plan, names, cause, named):
    msg = tm.trajectory_msg(plan)
    msg.joint_names = names
    with pytest.raises(Rejected, match=named) as error:
        tm.plan_from_msg(msg, topics.ARM_JOINTS, plan.gripper)
    assert error.value.cause == cause


def test_the_empty_trajectory_is_still_read_as_a_stop():
    stop = tm.empty_trajectory()
    assert tm.is_stop(stop) and stop.joint_names == list(topics.ARM_JOINTS)
    assert tm.is_stop(messages.deserialize(messages.serialize(stop), tm.JOINT_TRAJECTORY))
    assert tm.hold_positions(stop, topics.ARM_JOINTS) is None


def test_the_stop_command_is_the_jtcs_hold(plan):
    q = np.linspace(-0.3, 0.3, 7)
    stop = tm.stop_trajectory(topics.ARM_JOINTS, q)
    wire = messages.deserialize(messages.serialize(stop), tm.JOINT_TRAJECTORY)
    for msg in (stop, wire):
        (point,) = msg.points
        assert tm.is_stop(msg) and messages.stamp_ns(msg) == 0
        assert msg.joint_names == list(topics.ARM_JOINTS)
        np.testing.assert_array_equal(point.positions, q)
        assert not np.any(point.velocities) and not np.any(point.accelerations)
        assert (point.time_from_start.sec, point.time_from_start.nanosec) == (0, 0)
    # Joints in another order are read back in the arm's order.
    order = list(reversed(topics.ARM_JOINTS))
    reordered = tm.hold_trajectory(tuple(order), q[::-1])
    np.testing.assert_array_equal(tm.hold_positions(reordered, topics.ARM_JOINTS), q)
    # No joint state yet: the empty trajectory.
    assert not tm.stop_trajectory(topics.ARM_JOINTS, None).points
    # A one-point trajectory due later, and a plan, are motions, not stops.
    assert not tm.is_stop(tm.trajectory_msg(plan))
    later = tm.hold_trajectory(topics.ARM_JOINTS, q)
    later.points[0].time_from_start = tm._duration(0.5)
    assert not tm.is_stop(later)
    with pytest.raises(ValueError, match='one per joint'):
        tm.hold_trajectory(topics.ARM_JOINTS, q[:6])


def test_gripper_commands_are_checked():
    assert tm.gripper_command_from_msg(tm.gripper_command_msg(0.85)) == 0.85
    for bad in (-0.1, 0.9, float('nan')):
        with pytest.raises(Rejected) as error:
            tm.gripper_command_from_msg(tm.gripper_command_msg(bad))
        assert error.value.cause == 'bad_gripper_command'


def test_joint_states_are_read_by_name_and_checked():
    names = ('joint3', 'joint1', 'joint2', 'joint4', 'joint5', 'joint6', 'joint7')
    msg = messages.joint_state(names, np.arange(7.0), None, 5)
    q, qd = tm.joint_positions(msg, topics.ARM_JOINTS)
    assert q.tolist() == [1.0, 2.0, 0.0, 3.0, 4.0, 5.0, 6.0] and not qd.any()
    msg.position[2] = np.nan
    with pytest.raises(Rejected, match='NaN'):
        tm.joint_positions(msg, topics.ARM_JOINTS)
    with pytest.raises(Rejected, match='joint7'):
        tm.joint_positions(messages.joint_state(names[:6], np.zeros(6), None, 5),
                           topics.ARM_JOINTS)


def test_state_messages_follow_the_topic_contract():
    out = tm.robot_state_messages(np.zeros(7), np.ones(7), 0.425, tm.finger_positions(0.425, 0.04),
                                  np.array([0.4, 0.0, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]), 7)
    assert list(out) == [topics.JOINT_STATES, topics.GRIPPER_STATES, topics.TCP_POSE]
    gripper = out[topics.GRIPPER_STATES]
    assert tuple(gripper.name) == topics.GRIPPER_JOINTS
    assert gripper.position.tolist() == pytest.approx([0.425, 0.02, 0.02])
    assert tm.gripper_drive(gripper) == 0.425 and not topics.gripper_open(0.425)
    assert out[topics.TCP_POSE].header.frame_id == 'base'
    assert all(messages.stamp_ns(m) == 7 for m in out.values())
