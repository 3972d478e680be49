"""bag_play: `ros2 bag play` for rosbag2 mcap bags (one, a .mcap, or a folder of episodes).

Thin over gnfactor_ros.suite.bag_play_plan (plan, restamp, schedule) and suite.bag_player
(the loop). Every topic gets a publisher with the QoS offered in the bag's metadata, so latched
topics (/instruction, /calibration) are transient local again, and publishes the bag's CDR
bytes (never deserialized). The Player runs on a worker thread while the main thread spins:
sleeping to each message's due time and reading the mcap never delay the executor
(diagnostics, shutdown), and rclpy publishers are thread safe.

With wait_for_subscribers, playback starts once each of those topics has a subscriber (the
policy subscribes /instruction once its model is loaded), then start_delay_s.

A bad bag in a folder (data.bag_check.BadBag) is logged with its reason, counted (bags_bad in
/diagnostics) and skipped; the rest play. A bad bag given alone cannot start the node.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback

from rclpy.duration import Duration
from rclpy.qos import ReliabilityPolicy

from gnfactor_ros.data import messages
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.node import message_class, run_node, StartupError, SuiteNode
from gnfactor_ros.suite.bag_play_plan import BagPlayConfig, plan_playback
from gnfactor_ros.suite.bag_player import Player
from gnfactor_ros.data.protocol import BAG_PLAY_STATUS
from gnfactor_ros.suite.waiting import SubscriberWait

ACK_TIMEOUT_S = 2.0


class BagPlay(SuiteNode):
    def __init__(self) -> None:
        super().__init__('bag_play', BagPlayConfig)
        try:
            plan = plan_playback(self.config)
        except (ValueError, FileNotFoundError) as error:
            raise StartupError(str(error)) from None
        self._outputs = {}
        for topic, spec in plan.outputs.items():
            try:
                msg_class = message_class(spec.msgtype)
            except (ImportError, AttributeError, ValueError):
                raise StartupError(f'topic {spec.name}: message type {spec.msgtype} is not '
                                   f'installed (exclude it with exclude_topics)') from None
            self._outputs[topic] = self.create_publisher(msg_class, topic,
                                                         qos.from_bag(spec.qos))
        self._status = self.raw_publisher(BAG_PLAY_STATUS, messages.STRING, qos.LATCHED)
        for bad in plan.bad:
            self.get_logger().error(f'skipping {bad}')
            self.health.count('bags_bad')
        c = self.config
        subscribers = SubscriberWait(
            c.wait_for_subscribers, lambda t: (self._status.publisher if t == BAG_PLAY_STATUS
                                               else self._outputs[t]).get_subscription_count(),
            time.monotonic(), timeout_s=c.ready_timeout_s) if c.wait_for_subscribers else None
        self.player = Player(c, plan, self._publish, status=self._status,
                             health=self.health, wall_ns=self.now_ns,
                             report=self.get_logger().error, subscribers=subscribers,
                             say=self.get_logger().info)
        self._thread = threading.Thread(target=self._play, name='bag_play', daemon=True)
        self._thread.start()
        self.get_logger().info(
            f'playing {len(plan.bags)} bag(s) from {plan.bags[0].path}'
            + (f' ({len(plan.bad)} bad skipped)' if plan.bad else '')
            + f': {len(plan.sources)} topics at rate {self.config.rate}, '
            f'restamp={self.config.restamp}, loop={self.config.loop}')

    def _publish(self, topic: str, raw: bytes) -> None:
        self._outputs[topic].publish(raw)

    def _play(self) -> None:
        try:
            finished = self.player.run()
        except Exception:                      # noqa: BLE001 - an unreadable bag ends the run
            self.get_logger().error(f'playback failed: {traceback.format_exc()}')
            self.health.fault = 'playback failed'
            self.request_exit(1)
            return
        if not finished:
            return
        # Let reliable subscribers acknowledge the last messages (and the done status) before
        # the process, and with it the publishers' history, goes away.
        for publisher in [*self._outputs.values(), self._status.publisher]:
            if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
        bad = len(self.player.plan.bad) + len(self.player.bad)
        self.get_logger().info(f'done: {self.player.published} messages published'
                               + (f', {bad} bad bag(s) skipped' if bad else ''))
        if self.config.exit_when_done:
            self.request_exit(0)

    def destroy_node(self) -> None:
        self.player.stop()
        self._thread.join(timeout=5.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(BagPlay, args)


if __name__ == '__main__':
    sys.exit(main())
