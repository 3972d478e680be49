"""The xArm7 stand-in executes plans like a trajectory controller; the motion benchmark runs."""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from gnfactor_ros.bench.suite import CASES
from gnfactor_ros.bench.timing import BenchSettings
from gnfactor_ros.motion.plan import JointTrajectoryPlan, sample_plan, TrajectoryPoint
from gnfactor_ros.motion.robot import Pose
from gnfactor_ros.motion.standin import MAX_POINTS, XArm7StandIn

T0 = 100.0                                      # the injected clock need not start at 0


@pytest.fixture(scope='module')
def plan(planner):
    start = planner.model.fk(planner.model.home)
    rotation = start.rotation @ pin.exp3(np.array([0.0, 0.0, math.pi / 2]))
    target = Pose(position=start.position + [0.05, 0.25, -0.1], rotation=rotation)
    result = planner.plan(planner.model.home, target.position, target.quaternion,
                          gripper_open=False)
    assert result.ok, result.message
    return result.plan


def with_point(plan, index, **changes):
    points = list(plan.points)
    points[index] = dataclasses.replace(points[index], **changes)
    return dataclasses.replace(plan, points=tuple(points))


def test_it_holds_then_executes_then_holds_at_the_last_point(planner, plan):
    arm = XArm7StandIn(planner.config, now=T0)
    before = arm.state(T0 + 0.5)
    assert before.positions == tuple(planner.model.home) and not before.executing
    assert arm.execute(plan, T0 + 1.0).accepted
    arrays = plan.arrays()
    for t in np.arange(0.0, plan.duration, 0.01):          # sampled at 100 Hz by its caller
        state = arm.state(T0 + 1.0 + t)
        expected = sample_plan(arrays, np.array([t]))
        np.testing.assert_allclose(state.positions, expected.positions[0], atol=1e-12)
        np.testing.assert_allclose(state.velocities, expected.velocities[0], atol=1e-12)
        assert state.executing
    end = arm.state(T0 + 1.0 + plan.duration)
    np.testing.assert_allclose(end.positions, plan.points[-1].positions, atol=1e-9)
    later = arm.state(T0 + 60.0)
    assert later.positions == end.positions and later.velocities == (0.0,) * 7
    assert not later.executing


def test_the_gripper_moves_after_the_arm_arrives(planner, plan):
    arm = XArm7StandIn(planner.config, now=0.0)
    assert arm.state(0.0).gripper_open
    arm.execute(plan, 0.0)
    assert arm.state(plan.duration).gripper_position == 0.0           # arm done, gripper starts
    half = arm.state(plan.duration + 0.25)
    assert half.gripper_position == pytest.approx(0.425) and half.executing
    closed = arm.state(plan.duration + 1.0)
    assert closed.gripper_position == 0.85 and not closed.gripper_open and not closed.executing


def test_joint_order_is_matched_by_name(planner, plan):
    order = list(reversed(range(7)))
    reversed_plan = dataclasses.replace(
        plan, joint_names=tuple(plan.joint_names[i] for i in order),
        points=tuple(TrajectoryPoint(tuple(p.positions[i] for i in order),
                                     tuple(p.velocities[i] for i in order),
                                     tuple(p.accelerations[i] for i in order),
                                     p.time_from_start) for p in plan.points))
    arm = XArm7StandIn(planner.config)
    assert arm.execute(reversed_plan, 0.0).accepted
    np.testing.assert_allclose(arm.state(plan.duration).positions, plan.points[-1].positions,
                               atol=1e-9)


def test_a_plan_starting_later_is_joined_from_the_current_state(planner, plan):
    shifted = dataclasses.replace(plan, points=tuple(
        dataclasses.replace(p, time_from_start=p.time_from_start + 0.5) for p in plan.points))
    arm = XArm7StandIn(planner.config)
    assert arm.execute(shifted, 0.0).accepted
    np.testing.assert_allclose(arm.state(0.25).positions, planner.model.home, atol=1e-12)
    np.testing.assert_allclose(arm.state(shifted.duration).positions,
                               plan.points[-1].positions, atol=1e-9)


