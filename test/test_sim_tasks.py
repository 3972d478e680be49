"""The simulated cell's tasks: the experts succeed, doing nothing never does, layouts are seeded.

Physics only (no rendering), so the 120 expert episodes take about a minute on 2 cores.
"""

import numpy as np
import pytest

from gnfactor_ros.model.config import load_config
from gnfactor_ros.sim.demos import run_expert_episode
from gnfactor_ros.sim.tasks import TASKS, VARIANTS, variation_count

EPISODES = 20


def test_task_set_is_large_enough():
    assert len(TASKS) >= 6
    assert variation_count() >= 40
    assert VARIANTS == ('train', 'distractor', 'larger', 'smaller', 'new_position')
    for cls in TASKS.values():
        # One language template per task, filled with each variation's words.
        assert cls.template.count('{}') == 1, cls.name
        assert len(set(cls.variations)) == len(cls.variations), cls.name


@pytest.mark.parametrize('task', list(TASKS))
def test_expert_succeeds_in_95_percent_of_20_seeded_episodes(cell, task):
    count = len(TASKS[task].variations)
    results = [run_expert_episode(cell, task, seed % count, seed) for seed in range(EPISODES)]
    successes = sum(r.success for r in results)
    assert successes >= 0.95 * EPISODES, [(r.seed, r.success, r.refusals) for r in results]
    assert all(not r.refusals for r in results), [r.refusals for r in results if r.refusals]


def test_doing_nothing_fails_every_success_check(cell):
    for task, cls in TASKS.items():
        for variation in range(len(cls.variations)):
            cell.reset(task, variation, seed=100 + variation)
            assert not cell.success(), (task, variation)
            cell.idle(1.0)
            assert not cell.success(), (task, variation)


def test_objects_lie_inside_the_policy_scene_bounds(cell):
    scene = load_config('cpu').scene
    low, high = np.array(scene.bounds_min), np.array(scene.bounds_max)
    # A geom centre may lie up to one voxel beyond a face (new_position's cabinet wall at
    # y = 0.325 m): that part of it is cut off, while every keyframe target stays inside.
    slack = np.array(scene.resolution)
    for task in TASKS:
        for variant in VARIANTS:
            cell.reset(task, 0, seed=3, variant=variant)
            data, model = cell.physics.data, cell.physics.model
            keys = [k for k in cell.scene.object_ids if k not in ('arm', 'table', 'floor')]
            for key in keys:
                geoms = [g for g in range(model.ngeom)
                         if cell.scene.object_of_geom[g] == cell.scene.object_ids[key]]
                for g in geoms:
                    centre = data.geom_xpos[g]
                    assert np.all(centre >= low - slack) and np.all(centre <= high + slack), \
                        (task, variant, key)
            for k in cell.expert_keyframes():
                assert np.all(k.position >= low) and np.all(k.position <= high), (task, k)
                assert np.all(k.position >= scene.keyframe_min), (task, variant, k)
                assert np.all(k.position <= scene.keyframe_max), (task, variant, k)


def test_layout_depends_on_the_seed_only(cell):
    positions = []
    for seed in (7, 7, 8):
        cell.reset('stack_blocks', 1, seed)
        positions.append(cell.physics.data.qpos.copy())
    assert np.array_equal(positions[0], positions[1])
    assert not np.allclose(positions[0], positions[2])


def test_variants_change_the_scene_as_named(cell):
    cell.reset('put_block_in_box', 0, 1)
    train_ids = set(cell.descriptions().values())
    cell.reset('put_block_in_box', 0, 1, variant='distractor')
    assert set(cell.descriptions().values()) - train_ids == {'grey can'}
    sizes = {}
    for variant in ('train', 'larger', 'smaller'):
        cell.reset('put_block_in_box', 0, 1, variant=variant)
        sizes[variant] = float(cell.physics.model.geom('block0/box').size[0])
    assert sizes['larger'] == pytest.approx(1.25 * sizes['train'])
    assert sizes['smaller'] == pytest.approx(0.8 * sizes['train'])
    cell.reset('turn_tap', 0, 1)
    x_train = cell.physics.model.body('left_tap').pos[0]
    cell.reset('turn_tap', 0, 1, variant='new_position')
    x_new = cell.physics.model.body('left_tap').pos[0]
    assert x_train >= 0.34 and x_new < 0.34      # outside the training range


def test_instruction_names_the_variation(cell):
    observation = cell.reset('open_drawer', 2, 0)
    assert observation.instruction == 'open the bottom drawer'
    observation = cell.reset('stack_blocks', 7, 0)
    assert observation.instruction == 'stack 3 green blocks'
    blocks = [d for d in cell.descriptions().values() if d.endswith('block')]
    assert blocks.count('green block') == 3


def test_bad_names_are_refused_with_the_choices(cell):
    with pytest.raises(ValueError, match="task 'fly'"):
        cell.reset('fly', 0, 0)
    with pytest.raises(ValueError, match="variant 'huge'"):
        cell.reset('push_button', 0, 0, variant='huge')
    with pytest.raises(ValueError, match='variation 12'):
        cell.reset('push_button', 12, 0)


def test_a_layout_without_room_is_drawn_again(cell):
    # Evaluation seed 1, episode 8: the larger target block left no room for the other two
    # (gnfactor eval crashed there); the layout is now redrawn from the same generator.
    cell.reset('put_block_in_box', 2, 101_008, 'larger')
    first = cell.physics.data.qpos.copy()
    cell.reset('put_block_in_box', 2, 101_008, 'larger')
    assert np.array_equal(first, cell.physics.data.qpos)          # still seeded
    from gnfactor_ros.sim.tasks.base import NoRoom, sample_spots
    with pytest.raises(NoRoom, match='no room for 3 objects'):
        sample_spots(np.random.default_rng(0), 3, (0.0, 0.1), (0.0, 0.1), [0.05] * 3)
