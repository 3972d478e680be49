"""Run a profile: every node as its own process, output prefixed, a dead node reported, and
a clean stop of all on Ctrl-C or when the profile's `until` node has finished.

What `ros2 launch` would do, here without launch/launch_ros (not available as wheels): each
node runs `python -m gnfactor_ros.nodes.<node> --ros-args --params-file config/<node>.yaml -p
...` (what `ros2 run` starts after colcon build), on one ROS_DOMAIN_ID.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from gnfactor_ros.launch.process import node_command, NodeProcess, ros_environment, stop_all
from gnfactor_ros.launch.profiles import Profile
from gnfactor_ros.paths import config_dir


@dataclass(frozen=True)
class LaunchResult:
    exit_code: int                      # 0 ok, 1 a node failed, 130 interrupted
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
        print(f'[launch] {text}', file=self.out, flush=True)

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
        except KeyboardInterrupt:
            code, reason = 130, 'interrupted (Ctrl-C)'
        self._say(f'{reason}: stopping all nodes')
        return LaunchResult(code, self.stop(), reason)

    def stop(self) -> dict[str, int]:
        """SIGINT to every node at once, then SIGTERM and SIGKILL to all still running; codes.

        The escalation runs over all nodes together, so Ctrl-C takes at most one SIGINT wait
        plus the two short ones however many nodes hang (not that sum per node).
        """
        stop_all(list(self.processes.values()))
        codes = {node: process.stop() for node, process in reversed(self.processes.items())}
        for node, rc in codes.items():
            if rc not in (0, -2, 130):
                self._say(f'{node} exit code {rc}')
        return codes
