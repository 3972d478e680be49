"""One node as a child process: its command line, its environment, its prefixed output.

The ROS wheels' .pth bootstrap sets LD_LIBRARY_PATH and re-execs Python, so a child gets a
copy of the parent's environment (REFERENCE 8), plus ROS_DOMAIN_ID, ROS_LOG_DIR (rclpy.init
fails without HOME otherwise) and AMENT_PREFIX_PATH (ament_index needs the venv prefix).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, TextIO

NODES = ('camera_ingest', 'voxelizer', 'policy', 'linear_motion_executor', 'xarm7_sim',
         'bag_play', 'bag_record', 'suite_monitor')


def _param_text(value: Any) -> str:
    """A `-p name:=value` value (YAML): strings quoted so '', 'true' or '1' stay strings."""
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_param_text(v) for v in value) + ']'
    return str(value)


def node_command(node: str, *, params: dict[str, Any] | None = None,
                 params_file: Path | None = None, name: str | None = None,
                 remaps: dict[str, str] | None = None) -> list[str]:
    """`python -m gnfactor_ros.nodes.<node> --ros-args ...` (what `ros2 run` would start)."""
    if node not in NODES:
        raise ValueError(f'node {node!r}: expected one of {NODES}')
    command = [sys.executable, '-m', f'gnfactor_ros.nodes.{node}', '--ros-args']
    if name:
        command += ['-r', f'__node:={name}']
    if params_file is not None:
        command += ['--params-file', str(params_file)]
    for key, value in (params or {}).items():
        command += ['-p', f'{key}:={_param_text(value)}']
    for source, target in (remaps or {}).items():
        command += ['-r', f'{source}:={target}']
    return command


def ros_environment(domain_id: int, log_dir: Path, **extra: str) -> dict[str, str]:
    """A copy of this process's environment for a node on ROS_DOMAIN_ID `domain_id`."""
    if not 0 <= domain_id <= 232:
        raise ValueError(f'ROS_DOMAIN_ID {domain_id}: expected 0..232 (Fast DDS port range)')
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_LOG_DIR'] = str(log_dir)
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    env.update(extra)
    return env


class NodeProcess:
    """A started node: output lines go to `sink` prefixed with [label] and are kept."""

    def __init__(self, label: str, command: list[str], env: dict[str, str], *,
                 sink: TextIO | None = None,
                 on_line: Callable[[str, str], None] | None = None) -> None:
        self.label = label
        self.command = command
        self.lines: list[str] = []
        self._sink = sink
        self._on_line = on_line
        self.process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True, bufsize=1,
                                        start_new_session=True)
        self._reader = threading.Thread(target=self._pump, daemon=True)
        self._reader.start()

    def _pump(self) -> None:
        for line in self.process.stdout:
            line = line.rstrip('\n')
            self.lines.append(line)
            if self._sink is not None:
                print(f'[{self.label}] {line}', file=self._sink, flush=True)
            if self._on_line is not None:
                self._on_line(self.label, line)

    @property
    def pid(self) -> int:
        return self.process.pid

    def poll(self) -> int | None:
        return self.process.poll()

    def output(self) -> str:
        return '\n'.join(self.lines)

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGINT (the node shuts down cleanly), then SIGTERM, then SIGKILL; the exit code."""
        stop_all([self], sigint_wait_s=timeout_s)
        self.process.wait()
        self._reader.join(timeout=2.0)
        return self.process.returncode


def stop_all(processes: list[NodeProcess], *, sigint_wait_s: float = 10.0) -> None:
    """SIGINT, then SIGTERM (3 s), then SIGKILL (3 s) to those still running: each signal goes
    to all of them at once and they are awaited under one deadline."""
    for sig, wait in ((signal.SIGINT, sigint_wait_s), (signal.SIGTERM, 3.0),
                      (signal.SIGKILL, 3.0)):
        running = [p for p in processes if p.poll() is None]
        if not running:
            return
        for process in running:
            process.process.send_signal(sig)
        deadline = time.monotonic() + wait
        for process in running:
            try:
                process.process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
