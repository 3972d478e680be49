"""The bag_play loop: bags in order, each message at its due time, a status per bag and at the end.

It runs on its own thread (bag_play starts it next to the node's executor): reading and
decompressing the mcap and sleeping until the next message never holds up the executor, and
one thread sleeping to each due time is more precise than re-armed rclpy timers. It publishes
through a `publish(topic, raw)` callback (rclpy publishers are thread safe) and is stopped by
stop(), which also interrupts a sleep. With an injected clock and sleep it runs without ROS.
A bag that turns out bad while playing (a corrupt chunk: data.bag_check.BadBag) is reported,
counted as bags_bad and left; the next bag plays, as plan_playback does with unreadable ones.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from typing import Callable

import yaml

from gnfactor_ros.data import messages
from gnfactor_ros.data.bag_check import BadBag, open_bag, raw_messages
from gnfactor_ros.suite.bag_play_plan import (BagInfo, BagPlayConfig, HEADER_TYPES,
                                              PlayPlan, PlaySchedule, restamp_cdr)
from gnfactor_ros.suite.health import Health
from gnfactor_ros.suite.waiting import SubscriberWait

LOG = logging.getLogger(__name__)
PLAYING, DONE = 'playing', 'done'
POLL_S = 0.05                 # how often the subscriber counts are looked at before playing
STATUS_KEYS = ('state', 'bag', 'index', 'count', 'offset_ns', 'messages', 'bag_start_ns',
               'rate')


def status_message(state: str, bag: str, index: int, count: int, offset_ns: int,
                   published: int, bag_start_ns: int = 0, rate: float = 1.0) -> object:
    """The std_msgs/String YAML status of protocol.BAG_PLAY_STATUS (with what maps a bag
    stamp to its restamped one: suite.bag_play_plan.played_stamp)."""
    return messages.string(yaml.safe_dump(
        dict(zip(STATUS_KEYS, (state, bag, index, count, offset_ns, published, bag_start_ns,
                               rate))),
        default_flow_style=True, width=1000, sort_keys=False).strip())


def parse_status(msg: object) -> dict:
    data = yaml.safe_load(msg.data)
    if not isinstance(data, dict) or set(STATUS_KEYS) - set(data):
        raise ValueError(f'bag_play status {msg.data[:80]!r}: expected keys {STATUS_KEYS}')
    return data


class Player:
    """Plays a PlayPlan: run() blocks until the last bag is done (True) or stop() (False)."""

    def __init__(self, config: BagPlayConfig, plan: PlayPlan,
                 publish: Callable[[str, bytes], None], *, status: Callable[[object], None],
                 health: Health, wall_ns: Callable[[], int],
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], bool] | None = None,
                 report: Callable[[str], None] = LOG.error,
                 subscribers: SubscriberWait | None = None,
                 say: Callable[[str], None] = LOG.info) -> None:
        self.config = config
        self.plan = plan
        self.publish = publish
        self.status = status
        self.health = health                  # CPython: single-key updates from this thread
        self.wall_ns = wall_ns
        self.clock = clock
        self._stop = threading.Event()
        self._sleep = sleep or self._stop.wait  # sleep(s) -> True when stopped meanwhile
        self.report = report                  # one line per bag found bad while playing
        self.subscribers = subscribers        # readiness: who must listen before it plays
        self.say = say
        self.published = 0
        self.bad: list[BadBag] = []

    def stop(self) -> None:
        self._stop.set()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def run(self) -> bool:
        config, bags = self.config, self.plan.bags
        if not self._wait_for_subscribers() or self._sleep(config.start_delay_s) \
                or self.stopped:
            return False
        last, offset = bags[-1], 0
        first = True
        while True:
            for index, bag in enumerate(bags):
                if not first and (self._sleep(config.pause_between_bags_s) or self.stopped):
                    return False
                first = False
                offset = self._play(index, bag)
                if offset is None:
                    return False
                last = bag
            if not config.loop:
                break
        self.status(status_message(DONE, str(last.path), len(bags) - 1, len(bags), offset,
                                   self.published))
        return True

    def _wait_for_subscribers(self) -> bool:
        """Until every wait_for_subscribers topic is listened to (or ready_timeout_s); False
        when stopped meanwhile."""
        while self.subscribers is not None:
            go, line = self.subscribers.poll(self.clock())
            if line:
                self.say(line)
            if go:
                self.health.info['waited_for_subscribers_s'] = f'{self.subscribers.waited_s:.1f}'
                return True
            if self._sleep(POLL_S) or self.stopped:
                return False
        return True

    def _play(self, index: int, bag: BagInfo) -> int | None:
        """Play one bag; its restamp offset (0 when it went bad), or None when stopped."""
        try:
            return self._play_bag(index, bag)
        except BadBag as error:
            self.bad.append(error)
            self.health.count('bags_bad')
            self.report(f'{error}: skipped the rest of it, {self.published} messages '
                        f'published so far')
            return 0

    def _play_bag(self, index: int, bag: BagInfo) -> int | None:
        sources = self.plan.sources
        with open_bag(bag.path) as reader:
            connections = [c for c in reader.connections if c.topic in sources]
            items = iter(raw_messages(reader, bag.path, connections) if connections else ())
            first = next(items, None)
            # The clock starts now: opening the bag (about 0.3 s) and its first chunk would
            # otherwise make the first messages late, and they would go out in a burst.
            schedule = PlaySchedule(bag.start_ns, self.config.rate, clock=self.clock)
            offset = self.wall_ns() - bag.start_ns if self.config.restamp else 0
            self.status(status_message(PLAYING, str(bag.path), index, len(self.plan.bags),
                                       offset, self.published, bag.start_ns, self.config.rate))
            for connection, log_time, raw in itertools.chain([first] if first else [], items):
                wait = schedule.wait_s(log_time)
                if (wait > 0 and self._sleep(wait)) or self.stopped:
                    return None
                # Behind schedule: publish anyway (a replay never drops), count how late.
                self.health.latency('lateness', max(0.0, -schedule.wait_s(log_time)))
                if offset and connection.msgtype in HEADER_TYPES:
                    raw = restamp_cdr(raw, offset, bag_start_ns=bag.start_ns,
                                      rate=self.config.rate)
                self.publish(sources[connection.topic], raw)
                self.published += 1
                self.health.count('messages_published')
        self.health.count('bags_played')
        return offset
