"""The policy node's logic: start-up checks, the step protocol, refusals, outputs, no rendering."""

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch

from gnfactor_ros.core.camera import CameraIntrinsics, deproject_depth
from gnfactor_ros.core.synthetic_scene import render_tabletop
from gnfactor_ros.core.voxelizer import Voxelizer
from gnfactor_ros.data import clouds, messages, topics
from gnfactor_ros.model.checkpoint import save_checkpoint
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.field import NeuralFeatureField
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.paths import resolve_package_path, share_dir
from gnfactor_ros.core.params import load_node_config
from gnfactor_ros.suite.policy_runner import (build_policy, PolicyConfig, PolicyRunner,
                                              PolicyStartupError)
from gnfactor_ros.data.protocol import KeyframeCommand, StepRequest
from gnfactor_ros.core.rejection import Rejected

CPU = load_config('cpu')


def _config(**overrides):
    """The node's config; untrained unless a checkpoint is given (these test the runner)."""
    return load_node_config(PolicyConfig, 'policy', {'checkpoint': '', **overrides})


def _grid_msg(stamp_ns, scene=CPU.scene, seed=0):
    frame = render_tabletop(64, 64, seed=seed, scene=scene)
    cloud = deproject_depth(frame.depth, CameraIntrinsics.from_matrix(frame.intrinsics, 64, 64),
                            frame.camera_to_base, colors=frame.rgb)
    grid = Voxelizer(scene).voxelize(cloud.points, cloud.colors).grid
    return clouds.grid_to_cloud(grid, scene, stamp_ns)


def _gripper(drive=0.0, fingers=(0.04, 0.04)):
    return messages.joint_state(topics.GRIPPER_JOINTS, np.array([drive, *fingers]), None, 0)


def _scene_msg(scene=CPU.scene):
    """What the voxelizer of `scene` latches on /gnfactor/voxel_scene."""
    return messages.string(clouds.scene_text(scene))


def _ready(runner, instruction='push the red button'):
    runner.on_scene(_scene_msg())
    runner.on_instruction(messages.string(instruction))
    runner.on_gripper(_gripper())


def test_untrained_policy_is_flagged_and_warned(caplog):
    with caplog.at_level(logging.WARNING):
        policy, untrained = build_policy(_config(), torch.device('cpu'))
    assert untrained and 'UNTRAINED' in caplog.text
    assert policy.renderer is None and not policy.training


def test_the_default_config_loads_the_shipped_checkpoint(language):
    runner = PolicyRunner(load_node_config(PolicyConfig, 'policy', {}), language=language)
    assert not runner.untrained and runner.health.info['untrained'] == 'false'
    assert runner.policy.renderer is None
    # It was trained on 20 demos per task (seeds 0..19, gnfactor bench learning), which include
    # the shipped bags' layouts (seeds 0..2): their instructions are known, made-up ones not.
    from gnfactor_ros.data.bag_reader import load_episode
    shipped = {load_episode(bag).instruction for bag in sorted(share_dir('bags').iterdir())
               if bag.is_dir()}
    assert shipped < set(runner.known)
    assert 'juggle the red block' not in runner.known


def test_missing_checkpoint_names_the_path(tmp_path):
    path = tmp_path / 'no' / 'such.pt'
    with pytest.raises(PolicyStartupError, match=str(path)):
        PolicyRunner(_config(checkpoint=str(path)))


def test_package_urls_resolve_in_the_share_folder_and_name_a_bad_one():
    shipped = resolve_package_path('package://gnfactor_ros/config/policy.yaml')
    assert shipped == share_dir('config') / 'policy.yaml' and shipped.is_file()
    assert resolve_package_path('/tmp/x.pt') == Path('/tmp/x.pt')
    with pytest.raises(ValueError, match='package://other/models/a.pt'):
        resolve_package_path('package://other/models/a.pt')
    with pytest.raises(PolicyStartupError, match='package://gnfactor_ros/models/none.pt'):
        PolicyRunner(_config(checkpoint='package://gnfactor_ros/models/none.pt'))


def test_checkpoint_of_another_grid_is_refused_at_start_up(tmp_path):
    other = dataclasses.replace(CPU, scene=dataclasses.replace(CPU.scene, voxel_size=30))
    path = save_checkpoint(tmp_path / 'other.pt', GNFactorPolicy(other), step=1)
    with pytest.raises(PolicyStartupError, match='voxel_size 30 vs 40'):
        build_policy(_config(checkpoint=str(path)), torch.device('cpu'))


