"""StopSignals: Ctrl-C and SIGTERM ask a node to stop; they never raise inside it.

rclpy's own handling (rclpy.init's default) shuts the context down from its signal thread AND
lets Python raise KeyboardInterrupt wherever the main thread is. Measured on this machine: a
Ctrl-C right after a node's start-up line killed the node by the signal (exit -2, no traceback,
no clean-up) in 5 of 10 starts, because the KeyboardInterrupt surfaced where nothing could catch
it. So run_node starts rclpy without its handlers and installs these: the first SIGINT or
SIGTERM only sets `requested` (read by the spin loop, which then shuts down in order); a second
one means "now": SIGINT raises KeyboardInterrupt, as Python's default does.

A callback that is running when the signal comes finishes first (e.g. a policy forward), so a
node never stops half-way through sending a trajectory.
"""

from __future__ import annotations

import signal
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """Install with `install()`; `requested` turns True at the first SIGINT/SIGTERM."""

    def __init__(self) -> None:
        self.requested = False
        self.received: list[str] = []          # signal names in arrival order (for the log)
        self._saved: dict[int, object] = {}

    def install(self) -> None:
        for number in SIGNALS:
            self._saved[number] = signal.signal(number, self._on_signal)

    def _on_signal(self, number: int, _frame: FrameType | None) -> None:
        self.received.append(signal.Signals(number).name)
        if self.requested:
            # The second one: the user insists. Python's default behaviour from here.
            raise KeyboardInterrupt
        self.requested = True

    def ignore(self) -> None:
        """From here on (the clean-up), signals are ignored. Our handler never raises on the
        first signal, so installing SIG_IGN cannot be interrupted half-way; a pending second
        signal's KeyboardInterrupt is absorbed and the ignoring retried."""
        while True:
            try:
                for number in SIGNALS:
                    signal.signal(number, signal.SIG_IGN)
                return
            except KeyboardInterrupt:
                continue

    def restore(self) -> None:
        """Put back the handlers found at install() (tests, embedding)."""
        for number, handler in self._saved.items():
            signal.signal(number, handler)
        self._saved.clear()
