"""The loop-stall watchdog: a thread that stops every motor when the control tick stops.

The control tick feeds it; if no feed comes for `timeout_s` (wall clock: a blocked event loop
stops its own clock too), the thread calls `stop` itself, outside the event loop, and remembers
that it did. The systemd watchdog (WatchdogSec) then restarts the daemon if the loop stays stuck;
if the loop comes back first, the daemon reads `tripped` and lets the safety rules surface.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)

CHECKS_PER_TIMEOUT = 10
"""The thread looks every timeout_s / 10: the motors stop at most 1.1 timeout_s after the last
feed (a thread waking 10 times a second costs nothing on the Pi)."""


class LoopWatchdog:
    def __init__(
        self,
        stop: Callable[[], None],
        timeout_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._stop = stop
        self._timeout_s = timeout_s
        self._clock = clock
        self._last_feed_s = clock()
        self._closed = threading.Event()
        self._tripped = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="loop-watchdog", daemon=True)

    def start(self) -> None:
        self._last_feed_s = self._clock()
        self._thread.start()

    def feed(self) -> None:
        """Called by every control tick."""
        self._last_feed_s = self._clock()

    def take_trip(self) -> bool:
        """True once after the thread stopped the motors."""
        # Every tick: Event.clear() takes the event's lock, so only once the thread set it.
        if not self._tripped.is_set():
            return False
        self._tripped.clear()
        return True

    def close(self) -> None:
        self._closed.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)

    def _watch(self) -> None:
        stopped_for_s: float | None = None  # the feed time the last stop was for
        while not self._closed.wait(self._timeout_s / CHECKS_PER_TIMEOUT):
            last = self._last_feed_s
            if self._clock() - last < self._timeout_s or stopped_for_s == last:
                continue
            try:
                self._stop()
            except Exception:  # noqa: BLE001 - a thread boundary: log, keep watching
                log.exception("loop watchdog: stopping the motors failed")
                continue
            stopped_for_s = last
            self._tripped.set()
            log.error("loop watchdog: no control tick for %.1f s: motors stopped", self._timeout_s)
