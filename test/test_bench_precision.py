"""`gnfactor bench precision` on synthetic steps: counts, flips and margins add up."""

import torch

from gnfactor_ros.bench.precision import (agreement, agreement_table, FIELDS, flips_table,
                                          speed, speed_table, StepInput, top2_margin, VARIANTS)
from gnfactor_ros.model.batch import BatchKey, random_batch
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.policy import GNFactorPolicy


def test_top2_margin_is_absolute_and_relative_to_the_larger_q():
    gap, relative = top2_margin(torch.tensor([1.0, 10.0, 9.9]))
    assert abs(gap - 0.1) < 1e-5 and abs(relative - 0.01) < 1e-6


def test_agreement_counts_match_the_listed_flips():
    config = load_config('cpu')
    torch.manual_seed(0)
    policy = GNFactorPolicy(config).eval()
    batch = random_batch(config, 3, torch.device('cpu'))
    steps = [StepInput('synthetic', i, batch[BatchKey.GRID][i], batch[BatchKey.PROPRIO][i],
                       batch[BatchKey.LANG_TOKENS][i], batch[BatchKey.LANG_MASK][i])
             for i in range(3)]
    results = agreement(policy, steps, VARIANTS, name='random', progress=False)
    assert [r.variant for r in results] == list(VARIANTS)
    for result in results:
        assert result.steps == 3 and 0 <= result.near_tie_steps <= 3
        for field in FIELDS:
            flipped = {f.step for f in result.flips if f.field == field}
            assert result.equal[field] == 3 - len(flipped), field
        assert all(f.margin >= 0 and f.relative_margin >= 0 for f in result.flips)
        # Only a rotation/gripper/collision flip on a step whose voxel flipped can follow it.
        voxel_flips = {f.step for f in result.flips if f.field == 'translation'}
        assert all(f.own or f.step in voxel_flips for f in result.flips)
    assert '| random | bf16 | 3 |' in agreement_table(results)
    assert flips_table(results).startswith(('| checkpoint', 'no disagreements'))


def test_speed_rows_time_fp32_and_every_variant():
    rows = speed(('cpu',), (1,), repeats=1, slow_repeats=1)
    assert len(rows) == 1 and set(rows[0].timings) == {'fp32', *VARIANTS}
    assert '| cpu | 1 | 1 |' in speed_table(rows)
