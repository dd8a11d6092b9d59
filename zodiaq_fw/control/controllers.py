"""Speed-limited cascade controllers for depth and heading (docs/model.md section 5).

The thrust of this robot is weak (0.08 N, 0.0065 N m at the cap), so a linear PD law saturates at
millimetre errors. Instead the position error sets a rate setpoint that respects what the robot
can do: at most rate_max, and no faster than it can still brake from, sqrt(2 accel_max |e|); close
in it is linear, kp |e|. A rate loop turns the rate error into force. Integral action absorbs what
the model does not know (net buoyancy, thrust-curve mismatch, a current); it integrates only in the
linear region near the setpoint and only while the allocator granted the whole demand, so it cannot
wind up during a large step or a push.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class CascadeGains:
    """Gains of one axis. inertia is kg (or kg m^2 for yaw); rates in units/s."""

    kp_per_s: float
    kv_per_s: float
    ki_per_s: float
    rate_max: float
    accel_max: float
    inertia: float
    integral_limit: float


@dataclass
class CascadeAxis:
    """One axis: error (m or rad) and measured rate -> force (N) or torque (N m)."""

    gains: CascadeGains
    integral: float = field(default=0.0)

    def rate_setpoint(self, error: float) -> float:
        """Rate setpoint (units/s) for a position error, braking-limited and capped."""
        g = self.gains
        magnitude = min(
            g.rate_max, g.kp_per_s * abs(error), math.sqrt(2.0 * g.accel_max * abs(error))
        )
        return math.copysign(magnitude, error)

    def update(self, error: float, rate: float, dt_s: float, granted: bool) -> float:
        """Output for this tick. granted: the previous output was fully allocated."""
        g = self.gains
        rate_sp = self.rate_setpoint(error)
        # Linear region: the proportional term, not a limit, sets the rate (no integration while
        # the setpoint is capped or braking-limited, i.e. mid-step).
        linear_region = g.kp_per_s * abs(error) <= min(
            g.rate_max, math.sqrt(2.0 * g.accel_max * abs(error))
        )
        if granted and linear_region and dt_s > 0.0:
            stiffness = g.inertia * g.kv_per_s * g.kp_per_s
            self.integral += g.ki_per_s * stiffness * error * dt_s
            self.integral = max(-g.integral_limit, min(g.integral_limit, self.integral))
        return g.inertia * g.kv_per_s * (rate_sp - rate) + self.integral

    def reset(self) -> None:
        self.integral = 0.0
