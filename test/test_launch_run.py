"""`gnfactor launch` as a user runs it: the console script, real node processes, real DDS."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from ros_probe import private_domain_id

GNFACTOR = str(Path(sys.executable).parent / 'gnfactor')


def _launch(tmp_path, *args):
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / 'log'), PYTHONUNBUFFERED='1')
    return subprocess.Popen([GNFACTOR, 'launch', *args, '--out', str(tmp_path / 'run'),
                             '--domain-id', str(private_domain_id())], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _pids_alive(pids):
    return [pid for pid in pids if os.path.exists(f'/proc/{pid}') and
            'zombie' not in open(f'/proc/{pid}/status').read().lower()]


def test_replay_of_one_bag_ends_by_itself_with_a_summary(tmp_path):
    # Half speed: on a loaded 2-core machine the policy's answer can take a second,
    # and the demo's last step starts 0.5 s before the bag ends (msgs_doc/protocol.md).
    launch = _launch(tmp_path, 'replay', '--bag', 'push_button_v00_s0000', '--set',
                     'bag_play.start_delay_s=4.0', '--set', 'suite_monitor.finish_grace_s=2',
                     '--set', 'bag_play.rate=0.5')
    output = launch.communicate(timeout=240)[0]
    assert launch.returncode == 0, output[-4000:]
    assert 'suite_monitor finished (exit code 0)' in output
    assert 'model: checkpoint package://gnfactor_ros/models/cpu/gnfactor.pt' in output
    summary = yaml.safe_load((tmp_path / 'run' / 'summary.yaml').read_text())
    assert summary['replay']['steps_expected'] == 4
    assert summary['replay']['steps_answered'] == 4, output[-4000:]
    assert summary['end_to_end_ms']['median'] > 0
    assert {'camera_ingest.deproject', 'voxelizer.voxelize', 'policy.predict'} <= set(
        summary['stages_ms'])
    assert (tmp_path / 'run' / 'summary.png').stat().st_size > 10_000
    for node in ('camera_ingest', 'voxelizer', 'policy', 'bag_play', 'suite_monitor'):
        assert f'[{node}]' in output                       # prefixed output of every node


def test_a_node_that_dies_is_reported_and_stops_the_run(tmp_path):
    launch = _launch(tmp_path, 'real', '--checkpoint', str(tmp_path / 'missing.pt'))
    output = launch.communicate(timeout=120)[0]
    assert launch.returncode == 1, output[-3000:]
    assert 'policy died (exit code 1): stopping all nodes' in output
    assert 'missing.pt' in output


def test_ctrl_c_stops_every_node_cleanly(tmp_path):
    launch = _launch(tmp_path, 'real')
    lines, pids = [], []
    deadline = time.monotonic() + 60
    while len(pids) < 5 and time.monotonic() < deadline:
        line = launch.stdout.readline()
        lines.append(line)
        if '[launch] started' in line:
            pids.append(int(line.rsplit('pid ', 1)[1].rstrip(')\n')))
    assert len(pids) == 5, ''.join(lines)
    # Ctrl-C once the policy is up (it loads the shipped checkpoint and MiniLM; on a loaded
    # machine that can take longer than a fixed sleep).
    while time.monotonic() < deadline + 60 and not any('policy ready' in x for x in lines):
        lines.append(launch.stdout.readline())
    time.sleep(1.0)
    assert len(_pids_alive(pids)) == 5, ''.join(lines)
    os.killpg(launch.pid, signal.SIGINT)                 # Ctrl-C in the terminal
    try:
        output = ''.join(lines) + launch.communicate(timeout=60)[0]
    except subprocess.TimeoutExpired as timeout:
        os.killpg(launch.pid, signal.SIGKILL)
        tail = timeout.output or ''
        tail = tail.decode(errors='replace') if isinstance(tail, bytes) else tail
        seen = ''.join(lines) + tail
        pytest.fail(f'launch did not stop within 60 s of Ctrl-C:\n{seen[-6000:]}')
    assert launch.returncode == 130, output[-3000:]
    assert 'interrupted (Ctrl-C): stopping all nodes' in output
    assert _pids_alive(pids) == [], output[-3000:]
    assert 'Traceback' not in output.split('interrupted (Ctrl-C)')[0], output[-3000:]


def test_sim_profile_closes_the_loop_and_scores_an_episode(tmp_path):
    launch = _launch(tmp_path, 'sim', '--set', 'xarm7_sim.tasks=[push_button]',
                     '--set', 'xarm7_sim.max_steps=2', '--set', 'policy.seed=2')
    output = launch.communicate(timeout=240)[0]
    assert launch.returncode == 0, output[-4000:]
    assert 'xarm7_sim finished (exit code 0)' in output
    summary = yaml.safe_load((tmp_path / 'run' / 'summary.yaml').read_text())
    assert summary['episodes'] == 1 and 'push_button' in summary['per_task_success']
    assert summary['keyframes'] >= 2
    assert sum(summary['motion'].get(s, 0) for s in ('done', 'refused', 'stopped')) == 2
