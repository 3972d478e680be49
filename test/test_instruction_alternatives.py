"""Instruction-contrastive first steps: what `gnfactor sim record` lists as the other
instructions a demo's first frame can follow, and the training samples they make."""

import numpy as np
import pytest
import yaml

from gnfactor_ros.data.bag_reader import custom_data
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.sim.demos import instruction_alternatives, record_demos
from gnfactor_ros.training.cache import DatasetConfig, build_dataset

SEED = 7


@pytest.fixture(scope='module')
def cell():
    cell = SimCell(render='none')
    yield cell
    cell.close()


def test_a_variation_that_keeps_the_scene_gives_its_own_expert_first_keyframe(cell):
    found = instruction_alternatives(cell, 'open_drawer', 0, SEED)
    assert [a['instruction'] for a in found] == ['open the middle drawer',
                                                 'open the bottom drawer']
    cell.reset('open_drawer', 0, SEED)
    own = np.asarray(cell.expert_keyframes()[0].position)
    for alternative in found:
        cell.reset('open_drawer', alternative['variation'], SEED)
        expected = cell.expert_keyframes()[0]
        np.testing.assert_allclose(alternative['first_keyframe']['position'],
                                   expected.position, atol=1e-6)
        np.testing.assert_allclose(alternative['first_keyframe']['quaternion_xyzw'],
                                   expected.quaternion_xyzw, atol=1e-6)
        # Another drawer of the same cabinet: a different height, the same front.
        assert abs(expected.position[2] - own[2]) > 0.05


def test_other_objects_of_the_scene_give_their_colour_and_their_place(cell):
    found = instruction_alternatives(cell, 'push_button', 0, SEED)
    cell.reset('push_button', 0, SEED)                 # the episode's own scene again
    task, data = cell.task, cell.physics.data
    caps = {colour: data.geom(f'{button.key}/cap').xpos.copy()
            for button, colour in zip(task.buttons, task.colours)}
    assert sorted(a['instruction'] for a in found) == sorted(
        f'push the {colour} button' for colour in task.colours[1:])
    for alternative in found:
        colour = alternative['instruction'].split()[2]
        position = np.asarray(alternative['first_keyframe']['position'])
        np.testing.assert_allclose(position[:2], caps[colour][:2], atol=1e-6)   # above it
        assert position[2] > caps[colour][2] + 0.05
        assert alternative['first_keyframe']['gripper_open']


def test_slide_block_offers_every_other_target_pushed_from_its_far_side(cell):
    # The block is a cube facing its goal: reset with another colour, the same seed gives the
    # same scene turned by a multiple of 90 degrees, and the expert starts where we say.
    found = instruction_alternatives(cell, 'slide_block', 1, SEED)
    assert sorted(a['variation'] for a in found) == [0, 2, 3]
    cell.reset('slide_block', 1, SEED)
    block = cell.physics.data.body('block').xpos[:2].copy()
    for alternative in found:
        colour = cell.task.variations[alternative['variation']]
        assert alternative['instruction'] == f'slide the block to the {colour} target'
        target = cell.physics.model.body(f'{colour}_target').pos[:2].copy()
        start = np.asarray(alternative['first_keyframe']['position'])
        assert np.dot(start[:2] - block, target - block) < 0          # behind the block
        cell.reset('slide_block', alternative['variation'], SEED)
        np.testing.assert_allclose(start, cell.expert_keyframes()[0].position, atol=1e-6)
        cell.reset('slide_block', 1, SEED)


def test_a_scene_that_changes_with_the_instruction_has_no_alternatives(cell):
    # stack_blocks colours its blocks by the instruction: no other instruction fits the frame.
    assert instruction_alternatives(cell, 'stack_blocks', 0, SEED) == []


@pytest.fixture(scope='module')
def tap_demo(cell, tmp_path_factory):
    (result,) = record_demos('turn_tap', 1, tmp_path_factory.mktemp('bags'), orbit=False,
                             progress=False, cell=cell)
    return result


