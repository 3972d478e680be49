"""Probe: an rclpy node spinning in a background thread, for tests and benchmarks.

It publishes and records rosbags message objects over raw CDR, exactly like the suite's nodes,
on its own rclpy context (so a test or a benchmark can hold one next to anything else).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from gnfactor_ros.data import messages
from gnfactor_ros.ros.node import message_class


class Probe:
    """An rclpy node in a background thread: publish(topic, msg) and received[topic] lists."""

    def __init__(self, name: str = 'probe') -> None:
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
            msg = messages.deserialize(raw, msgtype)
            with self._lock:
                store.append((time.monotonic(), msg))
        self.node.create_subscription(message_class(msgtype), topic, on_raw, qos,
                                      raw=True)
        return store

    def publisher(self, topic: str, msgtype: str, qos: object) -> Callable[[object], None]:
        """publish(msg) for rosbags message objects; publish.publisher is the rclpy one (to
        wait for matched subscriptions before publishing a volatile message)."""
        pub = self.node.create_publisher(message_class(msgtype), topic, qos)

        def publish(msg: object) -> None:
            pub.publish(messages.serialize(msg))
        publish.publisher = pub
        return publish

    def messages(self, topic: str) -> list:
        with self._lock:
            return [m for _, m in self.received.get(topic, [])]

    def now_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    def close(self) -> None:
        self._executor.shutdown()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)
