"""Straight-line plans: limits, the 2 mm line budget, rest at both ends, the target reached.

Plans are checked densely: resampled at 1 kHz through the stand-in's quintic interpolation (what
a joint trajectory controller executes), not only at the planned points.
"""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from gnfactor_ros.motion.linear_path import interpolate_pose, line_distance
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.motion.robot import Pose, pose_error
from gnfactor_ros.motion.spline import JointSpline
from gnfactor_ros.motion.plan import sample_plan

CONTROL_HZ = 1000.0


def typical_move(planner):
    """From home: 30 cm down and sideways with a 90 deg turn about the tool axis."""
    start = planner.model.fk(planner.model.home)
    direction = np.array([0.0, 0.3, -0.1]) / np.linalg.norm([0.0, 0.3, -0.1])
    rotation = start.rotation @ pin.exp3(np.array([0.0, 0.0, math.pi / 2]))
    return planner.model.home, Pose(position=start.position + 0.3 * direction, rotation=rotation)


def random_moves(planner, count, seed):
    """Targets from FK of seeded joint configurations around home, inside the workspace."""
    rng = np.random.default_rng(seed)
    model, box = planner.model, planner.config.workspace
    moves = []
    while len(moves) < count:
        q = np.clip(model.home + rng.uniform(-0.6, 0.6, size=7), model.lower, model.upper)
        target = model.fk(q)
        if np.all(target.position > box.box_min) and np.all(target.position < box.box_max):
            moves.append((model.home, target))
    return moves


def check_plan(planner, q_start, target, plan):
    model = planner.model
    arrays = plan.arrays()
    times = np.append(np.arange(0.0, plan.duration, 1.0 / CONTROL_HZ), plan.duration)
    executed = sample_plan(arrays, times)
    q = executed.positions                                      # (T, 7)
    slack = 1e-6
    assert np.all(q >= model.lower - slack) and np.all(q <= model.upper + slack)
    assert np.max(np.abs(executed.velocities) / model.velocity) <= 1.0 + slack
    assert np.max(np.abs(executed.accelerations) / model.acceleration) <= 1.0 + slack
    # The planner checks the jerk on its own grid: between its grid points it may peak higher.
    assert np.max(np.abs(executed.jerks) / model.jerk) <= 1.02
    start = model.fk(q_start)
    distance = line_distance(model.fk_positions(q), start.position, target.position)
    assert distance.max() < planner.config.path.line_tolerance_m
    first, last = plan.points[0], plan.points[-1]
    np.testing.assert_allclose(first.positions, q_start, atol=1e-12)
    for point in (first, last):
        assert np.all(np.array(point.velocities) == 0.0)
        assert np.all(np.array(point.accelerations) == 0.0)
    assert first.time_from_start == 0.0 and np.all(np.diff(arrays.times) > 0)
    position_error, orientation_error = pose_error(model.fk(np.array(last.positions)), target)
    assert position_error < 1e-3 and math.degrees(orientation_error) < 0.5
    return distance.max()


def test_the_typical_move_is_planned_within_every_limit(planner):
    q_start, target = typical_move(planner)
    result = planner.plan(q_start, target.position, target.quaternion, gripper_open=False)
    assert result.ok, result.message
    assert result.plan.joint_names == tuple(f'joint{i}' for i in range(1, 8))
    assert result.plan.gripper.open is False and result.plan.gripper.position == 0.85
    assert result.stats.length_m == pytest.approx(0.3)
    assert result.stats.rotation_rad == pytest.approx(math.pi / 2)
    check_plan(planner, q_start, target, result.plan)
    # The TCP speed cap (0.5 m/s) holds too: 30 cm cannot take less than 0.6 s.
    assert result.plan.duration > 0.3 / planner.config.timing.max_tcp_speed_m_s


def test_seeded_random_moves_are_planned_within_every_limit(planner):
    for q_start, target in random_moves(planner, 6, seed=0):
        result = planner.plan(q_start, target.position, target.quaternion, gripper_open=True)
        assert result.ok, result.message
        assert result.plan.gripper.open and result.plan.gripper.position == 0.0
        check_plan(planner, q_start, target, result.plan)


