"""Test helpers for real DDS: a private ROS_DOMAIN_ID, node processes, and an rclpy probe.

Every integration test gets its own domain (other processes on the machine may use 0), starts
real node processes (gnfactor_ros.launch.process, what the launcher uses) and talks to them
through a Probe: an rclpy node spinning in a background thread that publishes and records
rosbags message objects over raw CDR, exactly like the suite's nodes.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from pathlib import Path
from typing import Callable

from gnfactor_ros.launch.process import node_command, NodeProcess, ros_environment

_COUNTER = itertools.count()


def private_domain_id() -> int:
    """A domain id unlikely to be shared with a concurrently running test process."""
    return 1 + (os.getpid() * 31 + next(_COUNTER) * 7) % 230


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


class Probe:
    """An rclpy node in a background thread: publish(topic, msg) and received[topic] lists."""

    def __init__(self, name: str = 'probe') -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from gnfactor_ros.data import messages
        from gnfactor_ros.ros.node import message_class
        self._messages = messages
        self._message_class = message_class
        self._context = rclpy.context.Context()
        rclpy.init(context=self._context)
        self.node = Node(name, context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._publishers: dict[str, object] = {}
        self.received: dict[str, list[tuple[float, object]]] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self._executor.spin()
        except Exception:             # noqa: BLE001 - the executor shut down under us
            pass

    def subscribe(self, topic: str, msgtype: str, qos: object) -> list:
        """Record every message of topic as (receive time.monotonic(), rosbags message)."""
        store = self.received.setdefault(topic, [])

        def on_raw(raw: bytes) -> None:
            msg = self._messages.deserialize(raw, msgtype)
            with self._lock:
                store.append((time.monotonic(), msg))
        self.node.create_subscription(self._message_class(msgtype), topic, on_raw, qos,
                                      raw=True)
        return store

    def publisher(self, topic: str, msgtype: str, qos: object) -> Callable[[object], None]:
        pub = self.node.create_publisher(self._message_class(msgtype), topic, qos)
        return lambda msg: pub.publish(self._messages.serialize(msg))

    def messages(self, topic: str) -> list:
        with self._lock:
            return [m for _, m in self.received.get(topic, [])]

    def now_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    def close(self) -> None:
        import rclpy
        self._executor.shutdown()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)
