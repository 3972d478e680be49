"""The emergency stop as its subscribers see it: one sample may arrive several times.

An e-stop must reach the arm whatever QoS its publisher offers (msgs_doc/topics.md, "The
emergency stop"), so the nodes subscribe /gnfactor/emergency_stop three times
(ros.qos.EMERGENCY_STOP_SUBSCRIPTIONS): a reliable transient-local one (the latched e-stop
published before the node started), a reliable volatile one (every reliable publisher,
delivered reliably) and a best-effort volatile one (best-effort publishers). A reliable
publisher matches two or three of them, so each of its samples comes two or three times, and
not necessarily in order across the subscriptions. EstopFilter passes each sample once:

- A sample is known by (source timestamp, publication sequence number, value): the copies of
  one sample share all three, two samples (even of two publishers) do not.
- A stop (True) is always applied (unless it is a copy): stopping twice is harmless, missing
  one is not; publisher clocks are never compared for a stop.
- A release (False) older than the newest stop applied (by source timestamp) is stale: a copy
  that lagged on another subscription, or a publisher that released before another one
  pressed. It is refused: the arm stays stopped until a newer release. With two publishers on
  hosts whose clocks disagree this can hold a stop until the release is sent again: the safe
  way to be wrong.
- A sample without a source timestamp (0: an RMW that does not give one) cannot be told from
  its copies: it is applied every time it arrives.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

APPLY, COPY, STALE_RELEASE = 'apply', 'copy', 'stale_estop_release'   # the last: a cause


@dataclass(frozen=True)
class EstopSample:
    active: bool
    source_ns: int          # the publisher's source timestamp (0 = unknown)
    sequence: int           # its publication sequence number (0 = unknown)


class EstopFilter:
    """Pass each e-stop sample once (APPLY), name the rest (COPY, STALE_RELEASE)."""

    def __init__(self, *, memory: int = 256) -> None:
        if memory < 1:
            raise ValueError(f'memory={memory}: expected >= 1 samples')
        self._seen: collections.OrderedDict[EstopSample, None] = collections.OrderedDict()
        self._memory = memory
        self.last_stop_ns = 0          # source timestamp of the newest stop applied

    def verdict(self, sample: EstopSample) -> str:
        if sample.source_ns <= 0:
            return APPLY
        if sample in self._seen:
            return COPY
        self._seen[sample] = None
        while len(self._seen) > self._memory:
            self._seen.popitem(last=False)
        if sample.active:
            self.last_stop_ns = max(self.last_stop_ns, sample.source_ns)
            return APPLY
        if sample.source_ns < self.last_stop_ns:
            return STALE_RELEASE
        return APPLY
