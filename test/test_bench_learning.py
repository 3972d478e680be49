"""gnfactor bench learning: both trained alike, evaluated on the same episodes, resumable."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from gnfactor_ros.bench.learning import (comparison_markdown, dataset_config, late_mean,
                                         LearningBenchConfig,
                                         ratio_text, record_training_demos, run_learning_bench,
                                         ship)
from gnfactor_ros.cli.main import main
from gnfactor_ros.data.bag_reader import bag_topics
from gnfactor_ros.model.checkpoint import load_checkpoint, read_checkpoint
from gnfactor_ros.paths import share_dir
from gnfactor_ros.training.eval_report import EvalResults

pytestmark = pytest.mark.slow      # minutes on 2 cores

BAGS = ('push_button_v00_s0000', 'push_button_v01_s0001')


@pytest.fixture(scope='module')
def bench(tmp_path_factory):
    """A tiny comparison on two push_button bags, run as a user would: one policy at a time."""
    root = tmp_path_factory.mktemp('learning')
    bags = root / 'bags'
    for name in BAGS:
        shutil.copytree(share_dir('bags') / name, bags / name)
    config = LearningBenchConfig(bags=bags, out=root / 'run', tasks=('push_button',), steps=3,
                                 episodes=2, seeds=(0,), max_steps=2, steps_per_expert_keyframe=0,
                                 progress=False,
                                 generalization=('distractor',), generalization_episodes=1,
                                 curve_every=2, curve_episodes=1)
    partial = run_learning_bench(config, only=('peract',))
    peract_eval = config.out / 'peract' / 'eval' / 'results.json'
    first_eval = peract_eval.stat().st_mtime_ns
    result = run_learning_bench(config)
    return config, partial, result, first_eval, peract_eval


def test_one_policy_alone_writes_no_table(bench):
    config, partial, result, *_ = bench
    assert partial is None
    assert result is not None and result.paths['md'].is_file()


def test_both_trained_alike_and_evaluated_on_the_same_episodes(bench):
    config, _, result, *_ = bench
    gn, pa = result.outcomes['gnfactor'], result.outcomes['peract']
    logs = {name: (config.out / name / 'train_log.csv').read_text().splitlines()
            for name in ('gnfactor', 'peract')}
    assert logs['gnfactor'][-1].startswith('3,') and logs['peract'][-1].startswith('3,')
    assert 'psnr' in logs['gnfactor'][0] and 'psnr' not in logs['peract'][0]   # field off
    episodes = [[(r.task, r.variation, r.variant, r.episode_seed) for r in o.results.records]
                for o in (gn, pa)]
    # 2 train episodes, then 1 generalization episode (distractor) on seed 0.
    assert episodes[0] == episodes[1] and len(episodes[0]) == 3
    assert [e[2] for e in episodes[0]] == ['train', 'train', 'distractor']
    # Held-out bags: recorded from layouts the training bags and the evaluation do not use.
    heldout = sorted(p.name for p in (config.out / 'heldout_bags').iterdir() if p.is_dir())
    assert heldout == ['push_button_v00_s50004']      # variation 0 (in the bags), new layout
    assert gn.offline['all']['answered'] == pa.offline['all']['answered'] > 0


def test_success_against_steps_and_keyframe_metrics(bench):
    config, _, result, *_ = bench
    for name in ('gnfactor', 'peract'):
        curve = result.outcomes[name].curve
        assert [p['step'] for p in curve] == [2, 3]            # every curve_every, and the last
        assert all(p['episodes'] == 1 and 0.0 <= p['success'] <= 1.0 for p in curve)
        offline = result.outcomes[name].offline['all']
        for key in ('translation_voxel_accuracy', 'translation_within_1cm',
                    'rotation_within_10deg', 'rotation_within_10deg_half_turn',
                    'gripper_accuracy_keyframe'):
            assert 0.0 <= offline[key] <= 1.0
    png = result.paths['curve'].read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n'
    text = result.paths['md'].read_text()
    assert '## Success against training steps' in text and '| step 2 | step 3 | best |' in text
    assert '## Variant `distractor`' in text and 'exact voxel' in text
    data = json.loads(result.paths['json'].read_text())
    assert [p['step'] for p in data['policies']['gnfactor']['success_vs_steps']] == [2, 3]


def test_training_demos_are_recorded_once_when_no_bags_are_given(tmp_path):
    config = LearningBenchConfig(out=tmp_path / 'run', tasks=('push_button',),
                                 demos_per_task=1, progress=False)
    folder = record_training_demos(config)
    assert folder == config.out / 'demos' == config.bags
    bags = sorted(p.name for p in folder.iterdir() if p.is_dir())
    assert bags == ['push_button_v00_s0000']
    stamp = (folder / bags[0] / 'metadata.yaml').stat().st_mtime_ns
    assert record_training_demos(config) == folder            # reused, not recorded again
    assert (folder / bags[0] / 'metadata.yaml').stat().st_mtime_ns == stamp
    given = LearningBenchConfig(bags=folder, out=tmp_path / 'other')
    assert record_training_demos(given) == folder


def test_only_the_first_demos_carry_the_orbit_views(tmp_path):
    config = LearningBenchConfig(out=tmp_path / 'run', tasks=('push_button',),
                                 demos_per_task=2, orbit_demos_per_task=1, progress=False)
    folder = record_training_demos(config)
    bags = sorted(p for p in folder.iterdir() if p.is_dir())
    assert [b.name for b in bags] == ['push_button_v00_s0000', 'push_button_v01_s0001']
    orbit = [any(t.startswith('/orbit_') for t in bag_topics(b)) for b in bags]
    assert orbit == [True, False]


def test_the_second_run_reuses_the_finished_stages(bench):
    config, _, result, first_eval, peract_eval = bench
    assert peract_eval.stat().st_mtime_ns == first_eval     # not evaluated again
    saved = EvalResults.from_dict(json.loads(peract_eval.read_text()))
    general = EvalResults.from_dict(json.loads(
        (config.out / 'peract' / 'eval_generalization' / 'results.json').read_text()))
    combined = EvalResults(saved.records + general.records, max_steps=saved.max_steps)
    assert combined == result.outcomes['peract'].results
    assert {r.variant for r in saved.records} == {'train'}
    assert {r.variant for r in general.records} == {'distractor'}


def test_more_generalization_seeds_rerun_only_the_generalization(bench, tmp_path):
    config, _, result, *_ = bench
    wider = dataclasses.replace(config, out=tmp_path / 'run', generalization_seeds=(0, 1))
    shutil.copytree(config.out, wider.out)                  # the module's run stays as it was
    peract_eval = wider.out / 'peract' / 'eval' / 'results.json'
    general_eval = wider.out / 'peract' / 'eval_generalization' / 'results.json'
    first_eval, before = peract_eval.stat().st_mtime_ns, general_eval.stat().st_mtime_ns
    again = run_learning_bench(wider, only=('peract',))
    assert again is None                                    # gnfactor not asked for
    assert peract_eval.stat().st_mtime_ns == first_eval     # the train evaluation is reused
    assert general_eval.stat().st_mtime_ns != before
    records = EvalResults.from_dict(json.loads(general_eval.read_text())).records
    assert sorted(r.seed for r in records) == [0, 1]
    text = comparison_markdown(wider, result.outcomes)
    assert '1 episodes per task and seed, seeds [0, 1].' in text
    with pytest.raises(ValueError, match='generalization_seeds'):
        dataclasses.replace(config, generalization_seeds=())


def test_table_puts_both_side_by_side_with_the_paper_reference(bench):
    config, _, result, *_ = bench
    text = result.paths['md'].read_text()
    assert '| task | PerAct | GNFactor | GNFactor / PerAct |' in text
    assert '| push_button |' in text and '| **all** |' in text
    assert 'PerAct 20.4%, GNFactor 31.7%, 1.55x' in text
    assert text == comparison_markdown(config, result.outcomes)
    png = result.paths['png'].read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 10_000
    data = json.loads(result.paths['json'].read_text())
    assert set(data['policies']) == {'gnfactor', 'peract'} and data['config']['steps'] == 3


def test_ship_writes_deployment_checkpoints_that_act_like_the_trained_ones(bench, tmp_path):
    config, _, result, *_ = bench
    shipped = {p.name: p for p in ship(result, config, tmp_path / 'models')}
    assert {'gnfactor.pt', 'peract.pt', 'gnfactor_train_log.csv', 'gnfactor_curves.png',
            'gnfactor_render.png', 'peract_eval.md', 'results.md',
            'comparison.png'} <= set(shipped)
    for name in ('gnfactor', 'peract'):
        trained, _ = load_checkpoint(result.outcomes[name].checkpoint)
        deployed, info = load_checkpoint(shipped[f'{name}.pt'])
        assert info.step == 3 and info.extra['instructions'] and 'rng' not in info.extra
        assert all(torch.equal(a, b) for a, b in zip(trained.state_dict().values(),
                                                     deployed.state_dict().values()))
        size = shipped[f'{name}.pt'].stat().st_size
        assert size < result.outcomes[name].checkpoint.stat().st_size / 2   # no LAMB moments
        assert read_checkpoint(shipped[f'{name}.pt'])['optimizer'] is None


def test_late_action_loss_averages_the_last_logged_rows(tmp_path):
    log = tmp_path / 'train_log.csv'
    log.write_text('step,loss_action,psnr\n1,9.0,\n2,4.0,10\n3,2.0,11\n')
    assert late_mean(log, 'loss_action', rows=2) == 3.0
    assert late_mean(log, 'psnr', rows=50) == 10.5
    assert np.isnan(late_mean(log, 'loss_recon'))


def test_ratio_text():
    assert ratio_text(31.7, 20.4) == '1.55x'
    assert ratio_text(10.0, 0.0) == 'n/a (PerAct 0%)'
    assert ratio_text(0.0, 0.0) == 'n/a (both 0%)'


def test_bad_settings_are_named(capsys):
    with pytest.raises(ValueError, match='steps=0'):
        LearningBenchConfig(steps=0)
    with pytest.raises(ValueError, match="'fly'"):
        LearningBenchConfig(tasks=('fly',))
    with pytest.raises(ValueError, match="'rainy'"):
        LearningBenchConfig(generalization=('rainy',))
    with pytest.raises(ValueError, match='demos_per_task=-1'):
        LearningBenchConfig(demos_per_task=-1)
    with pytest.raises(ValueError, match='orbit_demos_per_task=3: expected 0..demos_per_task=2'):
        LearningBenchConfig(demos_per_task=2, orbit_demos_per_task=3)
    assert main(['bench', 'learning', 'voxelizer']) == 2
    assert 'runs alone' in capsys.readouterr().err


def test_both_policies_train_on_the_instruction_alternatives_unless_told_not_to(tmp_path):
    # On by default: the shipped models/cpu run (bench/RESULTS.md).
    contrastive = dataset_config(LearningBenchConfig(out=tmp_path))
    plain = dataset_config(LearningBenchConfig(out=tmp_path, instruction_alternatives=False))
    assert not plain.instruction_alternatives and contrastive.instruction_alternatives
    assert contrastive.identity() != plain.identity()          # a cache of its own
