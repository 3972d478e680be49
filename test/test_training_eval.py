"""gnfactor eval: closed loop on the simulated cell, reports, offline keyframe metrics on bags."""

import argparse
import dataclasses
import json

import numpy as np
import pytest
import torch
import yaml

from gnfactor_ros.cli import eval as eval_cli
from gnfactor_ros.core.action_coding import ContinuousAction
from gnfactor_ros.core.rejection import Rejected
from gnfactor_ros.core.rotation import quaternion_multiply
from gnfactor_ros.model.checkpoint import save_checkpoint
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.policy import GNFactorPolicy
from gnfactor_ros.paths import share_dir
from gnfactor_ros.sim.cell import SimCell
from gnfactor_ros.training.eval_report import (EpisodeRecord, EvalResults, FORCED_CONTACT_M,
                                               write_report)
from gnfactor_ros.training.evaluate import (BagExpertPredictor, CheckpointPolicy,
                                            DoNothingPolicy, episode_seed, episode_step_limit,
                                            evaluate,
                                            first_step_misses, offline_metrics,
                                            ScriptedExpertPolicy)

BAG = share_dir('bags') / 'push_button_v00_s0000'


@pytest.fixture(scope='module')
def cell():
    cell = SimCell(render='front')
    yield cell
    cell.close()


@pytest.fixture(scope='module')
def untrained():
    torch.manual_seed(0)
    return CheckpointPolicy(GNFactorPolicy(load_config('cpu')), 'cpu')


@pytest.fixture(scope='module')
def expert_results(cell):
    return evaluate(ScriptedExpertPolicy, tasks=['push_button', 'stack_blocks'],
                    episodes_per_task=2, seeds=(0,), variants=('train', 'distractor'),
                    max_steps=12, progress=False, cell=cell)


def test_episode_seeds_never_reuse_training_layouts():
    seeds = {episode_seed(s, e) for s in range(3) for e in range(25)}
    assert len(seeds) == 75 and min(seeds) >= 1000
    with pytest.raises(ValueError, match='episode'):
        episode_seed(0, 1000)


def test_scripted_expert_scores_its_known_success_rate(expert_results):
    records = expert_results.records
    assert len(records) == 2 * 2 * 2
    assert all(r.success and r.refusals == 0 for r in records), records
    assert {r.episode_seed for r in records} == {episode_seed(0, 0), episode_seed(0, 1)}
    # Success is checked every step: push_button is done before its last (retreat) keyframe.
    assert all(r.steps <= {'push_button': 4, 'stack_blocks': 8}[r.task] for r in records)
    rows = {(r.variant, r.task): r for r in expert_results.summary()}
    assert rows[('distractor', 'push_button')].mean == 1.0
    assert rows[('train', 'all')].episodes == 4


def test_do_nothing_scores_zero(cell):
    # Both experts take 4 keyframes, so each episode gets ceil(1.25 x 4) = 5 > max_steps steps.
    results = evaluate(DoNothingPolicy, tasks=['push_button', 'open_drawer'],
                       episodes_per_task=2, seeds=(0,), max_steps=3, progress=False, cell=cell)
    assert [r.success for r in results.records] == [False] * 4
    assert all(r.steps == 5 and r.refusals == 0 for r in results.records)
    assert all(row.mean == 0.0 for row in results.summary())


def test_an_episode_gets_the_steps_its_expert_needs(cell):
    # 'stack 3 red blocks' (variation 6) takes the expert 16 keyframes: a flat 10 made it
    # impossible; the limit is ceil(1.25 x 16) = 20.
    assert [episode_step_limit(10, n) for n in (0, 8, 9, 16)] == [10, 10, 12, 20]
    results = evaluate(ScriptedExpertPolicy, tasks=['stack_blocks'], episodes_per_task=1,
                       seeds=(0,), max_steps=10, progress=False, cell=cell,
                       variations={'stack_blocks': [6]})
    record, = results.records
    # Success is checked after every step: the stack stands before the last retreat.
    assert record.variation == 6 and record.success and 10 < record.steps <= 16, record
    flat = evaluate(ScriptedExpertPolicy, tasks=['stack_blocks'], episodes_per_task=1,
                    seeds=(0,), max_steps=10, progress=False, cell=cell,
                    variations={'stack_blocks': [6]}, steps_per_expert_keyframe=0)
    assert not flat.records[0].success and flat.records[0].steps == 10
    with pytest.raises(ValueError, match='max_steps=0'):
        episode_step_limit(0, 4)
    # The commands' defaults are the library's.
    from gnfactor_ros.bench.learning import LearningBenchConfig
    from gnfactor_ros.training.evaluate import STEPS_PER_EXPERT_KEYFRAME
    assert LearningBenchConfig().steps_per_expert_keyframe == STEPS_PER_EXPERT_KEYFRAME
    parser = argparse.ArgumentParser()
    eval_cli.add_arguments(parser)
    assert parser.parse_args(['--checkpoint', 'x.pt']).steps_per_expert_keyframe == \
        STEPS_PER_EXPERT_KEYFRAME


