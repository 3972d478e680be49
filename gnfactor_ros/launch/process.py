"""One node as a child process: its command line, its environment, its prefixed output.

The ROS wheels' .pth bootstrap sets LD_LIBRARY_PATH and re-execs Python, so a child gets a
copy of the parent's environment (REFERENCE 8), plus ROS_DOMAIN_ID, ROS_LOG_DIR (rclpy.init
fails without HOME otherwise) and AMENT_PREFIX_PATH (ament_index needs the venv prefix).

A node never outlives the process that started it: each child asks the kernel for SIGTERM
when its parent dies (prctl PR_SET_PDEATHSIG), so a launcher killed with SIGKILL (or crashed)
does not leave an executor driving the arm. The setting survives the bootstrap's execve (same
pid, not set-uid) and SIGTERM is what run_node turns into a clean shutdown (and what kills a
node that has not reached rclpy.init yet).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, TextIO

PR_SET_PDEATHSIG = 1                    # <linux/prctl.h>
PARENT_DEATH_SIGNAL = signal.SIGTERM


def _libc_prctl() -> Callable[..., int] | None:
    """libc's prctl, looked up once here: the child between fork and exec must not load it."""
    if not sys.platform.startswith('linux'):
        return None
    try:
        prctl = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.restype = ctypes.c_int
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                      ctypes.c_ulong]
    return prctl


_PRCTL = _libc_prctl()


def die_with_parent(parent_pid: int) -> Callable[[], None] | None:
    """A preexec_fn that makes the child get PARENT_DEATH_SIGNAL when `parent_pid` dies.

    It runs in the forked child before exec, where the parent's other threads (the output
    pumps) may hold locks: it only calls the prctl resolved at import and os functions. A
    parent that died between fork and prctl would never signal: the child checks and exits.
    None where prctl does not exist (not Linux): nodes then rely on the launcher's stop.
    """
    prctl = _PRCTL
    if prctl is None:
        return None

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(PARENT_DEATH_SIGNAL), 0, 0, 0)
        if os.getppid() != parent_pid:
            os._exit(1)
    return preexec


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
    """`python -P -m gnfactor_ros.nodes.<node> --ros-args ...` (what `ros2 run` would start).

    -P (safe path): `python -m` puts the current directory first on sys.path, so a
    `gnfactor_ros/` folder there (a checkout, a copy, a stray one) would run instead of the
    installed package. -P leaves the current directory off and keeps PYTHONPATH (a colcon
    install's prefix), unlike -I. The wheels' bootstrap re-execs with sys.orig_argv, -P
    included.
    """
    if node not in NODES:
        raise ValueError(f'node {node!r}: expected one of {NODES}')
    command = [sys.executable, '-P', '-m', f'gnfactor_ros.nodes.{node}', '--ros-args']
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
        # start_new_session: the terminal's Ctrl-C / hang-up reach the launcher only, which
        # stops the nodes in order. The kernel's parent-death signal covers a launcher that
        # cannot (SIGKILL). NOTE: it fires when the THREAD that forked exits, so start nodes
        # from a thread that lives as long as they should (the launcher's main thread).
        self.process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True, bufsize=1,
                                        start_new_session=True,
                                        preexec_fn=die_with_parent(os.getpid()))
        self._reader = threading.Thread(target=self._pump, daemon=True)
        self._reader.start()

    def _pump(self) -> None:
        for line in self.process.stdout:
            line = line.rstrip('\n')
            self.lines.append(line)
            if self._sink is not None:
                try:
                    print(f'[{self.label}] {line}', file=self._sink, flush=True)
                except (OSError, ValueError):
                    # The terminal hung up (EIO after SIGHUP) or the sink was closed: keep
                    # draining the pipe, else the node blocks on a full pipe while stopping.
                    self._sink = None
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
