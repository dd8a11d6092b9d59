"""Speed-limited cascade controllers for depth and heading (docs/model.md section 5).

The thrust of this robot is weak (0.08 N, 0.0065 N m at the cap), so a linear PD law saturates at
millimetre errors. Instead the position error sets a rate setpoint that respects what the robot
can do: at most rate_max, and no faster than it can still brake from, sqrt(2 accel_max |e|); close
in it is linear, kp |e|. A rate loop turns the rate error into force, plus
the drag at the rate setpoint fed forward. Integral action absorbs what
the model does not know (net buoyancy, thrust-curve mismatch, a current); it integrates only in the
linear region near the setpoint and only while the allocator granted the whole demand, so it cannot
wind up during a large step or a push.

rate_max and accel_max need not be fixed numbers: authority_limits derives them from the largest
force the allocator gives on the axis (pilot.py does, per failed set), so a move uses what the
motors can give and brakes with what they can give.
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
    # Drag of the axis, F = drag_lin v + drag_quad v |v| (N s/m, N s^2/m^2 or per rad): fed
    # forward at the rate setpoint, so the rate loop's proportional term need not hold it (it
    # would lag the setpoint by drag / (inertia kv)). 0: none.
    drag_lin: float = 0.0
    drag_quad: float = 0.0


def authority_limits(
    force_max: float, inertia: float, drag_lin: float, drag_quad: float, margin: float
) -> tuple[float, float]:
    """(rate_max, accel_max) of an axis whose motors give at most force_max (N or N m), keeping
    the fraction 1 - margin for disturbances, the integral and the other layers: the speed at
    which drag (drag_lin v + drag_quad v^2) takes all of margin * force_max, and the acceleration
    that force gives the inertia (incl. added mass) from rest. Braking with it is conservative:
    the drag then helps. Both 0 if the axis has no authority."""
    usable = max(0.0, margin * force_max)
    if drag_quad > 0.0:
        rate = (math.sqrt(drag_lin * drag_lin + 4.0 * drag_quad * usable) - drag_lin) / (
            2.0 * drag_quad
        )
    else:
        rate = usable / drag_lin if drag_lin > 0.0 else math.inf
    return rate, usable / inertia


@dataclass
class CascadeAxis:
    """One axis: error (m or rad) and measured rate -> force (N) or torque (N m)."""

    gains: CascadeGains
    integral: float = field(default=0.0)

    def _rate(self, error: float) -> tuple[float, bool]:
        """The rate setpoint (units/s) for a position error, braking-limited and capped, and
        whether the proportional term, not a limit, sets it (the linear region)."""
        g = self.gains
        error_abs = abs(error)
        proportional = g.kp_per_s * error_abs
        limit = min(g.rate_max, math.sqrt(2.0 * g.accel_max * error_abs))
        return math.copysign(min(proportional, limit), error), proportional <= limit

    def rate_setpoint(self, error: float) -> float:
        """Rate setpoint (units/s) for a position error, braking-limited and capped."""
        return self._rate(error)[0]

    def update(self, error: float, rate: float, dt_s: float, granted: bool) -> float:
        """Output for this tick. granted: the previous output was fully allocated."""
        g = self.gains
        # No integration outside the linear region: while the setpoint is capped or
        # braking-limited, i.e. mid-step.
        rate_sp, linear_region = self._rate(error)
        if granted and linear_region and dt_s > 0.0:
            stiffness = g.inertia * g.kv_per_s * g.kp_per_s
            self.integral += g.ki_per_s * stiffness * error * dt_s
            self.integral = max(-g.integral_limit, min(g.integral_limit, self.integral))
        drag = (g.drag_lin + g.drag_quad * abs(rate_sp)) * rate_sp
        return g.inertia * g.kv_per_s * (rate_sp - rate) + drag + self.integral

    def reset(self) -> None:
        self.integral = 0.0
