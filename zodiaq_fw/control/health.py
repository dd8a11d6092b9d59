"""A part's health from the outcome of each read or check: reported once, recovered once, lost.

Pure: the caller says what happened and when (loop time, s). A run of failures is reported when it
starts and when it ends (the event log gets one line each way, not one per tick), counts towards
setting the part up again, and makes the part lost once it has lasted `lost_after_s`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

OK, DEGRADED, LOST = 0, 1, 2  # telemetry health_<part> codes


@dataclass
class PartHealth:
    lost_after_s: float = math.inf  # failing this long: lost (a HAT; sensors go by sample age)
    failures: int = 0  # in a row
    failing_since_s: float | None = None

    def failed(self, now_s: float) -> bool:
        """One more failure; True when it starts a run (report it)."""
        self.failures += 1
        if self.failing_since_s is None:
            self.failing_since_s = now_s
            return True
        return False

    def succeeded(self) -> bool:
        """A success; True when it ends a run of failures (report the recovery)."""
        ended = self.failing_since_s is not None
        self.failures, self.failing_since_s = 0, None
        return ended

    def lost(self, now_s: float) -> bool:
        return (
            self.failing_since_s is not None and now_s - self.failing_since_s >= self.lost_after_s
        )

    def code(self, now_s: float, lost: bool = False) -> int:
        """OK, DEGRADED (failing) or LOST (lost, or lost_after_s of failing)."""
        if self.failing_since_s is None:  # the usual case, for every part every tick
            return LOST if lost else OK
        return LOST if lost or self.lost(now_s) else DEGRADED
