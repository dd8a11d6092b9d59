"""A part's health from the outcome of each read or check: reported once, recovered once, lost.

Pure: the caller says what happened and when (loop time, s). A run of failures is reported when it
starts and when it ends (the event log gets one line each way, not one per tick), counts towards
setting the part up again, and makes the part lost once it has lasted `lost_after_s`, or once runs
of failures fill `flap_share` of the last `flap_window_s`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

OK, DEGRADED, LOST = 0, 1, 2  # telemetry health_<part> codes


@dataclass
class PartHealth:
    lost_after_s: float = math.inf  # failing this long: lost (a HAT; sensors go by sample age)
    # ... or failing for flap_share of the last flap_window_s (s): a part that fails again and
    # again, each run just under lost_after_s (a HAT NACKing 0.9 s of every 1.1 s was never lost).
    flap_window_s: float = math.inf
    flap_share: float = 0.5
    failures: int = 0  # in a row
    failing_since_s: float | None = None
    _runs: deque[tuple[float, float]] = field(default_factory=deque)  # ended runs (start, end)

    def failed(self, now_s: float) -> bool:
        """One more failure; True when it starts a run (report it)."""
        self.failures += 1
        if self.failing_since_s is None:
            self.failing_since_s = now_s
            return True
        return False

    def succeeded(self, now_s: float) -> bool:
        """A success; True when it ends a run of failures (report the recovery)."""
        since_s = self.failing_since_s
        self.failures, self.failing_since_s = 0, None
        if since_s is None:
            return False
        if math.isfinite(self.flap_window_s):
            self._runs.append((since_s, now_s))
            while self._runs[0][1] < now_s - self.flap_window_s:
                self._runs.popleft()
        return True

    def lost(self, now_s: float) -> bool:
        since_s = self.failing_since_s
        if since_s is not None and now_s - since_s >= self.lost_after_s:
            return True
        if not self._runs and since_s is None:
            return False  # the usual case: nothing failed within the window
        return self.failing_share(now_s) >= self.flap_share

    def failing_share(self, now_s: float) -> float:
        """The share of the last flap_window_s spent failing (0 with no window)."""
        window_s = self.flap_window_s
        if not math.isfinite(window_s):
            return 0.0
        start_s = now_s - window_s
        runs = list(self._runs)
        if self.failing_since_s is not None:
            runs.append((self.failing_since_s, now_s))
        failing_s = sum(max(0.0, end - max(begin, start_s)) for begin, end in runs)
        return failing_s / window_s

    def code(self, now_s: float, lost: bool = False) -> int:
        """OK, DEGRADED (failing) or LOST (lost, or lost by lost_after_s or flap_share)."""
        if lost or self.lost(now_s):
            return LOST
        return DEGRADED if self.failing_since_s is not None else OK
