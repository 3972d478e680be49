"""Every expected refusal comes back as its reason with a message, and nothing planned."""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from gnfactor_ros.motion.plan import PlanResult, Refusal
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.motion.robot import Pose

DOWN = np.array([1.0, 0.0, 0.0, 0.0])          # (x, y, z, w): TCP pointing down, as at home


def assert_refused(result, reason, *words):
    assert isinstance(result, PlanResult)
    assert not result.ok and result.plan is None
    assert result.refusal is reason, (result.refusal, result.message)
    for word in words:
        assert word in result.message, result.message


def planner_with(planner, **path_changes):
    config = planner.config
    return LinearMotionPlanner(dataclasses.replace(
        config, path=dataclasses.replace(config.path, **path_changes)))


@pytest.mark.parametrize('joints, position, quaternion, words', [
    ([0.0] * 6 + [math.nan], [0.4, 0.0, 0.3], DOWN, ['current joints', 'NaN/inf']),
    (None, [0.4, math.nan, 0.3], DOWN, ['target position', 'NaN/inf']),
    (None, [0.4, 0.0, 0.3], [math.inf, 0.0, 0.0, 1.0], ['target quaternion', 'NaN/inf']),
    (None, [0.4, 0.0], DOWN, ['target position', 'shape (2,)']),
    (None, [0.4, 0.0, 0.3], [0.0, 0.0, 0.0, 0.0], ['zero norm']),
    ([0.0, 0.0, 0.0, -0.5, 0.0, 1.0, 0.0], [0.4, 0.0, 0.3], DOWN, ['joint4', 'outside']),
])
def test_bad_requests_are_refused_as_invalid(planner, joints, position, quaternion, words):
    joints = planner.model.home if joints is None else joints
    assert_refused(planner.plan(joints, position, quaternion, True), Refusal.INVALID_REQUEST,
                   *words)


@pytest.mark.parametrize('position', [[0.9, 0.0, 0.3], [0.4, 0.0, -0.05], [0.4, -0.6, 0.3]])
def test_targets_outside_the_workspace_box_are_refused(planner, position):
    assert_refused(planner.plan(planner.model.home, position, DOWN, True),
                   Refusal.OUTSIDE_WORKSPACE, 'workspace box')


def test_an_unreachable_target_inside_the_box_is_refused(planner):
    corner = np.array([0.69, 0.44, 0.03])            # 0.82 m out at table height: beyond reach
    box = planner.config.workspace
    assert np.all(corner > box.box_min) and np.all(corner < box.box_max)
    assert_refused(planner.plan(planner.model.home, corner, DOWN, True), Refusal.UNREACHABLE,
                   'no IK solution')


def test_a_path_across_a_joint_limit_is_refused(planner):
    model = planner.model
    start = model.home.copy()
    start[6] = 6.0                                    # joint7 near its +2 pi limit
    pose = model.fk(start)
    turn = Pose(position=pose.position,
                rotation=pose.rotation @ pin.exp3(np.array([0.0, 0.0, math.pi / 2])))
    # The target itself is reachable (joint7 one turn lower) ...
    assert planner.ik.solve(turn, start).ok
    assert_refused(planner.plan(start, turn.position, turn.quaternion, True),
                   Refusal.JOINT_LIMIT, 'upper limit of joint7')
    # ... and turning the other way, away from the limit, is planned.
    back = Pose(position=pose.position,
                rotation=pose.rotation @ pin.exp3(np.array([0.0, 0.0, -math.pi / 2])))
    assert planner.plan(start, back.position, back.quaternion, True).ok


def test_a_path_through_a_singularity_is_refused(planner):
    # Found by a seeded search over random moves: the line stretches the arm out straight.
    model = planner.model
    start = np.array([-0.05631846971240062, 1.5679522158641253, -0.5457326936032607,
                      3.196042709832434, 0.15904796793143383, 1.6404750658212526,
                      0.7138912334497562])
    goal = np.array([-0.09237936884288578, 1.4652790620843366, -2.9575412096422227,
                     3.429452774276991, -2.3659050787448934, 3.041862801334199,
                     -2.305621927250323])
    threshold = planner.config.path.min_singular_value
    assert model.min_singular_value(start) > threshold
    assert model.min_singular_value(goal) > threshold
    target = model.fk(goal)
    assert_refused(planner.plan(start, target.position, target.quaternion, True),
                   Refusal.SINGULARITY, 'singular value')


def test_a_joint_jump_between_samples_is_refused(planner):
    # With a 5 mrad jump budget the ordinary 1 cm samples of a wrist turn already "jump".
    strict = planner_with(planner, max_joint_step_rad=0.005)
    pose = strict.model.fk(strict.model.home)
    turn = pose.rotation @ pin.exp3(np.array([0.0, 0.0, 1.0]))
    assert_refused(strict.plan(strict.model.home, pose.position + [0.0, 0.1, 0.0],
                               Pose(position=pose.position, rotation=turn).quaternion, True),
                   Refusal.JOINT_JUMP, 'joint7', 'flip')


def test_a_line_that_needs_too_many_samples_is_refused(planner):
    fussy = planner_with(planner, line_tolerance_m=1e-7, max_samples=60)
    pose = fussy.model.fk(fussy.model.home)
    result = fussy.plan(fussy.model.home, pose.position + [0.0, 0.3, -0.1], DOWN, True)
    assert_refused(result, Refusal.LINE_DEVIATION, 'path.max_samples')


def test_a_result_cannot_carry_both_a_plan_and_a_refusal(planner):
    pose = planner.model.fk(planner.model.home)
    plan = planner.plan(planner.model.home, pose.position, pose.quaternion, True).plan
    with pytest.raises(ValueError, match='exactly one of plan and refusal'):
        PlanResult(plan=plan, refusal=Refusal.TIMING, message='both')
    with pytest.raises(ValueError, match='exactly one of plan and refusal'):
        PlanResult(plan=None, refusal=None, message='neither')
