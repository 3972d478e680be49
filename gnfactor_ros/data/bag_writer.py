"""Write rosbag2 bags (metadata.yaml + one .mcap file) with rosbags, without rclpy.

The bag is what `ros2 bag record -s mcap` writes: rosbag2 metadata version 9, CDR messages, the
ros2msg schemas of the Jazzy typestore, the offered QoS of each topic (so a replay re-creates
latched topics as latched), and mcap chunks compressed with zstd (rosbag2's 'zstd_fast'
storage preset does the same; every mcap reader, rosbag2's included, reads them).

Crashes: rosbags writes metadata.yaml and the mcap summary only at close(), and keeps the open
chunk (up to 1 MiB) in memory. flush() closes that chunk and hands the file's buffer to the OS,
so a process killed afterwards (SIGKILL, the OOM killer) leaves every flushed message in
complete chunks; `gnfactor bag reindex` (data/bag_reindex.py) makes such a bag readable again.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from gnfactor_ros.data import messages
from gnfactor_ros.data.topics import TopicSpec


class BagWriter:
    """One rosbag2 bag; topics are declared once with their type and QoS, then written to."""

    def __init__(self, path: Path, *, compress: bool = True) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f'bag {self.path} exists already: expected a new folder')
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self._writer.open()

    def add_topic(self, spec: TopicSpec) -> None:
        if spec.name in self._connections:
            if self._types[spec.name] != spec.msgtype:
                raise ValueError(f'topic {spec.name} declared as {self._types[spec.name]} and '
                                 f'{spec.msgtype}')
            return
        self._connections[spec.name] = self._writer.add_connection(
            spec.name, spec.msgtype, typestore=messages.TYPESTORE,
            offered_qos_profiles=[spec.qos])
        self._types[spec.name] = spec.msgtype

    def write(self, topic: str, msg: object, stamp_ns: int) -> None:
        """Write msg on a declared topic at receive time stamp_ns (the bag's log time)."""
        if topic not in self._connections:
            raise KeyError(f'topic {topic!r} was not declared: call add_topic first')
        if msg.__msgtype__ != self._types[topic]:
            raise ValueError(f'{msg.__msgtype__} on {topic}: declared {self._types[topic]}')
        self._writer.write(self._connections[topic], int(stamp_ns), messages.serialize(msg))

    def write_raw(self, topic: str, raw: bytes, log_time_ns: int) -> None:
        """Write CDR bytes as received (bag_record): no deserialization, no type check."""
        if topic not in self._connections:
            raise KeyError(f'topic {topic!r} was not declared: call add_topic first')
        self._writer.write(self._connections[topic], int(log_time_ns), raw)

    def flush(self) -> None:
        """Close the open chunk and write the file buffer to the OS (no fsync: this survives a
        killed process, not a power cut). Each flush ends a zstd chunk, so flush about once a
        second, not per message. Uses the storage of rosbags 0.11 (no public flush there);
        test_bag_reindex checks that a flushed chunk is in the file."""
        storage = self._writer.storage
        if storage.chunk.msgs:            # a chunk with messages (schemas alone can wait)
            storage.close_chunk()
        storage.bio.flush()

    def set_custom_data(self, key: str, value: str) -> None:
        self._writer.set_custom_data(key, value)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()
