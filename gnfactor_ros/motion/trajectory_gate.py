"""When a received trajectory may run: its start stamp, the stops sent before it, and stalls.

A controller that was stalled (its process stopped, starved of CPU, its link down) must not
wake up and run what it was sent before: by then the sender may have given the motion up and
sent a stop (linear_motion_executor does after `stale_after_s` without joint states), and a
trajectory started late by its own stamp jumps the arm to wherever the plan is due by now.
The gate applies three rules, all on the receiver's clock in nanoseconds (ROS time):
- start: a trajectory starts at its header stamp; stamp 0 (trajectory_msgs' "start on
  receipt") is read as the time it was SENT (the DDS source timestamp) when the middleware
  gives one, so a zero-stamped trajectory queued through a stall is judged the same way.
  A start older than `stale_after_s` when it is received is refused ('stale_trajectory'); a
  start in the past but within it begins on receipt (late, never mid-plan); one more than
  `max_start_ahead_s` in the future is refused ('start_too_far_ahead': a clock offset, or a
  plan that would move the arm long after anyone expects it).
- stops win: a stop records when it was issued (its stamp, capped at its receipt); a
  trajectory issued (sent, or without a source timestamp: its start) no later than the newest
  stop is refused ('superseded_by_stop'), in whichever order the two are handled (a stall can
  deliver both in one spin, another publisher may reorder them). Issue times, not starts: a
  trajectory stamped to start 50 ms ahead and then stopped 20 ms later is still superseded.
- stalls: the receiver reports every instant it runs (`clock`); a gap longer than
  `stale_after_s` is a stall, and the caller halts whatever ran or waited through it where the
  arm was before the gap (the arm got no setpoints meanwhile), so a stop handled after the wake
  finds the arm where the stall left it, and the old plan is never resumed.
Pure: no ROS, no clock of its own; the xarm7_sim stand-in (sim/live.py) applies it, and
msgs_doc/topics.md states what a real driver does instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Verdict:
    """A trajectory's start (ns, receiver clock) or, when cause is not '', why it may not run."""

    start_ns: int
    cause: str = ''
    message: str = ''

    @property
    def ok(self) -> bool:
        return not self.cause


class TrajectoryGate:
    """The rules of the module docstring for one receiver."""

    def __init__(self, *, stale_after_s: float, max_start_ahead_s: float) -> None:
        for name, value in (('stale_after_s', stale_after_s),
                            ('max_start_ahead_s', max_start_ahead_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name}={value}: expected a finite number > 0')
        self.stale_after_ns = int(stale_after_s * 1e9)
        self.max_start_ahead_ns = int(max_start_ahead_s * 1e9)
        self.last_stop_ns = -1                   # the newest stop's stamp, -1 before any
        self._last_ns: int | None = None         # the latest instant the receiver ran

    @staticmethod
    def start_of(stamp_ns: int, sent_ns: int, now_ns: int) -> int:
        """When a message means to start: its stamp, else when it was sent, else now."""
        return int(stamp_ns) or int(sent_ns) or int(now_ns)

    def clock(self, now_ns: int) -> float:
        """Record that the receiver runs at now_ns; the seconds it was away if that was a
        stall (longer than stale_after_s), else 0."""
        now_ns = int(now_ns)
        last = self._last_ns
        self._last_ns = now_ns if last is None else max(last, now_ns)
        if last is not None and now_ns - last > self.stale_after_ns:
            return (now_ns - last) * 1e-9
        return 0.0

    def stop(self, stamp_ns: int, sent_ns: int, now_ns: int) -> None:
        """A stop arrived: trajectories starting at or before it may no longer run."""
        start = min(self.start_of(stamp_ns, sent_ns, now_ns), int(now_ns))
        self.last_stop_ns = max(self.last_stop_ns, start)

    def admit(self, stamp_ns: int, sent_ns: int, now_ns: int) -> Verdict:
        """When a received trajectory starts (>= now_ns), or the rule it breaks."""
        start = self.start_of(stamp_ns, sent_ns, now_ns)
        issued = int(sent_ns) or start
        now_ns = int(now_ns)
        if issued <= self.last_stop_ns:
            return Verdict(start, 'superseded_by_stop', (
                f'trajectory issued at {issued} ns is not newer than the stop issued at '
                f'{self.last_stop_ns} ns: a stop wins over what was sent before it'))
        late = now_ns - start
        if late > self.stale_after_ns:
            return Verdict(start, 'stale_trajectory', (
                f'trajectory starting at {start} ns arrived {late * 1e-9:.3f} s after its '
                f'start (> trajectory_stale_s {self.stale_after_ns * 1e-9:g} s): not run'))
        if -late > self.max_start_ahead_ns:
            return Verdict(start, 'start_too_far_ahead', (
                f'trajectory starting at {start} ns is {-late * 1e-9:.3f} s in the future '
                f'(> max_start_ahead_s {self.max_start_ahead_ns * 1e-9:g} s): not queued'))
        return Verdict(max(start, now_ns))
