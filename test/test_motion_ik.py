"""The xArm7 model (URDF + TCP + config limits) and the damped-least-squares IK."""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.motion.config import (LimitsConfig, load_motion_config, motion_config_from_dict,
                                        MotionConfig, RobotConfig)
from gnfactor_ros.motion.ik import IKSolver
from gnfactor_ros.motion.robot import Pose, pose_error, XArm7Model


@pytest.fixture(scope='module')
def model():
    return XArm7Model(load_motion_config())


def random_joints(model, rng, count):
    """Joint configurations (count, 7) uniform within the limits (multi-turn joints in +-pi)."""
    lower = np.where(model.wraps, -np.pi, model.lower)
    upper = np.where(model.wraps, np.pi, model.upper)
    return rng.uniform(lower, upper, size=(count, model.dof))


def test_the_shipped_config_is_the_reference_arm(model):
    config = load_motion_config()
    assert config.robot.joint_names == tuple(f'joint{i}' for i in range(1, 8))
    assert config.limits.position_lower[3] == -0.19198 and config.limits.position_upper[5] == \
        pytest.approx(math.pi)
    assert config.limits.velocity == (2.14,) * 7 and config.limits.acceleration == (10.0,) * 7
    assert model.within_limits(model.home)


def test_the_tcp_sits_0172_m_along_the_flange_z(model):
    q = np.array([0.3, -0.4, 0.2, 1.2, -0.5, 0.9, 0.7])
    pin.forwardKinematics(model.model, model.data, q)
    flange = pin.updateFramePlacement(model.model, model.data,
                                      model.model.getFrameId('link_eef'))
    tcp = model.fk(q)
    np.testing.assert_allclose(tcp.position, flange.translation + 0.172 * flange.rotation[:, 2],
                               atol=1e-12)
    shorter = XArm7Model(MotionConfig(robot=RobotConfig(tcp_offset_xyz=(0.0, 0.0, 0.1))))
    assert np.linalg.norm(shorter.fk(q).position - tcp.position) == pytest.approx(0.072)


def test_limits_wider_than_the_urdf_are_rejected_by_name():
    turn = 2.0 * math.pi
    wide = LimitsConfig(position_upper=(turn, 2.5, turn, 3.927, turn, math.pi, turn))
    with pytest.raises(ConfigError, match='position_upper of joint2 is wider'):
        XArm7Model(MotionConfig(limits=wide))
    fast = LimitsConfig(velocity=(4.0,) * 7)
    with pytest.raises(ConfigError, match='velocity of joint1 is wider'):
        XArm7Model(MotionConfig(limits=fast))


def test_unknown_keys_and_bad_values_are_named():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['dampin'\]"):
        motion_config_from_dict({'ik': {'dampin': 0.1}})
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['planner'\] \(known: collision, "):
        motion_config_from_dict({'planner': {}})
    with pytest.raises(ConfigError, match='limits.jerk'):
        motion_config_from_dict({'limits': {'jerk': [0.0] * 7}})
    with pytest.raises(ConfigError, match='joint_names'):
        XArm7Model(MotionConfig(robot=RobotConfig(joint_names=tuple(f'j{i}' for i in range(7)))))


def test_cold_ik_on_1000_random_reachable_poses(model):
    solver = IKSolver(model)
    rng = np.random.default_rng(7)
    solved, position_errors, orientation_errors = 0, [], []
    for q in random_joints(model, rng, 1000):
        target = model.fk(q)
        result = solver.solve(target, model.home)          # cold: seeded at home, not near q
        if result.ok:
            solved += 1
            assert model.within_limits(result.q)
            position_error, orientation_error = pose_error(model.fk(result.q), target)
            position_errors.append(position_error)
            orientation_errors.append(orientation_error)
    assert solved >= 990
    assert max(position_errors) < 1e-3
    assert math.degrees(max(orientation_errors)) < 0.5


def test_warm_start_converges_in_a_few_iterations_to_a_nearby_solution(model):
    solver = IKSolver(model)
    rng = np.random.default_rng(3)
    iterations = []
    for q in random_joints(model, rng, 50):
        start = np.clip(q + rng.normal(0.0, 0.03, size=7), model.lower, model.upper)
        result = solver.solve(model.fk(q), start)
        assert result.ok and result.attempts == 1
        assert np.abs(result.q - start).max() < 0.5
        iterations.append(result.iterations)
    assert np.median(iterations) <= 4


def test_multi_turn_joints_prefer_the_turn_nearest_the_current_joints(model):
    solver = IKSolver(model)
    current = model.home.copy()
    current[6] = 5.5
    other_turn = current.copy()
    other_turn[6] -= 2.0 * np.pi                     # the same pose, one turn away
    result = solver.solve(model.fk(other_turn), current)
    assert result.ok
    assert result.q[6] == pytest.approx(5.5, abs=1e-3)


def test_the_nearest_of_several_solutions_wins(model):
    # Compare every restart: the answer must be the nearest of all the seeds' solutions.
    config = load_motion_config()
    config = dataclasses.replace(config, ik=dataclasses.replace(
        config.ik, solutions_to_compare=config.ik.restarts + 1))
    solver = IKSolver(XArm7Model(config))
    current = np.array([2.5, 0.8, -1.0, 2.0, 1.0, 0.5, -2.0])
    target = model.fk(np.array([0.0, -0.3, 0.1, 1.2, 0.1, 1.4, 0.3]))
    result = solver.solve(target, current)
    assert result.ok and result.attempts > 1
    distances = [np.linalg.norm(model.wrap_toward(solver.dls(target, seed).q, current) - current)
                 for seed in solver.seeds if solver.dls(target, seed).ok]
    assert len(distances) >= 2
    assert np.linalg.norm(result.q - current) <= min(distances) + 1e-9


def test_unreachable_pose_fails_with_its_best_error(model):
    solver = IKSolver(model)
    far = Pose(position=np.array([1.5, 0.0, 0.3]), rotation=np.eye(3))
    result = solver.solve(far, model.home)
    assert not result.ok
    assert result.position_error > 0.5
    assert result.attempts == model.config.ik.restarts + 1
