"""The simulated gripper holds blocks by friction and finger force alone (no weld)."""

import dataclasses

import numpy as np
import pytest

from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.sim.config import load_sim_config
from gnfactor_ros.sim.tasks.blocks import block_pose


def _pick_and_lift(cell: SimCell) -> tuple[list[float], list[float]]:
    """Run the expert of put_block_in_box up to its lift; return block z and TCP z per frame."""
    cell.reset('put_block_in_box', 0, seed=5)
    keyframes = cell.expert_keyframes()
    for k in keyframes[:3]:                      # pre-grasp, grasp, close
        cell.execute(k)
    heights, tcp = [], []
    physics = cell.physics

    def hook() -> None:
        cell.task.step_hook(physics.model, physics.data)
        heights.append(block_pose(physics.model, physics.data, 'block0')[0][2])
        tcp.append(physics.tcp_pose()[0][2])
    physics.step_hook = hook
    cell.execute(keyframes[3])                   # lift 10 cm
    cell.idle(1.0)                               # and hold it up there
    return heights, tcp


def test_the_model_has_no_weld_or_other_equality_constraint():
    cell = SimCell(render='none')
    cell.reset('stack_blocks', 0, 0)
    assert cell.physics.model.neq == 0
    # The fingers are joints driven by force-limited position servos.
    model = cell.physics.model
    assert model.nu == 2 and np.all(model.actuator_forcelimited == 1)
    assert np.all(np.abs(model.actuator_forcerange) == cell.config.gripper.finger_force_n)
    cell.close()


def test_a_grasped_block_rises_with_the_gripper_and_stays_up():
    cell = SimCell(render='none')
    heights, tcp = _pick_and_lift(cell)
    start = heights[0]
    assert tcp[-1] - tcp[0] == pytest.approx(0.10, abs=1e-3)
    # The block follows the TCP (offset constant within 2 mm), ends 10 cm up, does not fall.
    offsets = np.array(heights) - np.array(tcp)
    assert np.ptp(offsets) < 0.002
    assert heights[-1] - start == pytest.approx(0.10, abs=0.003)
    # Held by the fingers: they stop on the block's faces, not closed.
    fingers = cell.physics.fingers
    assert np.all(fingers > 0.015) and np.all(fingers < 0.025)
    cell.close()


def test_without_finger_force_the_block_slips_out():
    weak = load_sim_config()
    weak = dataclasses.replace(weak, gripper=dataclasses.replace(weak.gripper,
                                                                 finger_force_n=0.05))
    cell = SimCell(config=weak, render='none')
    heights, tcp = _pick_and_lift(cell)
    # With a 0.05 N squeeze friction cannot carry 50 g: the block stays on the table.
    assert heights[-1] - heights[0] < 0.01
    assert tcp[-1] - tcp[0] == pytest.approx(0.10, abs=1e-3)
    cell.close()


def test_opening_the_gripper_drops_the_block():
    cell = SimCell(render='none')
    _pick_and_lift(cell)
    keyframe = cell.expert_keyframes()[0]
    here = cell.planner.model.fk(cell.physics.q)
    release = dataclasses.replace(keyframe, position=here.position,
                                  quaternion_xyzw=here.quaternion, gripper_open=True)
    cell.execute(release)
    cell.idle(1.0)
    centre, _ = block_pose(cell.physics.model, cell.physics.data, 'block0')
    size = cell.task.size
    assert centre[2] == pytest.approx(cell.config.table.top_z + size / 2, abs=0.003)
    cell.close()
