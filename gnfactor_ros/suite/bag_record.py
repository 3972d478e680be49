"""bag_record's logic: `ros2 bag record` into a new rosbag2 mcap folder, without rclpy.

Types and QoS, the simplest approach that misses nothing (no `types` parameter to keep aligned
with `topics`): a topic of the cell contract (data/topics.py: robot, language, calibration,
and every camera's /<camera>/... topics) has a known type and offered QoS, so it is subscribed
at start-up, before any publisher exists, and its first messages are recorded. Any other topic
is looked up in the ROS graph (the node polls until a publisher appears) and subscribed with a
QoS every publisher is compatible with (subscription_qos), as `ros2 bag record` does.

Writing happens on a writer thread (Recorder): the subscription callbacks only enqueue the raw
CDR bytes with their receive time, so zstd chunk compression never stalls the executor (a
stalled best-effort reader drops camera frames), and a Ctrl-C landing in a callback can never
interrupt a half-written chunk. close() drains the queue and writes a complete metadata.yaml.

A killed recorder (SIGKILL, the OOM killer) runs no close(): the writer thread therefore
flushes the open chunk to the file every FLUSH_PERIOD_S, busy or idle, and such a bag loses
at most about the last FLUSH_PERIOD_S (plus what was still queued) once `gnfactor bag reindex`
has rebuilt its index and metadata.yaml.
"""

from __future__ import annotations

import collections
import logging
import queue
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosReliability

from gnfactor_ros.data.bag_writer import BagWriter
from gnfactor_ros.data.topics import camera_topics, cell_topics, TopicSpec
from gnfactor_ros.suite.bag_play_plan import check_topic
from gnfactor_ros.core.params import param

logger = logging.getLogger(__name__)
CELL_CAMERAS = ('front', 'left', 'right')
RECORD_DEPTH = 100          # subscription history: a burst waits here instead of being dropped
QUEUE_LIMIT = 1000          # messages waiting for the writer thread before new ones are dropped
FLUSH_PERIOD_S = 0.5        # a chunk reaches the file at least this often (what a crash loses)
_CAMERA_TOPIC = re.compile(r'^/([A-Za-z_]\w*)/(color|aligned_depth_to_color|segmentation)/')


@dataclass(frozen=True)
class BagRecordConfig:
    output: str = param('new rosbag2 folder to write (an existing non-empty one is refused)')
    topics: tuple[str, ...] = param('absolute topic names to record')
    all_cell_topics: bool = param('also record the cell contract: robot, language, calibration '
                                  'and the front/left/right camera topics')

    def __post_init__(self) -> None:
        if not self.output.strip():
            raise ValueError("bag_record output='': expected a folder path")
        if not self.topics and not self.all_cell_topics:
            raise ValueError('bag_record topics=[] and all_cell_topics=false: expected topics '
                             'to record')
        for topic in self.topics:
            if not topic.startswith('/'):
                raise ValueError(f'bag_record topics: {topic!r} is not absolute (expected /...)')
            check_topic(topic, 'bag_record topics')


def cell_specs(cameras: tuple[str, ...] = CELL_CAMERAS) -> list[TopicSpec]:
    """The contract's topics of a cell with these cameras (depth and segmentation included:
    a topic nobody publishes costs nothing and does not appear in the bag)."""
    specs = list(cell_topics())
    for camera in cameras:
        specs += camera_topics(camera, depth=True, segmentation=True)
    return specs


def contract_spec(topic: str) -> TopicSpec | None:
    """The contract's type and QoS of a topic, None for a topic outside the contract."""
    match = _CAMERA_TOPIC.match(topic)
    specs = camera_topics(match.group(1), depth=True, segmentation=True) if match else []
    return next((s for s in [*cell_topics(), *specs] if s.name == topic), None)


def record_topics(config: BagRecordConfig) -> list[str]:
    """Topics to record, the contract's first, without duplicates."""
    names = [s.name for s in cell_specs()] if config.all_cell_topics else []
    return list(dict.fromkeys([*names, *config.topics]))


