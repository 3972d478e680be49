"""The `gnfactor` command: info, demo and bench run end to end; bad input is one clear line."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from gnfactor_ros.cli.main import main
from gnfactor_ros.model.config import load_config
from gnfactor_ros.model.policy import GNFactorPolicy

GNFACTOR = Path(sys.executable).with_name('gnfactor')


def test_info_prints_every_module_with_its_parameter_count(capsys):
    assert main(['info', '--config', 'cpu']) == 0
    out = capsys.readouterr().out
    policy = GNFactorPolicy(load_config('cpu'))
    expected = {'encoder': policy.encoder, 'perceiver': policy.perceiver, 'heads': policy.heads,
                'language voxel query': policy.language_query,
                'language FiLM': policy.language_film, 'neural feature field': policy.renderer}
    for name, module in expected.items():
        count = sum(p.numel() for p in module.parameters())
        assert re.search(rf'^{name}.*\s{count:,}\s', out, re.MULTILINE), (name, count, out)
    # The grid's 10 channels and the instruction's 6 filters of it (encoder.language_query).
    assert '1x16x40x40x40 -> 1x32x40x40x40' in out
    assert re.search(r'^language voxel query .* 1x10x40x40x40, 1x768 -> 1x6x40x40x40', out,
                     re.MULTILINE), out
    total = sum(p.numel() for p in policy.parameters())
    assert re.search(rf'^total\s+{total:,}', out, re.MULTILINE), out
    assert '589 Perceiver tokens' in out


def test_demo_runs_the_main_job_on_the_simulated_cell(tmp_path, capsys):
    assert main(['demo', '--steps', '1', '--out', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    # The shipped bag replays and keyframe discovery finds the expert's steps in it.
    assert re.search(r'replay push_button_v00_s0000: \d+ frames .* finds [1-9]\d* keyframes', out)
    assert 'expert in the simulated cell: 4 keyframes, success True' in out
    assert 'checkpoint package://gnfactor_ros/models/cpu/gnfactor.pt (step ' in out
    assert re.search(r'step 0: \d+ points .* -> keyframe at \[[-\d., ]+\] m', out)
    assert re.search(r'-> (executed|refused \(\w+\))', out)
    assert re.search(r'policy\s+[\d.]+ ms', out)
    figure = tmp_path / 'demo.png'
    assert figure.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_bench_quick_runs_every_group(tmp_path, capsys):
    out_file = tmp_path / 'bench.md'
    assert main(['bench', '--quick', '--configs', 'cpu', '--out', str(out_file)]) == 0
    table = out_file.read_text()
    for group in ('voxelizer', 'attention', 'policy forward', 'training step'):
        assert f'| {group} |' in table, group
    assert 'plain reference' in table and 'einsum attention' in table
    assert 'via the dense grid (previous), interleaved' in table     # the voxelizer node row
    assert "PerAct's algorithm (dense scatter), interleaved" in table  # the peer
    assert 'detailed checks only (previous), interleaved' in table   # the policy input check
    assert 'autograd through 27 slices (previous)' in table          # the Q_trans head row
    assert 'max + spatial softmax + gather as autograd ops (previous)' in table  # read-out
    assert 'cpu bf16 (batch 1, no grad)' in table and 'of the bf16 matmul' in table
    for previous in ('nn.Conv3d (previous)', 'no exp floor (previous)', 'cat, then FiLM',
                     'chunk @ [c, 1] (previous)'):
        assert previous in table, previous                            # the batch-1 kernel rows
    assert re.search(r'\| [\d.]+x \|', table)


def test_bad_config_is_one_clear_line_through_the_console_script():
    env = dict(os.environ)
    result = subprocess.run([str(GNFACTOR), 'info', '--config', 'nope'], capture_output=True,
                            text=True, env=env, timeout=120)
    assert result.returncode == 2
    assert "'nope' not found" in result.stderr and 'Traceback' not in result.stderr


@pytest.mark.parametrize('profile, override, name', [
    ('replay', 'policy.top_kk=5', "'top_kk'"),
    ('sim', 'linear_motion_executor.stale_after_s=.inf', 'stale_after_s=inf'),
])
def test_launch_refuses_a_bad_parameter_in_one_line_before_any_node_starts(
        tmp_path, profile, override, name):
    result = subprocess.run([str(GNFACTOR), 'launch', profile, '--set', override,
                             '--out', str(tmp_path / 'run'), '--timeout', '30'],
                            capture_output=True, text=True, env=dict(os.environ), timeout=180)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and 'Traceback' not in result.stderr, (
        result.stderr)
    assert 'started' not in result.stdout and not (tmp_path / 'run').exists(), result.stdout


def test_torch_threads_sets_the_commands_threads_and_refuses_zero(capsys):
    import torch
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert main(['--torch-threads', '1', 'info', '--config', 'cpu']) == 0
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    with pytest.raises(SystemExit):
        main(['--torch-threads', '0', 'info'])
    assert '--torch-threads 0: expected >= 1' in capsys.readouterr().err


def test_bench_rejects_an_unknown_group(capsys):
    assert main(['bench', 'voxelizr']) == 2
    assert "unknown benchmark group(s) ['voxelizr']" in capsys.readouterr().err
