"""Ctrl-C and SIGTERM stop a node cleanly, however soon after its start they come.

Before StopSignals, a Ctrl-C right at a node's start-up line killed it by the signal (exit -2,
no clean-up) in 5 of 10 starts on this machine: rclpy's handler let a KeyboardInterrupt surface
where nothing caught it. These tests send the signal at the earliest moment a user can.
"""

import os
import signal
import subprocess
import sys

import pytest

from gnfactor_ros.launch.process import node_command, ros_environment
from gnfactor_ros.ros.stop_signals import StopSignals
from ros_probe import private_domain_id

READY = 'kinematic stand-in at home'          # xarm7_sim's start-up line (no scene)


def test_the_first_signal_only_asks_and_the_second_interrupts():
    before = signal.getsignal(signal.SIGINT)
    stop = StopSignals()
    stop.install()
    try:
        os.kill(os.getpid(), signal.SIGINT)     # handled before os.kill returns to Python
        assert stop.requested and stop.received == ['SIGINT']
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
        assert stop.received == ['SIGINT', 'SIGTERM']
    finally:
        stop.restore()
    assert signal.getsignal(signal.SIGINT) is before                  # restored as found


def test_ignore_survives_a_pending_second_signal():
    stop = StopSignals()
    stop.install()
    try:
        os.kill(os.getpid(), signal.SIGINT)
        stop.ignore()
        os.kill(os.getpid(), signal.SIGINT)     # ignored: nothing raised, nothing recorded
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert stop.received == ['SIGINT']
    finally:
        stop.restore()


def _stop_at_start_up(env, sig):
    process = subprocess.Popen(node_command('xarm7_sim'), env=env, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               start_new_session=True)
    lines = []
    try:
        for line in process.stdout:
            lines.append(line)
            if READY in line:
                os.killpg(process.pid, sig)         # at once: the moment that used to race
                break
        lines.append(process.communicate(timeout=120)[0])
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode, ''.join(lines)


@pytest.mark.dds
@pytest.mark.parametrize('sig', [signal.SIGINT] * 4 + [signal.SIGTERM] * 2)
def test_a_node_stopped_right_at_its_start_up_line_exits_cleanly(tmp_path, sig):
    env = ros_environment(private_domain_id(), tmp_path)
    code, output = _stop_at_start_up(env, sig)
    assert READY in output, output[-2000:]
    assert code == 0, f'exit {code} after {sig.name}:\n{output[-2000:]}'
    assert f'stopping on {sig.name}' in output, output[-2000:]


STUCK_NODE = '''
import sys, time
from gnfactor_ros.nodes.camera_ingest import CameraIngestNode
from gnfactor_ros.ros.node import run_node

class StuckCleanUp(CameraIngestNode):
    EXIT_BOUND_S = 3.0

    def destroy_node(self):
        print('clean-up stuck', flush=True)
        time.sleep(600)

sys.exit(run_node(StuckCleanUp, sys.argv[1:]))
'''


def test_a_node_whose_clean_up_hangs_still_ends_within_its_exit_bound(tmp_path):
    """A stopped node must not linger (a launcher killed with SIGKILL relies on it): past
    EXIT_BOUND_S the kernel's SIGALRM ends the process wherever its exit hangs."""
    env = ros_environment(private_domain_id(), tmp_path)
    node = subprocess.Popen([sys.executable, '-c', STUCK_NODE, '--ros-args'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        for line in node.stdout:
            lines.append(line)
            if 'camera_ingest]: camera' in line:       # its start-up line: spinning
                break
        node.send_signal(signal.SIGTERM)
        output = ''.join(lines) + node.communicate(timeout=60)[0]
    finally:
        if node.poll() is None:
            node.kill()
    assert node.returncode == -signal.SIGALRM, output[-2000:]
    assert 'stopping on SIGTERM' in output and 'clean-up stuck' in output, output[-2000:]