def test_trained_checkpoint_acts_without_the_neural_field(tmp_path, language, monkeypatch):
    torch.manual_seed(3)
    path = save_checkpoint(tmp_path / 'cpu.pt', GNFactorPolicy(CPU), step=7)
    runner = PolicyRunner(_config(checkpoint=str(path)), language=language)
    assert not runner.untrained and runner.health.info['untrained'] == 'false'
    assert runner.policy.renderer is None
    assert not any(isinstance(m, NeuralFeatureField) for m in runner.policy.modules())

    def never(*args, **kwargs):
        raise AssertionError('the neural field ran during select_action')
    monkeypatch.setattr(NeuralFeatureField, 'forward', never)
    _ready(runner)
    runner.on_step_request(StepRequest(0, 0, 0).to_msg())
    runner.on_grid(_grid_msg(10))
    assert runner.step(20).keyframe.step == 0


@pytest.fixture(scope='module')
def runner_factory(language):
    """Runners that have the voxelizer's matching scene already (scene=False: not yet)."""
    def build(scene=True, **overrides):
        runner = PolicyRunner(_config(**overrides), language=language)
        if scene:
            runner.on_scene(_scene_msg())
        return runner
    return build


def test_grids_are_used_only_while_the_voxelizers_scene_is_the_checkpoints(runner_factory):
    runner = runner_factory(scene=False)
    runner.on_instruction(messages.string('push the red button'))
    runner.on_gripper(_gripper())
    runner.on_step_request(StepRequest(0, 0, 5).to_msg())
    assert runner.health.info['voxel_scene'] == 'none yet'
    runner.on_grid(_grid_msg(10))
    with pytest.raises(Rejected, match='/gnfactor/voxel_scene') as error:
        runner.step(10)                                   # no scene yet: the grid is not read
    assert error.value.cause == 'no_scene'
    paper = load_config('paper').scene
    with pytest.raises(Rejected, match=r'voxel_size 100 vs 40; bounds_min \[-0.3, -0.5, 0.6\] '
                                       r'vs \[0.12, -0.32, -0.04\]') as error:
        runner.on_scene(_scene_msg(paper))
    assert error.value.cause == 'scene_mismatch'
    assert runner.health.info['voxel_scene'].startswith('MISMATCH voxel_size 100 vs 40')
    runner.on_grid(_grid_msg(20))          # a grid that would fit the checkpoint: refused too
    with pytest.raises(Rejected, match='give both nodes the same model_config') as error:
        runner.step(20)
    assert error.value.cause == 'scene_mismatch'
    order = dataclasses.replace(CPU.scene, channel_order='gnfactor')
    with pytest.raises(Rejected, match="channel_order gnfactor vs peract"):
        runner.on_scene(_scene_msg(order))
    for text in ('{"voxel_size": 40}', 'not json', '[1, 2]'):
        with pytest.raises(Rejected, match='expected a JSON object with exactly the keys') \
                as error:
            runner.on_scene(messages.string(text))
        assert error.value.cause == 'bad_scene'
    runner.on_grid(_grid_msg(30))
    with pytest.raises(Rejected) as error:
        runner.step(30)
    assert error.value.cause == 'bad_scene'
    runner.on_grid(_grid_msg(35))                         # held while the scene is bad ...
    runner.on_scene(_scene_msg())                         # the right voxelizer (re)starts
    assert runner.health.info['voxel_scene'] == 'matches the checkpoint'
    assert runner.health.counts['grids_dropped_on_scene_change'] == 1   # ... is not used
    assert runner.step(40) is None
    runner.on_grid(_grid_msg(40))
    assert runner.step(40).keyframe.source_stamp_ns == 40


def test_the_scene_text_round_trips_the_grid_contract_only():
    text = clouds.scene_text(CPU.scene)
    assert json.loads(text) == {'voxel_size': 40, 'bounds_min': [0.12, -0.32, -0.04],
                                'bounds_max': [0.76, 0.32, 0.56], 'channel_order': 'peract'}
    assert clouds.scene_difference(text, CPU.scene) == []
    # The keyframe box is the policy's own choice among the voxels, not part of the grid.
    wider = dataclasses.replace(CPU.scene, keyframe_min=None, keyframe_max=None)
    assert clouds.scene_difference(text, wider) == []
    finer = dataclasses.replace(CPU.scene, voxel_size=41)
    assert clouds.scene_difference(text, finer) == ['voxel_size 40 vs 41']