def test_the_recorded_alternatives_become_first_step_samples(tap_demo, tmp_path):
    result = tap_demo
    record = yaml.safe_load(custom_data(result.bag)['episode'])
    (alternative,) = record['instruction_alternatives']
    assert alternative['instruction'] == 'turn the right tap'
    cache = build_dataset(result.bag, tmp_path / 'cache',
                          DatasetConfig(instruction_alternatives=True), progress=False)
    ids = cache.samples
    own, extra = ids.index('turn_tap_v00_s0000-000'), ids.index('turn_tap_v00_s0000-000-i01')
    assert sum('-i' in i for i in ids) == 1
    first, contrast = cache.load(own), cache.load(extra)
    np.testing.assert_array_equal(contrast.points, first.points)     # the same first frame
    entry = cache.entry(extra)
    assert entry['instruction'] == 'turn the right tap' and entry['step'] == 0
    assert entry['views'] == [] and contrast.views is None
    np.testing.assert_allclose(entry['keyframe_position'],
                               alternative['first_keyframe']['position'])
    # The other tap, across the table (taps stand 12-15 cm either side of the centre line).
    assert abs(entry['keyframe_position'][1] - cache.entry(own)['keyframe_position'][1]) > 0.2
    assert set(cache.instructions) == {'turn the left tap', 'turn the right tap'}

    off = build_dataset(result.bag, tmp_path / 'cache_off', DatasetConfig(), progress=False)
    assert off.samples == [i for i in ids if '-i' not in i]       # the default: off
    assert off.manifest_hash != cache.manifest_hash
    assert 'instruction_alternatives' not in DatasetConfig().identity()   # old caches stay valid


def test_the_setting_must_be_a_bool():
    from gnfactor_ros.core.scene import ConfigError
    with pytest.raises(ConfigError, match="instruction_alternatives='yes'"):
        DatasetConfig(instruction_alternatives='yes')


class _AlwaysTheTopDrawer:
    """Ignores the instruction: the expert's first keyframe of variation 0 on this layout."""

    needs_images = False

    def __init__(self, cell, layout):
        cell.reset('open_drawer', 0, layout)
        self.keyframe = cell.expert_keyframes()[0]

    def reset(self, instruction):
        del instruction

    def act(self, observation, step):
        return self.keyframe


def test_first_keyframe_choices_tell_the_instruction_not_followed_from_a_hit(cell):
    from gnfactor_ros.training.evaluate import ScriptedExpertPolicy
    from gnfactor_ros.training.first_keyframes import (choices_markdown, first_keyframe_choices,
                                                       summarize)
    expert = first_keyframe_choices(ScriptedExpertPolicy(cell), cell,
                                    tasks=['open_drawer', 'push_button'], layouts=[SEED],
                                    variations={'push_button': [0, 1]}, progress=False)
    assert [c.outcome for c in expert] == ['target'] * 5
    assert all(c.error_cm < 1e-3 for c in expert)
    stubborn = first_keyframe_choices(_AlwaysTheTopDrawer(cell, SEED), cell,
                                      tasks=['open_drawer'], layouts=[SEED], progress=False)
    assert [c.outcome for c in stubborn] == ['target', 'other_instruction', 'other_instruction']
    summary = summarize(stubborn)['all']
    assert (summary['target'], summary['other_instruction'], summary['n']) == (1, 2, 3)
    assert '| **all** | 3 | 1 (33%) | 2 | 0 | 0 |' in choices_markdown(stubborn, 'stubborn')


def test_eval_first_keyframes_command_writes_the_table(tmp_path, capsys):
    from gnfactor_ros.cli.main import main
    assert main(['eval', '--expert', '--first-keyframes', '1', '--tasks', 'turn_tap',
                 '--out', str(tmp_path), '--no-progress']) == 0
    table = (tmp_path / 'first_keyframes.md').read_text()
    assert '| **all** | 2 | 2 (100%) | 0 | 0 | 0 |' in table
    assert 'first_keyframes.json' in capsys.readouterr().out


def test_gnfactor_train_takes_them_when_asked(tap_demo, tmp_path):
    from gnfactor_ros.cli.main import main
    from gnfactor_ros.training.cache import DatasetCache
    assert main(['train', '--config', 'cpu', '--bags', str(tap_demo.bag), '--out',
                 str(tmp_path / 'run'), '--steps', '1', '--instruction-alternatives',
                 '--baseline', 'peract', '--no-progress']) == 0
    cache = DatasetCache(tmp_path / 'run' / 'cache')
    assert 'turn_tap_v00_s0000-000-i01' in cache.samples
    assert cache.config.instruction_alternatives
