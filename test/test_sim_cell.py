"""The cell's step API: reset -> observation, execute(keyframe) -> observation, refusals."""

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.core.rotation import quaternion_angular_distance
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.sim.tasks.base import keyframe, top_down


@pytest.fixture(scope='module')
def cell():
    cell = SimCell(render='front')
    yield cell
    cell.close()


def test_reset_observes_the_front_rgbd_camera_and_the_robot(cell):
    obs = cell.reset('push_button', 3, seed=2)
    front = obs.images['front']
    assert set(obs.images) == {'front'}
    assert front.rgb.shape == (128, 128, 3) and front.rgb.dtype == np.uint8
    assert front.depth.shape == (128, 128) and front.depth.dtype == np.float32
    assert np.array_equal(obs.joint_positions, np.array(cell.motion_config.robot.home))
    assert obs.gripper_open and np.allclose(obs.finger_positions, 0.04, atol=1e-3)
    assert obs.instruction == 'push the yellow button'
    assert len(obs.calibration.cameras) == 3 + 19
    assert 'yellow button' in obs.descriptions.values()
    assert obs.time == 0.0 and obs.step == 0


def test_execute_moves_the_tcp_to_the_keyframe(cell):
    cell.reset('push_button', 0, seed=0)
    target = keyframe(np.array([0.35, 0.1, 0.15]), top_down(0.3), True, False)
    result = cell.execute(target)
    assert result.executed and result.refusal == '' and not result.collided
    obs = result.observation
    assert np.linalg.norm(obs.tcp_position - target.position) < 1e-3
    assert quaternion_angular_distance(obs.tcp_quaternion, target.quaternion_xyzw) < 1e-2
    assert np.abs(obs.joint_velocities).max() == 0.0          # at rest when the step ends
    assert obs.step == 1 and obs.time > 0.5


def test_a_refused_plan_is_reported_and_nothing_moves(cell):
    cell.reset('push_button', 0, seed=0)
    before = cell.observe()
    far = keyframe(np.array([0.35, 0.0, 1.5]), top_down(0.0), False, False)
    result = cell.execute(far)
    assert not result.executed and result.refusal == 'outside_workspace'
    assert 'workspace' in result.message
    after = result.observation
    assert np.array_equal(after.joint_positions, before.joint_positions)
    assert after.time == before.time and after.gripper_open     # the gripper did not close
    broken = dataclasses.replace(far, position=np.array([np.nan, 0.0, 0.2]))
    assert cell.execute(broken).refusal == 'invalid_request'


def test_contact_is_flagged_only_when_collisions_matter(cell):
    flags = []
    for ignore in (False, True):
        cell.reset('push_button', 0, seed=0)
        button = cell.physics.model.body('button1').pos
        # Down onto a distractor button: the fingertips end 1.8 cm below the TCP, in its base.
        onto = ContinuousAction(position=np.array([button[0], button[1], 0.025]),
                                quaternion_xyzw=keyframe(np.zeros(3), top_down(0.0), True,
                                                         False).quaternion_xyzw,
                                gripper_open=True, ignore_collision=ignore)
        result = cell.execute(onto)
        assert result.executed
        flags.append(result.collided)
    assert flags == [True, False]


def test_render_all_adds_the_side_and_orbit_views():
    cell = SimCell(render='all')
    obs = cell.reset('turn_tap', 0, 0)
    assert len(obs.images) == 22 and obs.images['orbit_18'].rgb.shape == (128, 128, 3)
    assert obs.images['left'].depth is None and obs.images['front'].depth is not None
    cell.close()


def test_execute_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match='before reset'):
        SimCell(render='none').execute(keyframe(np.zeros(3), np.eye(3), True, False))
    with pytest.raises(ValueError, match="render='x'"):
        SimCell(render='x')


def test_rendering_works_without_mujoco_gl_in_the_environment():
    env = {k: v for k, v in os.environ.items() if k not in ('MUJOCO_GL', 'PYOPENGL_PLATFORM')}
    code = ('from gnfactor_ros.sim.cell import SimCell; c = SimCell(render="front"); '
            'o = c.reset("push_button", 0, 0); c.close(); '
            'import os; print(os.environ["MUJOCO_GL"], int(o.images["front"].rgb.mean() > 10))')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    backend, lit = out.stdout.split()
    assert backend in ('egl', 'osmesa') and lit == '1'
