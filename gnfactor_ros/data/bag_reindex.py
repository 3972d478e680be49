"""`gnfactor bag reindex`: make a bag whose writer was killed readable again (`ros2 bag reindex`).

A recorder killed before close() (SIGKILL, the OOM killer) leaves <bag>/<name>.mcap without its
summary and footer, and no metadata.yaml: every reader refuses it. bag_record flushes a complete
zstd chunk about every 0.5 s (suite/bag_record.py), so all but the last moments are in the file
as whole chunks. reindex reads the file record by record from its start, keeps every message of
every complete chunk, and stops at the first record the crash cut off (a half-written chunk is
lost; an intact bag is read up to its end of data). It then writes a new mcap with the same
topics, types and offered QoS plus summary and index, a fresh metadata.yaml (message counts,
start, duration, and the old custom_data if a metadata.yaml was there), and replaces the old
files with them. Only the single-file bags written here and by `ros2 bag record -s mcap` are
handled (no split bags).
"""

from __future__ import annotations

import logging
import os
import shutil
import struct
from collections import Counter
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import BinaryIO, Iterator

import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import decompress

from gnfactor_ros.data import messages

LOG = logging.getLogger(__name__)
MAGIC = b'\x89MCAP0\r\n'
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x0F
WORK_DIR = '.reindex'          # inside the bag: the new files are written here, then moved


@dataclass(frozen=True)
class Channel:
    topic: str
    msgtype: str
    qos: list[Qos]


@dataclass
class ReindexReport:
    path: Path
    topics: Counter[str] = field(default_factory=Counter)     # messages kept per topic
    skipped: dict[str, str] = field(default_factory=dict)     # topic -> why not kept
    start_ns: int = 0
    end_ns: int = 0
    cut_at: int | None = None       # byte offset of the first cut-off record, None: intact
    size: int = 0                   # bytes of the old file

    @property
    def messages(self) -> int:
        return sum(self.topics.values())

    def summary(self) -> str:
        seconds = (self.end_ns - self.start_ns) / 1e9 if self.messages else 0.0
        if self.cut_at is None:
            tail = 'the file was complete'
        elif self.cut_at == self.size:
            tail = 'the file ended after a whole record, without a summary (never closed)'
        else:
            tail = (f'the file was cut off: its last {self.size - self.cut_at} bytes (a '
                    f'half-written record) are lost')
        skipped = ''.join(f'; skipped {t}: {why}' for t, why in self.skipped.items())
        return (f'reindexed {self.path}: kept {self.messages} messages on {len(self.topics)} '
                f'topics ({seconds:.1f} s); {tail}{skipped}')


# -- reading what is readable ----------------------------------------------------------------
def _string(body: BytesIO) -> str:
    (size,) = struct.unpack('<I', body.read(4))
    return body.read(size).decode()


def _records(stream: BinaryIO) -> Iterator[tuple[int, bytes, int]]:
    """(opcode, body, offset) of each whole record; ends quietly at a cut-off one."""
    while True:
        offset = stream.tell()
        head = stream.read(9)
        if len(head) < 9:
            return
        opcode, size = struct.unpack('<BQ', head)
        body = stream.read(size)
        if len(body) < size:
            return
        yield opcode, body, offset


def _chunk_records(body: bytes) -> bytes:
    """The records inside a chunk record (decompressed, CRC checked)."""
    stream = BytesIO(body)
    _, _, uncompressed, crc = struct.unpack('<QQQI', stream.read(28))
    compression = _string(stream)
    (size,) = struct.unpack('<Q', stream.read(8))
    return decompress(stream.read(size), compression, uncompressed, crc)


def _metadata(raw: bytes) -> dict[str, str]:
    stream, out = BytesIO(raw), {}
    while stream.tell() < len(raw):
        key = _string(stream)
        out[key] = _string(stream)
    return out