def test_step_requests_are_answered_once_with_the_first_grid_after(runner_factory):
    runner = runner_factory(top_k=5)
    assert runner.untrained and runner.health.info['untrained'] == 'true'
    _ready(runner)
    runner.on_grid(_grid_msg(100))
    runner.on_step_request(StepRequest(4, 0, 100).to_msg())
    assert runner.step(150) is None                    # grid 100 is not after 100
    runner.on_grid(_grid_msg(200))
    runner.on_grid(_grid_msg(300, seed=1))             # the first grid after wins
    out = runner.step(350)
    assert (out.keyframe.episode, out.keyframe.step, out.keyframe.source_stamp_ns) == (4, 0, 200)
    parsed = KeyframeCommand.from_msg(messages.deserialize(
        messages.serialize(out.keyframe_msg), messages.JOINT_STATE))
    assert np.allclose(parsed.position, out.prediction.position)
    assert messages.stamp_ns(out.pose_msg) == 200 and out.pose_msg.header.frame_id == 'base'
    cubes, *arrows = out.markers_msg.markers
    assert cubes.type == cubes.CUBE_LIST and len(cubes.points) == 5 == len(cubes.colors)
    assert cubes.header.frame_id == 'base' and len(arrows) == 3
    assert np.isclose(cubes.scale.x, CPU.scene.resolution[0])
    assert cubes.colors[0].r == 1.0                     # the best voxel is the reddest
    messages.serialize(out.markers_msg)                  # a valid MarkerArray
    runner.on_step_request(StepRequest(4, 0, 100).to_msg())
    runner.on_grid(_grid_msg(400))
    assert runner.step(450) is None                     # (4, 0) is never answered twice
    assert runner.health.counts['repeated_requests'] == 1
    runner.on_step_request(StepRequest(4, 1, 400).to_msg())
    runner.on_grid(_grid_msg(500))
    assert runner.step(550).keyframe.step == 1
    assert runner.health.counts['keyframes'] == 2 == runner.health.counts['untrained_predictions']
    assert runner.health.stats('predict').count == 2


def test_a_new_episode_resets_the_policy(runner_factory):
    runner = runner_factory()
    _ready(runner)
    resets = []
    original = runner.policy.reset
    runner.policy.reset = lambda: (resets.append(1), original())
    for episode, stamp in ((0, 10), (0, 20), (1, 30)):
        step = 0 if stamp != 20 else 1
        runner.on_step_request(StepRequest(episode, step, stamp - 1).to_msg())
        runner.on_grid(_grid_msg(stamp))
        assert runner.step(stamp).keyframe.episode == episode
    assert len(resets) == 2                              # episode 0 started, then episode 1


def test_refusals_name_their_cause(runner_factory):
    runner = runner_factory()
    with pytest.raises(Rejected, match="instruction '  ' is empty") as error:
        runner.on_instruction(messages.string('  '))
    assert error.value.cause == 'empty_instruction'
    runner.on_step_request(StepRequest(0, 0, 0).to_msg())
    runner.on_grid(_grid_msg(10))
    with pytest.raises(Rejected) as error:
        runner.step(10)
    assert error.value.cause == 'no_instruction'
    assert runner.step(10) is None                      # reported once per request
    runner.on_instruction(messages.string('push the red button'))
    with pytest.raises(Rejected, match=topics.GRIPPER_STATES) as error:
        runner.step(10)
    assert error.value.cause == 'no_gripper_state'
    with pytest.raises(Rejected, match='drive_joint') as error:
        runner.on_gripper(messages.joint_state(('joint1',), np.zeros(1), None, 0))
    assert error.value.cause == 'bad_gripper_state'
    runner.on_gripper(_gripper(drive=0.8, fingers=(0.01, 0.01)))
    assert runner.step(10).keyframe.step == 0           # all inputs there: answered
    runner.on_step_request(StepRequest(0, 1, 15).to_msg())
    shifted = dataclasses.replace(CPU.scene, bounds_min=(0.0, -0.4, -0.05),
                                  bounds_max=(0.8, 0.4, 0.75))
    runner.on_grid(_grid_msg(20, scene=shifted))
    with pytest.raises(Rejected, match='bounds') as error:
        runner.step(20)
    assert error.value.cause == 'grid_mismatch'
    runner.on_grid(_grid_msg(30))                        # a good grid still answers
    out = runner.step(30)
    assert (out.keyframe.step, out.keyframe.source_stamp_ns) == (1, 30)


def _garbage_grid_msg(stamp_ns, field, value):
    """A grid message whose first voxel's `field` is `value` ('empty': no voxel at all)."""
    msg = _grid_msg(stamp_ns)
    if field == 'empty':
        return clouds.grid_to_cloud(torch.zeros((10,) + (CPU.scene.voxel_size,) * 3),
                                    CPU.scene, stamp_ns)
    records = np.frombuffer(bytes(msg.data),
                            dtype=clouds._structured(clouds.GRID_FIELDS)).copy()
    records[field][0] = value
    msg.data = np.frombuffer(records.tobytes(), dtype=np.uint8)
    return msg