def test_tighter_jerk_limits_slow_the_plan_and_still_hold(planner):
    config = planner.config
    gentle = dataclasses.replace(config, limits=dataclasses.replace(
        config.limits, jerk=(10.0,) * 7))
    slow_planner = LinearMotionPlanner(gentle)
    q_start, target = typical_move(planner)
    fast = planner.plan(q_start, target.position, target.quaternion, True)
    slow = slow_planner.plan(q_start, target.position, target.quaternion, True)
    assert slow.ok and slow.plan.duration > fast.plan.duration * 1.2
    check_plan(slow_planner, q_start, target, slow.plan)


def test_a_pure_wrist_turn_stays_on_its_point(planner):
    start = planner.model.fk(planner.model.home)
    target = Pose(position=start.position,
                  rotation=start.rotation @ pin.exp3(np.array([0.0, 0.0, -2.0])))
    result = planner.plan(planner.model.home, target.position, target.quaternion, True)
    assert result.ok, result.message
    assert check_plan(planner, planner.model.home, target, result.plan) < 1e-3


def test_the_current_pose_is_one_rest_point(planner):
    start = planner.model.fk(planner.model.home)
    result = planner.plan(planner.model.home, start.position, start.quaternion, True)
    assert result.ok and len(result.plan.points) == 1
    assert result.plan.points[0].positions == tuple(planner.model.home)


def test_sub_millimetre_moves_are_rest_points_and_larger_ones_are_timed(planner):
    start = planner.model.fk(planner.model.home)
    tolerance = planner.config.path.rest_tolerance_m
    nudge = planner.plan(planner.model.home, start.position + [0.6 * tolerance, 0, 0],
                         start.quaternion, True)
    assert nudge.ok and len(nudge.plan.points) == 1 and 'rest point' in nudge.message
    step = planner.plan(planner.model.home, start.position + [1.2 * tolerance, 0, 0],
                        start.quaternion, True)
    assert step.ok and len(step.plan.points) > 1 and step.plan.duration > 0


def test_slerp_halfway_is_half_the_turn():
    start = Pose(position=np.zeros(3), rotation=np.eye(3))
    target = Pose(position=np.array([0.2, 0.0, 0.0]), rotation=pin.exp3(np.array([0, 0, 1.2])))
    half = interpolate_pose(start, target, 0.5)
    np.testing.assert_allclose(half.position, [0.1, 0.0, 0.0])
    np.testing.assert_allclose(pin.log3(half.rotation), [0.0, 0.0, 0.6], atol=1e-12)


def test_the_spline_interpolates_and_its_derivatives_match_finite_differences():
    rng = np.random.default_rng(0)
    knots = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0.05, 0.95, 8)]))
    values = rng.normal(size=(10, 7))
    spline = JointSpline(knots, values)
    np.testing.assert_allclose(spline(knots), values, atol=1e-12)
    s = np.linspace(0.02, 0.98, 40)
    h = 1e-6
    for order in (1, 2):
        numeric = (spline(s + h, order - 1) - spline(s - h, order - 1)) / (2 * h)
        np.testing.assert_allclose(spline(s, order), numeric, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(spline([0.0, 1.0], 2), 0.0, atol=1e-9)     # natural ends
    bounds = spline.derivative_bounds()
    dense = np.linspace(0.0, 1.0, 2001)
    assert np.all(np.abs(spline(dense, 1)).max(axis=0) <= bounds[0] * 1.01)
    with pytest.raises(ValueError, match='strictly increasing'):
        JointSpline(np.array([0.0, 0.5, 0.5]), np.zeros((3, 7)))


def test_the_quintic_interpolation_passes_through_every_point(planner):
    q_start, target = typical_move(planner)
    arrays = planner.plan(q_start, target.position, target.quaternion, True).plan.arrays()
    at_points = sample_plan(arrays, arrays.times)
    np.testing.assert_allclose(at_points.positions, arrays.positions, atol=1e-9)
    np.testing.assert_allclose(at_points.velocities, arrays.velocities, atol=1e-7)
    np.testing.assert_allclose(at_points.accelerations, arrays.accelerations, atol=1e-5)
    # Just before a point the interpolant arrives with that point's state (C2 at points).
    before = sample_plan(arrays, arrays.times[1:-1] - 1e-9)
    np.testing.assert_allclose(before.velocities, arrays.velocities[1:-1], atol=1e-5)
    np.testing.assert_allclose(before.accelerations, arrays.accelerations[1:-1], atol=1e-4)
