"""Run a profile: every node as its own process, output prefixed, a dead node reported, and
a clean stop of all on Ctrl-C, SIGTERM, SIGHUP (the terminal closed) or when the profile's
`until` node has finished. A launcher killed with SIGKILL cannot stop anything: its nodes get
SIGTERM from the kernel instead (launch.process, PR_SET_PDEATHSIG).

What `ros2 launch` would do, here without launch/launch_ros (not available as wheels): each
node runs `python -P -m gnfactor_ros.nodes.<node> --ros-args --params-file config/<node>.yaml -p
...` (what `ros2 run` starts after colcon build), on one ROS_DOMAIN_ID.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from gnfactor_ros.launch.process import node_command, NodeProcess, ros_environment, stop_all
from gnfactor_ros.launch.profiles import Profile
from gnfactor_ros.paths import config_dir


# What a shell, systemd or a closing terminal sends to end a program; Ctrl-C (SIGINT) is
# Python's KeyboardInterrupt already.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class StopSignal(Exception):
    """SIGTERM or SIGHUP reached the launcher: stop every node, as Ctrl-C does."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def _raise_stop(signum: int, frame: object) -> None:
    # Ignore the next ones first: a second signal raised while the handler of the first runs
    # (or inside the stop's escalation) would abandon the nodes half stopped.
    for sig in (signal.SIGINT, *STOP_SIGNALS):
        signal.signal(sig, signal.SIG_IGN)
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise StopSignal(signum)


def handle_stop_signals() -> None:
    """Ctrl-C raises KeyboardInterrupt, SIGTERM and SIGHUP raise StopSignal (main thread).

    By default SIGTERM and SIGHUP kill the launcher on the spot, and the nodes (own sessions,
    so a closing terminal's hang-up does not reach them) would keep running: the executor
    driving the arm. SIGINT is taken explicitly too: Python leaves it ignored when the parent
    ignored it (nohup, some CI runners, a test process), and Ctrl-C must still stop the run.
    """
    for sig in (signal.SIGINT, *STOP_SIGNALS):
        signal.signal(sig, _raise_stop)


@dataclass(frozen=True)
class LaunchResult:
    exit_code: int                      # 0 ok, 1 a node failed, 130 Ctrl-C, 128 + n signal n
    exit_codes: dict[str, int]          # every node's own exit code
    reason: str


class Launcher:
    def __init__(self, profile: Profile, *, domain_id: int, log_dir: Path,
                 out: TextIO = sys.stdout) -> None:
        self.profile = profile
        self.domain_id = domain_id
        self.log_dir = Path(log_dir)
        self.out = out
        self.processes: dict[str, NodeProcess] = {}

    def _say(self, text: str) -> None:
        try:
            print(f'[launch] {text}', file=self.out, flush=True)
        except (OSError, ValueError):
            pass        # the terminal hung up (EIO): stopping the nodes matters more than this

    def run(self, *, timeout_s: float | None = None) -> LaunchResult:
        """start() then supervise(); a Ctrl-C or stop signal during start-up stops the nodes
        started so far (supervise handles those that come later)."""
        try:
            self.start()
        except (KeyboardInterrupt, StopSignal) as stop:
            code, reason = _interrupted(stop)
            self._say(f'{reason} while starting: stopping all nodes')
            return LaunchResult(code, self.stop(), reason)
        return self.supervise(timeout_s=timeout_s)

    def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        env = ros_environment(self.domain_id, self.log_dir)
        for node, params in self.profile.nodes.items():
            command = node_command(node, params=params,
                                   params_file=config_dir() / f'{node}.yaml')
            self.processes[node] = NodeProcess(node, command, env, sink=self.out)
            self._say(f'started {node} (pid {self.processes[node].pid})')

    def supervise(self, *, timeout_s: float | None = None) -> LaunchResult:
        """Wait for the `until` node (or Ctrl-C / a failing node / timeout), then stop all."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        finished: set[str] = set()
        code, reason = 0, ''
        try:
            while True:
                for node, process in self.processes.items():
                    rc = process.poll()
                    if rc is None or node in finished:
                        continue
                    finished.add(node)
                    if node == self.profile.until:
                        code = 0 if rc == 0 else 1
                        reason = f'{node} finished (exit code {rc})'
                    elif rc != 0:
                        code, reason = 1, f'{node} died (exit code {rc})'
                    else:
                        self._say(f'{node} exited (exit code 0)')
                        continue
                    break
                if reason:
                    break
                if deadline is not None and time.monotonic() > deadline:
                    code, reason = 1, f'timed out after {timeout_s} s'
                    break
                time.sleep(0.1)
        except (KeyboardInterrupt, StopSignal) as stop:
            code, reason = _interrupted(stop)
        self._say(f'{reason}: stopping all nodes')
        return LaunchResult(code, self.stop(), reason)

    def stop(self) -> dict[str, int]:
        """SIGINT to every node at once, then SIGTERM and SIGKILL to all still running; codes.

        The escalation runs over all nodes together, so Ctrl-C takes at most one SIGINT wait
        plus the two short ones however many nodes hang (not that sum per node). A second
        Ctrl-C / SIGTERM / SIGHUP meanwhile is ignored: raised inside the escalation it would
        abandon the nodes half stopped.
        """
        with _signals_ignored():
            stop_all(list(self.processes.values()))
            codes = {node: process.stop()
                     for node, process in reversed(self.processes.items())}
        for node, rc in codes.items():
            if rc not in (0, -2, 130):
                self._say(f'{node} exit code {rc}')
        return codes


def _interrupted(stop: BaseException) -> tuple[int, str]:
    """(exit code, reason) of a Ctrl-C or a stop signal: 130 and 128 + n, as a shell reports."""
    if isinstance(stop, StopSignal):
        return 128 + stop.signum, f'{signal.Signals(stop.signum).name} received'
    return 130, 'interrupted (Ctrl-C)'


class _signals_ignored:
    """Ignore SIGINT, SIGTERM and SIGHUP inside the block (main thread only), then restore."""

    SIGNALS = (signal.SIGINT, *STOP_SIGNALS)

    def __enter__(self) -> None:
        self._saved = {}
        if threading.current_thread() is threading.main_thread():
            self._saved = {sig: signal.signal(sig, signal.SIG_IGN) for sig in self.SIGNALS}

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
