"""bag_play's logic: what `ros2 bag play` does, for our rosbag2 mcap bags, without rclpy.

- Which bags: a rosbag2 folder, a bare .mcap, or a folder of bags played in sorted order as
  consecutive episodes (resolve_bag, bag_sequence); which topics, under which names
  (select_topics, parse_remaps, plan_playback). In a folder, a bad bag (data.bag_check.BadBag:
  truncated, empty, corrupt metadata.yaml) is left out and kept in PlayPlan.bad, so a replay
  reports it and plays the rest; one bad bag given alone, or a folder of only bad ones, refuses.
- When: message k is due at play_start + (log_time_k - bag_start) / rate on a monotonic clock
  (PlaySchedule). The Player sleeps until each message is due and never skips one; a message
  published after its due time counts its lateness.
- What: the bag's CDR bytes as they are, or with every header stamp shifted by a constant
  (restamp_cdr): a copy with 8 bytes patched, never a deserialize/serialize round trip.
"""

from __future__ import annotations

import logging
import math
import re
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from rosbags.interfaces import Qos
from rosbags.typesys.store import Nodetype

from gnfactor_ros.data import messages
from gnfactor_ros.data.protocol import BAG_PLAY_STATUS
from gnfactor_ros.data.bag_check import (BadBag, find_bags, open_bag,
                                         refuse_if_none_readable)
from gnfactor_ros.paths import share_dir
from gnfactor_ros.core.params import param

logger = logging.getLogger(__name__)
NS = 1_000_000_000
_TOPIC = re.compile(r'^/?[A-Za-z_~{][\w/{}~]*$')


@dataclass(frozen=True)
class BagPlayConfig:
    bag: str = param('rosbag2 folder, bare .mcap, or a folder of bags played in sorted order; '
                     'relative paths: cwd first, then the package share bags/')
    rate: float = param('playback speed factor (> 0): 2.0 plays twice as fast')
    loop: bool = param('play the bags again and again until stopped')
    topics: tuple[str, ...] = param('topics to play (names in the bag); empty = all')
    exclude_topics: tuple[str, ...] = param('topics not to play (names in the bag)')
    remap: tuple[str, ...] = param("'from:=to' entries: publish bag topic `from` as `to`")
    start_delay_s: float = param('wait after creating publishers (and after the subscribers of '
                                 'wait_for_subscribers are there), so subscribers can match')
    wait_for_subscribers: tuple[str, ...] = param(
        'played topics (as published, after remap), or bag_play\'s own /bag_play/status, that '
        'must each have a subscriber before playback starts: the nodes downstream subscribe '
        'once they are ready (the policy after loading its model), the signal a fixed delay '
        'only guesses')
    ready_timeout_s: float = param('play anyway after waiting this long for those subscribers, '
                                   'naming the missing ones (0 = wait for ever)')
    restamp: bool = param('shift every header stamp by (play start wall time - bag start)')
    pause_between_bags_s: float = param('pause between consecutive bags (and loops)')
    exit_when_done: bool = param('exit with code 0 after the last bag (ignored with loop)')

    def __post_init__(self) -> None:
        for name in ('rate', 'start_delay_s', 'pause_between_bags_s', 'ready_timeout_s'):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0 or (name == 'rate' and value == 0):
                raise ValueError(f'bag_play {name}={value!r}: expected a finite number '
                                 f'{"> 0" if name == "rate" else ">= 0"}')
        if not self.bag.strip():
            raise ValueError("bag_play bag='': expected a bag path")
        for name in (*self.topics, *self.exclude_topics, *self.wait_for_subscribers):
            check_topic(name, 'bag_play topics/exclude_topics/wait_for_subscribers')
        parse_remaps(self.remap)


def check_topic(name: str, what: str) -> str:
    if not _TOPIC.match(name):
        raise ValueError(f'{what}: topic {name!r} is not a valid ROS topic name')
    return name


