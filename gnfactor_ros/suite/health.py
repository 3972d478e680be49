"""What a node reports on /diagnostics: rejected inputs by cause, drops, and stage latencies.

A node never dies on a bad message: it rejects it with a cause (a short snake_case name such as
'nan_depth'), logs it throttled, and counts it here. Once a second the node publishes one
diagnostic_msgs/DiagnosticStatus built from these counters, so a user watching /diagnostics (or
`rqt_robot_monitor` on a real install) sees what is wrong and how often. Latencies keep the last
`window` samples per stage, so memory stays flat however long the node runs.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np

from gnfactor_ros.data.messages import header, TYPESTORE

OK, WARN, ERROR, STALE = 0, 1, 2, 3        # diagnostic_msgs/DiagnosticStatus levels
_T = TYPESTORE.types
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'


@dataclass(frozen=True)
class LatencyStats:
    count: int
    median_ms: float
    p95_ms: float


class Health:
    """Counters and latency windows of one node; snapshot() -> a DiagnosticStatus."""

    def __init__(self, node: str, *, window: int = 1000) -> None:
        self.node = node
        self.rejected: collections.Counter[str] = collections.Counter()
        self.counts: collections.Counter[str] = collections.Counter()
        self._latency: dict[str, collections.deque] = {}
        self._window = window
        self._reported_rejections = 0
        self.fault = ''                     # a standing problem ('joint states stale'), or ''
        self.info: dict[str, str] = {}      # static facts shown as-is ('untrained': 'true')

    def reject(self, cause: str) -> int:
        """Count one rejected input; returns how many of this cause so far."""
        self.rejected[cause] += 1
        return self.rejected[cause]

    def count(self, name: str, n: int = 1) -> None:
        """Count an event that is not an error: 'frames_in', 'frames_dropped', 'keyframes'."""
        self.counts[name] += n

    def latency(self, stage: str, seconds: float) -> None:
        self._latency.setdefault(stage, collections.deque(maxlen=self._window)).append(seconds)

    def stats(self, stage: str) -> LatencyStats | None:
        samples = self._latency.get(stage)
        if not samples:
            return None
        ms = np.asarray(samples) * 1e3
        return LatencyStats(len(ms), float(np.median(ms)), float(np.percentile(ms, 95)))

    def stages(self) -> list[str]:
        return sorted(self._latency)

    def level(self) -> int:
        if self.fault:
            return ERROR
        return WARN if sum(self.rejected.values()) > self._reported_rejections else OK

    def values(self) -> dict[str, str]:
        """Every counter and latency as strings (DiagnosticStatus key/values)."""
        out = dict(self.info)
        out.update({f'rejected.{k}': str(v) for k, v in sorted(self.rejected.items())})
        out.update({k: str(v) for k, v in sorted(self.counts.items())})
        for stage in self.stages():
            s = self.stats(stage)
            out[f'latency.{stage}.median_ms'] = f'{s.median_ms:.2f}'
            out[f'latency.{stage}.p95_ms'] = f'{s.p95_ms:.2f}'
        return out

    def message(self) -> str:
        if self.fault:
            return self.fault
        fresh = sum(self.rejected.values()) - self._reported_rejections
        if fresh:
            worst = self.rejected.most_common(1)[0][0]
            return f'{fresh} inputs rejected since the last report (most: {worst})'
        return 'ok'

    def diagnostic_array(self, stamp_ns: int, hardware_id: str = '') -> object:
        """A diagnostic_msgs/DiagnosticArray (rosbags type) with this node's one status.

        WARN lasts one report after new rejections, so a burst is seen and then clears.
        """
        status = _T['diagnostic_msgs/msg/DiagnosticStatus'](
            level=self.level(), name=f'gnfactor_ros: {self.node}',
            message=self.message(), hardware_id=hardware_id,
            values=[_T['diagnostic_msgs/msg/KeyValue'](key=k, value=v)
                    for k, v in self.values().items()])
        self._reported_rejections = sum(self.rejected.values())
        return _T[DIAGNOSTIC_ARRAY](header=header(stamp_ns), status=[status])


def diagnostic_values(msg: object) -> dict[str, dict[str, str]]:
    """Status name -> key/values of a DiagnosticArray (for monitors and tests)."""
    return {s.name: {kv.key: kv.value for kv in s.values} for s in msg.status}