def subscription_qos(offered: list[Qos], depth: int = RECORD_DEPTH) -> Qos:
    """A subscription QoS every offering publisher matches: reliable only when all offer
    reliable, transient local (late-joiner history: latched topics) only when all do."""
    if not offered:
        raise ValueError('subscription_qos: expected at least one offered QoS')
    reliable = all(q.reliability == QosReliability.RELIABLE for q in offered)
    latched = all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    return offered[0]._replace(      # Qos is a NamedTuple
        history=QosHistory.KEEP_LAST, depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE)


def prepare_output(output: str, cwd: Path | None = None) -> Path:
    """The bag folder to create: new, or an empty folder (removed, the writer creates it)."""
    path = Path(output).expanduser()
    path = path if path.is_absolute() else (cwd or Path.cwd()) / path
    if path.exists():
        if not path.is_dir() or any(path.iterdir()):
            raise ValueError(f'bag_record output {path}: exists and is not an empty folder '
                             f'(expected a new folder; bags are never overwritten)')
        path.rmdir()
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


class Recorder:
    """A rosbag2 writer fed from any thread: offer() never blocks, a writer thread writes."""

    def __init__(self, path: Path, *, queue_limit: int = QUEUE_LIMIT) -> None:
        self.path = Path(path)
        self._writer = BagWriter(self.path)
        self._specs: dict[str, TopicSpec] = {}
        self._queue: queue.Queue = queue.Queue(maxsize=queue_limit)
        self.counts: collections.Counter[str] = collections.Counter()   # written per topic
        self.failures = 0
        self._closed = False
        self._thread = threading.Thread(target=self._write_loop, name='bag_record_writer',
                                        daemon=True)
        self._thread.start()

    def declare(self, spec: TopicSpec) -> None:
        """The type and offered QoS of a topic; its connection is added at its first message,
        so the bag lists only topics that were recorded."""
        self._specs[spec.name] = spec

    def offer(self, topic: str, raw: bytes, log_time_ns: int) -> bool:
        """Queue one message of a declared topic; False (dropped) when the writer is behind."""
        if self._closed or topic not in self._specs:
            return False
        try:
            self._queue.put_nowait((topic, raw, log_time_ns))
        except queue.Full:
            return False
        return True

    def _write_loop(self) -> None:
        declared: set[str] = set()
        flushed_at = time.monotonic()
        while True:
            try:
                # The timeout wakes an idle writer, so the last burst is flushed too.
                item = self._queue.get(timeout=FLUSH_PERIOD_S)
            except queue.Empty:
                item = ()
            if item is None:
                return                    # close() writes the rest and the summary
            if item:
                self._write(item, declared)
            if time.monotonic() - flushed_at >= FLUSH_PERIOD_S:
                self._flush()
                flushed_at = time.monotonic()

    def _write(self, item: tuple[str, bytes, int], declared: set[str]) -> None:
        topic, raw, log_time_ns = item
        try:
            if topic not in declared:
                self._writer.add_topic(self._specs[topic])
                declared.add(topic)
            self._writer.write_raw(topic, raw, log_time_ns)
            self.counts[topic] += 1
        except Exception:                 # noqa: BLE001 - keep draining; close() reports it
            self.failures += 1
            logger.exception('bag_record: cannot write a message of %s', topic)

    def _flush(self) -> None:
        try:
            self._writer.flush()
        except Exception:                 # noqa: BLE001 - a full disk: keep recording
            self.failures += 1
            logger.exception('bag_record: cannot flush %s', self.path)

    def close(self) -> dict[str, int]:
        """Write what is queued, then the metadata; the messages written per topic."""
        if not self._closed:
            self._closed = True
            self._queue.put(None)         # after everything already queued
            self._thread.join()
            self._writer.close()
        return dict(self.counts)