def test_mismatched_plans_are_rejected_with_the_reason(planner, plan):
    over = planner.model.upper[3] + 0.1
    positions = plan.points[3].positions
    fast = tuple(3.0 if j == 0 else v for j, v in enumerate(plan.points[5].velocities))
    cases = {
        'joint names': dataclasses.replace(
            plan, joint_names=('joint0',) + plan.joint_names[1:]),
        'position limit of joint4': with_point(
            plan, 3, positions=positions[:3] + (over,) + positions[4:]),
        'velocity limit of joint1': with_point(plan, 5, velocities=fast),
        'strictly increase': with_point(plan, 2, time_from_start=plan.points[1].time_from_start),
        'NaN/inf': with_point(plan, 4, accelerations=(math.nan,) * 7),
        'from the current joints': with_point(
            plan, 0, positions=tuple(np.array(plan.points[0].positions) + 0.1)),
        'expected 7 each': with_point(plan, 1, velocities=(0.0,) * 6),
        'gripper position': dataclasses.replace(
            plan, gripper=dataclasses.replace(plan.gripper, position=2.0)),
        'no points': dataclasses.replace(plan, points=()),
    }
    for reason, bad in cases.items():
        arm = XArm7StandIn(planner.config)
        answer = arm.execute(bad, 0.0)
        assert not answer.accepted and reason in answer.reason, (reason, answer.reason)
        assert arm.state(1.0).positions == tuple(planner.model.home)      # nothing moved


def test_a_second_plan_while_busy_is_rejected_and_time_never_runs_back(planner, plan):
    arm = XArm7StandIn(planner.config)
    assert arm.execute(plan, 0.0).accepted
    answer = arm.execute(plan, 0.1)
    assert not answer.accepted and 'busy' in answer.reason
    with pytest.raises(ValueError, match='never runs backwards'):
        arm.state(0.05)


def test_bad_initial_positions_are_named(planner):
    with pytest.raises(ValueError, match='expected 7 finite joint angles'):
        XArm7StandIn(planner.config, positions=np.zeros(6))


def test_the_motion_benchmark_runs_quick():
    rows = CASES['motion'](BenchSettings(quick=True, repeats=1, slow_repeats=1))
    assert {row.group for row in rows} == {'motion'}
    assert len(rows) >= 3
    assert all(row.reference is not None and row.value.median_s > 0 for row in rows)


def two_points(planner, dq, seconds, *, velocity=0.0, first_at=0.0):
    """home -> home + dq over `seconds`, both points with `velocity` on every joint."""
    home = planner.model.home
    zero = np.zeros((2, 7))
    velocities = np.full((2, 7), velocity)
    return JointTrajectoryPlan.from_arrays(
        planner.joint_names, np.array([first_at, first_at + seconds]),
        np.stack([home, home + np.asarray(dq)]), velocities, zero,
        planner.gripper_command(True))


def test_the_executed_motion_between_points_must_keep_the_velocity_limit(planner):
    # The case: 1.5 rad in 20 ms, every point at rest: the points pass a check of
    # their own velocities, the quintic between them peaks at 1.875 * 1.5 / 0.02 = 140 rad/s.
    dq = np.zeros(7)
    dq[0] = 1.5
    arm = XArm7StandIn(planner.config)
    answer = arm.execute(two_points(planner, dq, 0.02), 0.0)
    assert not answer.accepted and answer.cause == 'velocity_limit', answer
    assert 'joint1' in answer.reason and '140.6 rad/s' in answer.reason, answer.reason
    assert arm.state(1.0).positions == tuple(planner.model.home) and not arm.moving
    # The same jump as the segment the controller adds from the current joints to a first
    # point at time_from_start > 0 is refused too.
    late = two_points(planner, dq, 0.02, first_at=0.02)
    late = dataclasses.replace(late, points=late.points[1:])
    answer = XArm7StandIn(planner.config).execute(late, 0.0)
    assert not answer.accepted and answer.cause == 'velocity_limit', answer