def parse_remaps(entries: Iterable[str]) -> dict[str, str]:
    """{'from': 'to'} of 'from:=to' entries; a malformed or conflicting entry is named."""
    remaps: dict[str, str] = {}
    for entry in entries:
        source, sep, target = entry.partition(':=')
        source, target = source.strip(), target.strip()
        if not sep or not source or not target or ':=' in target:
            raise ValueError(f"bag_play remap {entry!r}: expected 'from:=to'")
        check_topic(source, f'bag_play remap {entry!r}')
        check_topic(target, f'bag_play remap {entry!r}')
        if source in remaps:
            raise ValueError(f'bag_play remap {entry!r}: {source} is remapped twice')
        remaps[source] = target
    targets = list(remaps.values())
    if len(set(targets)) != len(targets):
        raise ValueError(f'bag_play remap {list(entries)}: two topics remapped to one name')
    return remaps


def select_topics(available: Iterable[str], topics: Iterable[str] = (),
                  exclude: Iterable[str] = ()) -> list[str]:
    """The available topics to play, in their order: all or only `topics`, minus `exclude`."""
    wanted, excluded = set(topics), set(exclude)
    return [t for t in available if (not wanted or t in wanted) and t not in excluded]


# -- bags ------------------------------------------------------------------------------------
def is_bag(path: Path) -> bool:
    return (path.is_dir() and (path / 'metadata.yaml').is_file()) or (
        path.is_file() and path.suffix == '.mcap')


def resolve_bag(bag: str, *, cwd: Path | None = None, share: Path | None = None) -> Path:
    """The bag path: as given, relative to cwd, else to the package's shared bags/ folder."""
    path = Path(bag).expanduser()
    candidates = [path] if path.is_absolute() else [(cwd or Path.cwd()) / path]
    if not path.is_absolute():
        share = share if share is not None else share_dir('bags')
        candidates += [share / path, share.parent / path]   # 'x' or 'bags/x'
    for candidate in candidates:
        if candidate.exists():
            return candidate.resolve()
    raise FileNotFoundError(f'bag {bag!r}: not found (tried {[str(c) for c in candidates]})')


def bag_sequence(path: Path) -> list[Path]:
    """[path] for one bag; the bags (folders or .mcap) inside a folder of bags, sorted."""
    path = Path(path)
    if is_bag(path):
        return [path]
    bags = find_bags(path) if path.is_dir() else []
    if not bags:
        raise FileNotFoundError(f'bag {path}: not a rosbag2 folder (no metadata.yaml), not an '
                                f'.mcap, and no bags inside')
    return bags


@dataclass(frozen=True)
class BagTopic:
    name: str                       # as recorded
    msgtype: str
    qos: Qos | None                 # the first offered QoS in the bag's metadata


@dataclass(frozen=True)
class BagInfo:
    path: Path
    start_ns: int
    end_ns: int
    message_count: int
    topics: tuple[BagTopic, ...]


def bag_info(path: Path) -> BagInfo:
    """Times, count and topics of a bag; BadBag when it cannot be read."""
    with open_bag(Path(path)) as reader:
        topics = tuple(BagTopic(c.topic, c.msgtype, (c.ext.offered_qos_profiles or [None])[0])
                       for c in reader.connections)
        return BagInfo(Path(path), reader.start_time, reader.end_time, reader.message_count,
                       topics)


@dataclass(frozen=True)
class PlayPlan:
    bags: tuple[BagInfo, ...]
    outputs: dict[str, BagTopic]    # published topic -> its type and QoS
    sources: dict[str, str]         # bag topic -> published topic (selected topics only)
    bad: tuple[BadBag, ...] = ()    # bags of the folder left out, with why


def readable_bags(paths: list[Path]) -> tuple[tuple[BagInfo, ...], tuple[BadBag, ...]]:
    """(the bags that open, the BadBag of each that does not); BadBag when none opens."""
    bags, bad = [], []
    for path in paths:
        try:
            bags.append(bag_info(path))
        except BadBag as error:
            bad.append(error)
    refuse_if_none_readable(paths, bad)
    return tuple(bags), tuple(bad)


