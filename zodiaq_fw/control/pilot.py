"""One control step: estimates and setpoints -> wrench layers -> allocation -> 12 throttles.

Pure composition of the depth and heading cascades, the open-loop planar command (F = m a in the
mission frame, rotated into the body with the estimated attitude) and the prioritised allocator:
the fault-tolerant one (allocation_ft.py: each motor's speed and spin, failed motors left out;
its spin state is kept here between ticks and survives reset()) or the paper's pair law
(allocation.py; it cannot leave a motor out, so a failed motor's throttle is only zeroed and the
wrench it reports is then what the pair law meant, not what the robot gets).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from zodiaq_fw.control.allocation import (
    ThrustCurve,
    allocate,
    pair_axis_limits,
    pair_speeds,
)
from zodiaq_fw.control.allocation_ft import (
    FtModel,
    SpinParams,
    SpinState,
    allocate_ft,
    axis_limits,
    motor_speeds,
    present_limits,
    start_spins,
)
from zodiaq_fw.control.attitude import (
    heading_to_yaw_deg,
    rotate,
    world_to_body,
    world_to_body_rows,
    wrap_deg,
)
from zodiaq_fw.control.controllers import CascadeAxis, CascadeGains, authority_limits
from zodiaq_fw.control.estimation import Estimate
from zodiaq_fw.control.modes import Mode, Setpoints
from zodiaq_fw.geometry import N_MOTORS, PairMixingModel


@dataclass(frozen=True)
class PilotParams:
    mixing: PairMixingModel
    mass_kg: float  # for F = m a on planar commands (model.md section 5)
    omega_max_radps: float
    cap: float  # fraction of omega_max
    thrust_curve: ThrustCurve
    depth: CascadeGains  # inertia = mass + added mass, kg
    heading: CascadeGains  # inertia = I_zz, kg m^2
    blind_throttle: float = 0.5  # BLIND: largest |throttle| of the fixed upward thrust
    ft: FtModel | None = None  # the fault-tolerant allocator's model; None: the pair law
    # Full authority: (linear, quadratic) drag of heave (N s/m, N s^2/m^2) and yaw (N m s/rad,
    # N m s^2/rad^2). Given, each cascade's rate_max and accel_max are derived from the
    # allocator's limits for the failed set (authority_limits with authority_margin), the gains'
    # own values staying as upper caps; None: the gains' values as they are.
    heave_drag: tuple[float, float] | None = None
    yaw_drag: tuple[float, float] | None = None
    authority_margin: float = 0.85
    braking_margin: float = 0.6  # the share of the opposite force depth braking counts on


@dataclass(frozen=True)
class PilotOutput:
    throttles: tuple[float, ...]  # omega / omega_max, motor 1..12
    depth_force_n: float  # demanded, down positive
    yaw_torque_nm: float  # demanded, about +z
    scales: tuple[float, float, float]  # shares granted to depth, heading, planar
    vertical_accel_mps2: float  # achieved by the depth layer, down positive (estimator input)
    # Achieved [tau_z, Fx, Fy, Fz] (N m, N; body frame, about the CM) per the allocator's model,
    # and the layers' total demand less it (what could not be allocated).
    wrench: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    unallocated: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


_ZERO = (0.0,) * N_MOTORS
# BLIND asks for more upward force than the motors give: the allocator scales it to the cap,
# keeping its direction, and the throttles are then scaled down to blind_throttle.
_BLIND_FORCE_N = 1.0
# A neutrally buoyant robot cannot rise above the depth where its top breaks the surface: it
# loses ~0.35 N of buoyancy per mm above that, against 0.08 N of thrust. So near the top SURFACE
# pushes up with at most this force (N, about a quarter of the heave limit at the cap) and stops
# integrating, instead of winding up to full thrust for ever against the water line.
SURFACE_HOLD_FORCE_N = 0.02
SURFACE_NEAR_M = 0.15  # "near the top": within this of the SURFACE depth setpoint (m)
# SURFACE rises on at most this share of the heave the allocator gives, whatever the moves'
# authority_margin: with the pair law and a lost HAT (whose motors it cannot leave out) 0.85 left
# the heading 44 deg off on the way up (0x61, seeds 1-5), 0.8 within 2 deg.
SURFACE_RISE_SHARE = 0.8
# The ft allocator reverses no motor while the demand uses less than half the room along itself:
# holding still against sensor noise, reversals won on the reach would wander the spins (fewer
# motor writes too), e.g. to spins with 0.065 N of heave against the start spins' 0.104 N.
FT_SPINS = SpinParams(reach_below=2.0)


class Pilot:
    """Holds the two cascades' state between ticks."""

    def __init__(self, params: PilotParams) -> None:
        self.params = params
        self.depth_axis = CascadeAxis(params.depth)
        self.heading_axis = CascadeAxis(params.heading)
        self._granted = (True, True)
        self.failed: tuple[int, ...] = ()  # motors 1..12 left out of the allocation, ascending
        # Motors the failed-motor monitor leaves out for a probe (motor_monitor.py): the ft
        # allocator gives the same wrench without them; the limits stay the failed set's.
        self.probe: tuple[int, ...] = ()
        # The ft allocator starts in the spins with the most heave both ways (the motors are at
        # rest: any spins are free now); the pair law's if there is no ft model.
        self._spins = SpinState.initial(start_spins(params.ft) if params.ft is not None else None)
        self._heave_limits = (math.inf, math.inf)  # the failed set's best, up and down (N)
        self._heave_now = self._heave_limits  # what the present spins give of it (ft), N
        self._depth_gains = (params.depth, params.depth)  # for rising, for going deeper
        self._limits_of: object = None  # the allocator facets _follow_spins last saw
        self._axis_limits: dict[tuple[int, ...], tuple[float, float, float]] = {}
        self._derive_limits()

    def set_failed(self, motors: Sequence[int]) -> None:
        """Motors (1..12) to leave out from the next tick on (the spins are kept)."""
        failed = tuple(sorted(set(motors)))
        if failed != self.failed:
            self.failed = failed
            self._derive_limits()

    def axis_limits(self, failed: Sequence[int]) -> tuple[float, float, float]:
        """(heave up N, heave down N, yaw N m) the allocator gives with `failed` left out; kept
        per failed set (a search over spins: some 20 ms here, several times that on a Pi)."""
        key = tuple(sorted(set(failed)))
        limits = self._axis_limits.get(key)
        if limits is None:
            p = self.params
            if p.ft is not None:
                limits = axis_limits(p.ft, key)
            else:  # the pair law cannot leave a motor out: its limits are those of all 12
                limits = pair_axis_limits(p.mixing, self._cap_radps)
            self._axis_limits[key] = limits
        return limits

    def _derive_limits(self) -> None:
        """Each cascade's rate and acceleration limits from what the allocator gives the present
        failed set (the integrals are kept)."""
        p = self.params
        fz_up, fz_down, tz = self.axis_limits(self.failed)
        self._heave_limits = self._heave_now = (fz_up, fz_down)
        if p.heave_drag is None or p.yaw_drag is None:
            return
        # Braking a turn needs torque against the spins that made it: motors slow down and
        # reverse one at a time, so the turn brakes on what fixed spins give either way, the
        # pair law's yaw limit (the ft start spins give more: 0.0078 against 0.0065 N m; with
        # failed motors no more than the failed set's best).
        _, _, tz_brake = pair_axis_limits(p.mixing, self._cap_radps)
        self._limit_depth(fz_up, fz_down)
        # (A turn brakes mostly on the drag, and on authority_margin of that torque: the half
        # turn overshot 0.1-0.2 deg, as-built robots' heading steps held their bars.)
        self.heading_axis.gains = self._limited(
            p.heading, tz, min(tz, tz_brake), p.yaw_drag, p.authority_margin
        )
        self._limits_of = None

    def _limited(
        self,
        gains: CascadeGains,
        cruise: float,
        brake: float,
        drag: tuple[float, float],
        brake_margin: float,
    ) -> CascadeGains:
        """gains with the rate the force `cruise` holds against the drag and the braking
        acceleration brake_margin of the force `brake` gives (N or N m), capped by the gains'
        own values."""
        rate, _ = authority_limits(cruise, gains.inertia, *drag, self.params.authority_margin)
        _, accel = authority_limits(brake, gains.inertia, *drag, brake_margin)
        return replace(
            gains,
            rate_max=min(gains.rate_max, rate),
            accel_max=min(gains.accel_max, accel),
            drag_lin=drag[0],
            drag_quad=drag[1],
        )

    def _limit_depth(self, fz_up: float, fz_down: float) -> None:
        """Depth gains per direction: going deeper (error > 0) cruises on the downward force
        (body -z) and brakes with the upward one; rising the other way round."""
        p = self.params
        assert p.heave_drag is not None
        self._depth_gains = (
            self._limited(p.depth, fz_up, fz_down, p.heave_drag, p.braking_margin),
            self._limited(p.depth, fz_down, fz_up, p.heave_drag, p.braking_margin),
        )

    def _follow_spins(self) -> None:
        """Depth moves within what the ft allocator's present spins give, where they give less
        than the failed set's best: a reversal needs a slow motor, so while a move keeps the
        motors fast the spins stay, and braking must use what they give. Rechecked only when the
        allocator's facets change (a reversal, a failed set). Heading keeps its limits: a turn
        wins its spins by reversals while the torque asked is cut short, and brakes on the pair
        law's torque (_derive_limits)."""
        p = self.params
        cache = self._spins.cache
        if p.ft is None or p.heave_drag is None or cache is None or cache is self._limits_of:
            return
        self._limits_of = cache
        present = present_limits(p.ft, self._spins)
        if present is not None:
            best_up, best_down = self._heave_limits
            self._heave_now = (min(best_up, present[0]), min(best_down, present[1]))
            self._limit_depth(*self._heave_now)

    def reset(self) -> None:
        """Loops reset; the allocator's spins are kept (resetting them could reverse motors that
        still turn)."""
        self.depth_axis.reset()
        self.heading_axis.reset()
        self._granted = (True, True)

    def off(self) -> PilotOutput:
        """All motors off, loops reset (IDLE, or HOLD without fresh sensors)."""
        self.reset()
        return PilotOutput(_ZERO, 0.0, 0.0, (0.0, 0.0, 0.0), 0.0)

    def step(self, dt_s: float, est: Estimate, sp: Setpoints) -> PilotOutput:
        p = self.params
        if sp.mode is Mode.IDLE:
            return self.off()
        if sp.mode is Mode.DIRECT:
            self.reset()
            capped = tuple(max(-p.cap, min(p.cap, t)) for t in sp.direct_throttles)
            return PilotOutput(capped, 0.0, 0.0, (0.0, 0.0, 0.0), 0.0)
        if sp.mode is Mode.BLIND:
            return self._blind_ascent(est)
        heading_hold = sp.heading_hold and est.heading_ok
        if not heading_hold:
            self.heading_axis.reset()

        depth_error_m = sp.depth_m - est.depth_m
        self.depth_axis.gains = self._depth_gains[depth_error_m > 0.0]
        depth_force_n = self.depth_axis.update(depth_error_m, est.vz_mps, dt_s, self._granted[0])
        depth_force_n, depth_limited = self._surface_force(sp, est, depth_force_n)
        # Yaw grows counter-clockwise, compass heading clockwise: the yaw error is minus the
        # heading error, taken the short way round.
        yaw_error_rad = -math.radians(wrap_deg(sp.heading_deg - est.heading_deg))
        yaw_torque_nm = (
            self.heading_axis.update(yaw_error_rad, est.yaw_rate_radps, dt_s, self._granted[1])
            if heading_hold
            else 0.0
        )

        # Depth force along world down, planar force (F = m a) in the mission frame: both into
        # the body with the estimated attitude.
        yaw_rad = math.radians(heading_to_yaw_deg(est.heading_deg))
        mission_yaw = math.radians(heading_to_yaw_deg(sp.mission_heading_deg))
        cm, sm = math.cos(mission_yaw), math.sin(mission_yaw)
        ax, ay = (sp.accel_x_mps2, sp.accel_y_mps2) if heading_hold else (0.0, 0.0)
        planar_w = (p.mass_kg * (cm * ax - sm * ay), p.mass_kg * (sm * ax + cm * ay), 0.0)
        to_body = world_to_body_rows(est.roll_rad, est.pitch_rad, yaw_rad)
        layers = [
            (0.0, *rotate(to_body, (0.0, 0.0, -depth_force_n))),
            (yaw_torque_nm, 0.0, 0.0, 0.0),
            (0.0, *rotate(to_body, planar_w)),
        ]
        throttles, scales, wrench = self._allocate(layers)
        d_scale, h_scale, pl_scale = scales
        self._granted = (d_scale >= 1.0 - 1e-9 and not depth_limited, h_scale >= 1.0 - 1e-9)
        (_, dx, dy, dz), (hz, _, _, _), (_, px, py, pz) = layers
        tz, fx, fy, fz = wrench
        return PilotOutput(
            throttles=throttles,
            depth_force_n=depth_force_n,
            yaw_torque_nm=yaw_torque_nm,
            scales=(d_scale, h_scale, pl_scale),
            vertical_accel_mps2=d_scale * depth_force_n / p.depth.inertia,
            wrench=wrench,
            unallocated=(hz - tz, dx + px - fx, dy + py - fy, dz + pz - fz),
        )

    def _surface_force(self, sp: Setpoints, est: Estimate, force_n: float) -> tuple[float, bool]:
        """The depth force (N, down positive) SURFACE asks for, and whether it was cut.

        Near the top: up at most SURFACE_HOLD_FORCE_N. On the way up: within SURFACE_RISE_SHARE of
        the heave the allocator gives each way now (the failed set's, with ft its present
        spins'). The rate loop alone would ask for several times
        what the motors give whenever the speed is off its setpoint (15 kg at 1/s against 0.03
        m/s is 0.4 N), and the depth layer, allocated first, would then take every motor and
        leave the heading none, for the ten seconds and more a rise from rest takes on eight
        motors (a lost HAT): the heading wandered 20 deg. The cut costs the rise nothing once it
        cruises (its speed limit is what that share holds against the drag)."""
        if sp.mode is not Mode.SURFACE:
            return force_n, False
        if est.depth_m < sp.depth_m + SURFACE_NEAR_M:
            up_n, down_n = SURFACE_HOLD_FORCE_N, math.inf
        else:
            up_n, down_n = (SURFACE_RISE_SHARE * f for f in self._heave_now)
        cut = max(-up_n, min(down_n, force_n))
        return cut, cut != force_n

    def _allocate(
        self, layers: list[tuple[float, float, float, float]]
    ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, float, float, float]]:
        """Throttles, shares and achieved wrench of the layers, by the configured allocator."""
        p = self.params
        cap = self._cap_radps
        if p.ft is not None:
            left_out = self.failed + self.probe if self.probe else self.failed
            result = allocate_ft(p.ft, layers, self._spins, left_out, FT_SPINS)
            self._spins = result.state
            self._follow_spins()
            speeds = motor_speeds(result.speeds_radps, cap, p.thrust_curve).tolist()
            tz, fx, fy, fz = result.wrench.tolist()
            scales = result.scales
        else:
            pair = allocate(p.mixing, layers, cap)
            speeds = pair_speeds(pair.pair_inputs_radps, cap, p.thrust_curve)
            for motor in self.failed:
                speeds[motor - 1] = 0.0
            tz, fx, fy, fz = pair.wrench
            scales = pair.scales
        omega_max = p.omega_max_radps
        return tuple([s / omega_max for s in speeds]), scales, (tz, fx, fy, fz)

    @property
    def _cap_radps(self) -> float:
        return self.params.cap * self.params.omega_max_radps

    def _blind_ascent(self, est: Estimate) -> PilotOutput:
        """A fixed upward thrust with no depth feedback: world-up force on the tilt the IMU gives
        (level when it is stale too), scaled so no motor exceeds blind_throttle."""
        self.reset()
        p = self.params
        roll, pitch = (est.roll_rad, est.pitch_rad) if est.heading_ok else (0.0, 0.0)
        up_b = world_to_body(roll, pitch, 0.0, (0.0, 0.0, _BLIND_FORCE_N))
        at_cap, _, _ = self._allocate([(0.0, *up_b)])
        peak = max(abs(t) for t in at_cap)
        scale = p.blind_throttle / peak if peak > 0.0 else 0.0
        return PilotOutput(tuple(t * scale for t in at_cap), 0.0, 0.0, (0.0, 0.0, 0.0), 0.0)