class Salvage:
    """Iterate the messages of a (possibly cut off) mcap file; channels fill in as met."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.schemas: dict[int, str] = {}             # schema id -> message type
        self.channels: dict[int, Channel] = {}
        self.cut_at: int | None = None

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time ns, CDR bytes) in file order."""
        with self.path.open('rb') as stream:
            if stream.read(8) != MAGIC:
                raise ValueError(f'{self.path}: not an mcap file (expected the mcap magic)')
            readable = stream.tell()                  # where the unreadable tail begins
            for opcode, body, offset in _records(stream):
                if opcode == OP_DATA_END:
                    return                            # intact: the summary follows
                readable = offset + 9 + len(body)
                if opcode != OP_CHUNK:
                    yield from self._record(opcode, body)
                    continue
                try:
                    inner = BytesIO(_chunk_records(body))
                except (ReaderError, struct.error, ValueError) as error:
                    LOG.warning('%s: chunk at byte %d unreadable (%s)', self.path, offset, error)
                    self.cut_at = offset
                    return
                for inner_op, inner_body, _ in _records(inner):
                    yield from self._record(inner_op, inner_body)
            self.cut_at = readable                    # no end of data: the writer never closed

    def _record(self, opcode: int, body: bytes) -> Iterator[tuple[int, int, bytes]]:
        stream = BytesIO(body)
        if opcode == OP_SCHEMA:
            (schema_id,) = struct.unpack('<H', stream.read(2))
            self.schemas[schema_id] = _string(stream)
        elif opcode == OP_CHANNEL:
            channel_id, schema_id = struct.unpack('<HH', stream.read(4))
            topic = _string(stream)
            _string(stream)                           # message encoding: cdr
            (meta_size,) = struct.unpack('<I', stream.read(4))
            meta = _metadata(stream.read(meta_size))
            self.channels[channel_id] = Channel(topic, self.schemas.get(schema_id, ''),
                                                parse_qos(meta.get('offered_qos_profiles', '')))
        elif opcode == OP_MESSAGE:
            channel_id, _sequence, log_time, _publish = struct.unpack('<HIQQ', stream.read(22))
            yield channel_id, log_time, body[22:]


# -- rewriting ---------------------------------------------------------------------------------
def _old_files(bag: Path) -> tuple[Path, dict]:
    """The bag's one .mcap file, and the custom_data of its metadata.yaml (if any)."""
    if not bag.is_dir():
        raise FileNotFoundError(f'bag {bag}: expected a rosbag2 folder')
    custom = {}
    meta_path = bag / 'metadata.yaml'
    if meta_path.is_file():
        try:
            info = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
            custom = dict(info.get('custom_data') or {})
        except (yaml.YAMLError, KeyError, TypeError, AttributeError):
            LOG.warning('%s: unreadable; writing a new one', meta_path)
    files = sorted(bag.glob('*.mcap'))
    if len(files) != 1:
        raise ValueError(f'bag {bag}: {len(files)} .mcap files, expected one '
                         f'(split bags are not reindexed here)')
    return files[0], custom


def reindex(bag: Path) -> ReindexReport:
    """Rebuild bag's .mcap index and metadata.yaml in place (see module docstring)."""
    bag = Path(bag)
    old, custom = _old_files(bag)
    report = ReindexReport(bag, size=old.stat().st_size)
    work = bag / WORK_DIR
    shutil.rmtree(work, ignore_errors=True)          # left by an interrupted reindex
    work.mkdir()
    new_bag = work / old.stem                        # rosbags names its file <folder>.mcap
    writer = Writer(new_bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    for key, value in custom.items():
        writer.set_custom_data(str(key), str(value))
    writer.open()
    salvage, connections = Salvage(old), {}
    try:
        for channel_id, log_time, raw in salvage.messages():
            channel = salvage.channels.get(channel_id)
            if channel is None or channel.topic in report.skipped:
                continue
            if channel_id not in connections:
                if channel.msgtype not in messages.TYPESTORE.types:
                    report.skipped[channel.topic] = f'type {channel.msgtype!r} is not known'
                    continue
                connections[channel_id] = writer.add_connection(
                    channel.topic, channel.msgtype, typestore=messages.TYPESTORE,
                    offered_qos_profiles=channel.qos)
            writer.write(connections[channel_id], log_time, raw)
            report.topics[channel.topic] += 1
            report.start_ns = min(report.start_ns or log_time, log_time)
            report.end_ns = max(report.end_ns, log_time)
        writer.close()
    except BaseException:
        writer.abort()
        shutil.rmtree(work, ignore_errors=True)
        raise
    report.cut_at = salvage.cut_at
    # The old file is replaced only now, by a complete one (a rename: never half of each).
    os.replace(new_bag / f'{old.stem}.mcap', old)
    os.replace(new_bag / 'metadata.yaml', bag / 'metadata.yaml')
    shutil.rmtree(work)
    return report
