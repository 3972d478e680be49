"""The xArm7 stand-in executes plans like a trajectory controller; the motion benchmark runs."""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from gnfactor_ros.bench.suite import BenchSettings, CASES
from gnfactor_ros.motion.config import load_motion_config
from gnfactor_ros.motion.plan import sample_plan, TrajectoryPoint
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.motion.robot import Pose
from gnfactor_ros.motion.standin import XArm7StandIn

T0 = 100.0                                      # the injected clock need not start at 0


@pytest.fixture(scope='module')
def planner():
    return LinearMotionPlanner(load_motion_config())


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