class _Unreachable:
    """Always asks for a pose far outside the arm's reach: every step is refused."""

    def reset(self, instruction):
        self.instruction = instruction

    def act(self, observation, step):
        return ContinuousAction(np.array([3.0, 0.0, 0.5]), np.array([1.0, 0, 0, 0]), True,
                                False)


def test_refused_plans_are_wasted_steps(cell):
    results = evaluate(lambda _: _Unreachable(), tasks=['push_button'], episodes_per_task=1,
                       seeds=(0,), max_steps=3, progress=False, cell=cell,
                       steps_per_expert_keyframe=0)
    record = results.records[0]
    assert (record.success, record.steps, record.refusals) == (False, 3, 3)
    assert all(reason for reason in record.refusal_reasons)


class _RefusesEveryGrid:
    """What CheckpointPolicy does with a grid the policy node would refuse."""

    def reset(self, instruction):
        self.instruction = instruction

    def act(self, observation, step):
        raise Rejected('empty_grid', 'no occupied voxel')


def test_a_refused_grid_is_a_wasted_step_not_a_crash(cell):
    results = evaluate(lambda _: _RefusesEveryGrid(), tasks=['push_button'],
                       episodes_per_task=1, seeds=(0,), max_steps=2, progress=False, cell=cell,
                       steps_per_expert_keyframe=0)
    record = results.records[0]
    assert (record.success, record.steps) == (False, 2)
    assert list(record.refusal_reasons) == ['policy_empty_grid'] * 2


class _ThroughTheCabinet(ScriptedExpertPolicy):
    """open_drawer's expert, after first pushing the hand 15 cm into the cabinet at the handle."""

    def reset(self, instruction):
        super().reset(instruction)
        grasp = self._keyframes[1]
        into = self.cell.physics.data.body('cabinet').xmat.reshape(3, 3)[:, 0]
        self._keyframes.insert(0, ContinuousAction(grasp.position + 0.15 * into,
                                                   grasp.quaternion_xyzw, True, True))


def test_a_success_through_an_object_is_a_forced_failure(cell):
    honest = evaluate(ScriptedExpertPolicy, tasks=['open_drawer'], episodes_per_task=1,
                      seeds=(0,), max_steps=6, progress=False, cell=cell).records[0]
    assert honest.success and not honest.forced
    assert 0.0 < honest.penetration_mm < 1000 * FORCED_CONTACT_M / 2      # fingers on the handle
    forced = evaluate(_ThroughTheCabinet, tasks=['open_drawer'], episodes_per_task=1,
                      seeds=(0,), max_steps=6, progress=False, cell=cell).records[0]
    # The kinematic arm would drag the drawer open from there; the episode ends at that step.
    assert forced.forced and not forced.success and forced.steps == 1
    assert forced.penetration_mm > 1000 * FORCED_CONTACT_M
    row = {r.task: r for r in EvalResults((honest, forced)).summary()}['open_drawer']
    assert row.forced == 1 and row.mean == 0.5


def test_untrained_checkpoint_policy_runs_episodes_end_to_end(cell, untrained):
    results = evaluate(lambda _: untrained, tasks=['push_button'], episodes_per_task=2,
                       seeds=(0,), max_steps=2, progress=False, cell=cell,
                       steps_per_expert_keyframe=0)
    assert len(results.records) == 2
    for record in results.records:
        assert 1 <= record.steps <= 2 and record.refusals <= record.steps
        assert record.refusals == len(record.refusal_reasons)
        assert record.success or record.steps == 2


def test_checkpoint_file_acts_like_the_policy_it_saved(tmp_path, untrained):
    path = save_checkpoint(tmp_path / 'ckpt.pt', untrained.policy, step=7)
    loaded = CheckpointPolicy(path, 'cpu')
    assert 'step 7' in loaded.described
    a = offline_metrics(untrained, [BAG], progress=False)
    b = offline_metrics(loaded, [BAG], progress=False)
    assert a['all'] == b['all'] and a['all']['answered'] == 4


