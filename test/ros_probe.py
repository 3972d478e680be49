"""Test helpers for real DDS: a private ROS_DOMAIN_ID, node processes, and an rclpy probe.

Every integration test gets its own domain (other processes on the machine may use 0), starts
real node processes (gnfactor_ros.launch.process, what the launcher uses) and talks to them
through a Probe: an rclpy node spinning in a background thread that publishes and records
rosbags message objects over raw CDR, exactly like the suite's nodes.
"""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path
from typing import Callable

from gnfactor_ros.ros.probe import Probe  # noqa: F401 - re-exported for the tests

from gnfactor_ros.launch.process import node_command, NodeProcess, ros_environment

_COUNTER = itertools.count()


def private_domain_id() -> int:
    """A domain id unlikely to be shared with a concurrently running test process.

    Under pytest-xdist (setup.cfg runs the suite on 2 workers) each worker draws from its own
    slice of 1..230, so two workers' tests never share a domain; within a slice the pid and a
    counter spread consecutive tests and other test runs.
    """
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    workers = max(1, int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1')))
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    size = 230 // workers
    return 1 + (index % workers) * size + (os.getpid() * 31 + next(_COUNTER) * 7) % size


def use_domain(domain_id: int, log_dir: Path) -> None:
    """Point this (test) process's rclpy at the domain: call before rclpy.init()."""
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    os.environ['ROS_LOG_DIR'] = str(log_dir)


def start_node(node: str, domain_id: int, log_dir: Path, **params: object) -> NodeProcess:
    return NodeProcess(node, node_command(node, params=params),
                       ros_environment(domain_id, log_dir))


def wait_for(condition: Callable[[], object], timeout_s: float, what: str,
             processes: tuple[NodeProcess, ...] = ()) -> object:
    """Poll until condition() is truthy; on timeout fail with what and the nodes' output."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        for p in processes:
            if p.poll() is not None:
                raise AssertionError(f'{p.label} exited with {p.poll()} while waiting for '
                                     f'{what}:\n{p.output()[-3000:]}')
        time.sleep(0.02)
    logs = '\n'.join(f'--- {p.label}\n{p.output()[-3000:]}' for p in processes)
    raise AssertionError(f'timed out after {timeout_s} s waiting for {what}\n{logs}')