def plan_playback(config: BagPlayConfig, cwd: Path | None = None) -> PlayPlan:
    """Bags, publishers and topic mapping of a config; ValueError/FileNotFoundError naming
    an unknown topic, a type conflict between bags, or a missing bag (BadBag: unreadable)."""
    bags, bad = readable_bags(bag_sequence(resolve_bag(config.bag, cwd=cwd)))
    remaps = parse_remaps(config.remap)
    recorded = {t.name for b in bags for t in b.topics}
    unknown = sorted((set(config.topics) | set(remaps)) - recorded)
    if unknown:
        raise ValueError(f'bag_play topics/remap {unknown}: not in bag {config.bag} '
                         f'(its topics: {sorted(recorded)})')
    outputs: dict[str, BagTopic] = {}
    sources: dict[str, str] = {}
    for bag in bags:
        by_name = {t.name: t for t in bag.topics}
        for name in select_topics(by_name, config.topics, config.exclude_topics):
            out = remaps.get(name, name)
            other = next((s for s, o in sources.items() if o == out and s != name), None)
            if other is not None:
                raise ValueError(f'bag_play remap {list(config.remap)}: {name} and {other} '
                                 f'would both be published on {out} (collides)')
            first = outputs.setdefault(out, by_name[name])
            if first.msgtype != by_name[name].msgtype:
                raise ValueError(f'topic {out}: {first.msgtype} in one bag, '
                                 f'{by_name[name].msgtype} in {bag.path}')
            sources[name] = out
    unplayed = [t for t in config.wait_for_subscribers
                if t not in outputs and t != BAG_PLAY_STATUS]
    if unplayed:
        raise ValueError(f'bag_play wait_for_subscribers {unplayed}: not among the topics it '
                         f'plays {sorted(outputs)} or its status {BAG_PLAY_STATUS}')
    return PlayPlan(bags, outputs, sources, bad)


# -- restamping ------------------------------------------------------------------------------
def header_types(typestore: object = messages.TYPESTORE) -> frozenset[str]:
    """Message types whose first field is a std_msgs/Header (their stamp is at byte 4)."""
    out = set()
    for msgtype, (_, fields) in typestore.fielddefs.items():
        if fields and fields[0][1] == (Nodetype.NAME, 'std_msgs/msg/Header'):
            out.add(msgtype)
    return frozenset(out)


HEADER_TYPES = header_types()
_ENDIAN = {b'\x00\x01': '<iI', b'\x00\x00': '>iI'}     # CDR_LE, CDR_BE encapsulation


def played_stamp(stamp_ns: int, offset_ns: int, *, bag_start_ns: int = 0,
                 rate: float = 1.0) -> int:
    """Where a bag stamp lands when restamped: shifted by offset_ns and, at rate != 1, spread
    around the bag's start like the playback (so a stamp is the wall time it is published)."""
    return stamp_ns + offset_ns + round((stamp_ns - bag_start_ns) * (1.0 / rate - 1.0))


def restamp_cdr(raw: bytes, offset_ns: int, *, bag_start_ns: int = 0,
                rate: float = 1.0) -> bytes:
    """CDR bytes of a message that starts with a Header, with its stamp mapped by played_stamp.

    The 4-byte encapsulation header is followed by Header.stamp (int32 sec, uint32 nanosec,
    both 4-aligned): one copy with those 8 bytes replaced. A zero stamp ('unset') and a result
    outside int32 seconds stay unchanged.
    """
    layout = _ENDIAN.get(raw[:2])
    if layout is None or len(raw) < 12:
        return raw
    sec, nanosec = struct.unpack_from(layout, raw, 4)
    if sec == 0 and nanosec == 0:
        return raw
    stamp = played_stamp(sec * NS + nanosec, offset_ns, bag_start_ns=bag_start_ns, rate=rate)
    new_sec, new_nanosec = divmod(stamp, NS)
    if not -2**31 <= new_sec < 2**31:
        return raw
    return raw[:4] + struct.pack(layout, new_sec, new_nanosec) + raw[12:]


# -- timing ----------------------------------------------------------------------------------
class PlaySchedule:
    """Due times of one bag's messages: play_start + (log_time - bag_start) / rate."""

    def __init__(self, bag_start_ns: int, rate: float, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.bag_start_ns = bag_start_ns
        self.rate = rate
        self.clock = clock
        self.play_start = clock()

    def due(self, log_time_ns: int) -> float:
        """The clock time (s) at which the message logged at log_time_ns is published."""
        return self.play_start + (log_time_ns - self.bag_start_ns) / NS / self.rate

    def wait_s(self, log_time_ns: int) -> float:
        """Seconds until it is due (negative: it is late by that much)."""
        return self.due(log_time_ns) - self.clock()