def test_acceleration_and_position_limits_hold_between_points_too(planner):
    # 1 rad/s on joint1 reversed within 0.1 s: within the velocity limit, 20 rad/s^2 and up.
    dq = np.zeros(7)
    fast_turn = two_points(planner, dq, 0.1, velocity=0.0)
    points = list(fast_turn.points)
    points[0] = dataclasses.replace(points[0], velocities=(1.0,) + (0.0,) * 6)
    points[1] = dataclasses.replace(points[1], velocities=(-1.0,) + (0.0,) * 6)
    answer = XArm7StandIn(planner.config).execute(
        dataclasses.replace(fast_turn, points=tuple(points)), 0.0)
    assert not answer.accepted and answer.cause == 'acceleration_limit', answer
    assert 'joint1' in answer.reason
    # joint4 (limit 3.927 rad) at 3.90 at both points, but moving up at 0.5 rad/s at the
    # first: the quintic between them passes the upper limit.
    start = planner.model.home.copy()
    start[3] = 3.90
    arm = XArm7StandIn(planner.config, positions=start)
    zero = np.zeros((2, 7))
    velocities = zero.copy()
    velocities[0, 3] = 0.5
    over = JointTrajectoryPlan.from_arrays(planner.joint_names, np.array([0.0, 0.5]),
                                           np.stack([start, start]), velocities, zero,
                                           planner.gripper_command(True))
    answer = arm.execute(over, 0.0)
    assert not answer.accepted and answer.cause == 'position_limit', answer
    assert 'joint4' in answer.reason


def test_the_planners_own_plans_pass_and_the_limits_are_the_configs(planner, plan):
    rng = np.random.default_rng(4)
    home = planner.model.home
    plans = [plan]
    while len(plans) < 6:
        target = planner.model.fk(home + rng.uniform(-0.5, 0.5, size=7))
        result = planner.plan(home, target.position, target.quaternion, True)
        if result.ok:
            plans.append(result.plan)
    for p in plans:
        answer = XArm7StandIn(planner.config).execute(p, 0.0)
        assert answer.accepted, answer.reason
    # Tighter limits in the motion config are what the stand-in enforces.
    config = planner.config
    slow = dataclasses.replace(config, limits=dataclasses.replace(
        config.limits, velocity=(0.2,) * 7))
    answer = XArm7StandIn(slow).execute(plan, 0.0)
    assert not answer.accepted and answer.cause == 'velocity_limit'
    assert '[0.2] rad/s' in answer.reason or 'limit 0.2 rad/s' in answer.reason, answer.reason


def test_a_plan_can_start_later_than_now_and_the_arm_holds_until_then(planner, plan):
    arm = XArm7StandIn(planner.config, now=T0)
    assert arm.execute(plan, T0, start=T0 + 0.5).accepted
    assert arm.moving and arm.state(T0 + 0.4).positions == tuple(planner.model.home)
    assert arm.state(T0 + 0.4).velocities == (0.0,) * 7
    expected = sample_plan(plan.arrays(), np.array([0.3]))
    np.testing.assert_allclose(arm.state(T0 + 0.8).positions, expected.positions[0],
                               atol=1e-12)
    np.testing.assert_allclose(arm.state(T0 + 0.5 + plan.duration).positions,
                               plan.points[-1].positions, atol=1e-9)
    answer = XArm7StandIn(planner.config, now=T0).execute(plan, T0, start=T0 - 0.1)
    assert not answer.accepted and answer.cause == 'invalid_trajectory'


def test_too_many_points_are_refused_unread(planner):
    count = MAX_POINTS + 1
    times = np.arange(count) * 0.01
    positions = np.repeat(planner.model.home[None], count, axis=0)
    zero = np.zeros((count, 7))
    long_plan = JointTrajectoryPlan.from_arrays(planner.joint_names, times, positions, zero,
                                                zero, planner.gripper_command(True))
    answer = XArm7StandIn(planner.config).execute(long_plan, 0.0)
    assert not answer.accepted and 'points' in answer.reason
