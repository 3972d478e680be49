"""bag_record: `ros2 bag record` into a new rosbag2 mcap folder (zstd chunks).

Thin over gnfactor_ros.suite.bag_record: contract topics are subscribed at start, others once
the graph shows a publisher (polled every DISCOVERY_PERIOD_S); each message's CDR bytes are
queued as received, with log time = receive time, and written by the Recorder's thread. The
bag is closed in destroy_node, which run_node calls on Ctrl-C, SIGTERM and shutdown alike, so
metadata.yaml is then complete; a SIGKILL skips it, and the chunks the Recorder flushed about
every 0.5 s are read back by `gnfactor bag reindex` (msgs_doc/topics.md, Bags). Messages per
topic are counted on /diagnostics.
"""

from __future__ import annotations

import sys

from gnfactor_ros.data import messages
from gnfactor_ros.data.topics import TopicSpec
from gnfactor_ros.ros import qos
from gnfactor_ros.ros.node import message_class, run_node, StartupError, SuiteNode
from gnfactor_ros.suite.bag_record import (BagRecordConfig, contract_spec, prepare_output,
                                           record_topics, Recorder, subscription_qos)

DISCOVERY_PERIOD_S = 0.2
MATCH_PERIOD_S = 0.25


class BagRecord(SuiteNode):
    # The stop writes the queued backlog and the metadata: a bound that cut it would lose
    # the recording, so it is only a last resort here.
    EXIT_BOUND_S = 300.0

    def __init__(self) -> None:
        super().__init__('bag_record', BagRecordConfig)
        try:
            path = prepare_output(self.config.output)
        except (ValueError, OSError) as error:
            raise StartupError(str(error)) from None
        self.recorder = Recorder(path)
        self._pending: list[str] = []
        self._topic_subscriptions: dict[str, object] = {}
        for topic in record_topics(self.config):
            spec = contract_spec(topic)
            if spec is None:
                self._pending.append(topic)
            else:
                self._subscribe(spec, subscription_qos([spec.qos]))
        self._discovery = (self.create_timer(DISCOVERY_PERIOD_S, self._discover)
                           if self._pending else None)
        self.create_timer(MATCH_PERIOD_S, self._count_matched)
        self.get_logger().info(f'recording into {path}: {len(record_topics(self.config))} '
                               f'topics ({len(self._pending)} waiting for a publisher)')

    def _discover(self) -> None:
        """Subscribe to every pending topic that has publishers now (type and QoS from them)."""
        for topic in list(self._pending):
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            self._pending.remove(topic)
            types = sorted({info.topic_type for info in infos})
            if len(types) > 1:
                self.get_logger().warning(f'{topic}: publishers of {types}; recording {types[0]}')
            if types[0] not in messages.TYPESTORE.types:
                self.reject('unknown_type', f'{topic}: type {types[0]} is not in the Jazzy '
                                            f'typestore; not recorded')
                continue
            offered = [qos.to_bag(info.qos_profile) for info in infos
                       if info.topic_type == types[0]]
            self._subscribe(TopicSpec(topic, types[0], offered[0]), subscription_qos(offered))
        if not self._pending and self._discovery is not None:
            self._discovery.cancel()

    def _count_matched(self) -> None:
        """Gauge on /diagnostics: how many topics have a publisher now (a recording that
        starts before its publishers, as in a test, can wait for this)."""
        self.health.counts['topics_with_publishers'] = sum(
            1 for s in self._topic_subscriptions.values() if s.get_publisher_count() > 0)

    def _subscribe(self, spec: TopicSpec, subscription: object) -> None:
        self.recorder.declare(spec)
        counter = f'recorded.{spec.name}'

        def on_raw(raw: bytes) -> None:
            if self.recorder.offer(spec.name, raw, self.now_ns()):
                self.health.count(counter)
            else:
                self.health.count('messages_dropped')
        self._topic_subscriptions[spec.name] = self.create_subscription(
            message_class(spec.msgtype), spec.name, on_raw, qos.from_bag(subscription), raw=True)

    def destroy_node(self) -> None:
        counts = self.recorder.close()
        self.get_logger().info(f'closed {self.recorder.path}: {sum(counts.values())} messages '
                               f'on {len(counts)} topics')
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(BagRecord, args)


if __name__ == '__main__':
    sys.exit(main())