GARBAGE = [('z', np.nan, 'grid_not_finite'), ('r', np.inf, 'grid_not_finite'),
           ('g', 7.0, 'grid_out_of_range'), ('x', 1e6, 'grid_out_of_bounds'),
           ('z', -3.0, 'grid_out_of_bounds'), ('empty', None, 'empty_grid')]


@pytest.mark.parametrize('trigger', ['step_request', 'every_frame'])
def test_garbage_grids_are_refused_and_never_become_keyframes(runner_factory, trigger):
    runner = runner_factory(trigger=trigger)
    _ready(runner)
    runner.on_step_request(StepRequest(0, 0, 0).to_msg())
    for stamp, (field, value, cause) in enumerate(GARBAGE, start=10):
        runner.on_grid(_garbage_grid_msg(stamp, field, value))
        with pytest.raises(Rejected) as error:
            runner.step(stamp)
        assert error.value.cause == cause, str(error.value)
        assert runner.step(stamp) is None               # dropped: not retried, no keyframe
    assert runner.health.counts.get('keyframes', 0) == 0
    runner.on_grid(_grid_msg(100))                     # the next good grid is answered
    out = runner.step(100)
    assert out.keyframe.source_stamp_ns == 100 and out.keyframe.step == 0


def test_every_frame_predicts_the_latest_grid_and_counts_drops(runner_factory):
    runner = runner_factory(trigger='every_frame')
    _ready(runner)
    runner.on_step_request(StepRequest(9, 9, 0).to_msg())        # ignored in this mode
    for stamp in (10, 20, 30):
        runner.on_grid(_grid_msg(stamp))
    first = runner.step(30)
    assert (first.keyframe.source_stamp_ns, first.keyframe.step) == (30, 0)
    assert runner.health.counts['frames_dropped'] == 2
    assert runner.step(31) is None
    runner.on_grid(_grid_msg(40))
    assert runner.step(40).keyframe.step == 1
    runner.on_instruction(messages.string('open the top drawer'))  # a new instruction
    runner.on_grid(_grid_msg(50))
    out = runner.step(50)
    assert (out.keyframe.step, out.keyframe.episode) == (0, first.keyframe.episode + 1)


def test_an_instruction_the_checkpoint_was_not_trained_on_is_rejected(tmp_path, language):
    torch.manual_seed(3)
    path = save_checkpoint(tmp_path / 'cpu.pt', GNFactorPolicy(CPU), step=7,
                           extra={'instructions': ['push the red button']})
    runner = PolicyRunner(_config(checkpoint=str(path)), language=language)
    runner.on_instruction(messages.string('push the red button'))
    with pytest.raises(Rejected, match="'open the top drawer' is not one the checkpoint") as e:
        runner.on_instruction(messages.string('open the top drawer'))
    assert e.value.cause == 'unknown_instruction'
    assert runner.instruction == 'push the red button'             # the old one is kept
    lenient = PolicyRunner(_config(checkpoint=str(path), accept_unknown_instructions=True),
                           language=language)
    lenient.on_instruction(messages.string('open the top drawer'))
    assert lenient.instruction == 'open the top drawer'


def test_the_gripper_clearance_check_is_the_executors_and_its_replacements_are_counted(
        runner_factory):
    assert runner_factory().policy.gripper_clearance is None      # config/policy.yaml: off
    runner = runner_factory(gripper_clearance=True)
    check = runner.policy.gripper_clearance
    assert check is not None
    down = np.array([[1.0, 0.0, 0.0, 0.0]])         # pointing down, fingertips 1.8 cm below
    assert check(np.array([[0.4, 0.0, 0.05]]), down)[0] == pytest.approx(0.032)
    runner.policy.gripper_clearance = lambda p, q: np.where(np.arange(len(p)) == 2, 0.01, -0.01)
    runner.on_instruction(messages.string('push the red button'))
    runner.on_gripper(_gripper())
    runner.on_step_request(StepRequest(0, 0, 0).to_msg())
    runner.on_grid(_grid_msg(10))
    out = runner.step(20)
    assert out.prediction.candidate_rank >= 2
    assert runner.health.counts['keyframes_replaced_to_clear_the_table'] == 1
    runner.policy.gripper_clearance = lambda p, q: np.full(len(p), -0.01)   # nothing clears
    runner.on_step_request(StepRequest(0, 1, 30).to_msg())
    runner.on_grid(_grid_msg(40))
    assert runner.step(50).prediction.candidate_rank == 0
    assert runner.health.counts['keyframes_whose_gripper_enters_the_table'] == 1
    with pytest.raises(PolicyStartupError, match="motion config 'no_such_arm' not found"):
        PolicyRunner(_config(motion_config='no_such_arm', gripper_clearance=True))
