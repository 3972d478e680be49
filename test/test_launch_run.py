"""`gnfactor launch` as a user runs it: the console script, real node processes, real DDS."""

import fcntl
import os
import pty
import re
import signal
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest
import yaml

from ros_probe import private_domain_id

pytestmark = pytest.mark.dds       # starts node processes that talk over DDS

GNFACTOR = str(Path(sys.executable).parent / 'gnfactor')
# The signal tests are about processes, not the model: an untrained policy starts the same
# node whatever the shipped checkpoint's state (it is retrained when the cpu config changes).
UNTRAINED = ('--set', "policy.checkpoint=''")


def _launch(tmp_path, *args):
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / 'log'), PYTHONUNBUFFERED='1')
    return subprocess.Popen([GNFACTOR, 'launch', *args, '--out', str(tmp_path / 'run'),
                             '--domain-id', str(private_domain_id())], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _pids_alive(pids):
    alive = []
    for pid in pids:
        try:
            status = Path(f'/proc/{pid}/status').read_text()
        except OSError:                   # gone (between the listing and the read, too)
            continue
        if 'zombie' not in status.lower():
            alive.append(pid)
    return alive


def _wait_until_ready(readline, lines, nodes=5):
    """Read the launch's output until all `nodes` started and the policy is ready; their pids.

    The policy loads the shipped checkpoint and MiniLM: on a loaded machine that can take
    longer than any fixed sleep, so wait for its line.
    """
    pids = []
    deadline = time.monotonic() + 120
    while len(pids) < nodes and time.monotonic() < deadline:
        line = readline()
        lines.append(line)
        if '[launch] started' in line:
            pids.append(int(line.rsplit('pid ', 1)[1].rstrip(')\n')))
    assert len(pids) == nodes, ''.join(lines)
    while time.monotonic() < deadline + 60 and not any('policy ready' in x for x in lines):
        line = readline()
        if not line:
            break
        lines.append(line)
    assert any('policy ready' in x for x in lines), ''.join(lines)[-4000:]
    time.sleep(1.0)
    assert len(_pids_alive(pids)) == nodes, ''.join(lines)
    return pids


def _wait_gone(pids, timeout_s):
    deadline = time.monotonic() + timeout_s
    while _pids_alive(pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    return _pids_alive(pids)


def _kill_leftovers(pids):
    """A failed test must not leave nodes running on the machine."""
    for pid in _pids_alive(pids):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_replay_of_one_bag_ends_by_itself_with_a_summary(tmp_path):
    # Half speed: on a loaded 2-core machine the policy's answer can take a second,
    # and the demo's last step starts 0.5 s before the bag ends (msgs_doc/protocol.md).
    # No start delay to guess: bag_play plays once the policy (model loaded) and camera_ingest
    # subscribe (the profile's wait_for_subscribers).
    launch = _launch(tmp_path, 'replay', '--bag', 'push_button_v00_s0000', '--set',
                     'suite_monitor.finish_grace_s=2', '--set', 'bag_play.rate=0.5')
    output = launch.communicate(timeout=240)[0]
    assert launch.returncode == 0, output[-4000:]
    assert 'every subscriber is there after' in output, output[-4000:]
    # ... suite_monitor too, once it read the demos' keyframes (else early steps go unasked).
    assert re.search(r'every subscriber is there after .*/bag_play/status\)', output)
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


def _wait_for_lines(readline, lines, wanted, timeout_s=60):
    """Read on until every text of `wanted` is in some line (or the time is up)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not all(any(w in x for x in lines) for w in wanted):
        line = readline()
        if not line:
            break
        lines.append(line)
    return [w for w in wanted if not any(w in x for x in lines)]


def test_ctrl_c_stops_every_node_cleanly(tmp_path):
    launch = _launch(tmp_path, 'real')
    lines = []
    pids = _wait_until_ready(launch.stdout.readline, lines)
    # No camera driver, no arm driver: the nodes say what they wait for instead of sitting
    # silent (first after 5 s, then throttled).
    missing = _wait_for_lines(launch.stdout.readline, lines, [
        "waiting for camera 'front' colour on /front/color/image_raw",
        'waiting for joint states on /xarm/joint_states', 'an instruction on /instruction'])
    assert not missing, (missing, ''.join(lines)[-4000:])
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


def test_sigterm_stops_every_node_cleanly(tmp_path):
    # `kill PID`, systemd or a supervisor: the launcher alone gets it, not its process group.
    launch = _launch(tmp_path, 'real', *UNTRAINED)
    lines, pids = [], []
    try:
        pids = _wait_until_ready(launch.stdout.readline, lines)
        launch.send_signal(signal.SIGTERM)
        try:
            output = ''.join(lines) + launch.communicate(timeout=60)[0]
        except subprocess.TimeoutExpired:
            pytest.fail(f'launch did not stop within 60 s of SIGTERM:\n{"".join(lines)}')
        assert launch.returncode == 128 + signal.SIGTERM, output[-3000:]
        assert 'SIGTERM received: stopping all nodes' in output, output[-3000:]
        assert _pids_alive(pids) == [], output[-3000:]
        assert 'Traceback' not in output.split('SIGTERM received')[0], output[-3000:]
    finally:
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGKILL)
        _kill_leftovers(pids)


def test_closing_the_terminal_stops_every_node(tmp_path):
    """The launcher in a real terminal (a pty it controls); closing the terminal hangs it up:
    the kernel sends SIGHUP to the launcher (the nodes run in their own sessions) and every
    later write to the terminal fails with EIO, so the stop must not depend on printing."""
    master, slave = pty.openpty()
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / 'log'), PYTHONUNBUFFERED='1')
    launch = subprocess.Popen(
        [GNFACTOR, 'launch', 'real', *UNTRAINED, '--out', str(tmp_path / 'run'), '--domain-id',
         str(private_domain_id())], env=env, stdin=slave, stdout=slave, stderr=slave,
        start_new_session=True,            # a session leader that takes the pty as its tty
        preexec_fn=lambda: fcntl.ioctl(0, termios.TIOCSCTTY, 0))
    os.close(slave)
    terminal = os.fdopen(master, 'r', errors='replace')

    def readline():
        try:
            return terminal.readline()
        except OSError:                    # EIO: the launcher has closed its side
            return ''
    lines, pids = [], []
    try:
        pids = _wait_until_ready(readline, lines)
        terminal.close()                    # the terminal window is closed
        try:
            launch.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail(f'launch did not stop within 60 s of the hang-up:\n{"".join(lines)}')
        assert launch.returncode == 128 + signal.SIGHUP, ''.join(lines)[-3000:]
        assert _pids_alive(pids) == [], ''.join(lines)[-3000:]
    finally:
        if not terminal.closed:
            terminal.close()
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGKILL)
        _kill_leftovers(pids)


def test_a_killed_launcher_leaves_no_node_running(tmp_path):
    # SIGKILL cannot be handled: the kernel's parent-death signal stops each node instead.
    launch = _launch(tmp_path, 'real', *UNTRAINED)
    lines, pids = [], []
    try:
        pids = _wait_until_ready(launch.stdout.readline, lines)
        launch.kill()
        launch.wait(timeout=30)
        left = _wait_gone(pids, 60)         # generous: SIGTERM, then a clean rclpy shutdown
        assert left == [], f'nodes {left} outlived the launcher:\n{"".join(lines)[-3000:]}'
    finally:
        _kill_leftovers(pids)


def test_sim_profile_closes_the_loop_and_scores_an_episode(tmp_path):
    launch = _launch(tmp_path, 'sim', '--set', 'xarm7_sim.tasks=[push_button]',
                     '--set', 'linear_motion_executor.max_steps=2')
    output = launch.communicate(timeout=240)[0]
    assert launch.returncode == 0, output[-4000:]
    assert 'xarm7_sim finished (exit code 0)' in output
    # The episode began once the policy, the executor and camera_ingest listened.
    assert 'every subscriber is there after' in output, output[-4000:]
    summary = yaml.safe_load((tmp_path / 'run' / 'summary.yaml').read_text())
    assert summary['episodes'] == 1 and 'push_button' in summary['per_task_success']
    assert output.count('all episodes done') == 1, output[-4000:]
    assert output.count('episode 0 push_button v0 seed 0: success') == 1, output[-4000:]
    assert summary['keyframes'] >= 2
    assert sum(summary['motion'].get(s, 0) for s in ('done', 'refused', 'stopped')) == 2