def test_report_files(tmp_path, expert_results):
    paths = write_report(expert_results, tmp_path / 'eval', title='expert')
    text = paths['md'].read_text()
    assert '| task | train | distractor |' in text
    assert '| push_button | 100.0 ± 0.0 | 100.0 ± 0.0 |' in text
    assert '| refusals | forced |' in text and '| train | all | 4 | 100 | ' in text
    png = paths['png'].read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 10_000
    data = yaml.safe_load(paths['yaml'].read_text())
    assert len(data['episodes']) == 8 and len(data['summary']) == 2 * 3
    assert json.loads(paths['json'].read_text())['summary'][0]['mean'] == 1.0


class _Perturbed(BagExpertPredictor):
    """The expert's keyframes 5 cm off along x, turned 20 degrees about z, gripper flipped."""

    def predict(self, query):
        k = super().predict(query)
        turn = np.array([0.0, 0.0, np.sin(np.radians(10)), np.cos(np.radians(10))])
        return ContinuousAction(k.position + [0.05, 0, 0],
                                quaternion_multiply(turn, k.quaternion_xyzw),
                                not k.gripper_open, k.ignore_collision)


def test_offline_metrics_of_the_expert_are_exact_and_of_a_perturbed_answer_worse():
    good = offline_metrics(BagExpertPredictor(), [BAG], progress=False)['all']
    assert good['answered'] == good['expected'] == 4
    assert good['translation_cm_mean'] < 0.5
    assert good['rotation_accuracy'] == 1.0 and good['gripper_accuracy'] == 1.0
    assert good['first_keyframe_miss_3cm'] == good['later_keyframe_miss_3cm'] == 0.0
    bad = offline_metrics(_Perturbed(), [BAG], progress=False)['all']
    assert 4.5 < bad['translation_cm_median'] < 5.5
    assert bad['first_keyframe_miss_3cm'] == bad['later_keyframe_miss_3cm'] == 1.0   # 5 cm
    split = first_step_misses([(0, 4.0), (0, 1.0), (1, 0.5), (2, 3.5), (3, 0.2), (4, 0.1)])
    assert split == {'first_keyframe_miss_3cm': 0.5, 'later_keyframe_miss_3cm': 0.25}
    assert bad['rotation_accuracy'] == 0.0 and bad['gripper_accuracy'] == 0.0


class _HalfTurned(BagExpertPredictor):
    """The expert's keyframes turned half a turn about the gripper's own z (fingers swapped)."""

    def predict(self, query):
        k = super().predict(query)
        return ContinuousAction(k.position, quaternion_multiply(k.quaternion_xyzw,
                                                                np.array([0.0, 0.0, 1.0, 0.0])),
                                k.gripper_open, k.ignore_collision)


def test_rotation_within_10deg_half_turn_forgives_only_the_fingers_swapping():
    half = offline_metrics(_HalfTurned(), [BAG], progress=False)['all']
    assert half['rotation_within_10deg'] == 0.0                  # 180 degrees off
    assert half['rotation_within_10deg_half_turn'] == 1.0        # the same grasp
    assert half['translation_within_1cm'] == 1.0
    turned = offline_metrics(_Perturbed(), [BAG], progress=False)['all']   # 20 deg about z
    assert turned['rotation_within_10deg'] == turned['rotation_within_10deg_half_turn'] == 0.0


def _records(task, variant, rates):
    """Two episodes per seed with the given success rate (0, 0.5 or 1) per seed."""
    out = []
    for seed, rate in enumerate(rates):
        for e in range(2):
            out.append(EpisodeRecord(task, 0, variant, seed, episode_seed(seed, e),
                                     e < 2 * rate, 3, 0))
    return out


def test_mean_and_std_over_seeds_on_hand_made_results():
    results = EvalResults(tuple(_records('a', 'train', [1.0, 0.5, 0.0])
                                + _records('b', 'train', [1.0, 1.0, 1.0])
                                + _records('a', 'larger', [0.0, 0.0, 0.5])))
    rows = {(r.variant, r.task): r for r in results.summary()}
    a = rows[('train', 'a')]
    assert a.per_seed == {0: 1.0, 1: 0.5, 2: 0.0}
    assert a.mean == pytest.approx(0.5) and a.std == pytest.approx(np.sqrt(1 / 6))
    assert rows[('train', 'b')].std == 0.0
    # 'all': the task mean within each seed (1, 0.75, 0.5), then mean and std over seeds.
    assert rows[('train', 'all')].mean == pytest.approx(0.75)
    assert rows[('train', 'all')].std == pytest.approx(np.std([1.0, 0.75, 0.5]))
    assert rows[('larger', 'a')].mean == pytest.approx(1 / 6)
    assert ('larger', 'b') not in rows


