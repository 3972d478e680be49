"""Installed code runs: a `gnfactor_ros/` folder in the current directory is never imported.

`python -m pkg.module` puts the current directory first on sys.path, so a node started that way
from a checkout copy (or any folder holding a `gnfactor_ros/`) would run that code instead of
the installed package. Every test here runs from a directory whose `gnfactor_ros/__init__.py`
raises on import: a node that imported it would die with BOGUS in its output.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from gnfactor_ros.launch.process import node_command, ros_environment
from ros_probe import private_domain_id

pytestmark = pytest.mark.dds       # starts node processes that talk over DDS

BIN = Path(sys.executable).parent
BOGUS = 'bogus gnfactor_ros imported from the current directory'
READY = 'kinematic stand-in at home'          # xarm7_sim's start-up line (no scene)


def _stray_checkout(tmp_path: Path) -> Path:
    cwd = tmp_path / 'cwd'
    (cwd / 'gnfactor_ros' / 'nodes').mkdir(parents=True)
    for init in (cwd / 'gnfactor_ros' / '__init__.py',
                 cwd / 'gnfactor_ros' / 'nodes' / '__init__.py'):
        init.write_text(f'raise ImportError({BOGUS!r})\n')
    return cwd


def _run_until(command, cwd, env, text, timeout_s=120.0):
    """Start `command` in `cwd`, read until a line holds `text`, Ctrl-C it; (code, output)."""
    process = subprocess.Popen(command, cwd=cwd, env=env, text=True, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, start_new_session=True)
    lines = []
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            line = process.stdout.readline()
            if not line:
                break                                   # exited (e.g. the bogus import)
            lines.append(line)
            if text in line:
                os.killpg(process.pid, signal.SIGINT)
                break
        lines.append(process.communicate(timeout=60)[0])
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode, ''.join(lines)


def test_the_stray_package_would_shadow_a_plain_python_m(tmp_path):
    # The hazard itself: without -P the current directory's package wins.
    cwd = _stray_checkout(tmp_path)
    result = subprocess.run([sys.executable, '-m', 'gnfactor_ros.nodes.xarm7_sim', '--help'],
                            cwd=cwd, env=dict(os.environ), capture_output=True, text=True,
                            timeout=120)
    assert BOGUS in result.stderr


def test_a_node_started_as_the_launcher_starts_it_runs_the_installed_package(tmp_path):
    cwd = _stray_checkout(tmp_path)
    command = node_command('xarm7_sim')
    assert '-P' in command[1:command.index('-m')]
    env = ros_environment(private_domain_id(), tmp_path / 'log')
    code, output = _run_until(command, cwd, env, READY)
    assert BOGUS not in output, output[-3000:]
    assert READY in output and code == 0, output[-3000:]


def test_the_launcher_run_from_a_stray_checkout_starts_the_installed_nodes(tmp_path):
    cwd = _stray_checkout(tmp_path)
    profile = tmp_path / 'standin.yaml'
    profile.write_text(yaml.safe_dump({'description': 'the stand-in alone', 'until': '',
                                       'nodes': {'xarm7_sim': {}}}))
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / 'log'), PYTHONUNBUFFERED='1')
    code, output = _run_until(
        [str(BIN / 'gnfactor'), 'launch', str(profile), '--out', str(tmp_path / 'run'),
         '--domain-id', str(private_domain_id())], cwd, env, READY)
    assert BOGUS not in output, output[-3000:]
    assert '[xarm7_sim] ' in output and READY in output, output[-3000:]
    assert code == 130 and 'interrupted (Ctrl-C): stopping all nodes' in output, output[-3000:]


def test_a_node_executable_run_from_a_stray_checkout_runs_the_installed_package(tmp_path):
    # The console script (`ros2 run gnfactor_ros xarm7_sim` on a colcon install).
    cwd = _stray_checkout(tmp_path)
    env = ros_environment(private_domain_id(), tmp_path / 'log')
    code, output = _run_until([str(BIN / 'xarm7_sim')], cwd, env, READY)
    assert BOGUS not in output, output[-3000:]
    assert READY in output and code == 0, output[-3000:]
