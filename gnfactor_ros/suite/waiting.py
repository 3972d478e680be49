"""InputWatch: say what a node is waiting for, instead of sitting silent; SubscriberWait: start
once the nodes downstream are listening (readiness by signal, not a fixed delay).

On a cell with no camera driver or no arm driver running (or a wrong topic name), every node
would just wait. The nodes at the edge of the suite (camera_ingest, linear_motion_executor)
name the inputs they expect; this tracks when each last arrived and turns the missing ones into
one line the node logs: first `after_s` after start-up, then at most every `every_s` while
something is still missing, and once more when everything has arrived.

A stream (camera images, joint states) is missing when it has not arrived for `after_s`, also
after it had been arriving (a driver that stopped); a latched input (calibration, instruction)
only until it first arrives.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

WAIT_AFTER_S = 5.0             # first report this long after start-up (or after a stream stops)
WAIT_EVERY_S = 15.0            # then at most this often


@dataclass(frozen=True)
class Expected:
    what: str                  # 'joint states on /xarm/joint_states'
    latched: bool = False      # arrives once (transient local): never missing after that


class InputWatch:
    def __init__(self, expected: dict[str, Expected], now_s: float, *,
                 after_s: float = WAIT_AFTER_S, every_s: float = WAIT_EVERY_S) -> None:
        if not (after_s > 0 and every_s > 0):
            raise ValueError(f'after_s={after_s}, every_s={every_s}: expected > 0')
        self.expected = dict(expected)
        self.after_s, self.every_s = after_s, every_s
        self._start = now_s
        self._seen: dict[str, float] = {}
        self._reported_at: float | None = None

    def seen(self, key: str, now_s: float) -> None:
        if key not in self.expected:
            raise KeyError(f'{key!r}: not an expected input ({sorted(self.expected)})')
        self._seen[key] = now_s

    def missing(self, now_s: float) -> list[str]:
        """The expected inputs missing now, each with since when."""
        out = []
        for key, expected in self.expected.items():
            last = self._seen.get(key)
            if last is None:
                if now_s - self._start >= self.after_s:
                    out.append(f'{expected.what} (none yet, {now_s - self._start:.0f} s)')
            elif not expected.latched and now_s - last >= self.after_s:
                out.append(f'{expected.what} (none for {now_s - last:.0f} s)')
        return out

    @property
    def waiting(self) -> bool:
        """True from a 'waiting for' report until the 'no longer waiting' one."""
        return self._reported_at is not None

    def report(self, now_s: float) -> str | None:
        """A line to log now, or None (nothing missing, or said less than every_s ago)."""
        missing = self.missing(now_s)
        if not missing:
            if self._reported_at is None:
                return None
            self._reported_at = None
            return 'no longer waiting: every expected input is arriving'
        if self._reported_at is not None and now_s - self._reported_at < self.every_s:
            return None
        self._reported_at = now_s
        return 'waiting for ' + '; '.join(missing)


class SubscriberWait:
    """Readiness by signal for the nodes that drive the others (bag_play, xarm7_sim).

    A node downstream creates its subscriptions only once it can act on them (the policy after
    loading its model and language encoder), so a matched subscription on each of `topics` is
    the signal a fixed start delay could only guess: `poll` says go once every topic has one,
    or after `timeout_s` (0 = wait for ever) with a line naming the topics nobody listens to.
    `count(topic)` is the publisher's matched-subscription count.
    """

    def __init__(self, topics: tuple[str, ...], count: Callable[[str], int], now_s: float, *,
                 timeout_s: float, every_s: float = WAIT_AFTER_S) -> None:
        if not (timeout_s >= 0 and every_s > 0):
            raise ValueError(f'timeout_s={timeout_s}, every_s={every_s}: expected >= 0, > 0')
        self.topics, self.count = tuple(topics), count
        self.timeout_s, self.every_s = timeout_s, every_s
        self._start = self._said = now_s
        self.waited_s: float | None = None           # how long it waited, once it went

    def missing(self) -> list[str]:
        return [t for t in self.topics if self.count(t) < 1]

    def poll(self, now_s: float) -> tuple[bool, str | None]:
        """(go?, a line to log or None). Once go, always go."""
        if self.waited_s is not None:
            return True, None
        missing, waited = self.missing(), now_s - self._start
        if not missing:
            self.waited_s = waited
            return True, (f'every subscriber is there after {waited:.1f} s '
                          f'({", ".join(self.topics)})' if self.topics else None)
        if self.timeout_s and waited >= self.timeout_s:
            self.waited_s = waited
            return True, (f'starting anyway after {waited:.0f} s: no subscriber yet on '
                          f'{", ".join(missing)}')
        if now_s - self._said >= self.every_s:
            self._said = now_s
            return False, f'waiting for a subscriber on {", ".join(missing)} ({waited:.0f} s)'
        return False, None