def test_cli_expert_with_offline_metrics(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    eval_cli.add_arguments(parser)
    args = parser.parse_args(['--expert', '--tasks', 'push_button', '--episodes', '1',
                              '--seeds', '0', '--bags', str(BAG), '--out', str(tmp_path),
                              '--demo-variations', str(BAG.parent), '--no-progress'])
    assert eval_cli.run(args) == 0
    text = (tmp_path / 'results.md').read_text()
    assert '| push_button | 100.0 ± 0.0 |' in text and 'Offline keyframe metrics' in text
    assert (tmp_path / 'success.png').stat().st_size > 10_000
    out = capsys.readouterr().out
    assert 'scripted expert' in out and "'push_button': [0, 1, 2]" in out


def test_paired_comparison_counts_the_discordant_episodes_and_tests_them():
    from gnfactor_ros.training.eval_compare import (mcnemar_exact_p, paired_comparison,
                                                    paired_markdown)
    first = EvalResults(tuple(_records('a', 'train', [0.5, 0.5, 0.0])
                              + _records('b', 'train', [1.0, 1.0, 1.0])))
    flipped = [dataclasses.replace(r, success=not r.success) if r.task == 'a' else r
               for r in first.records]
    second = EvalResults(tuple(flipped))
    rows = {(r.variant, r.task): r for r in paired_comparison(first, second)}
    a = rows[('train', 'a')]
    assert (a.episodes, a.first_successes, a.second_successes) == (6, 2, 4)
    assert (a.only_first, a.only_second) == (2, 4)
    assert a.p_value == pytest.approx(2 * (1 + 6 + 15) / 64)              # binomial(6, 0.5)
    assert rows[('train', 'b')].only_first == rows[('train', 'b')].only_second == 0
    assert rows[('train', 'b')].p_value == 1.0 and rows[('train', 'all')].episodes == 12
    assert mcnemar_exact_p(0, 10) == pytest.approx(2 / 1024)
    table = paired_markdown(list(rows.values()), 'old', 'new')
    assert '| train | a | 6 | 2 | 4 | 2 | 4 | 0.688 |' in table and '**all**' in table
    with pytest.raises(ValueError, match='different episodes: 2 only in the first'):
        paired_comparison(first, EvalResults(second.records[2:]))


def test_cli_against_an_earlier_evaluation_appends_the_paired_table(tmp_path):
    parser = argparse.ArgumentParser()
    eval_cli.add_arguments(parser)
    common = ['--tasks', 'push_button', '--episodes', '2', '--seeds', '0', '--max-steps', '6',
              '--no-progress']
    assert eval_cli.run(parser.parse_args(['--expert', *common,
                                           '--out', str(tmp_path / 'expert')])) == 0
    assert eval_cli.run(parser.parse_args(['--do-nothing', *common, '--against',
                                           str(tmp_path / 'expert'),
                                           '--out', str(tmp_path / 'idle')])) == 0
    text = (tmp_path / 'idle' / 'results.md').read_text()
    assert f'## Paired against {tmp_path / "expert"}' in text
    assert '| train | push_button | 2 | 2 | 0 | 2 | 0 | 0.500 |' in text
    with pytest.raises(FileNotFoundError, match='no .*results.json'):
        eval_cli.run(parser.parse_args(['--do-nothing', *common, '--against',
                                        str(tmp_path / 'none'), '--out', str(tmp_path / 'x')]))


def test_demo_variations_reads_the_shipped_bags_metadata(tmp_path):
    from gnfactor_ros.training.evaluate import demo_variations
    bags = sorted(p for p in share_dir('bags').iterdir() if p.is_dir())
    got = demo_variations(bags)
    # Each bag's /sim/episode record names its task and variation; the shipped bags are named
    # task_vNN_sSEED after them, so the names are an independent reference.
    want: dict[str, set[int]] = {}
    for bag in bags:
        task, variation = bag.name.rsplit('_v', 1)
        want.setdefault(task, set()).add(int(variation.split('_')[0]))
    assert got == {task: sorted(v) for task, v in want.items()}
    # A bag that is not a `gnfactor sim record` demo (no custom_data) is named.
    import shutil
    import yaml
    plain = tmp_path / 'plain'
    shutil.copytree(bags[0], plain)
    meta = yaml.safe_load((plain / 'metadata.yaml').read_text())
    meta['rosbag2_bagfile_information'].pop('custom_data')
    (plain / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    with pytest.raises(ValueError, match=f'bag {plain}: no /sim/episode record'):
        demo_variations([plain])
