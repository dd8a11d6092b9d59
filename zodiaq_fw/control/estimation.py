"""State estimation for the two closed loops: depth and vertical speed, heading and yaw rate.

The Estimator owns everything between raw samples and the Estimate the pilot and the safety rules
read: the depth zero, the plausibility checks that tell a lying sensor from a silent one, tilt,
the compass calibration (compass_cal.py) and the two filters.

Depth: a Kalman filter on the pressure depth, driven by the commanded vertical acceleration as a
known input, with a bias state for what that input does not explain. Heading: the gyro integrates
yaw rate between magnetometer fixes, and a fixed-gain correction pulls the estimate to the
tilt-compensated magnetic heading (the magnetometer is noisy but unbiased; the gyro is smooth but
drifts).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from zodiaq_fw.control.attitude import (
    tilt_compensated_heading_deg,
    tilt_from_accel,
    wrap_deg,
)
from zodiaq_fw.control.compass_cal import CompassCal
from zodiaq_fw.control.depth_zero import DepthZero

# The depth filter's state on plain floats: x = (d, v, b), then P's upper triangle
# (p00, p01, p02, p11, p12, p22); numpy's per-call cost exceeds this arithmetic at this size.
_KalmanState = tuple[float, float, float, float, float, float, float, float, float]


def _kalman_predict(
    s: _KalmanState, dt_s: float, accel_mps2: float, q_accel: float, q_bias: float
) -> _KalmanState:
    """x' = F x + g a, P' = F P F^T + Q: F = [[1, dt, h], [0, 1, dt], [0, 0, 1]], g = (h, dt, 0),
    h = dt^2 / 2, Q = q_accel g g^T + diag(0, 0, q_bias dt) (q: variances, per s for the bias)."""
    d, v, b, p00, p01, p02, p11, p12, p22 = s
    h = 0.5 * dt_s * dt_s
    # Rows 0 and 1 of F P (its row 2 is P's own); F P F^T then takes F's rows again.
    fp00 = p00 + dt_s * p01 + h * p02
    fp01 = p01 + dt_s * p11 + h * p12
    fp02 = p02 + dt_s * p12 + h * p22
    fp11, fp12 = p11 + dt_s * p12, p12 + dt_s * p22
    return (
        d + dt_s * v + h * b + h * accel_mps2,
        v + dt_s * b + dt_s * accel_mps2,
        b,
        fp00 + dt_s * fp01 + h * fp02 + h * h * q_accel,
        fp01 + dt_s * fp02 + h * dt_s * q_accel,
        fp02,
        fp11 + dt_s * fp12 + dt_s * dt_s * q_accel,
        fp12,
        p22 + q_bias * dt_s,
    )


def _kalman_update(s: _KalmanState, depth_m: float, r_depth: float) -> _KalmanState:
    """Fuse depth z (m) of variance r: k = P[:, 0] / (P00 + r), x' = x + k (z - d),
    P' = P - k P[0, :]."""
    d, v, b, p00, p01, p02, p11, p12, p22 = s
    sigma = p00 + r_depth
    k0, k1, k2 = p00 / sigma, p01 / sigma, p02 / sigma
    innovation = depth_m - d
    return (
        d + k0 * innovation,
        v + k1 * innovation,
        b + k2 * innovation,
        p00 - k0 * p00,
        p01 - k0 * p01,
        p02 - k0 * p02,
        p11 - k1 * p01,
        p12 - k1 * p02,
        p22 - k2 * p02,
    )


@dataclass
class DepthFilter:
    """Kalman filter on x = [depth_m, vz_mps, bias_mps2] (down positive).

    The commanded vertical acceleration is a known input; bias_mps2 is what the model does not
    explain (net buoyancy, drag, thrust error), a random walk, so a constant disturbance cannot
    bias the depth estimate.
    accel_noise_mps2: white acceleration noise; bias_walk_mps2: bias drift per sqrt(s);
    depth_noise_m: standard deviation of one depth sample.
    x (3,) and the symmetric covariance p (3, 3) read and set as numpy arrays; the state itself
    is kept, and every tick's arithmetic done, on floats (_kalman_predict, _kalman_update).
    """

    accel_noise_mps2: float
    bias_walk_mps2: float
    depth_noise_m: float
    _s: _KalmanState | None = field(default=None, repr=False)

    @property
    def ready(self) -> bool:
        return self._s is not None

    @property
    def depth_m(self) -> float:
        return self._s[0] if self._s is not None else math.nan

    @property
    def vz_mps(self) -> float:
        return self._s[1] if self._s is not None else math.nan

    @property
    def x(self) -> np.ndarray | None:
        """[depth_m, vz_mps, bias_mps2], or None before the first sample."""
        return None if self._s is None else np.array(self._s[:3])

    @property
    def p(self) -> np.ndarray | None:
        """The state's covariance (3, 3), or None before the first sample."""
        if self._s is None:
            return None
        _, _, _, p00, p01, p02, p11, p12, p22 = self._s
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])

    @p.setter
    def p(self, cov: np.ndarray) -> None:
        """Replace the covariance (symmetric, 3 x 3; the upper triangle is taken)."""
        if self._s is None:
            raise ValueError("depth filter: no state yet (reset or update first)")
        (p00, p01, p02), (_, p11, p12), (_, _, p22) = np.asarray(cov, dtype=float).tolist()
        self._s = (*self._s[:3], p00, p01, p02, p11, p12, p22)

    def clear(self) -> None:
        """Forget the state: the next depth sample starts the filter again."""
        self._s = None

    def reset(self, depth_m: float) -> None:
        self._s = (
            float(depth_m),
            0.0,
            0.0,
            self.depth_noise_m**2,
            0.0,
            0.0,
            0.02**2,
            0.0,
            0.005**2,
        )

    def predict(self, dt_s: float, accel_mps2: float) -> None:
        """Propagate by dt_s with the known vertical acceleration (m/s^2, down positive)."""
        self.fuse(dt_s, accel_mps2, ())

    def update(self, depth_m: float) -> None:
        """Fuse one depth sample (m); the first one starts the filter."""
        self.fuse(0.0, 0.0, (depth_m,))

    def fuse(self, dt_s: float, accel_mps2: float, depths_m: Iterable[float]) -> None:
        """predict(dt_s, accel_mps2), then update() with each depth sample in turn."""
        s = self._s
        if s is not None and dt_s > 0.0:
            q_accel, q_bias = self.accel_noise_mps2**2, self.bias_walk_mps2**2
            s = _kalman_predict(s, dt_s, accel_mps2, q_accel, q_bias)
        r_depth = self.depth_noise_m**2
        for depth_m in depths_m:
            if s is None:
                self.reset(depth_m)
                s = self._s
            else:
                s = _kalman_update(s, depth_m, r_depth)
        self._s = s


@dataclass
class HeadingFilter:
    """Complementary filter on compass heading (deg) with the gyro's yaw rate.

    mag_gain: fraction of the magnetometer innovation taken per fix (0..1].
    """

    mag_gain: float
    heading_deg: float | None = None
    yaw_rate_radps: float = 0.0

    @property
    def ready(self) -> bool:
        return self.heading_deg is not None

    def predict(self, dt_s: float, yaw_rate_radps: float) -> None:
        """Integrate the yaw rate (rad/s, CCW positive about +z) over dt_s."""
        self.yaw_rate_radps = yaw_rate_radps
        if self.heading_deg is not None and dt_s > 0.0:
            # Compass heading runs clockwise: a positive yaw rate lowers it.
            self.heading_deg = (self.heading_deg - math.degrees(yaw_rate_radps) * dt_s) % 360.0

    def update(self, mag_heading_deg: float) -> None:
        """Fuse one tilt-compensated magnetic heading (deg)."""
        if self.heading_deg is None:
            self.heading_deg = mag_heading_deg % 360.0
            return
        innovation = wrap_deg(mag_heading_deg - self.heading_deg)
        self.heading_deg = (self.heading_deg + self.mag_gain * innovation) % 360.0


def yaw_rate_from_gyro(gyro_radps: Sequence[float], roll_rad: float, pitch_rad: float) -> float:
    """Euler yaw rate (rad/s) from body rates: (q sin r + w cos r) / cos p."""
    _, q, r = map(float, gyro_radps)
    return (q * math.sin(roll_rad) + r * math.cos(roll_rad)) / max(math.cos(pitch_rad), 0.1)


# -- plausibility: catch a lying part, not only a silent one ----------------------------------
ADC_RAIL = (0, (1 << 24) - 1)  # MS5837 ADC values no real conversion gives
DEPTH_MIN_M = -0.5  # above the water: a sensor reading this is lying
DEPTH_BEYOND_LIMIT_M = 5.0  # deeper than max_depth_m by this: lying
# The robot moves well below this (full-cap heave ~0.04 m/s, a 0.5 N push ~0.1 m/s), so a jump
# faster than this between valid samples is the sensor, not the robot.
MAX_DEPTH_RATE_MPS = 0.25
DEPTH_JUMP_MARGIN_M = 0.05  # plus this, for noise (25 sigma of one sample)
DEPTH_FROZEN_S = 2.0  # raw D1 and D2 both unchanged this long: a stuck converter
# After this long without a valid depth sample (s; the sensor gives one every 25 ms) the jump
# allowance has grown wide: a garbage-spewing sensor's one plausible value among thousands once
# passed it and was believed (7.5 m at a true 0.2 m). Depth then counts as back only after
# DEPTH_CONFIRM_SAMPLES in a row, each within the allowance of the one before.
DEPTH_CONFIRM_AFTER_S = 0.5
DEPTH_CONFIRM_SAMPLES = 3
G_MPS2 = 9.80665
ACCEL_TOLERANCE_MPS2 = 3.0  # |accel| this far from g is not a slow robot
MAG_RANGE_UT = (15.0, 80.0)  # the Earth's field anywhere, after hard-iron removal
IMU_FROZEN_S = 1.0  # every raw axis unchanged this long: a stuck chip
# REPEATS_ARE_NOT_NEW: a depth or IMU sample whose raw values are exactly the last one's brings
# nothing new. It is not fused (the filters predict through it) and not valid (the sample age
# grows, so a sensor that freezes is lost after sensor_lost_s as a silent one is), but it is a
# fault only once frozen for DEPTH_FROZEN_S / IMU_FROZEN_S (then the part is set up again).
# Fused, a freeze just under those limits, again and again, flew the loops on stale data: the
# believed heading 7.4 deg behind in a turn, a depth step overshooting 3.2 cm. A live BNO055
# never repeats all 18 bytes (accelerometer and gyro noise); a live MS5837 repeats D1 in about
# 1 % of samples here (D2 is converted every tenth): those are skipped, which costs nothing.
# Temperature and humidity both exactly unchanged over three 0.5 Hz readings: a stuck SHT31. Its
# noise is tens of counts on each word, so a live one repeats both words about once in 6,000
# readings, and twice running practically never. Three readings span two periods (4 s) give or
# take the bus's jitter: a threshold of exactly 4 s missed a 5 s freeze when the third reading
# came a few microseconds early; half a period less counts three readings whatever the jitter.
ENV_FROZEN_S = 3.0
HULL_TEMP_RANGE_C = (-40.0, 125.0)  # the SHT31's range: outside it the reading is a lie


def _within_depth_rate(change_m: float, dt_s: float) -> bool:
    """A depth change the robot can make in dt_s (MAX_DEPTH_RATE_MPS, plus the noise margin)."""
    return abs(change_m) <= MAX_DEPTH_RATE_MPS * max(dt_s, 0.0) + DEPTH_JUMP_MARGIN_M


@dataclass(frozen=True)
class DepthReading:
    """One MS5837 measurement: compensated pressure (Pa), temperature (C), raw D1 and D2."""

    pressure_pa: float
    temperature_c: float
    d1: int
    d2: int


class ImuSample(Protocol):
    """One IMU reading in the body frame (drivers/bno055.py ImuReading is one)."""

    @property
    def accel_mps2(self) -> tuple[float, float, float]: ...
    @property
    def mag_ut(self) -> tuple[float, float, float]: ...
    @property
    def gyro_radps(self) -> tuple[float, float, float]: ...
    @property
    def fusion_heading_deg(self) -> float | None: ...


@dataclass(frozen=True)
class HullReading:
    """Temperature (C) and relative humidity (%RH) inside the hull, taken at t_s (loop time)."""

    temp_c: float
    rh_pct: float
    t_s: float


@dataclass(frozen=True)
class EstimatorParams:
    accel_noise_mps2: float
    bias_walk_mps2: float
    depth_noise_m: float
    mag_gain: float
    water_pa_per_m: float  # rho g
    max_depth_m: float  # the safety limit; readings far beyond it are implausible
    fresh_s: float  # a sample older than this is stale for control
    heading_source: str = "magnetometer"  # or "fusion" (the chip's euler heading)
    declination_deg: float = 0.0
    compass: CompassCal = CompassCal()  # at start; set_compass replaces it
    zero_samples: int = 20  # pressures averaged for a ZERO_DEPTH command


@dataclass(frozen=True)
class Estimate:
    depth_m: float
    vz_mps: float  # down positive
    heading_deg: float
    yaw_rate_radps: float  # CCW about +z
    roll_rad: float
    pitch_rad: float
    depth_ok: bool = True  # a valid depth sample within fresh_s
    heading_ok: bool = True  # a valid IMU sample within fresh_s
    mag_raw_ut: tuple[float, float, float] | None = None  # the uncalibrated field fused this tick
    # ... corrected by the compass calibration, the motors' stray field still in it
    mag_ut: tuple[float, float, float] | None = None


@dataclass
class _Freeze:
    """How long a raw value has stayed exactly the same."""

    value: object = None
    since_s: float = 0.0

    def unchanged_for(self, value: object, t_s: float) -> float:
        if value != self.value:
            self.value, self.since_s = value, t_s
        return t_s - self.since_s


class Estimator:
    """Fuses depth and IMU samples into an Estimate; rejects implausible samples with a reason.

    Pure: times come as arguments (loop time, s). Depth is relative to the zero set with
    `set_zero` (Pa). Samples are checked on arrival; only valid ones reach the filters and count
    as "valid" for the ages the safety rules read.
    """

    def __init__(self, params: EstimatorParams) -> None:
        self.p = params
        self.depth_filter = DepthFilter(
            params.accel_noise_mps2, params.bias_walk_mps2, params.depth_noise_m
        )
        self.heading_filter = HeadingFilter(params.mag_gain)
        self.zero: DepthZero | None = None  # the one owner of the depth zero in the daemon
        self.compass = params.compass
        # The motors' stray field at the magnetometer (uT in B per unit throttle, motors 1..12;
        # MotorCal) and the throttles they were last given: their sum is taken out of every
        # reading before the heading is computed.
        self.motor_field: tuple[tuple[float, float, float], ...] | None = None
        self.throttles: Sequence[float] = ()
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self.depth_valid_s = -math.inf
        self.imu_valid_s = -math.inf
        self._last_depth: tuple[float, float] | None = None  # (t_s, depth_m) of the last valid
        self._depth_freeze = _Freeze()
        self._depth_candidates: list[tuple[float, float]] = []  # (t_s, depth_m), after a gap
        self._imu_freeze = _Freeze()
        self._env_freeze = _Freeze()
        self.env: HullReading | None = None  # the last valid hull reading
        self._pressures: list[float] = []
        self._pending_depths: list[float] = []
        self._pending_imu: ImuSample | None = None
        self._restart_heading = False

    # -- inputs ----------------------------------------------------------------------------
    def set_zero(self, zero: DepthZero) -> None:
        """Take zero.pressure_pa as depth 0; the depth filter restarts from the next sample."""
        if not (math.isfinite(zero.pressure_pa) and zero.pressure_pa > 0.0):
            raise ValueError(f"zero pressure {zero.pressure_pa!r} Pa must be finite and > 0")
        self.zero = zero
        self.depth_filter.clear()
        self._last_depth = None

    def set_compass(self, cal: CompassCal) -> None:
        """Correct the magnetometer with cal from the next sample on."""
        self.compass = cal

    def depth_of(self, pressure_pa: float) -> float:
        assert self.zero is not None, "set_zero first"
        return (pressure_pa - self.zero.pressure_pa) / self.p.water_pa_per_m

    def add_depth(self, r: DepthReading, t_s: float) -> str:
        """Check and queue one depth reading taken at t_s; returns why it is invalid ("" if ok)."""
        frozen_s = self._depth_freeze.unchanged_for((r.d1, r.d2), t_s)
        reason = self._check_depth(r, t_s, frozen_s)
        if reason or frozen_s > 0.0:
            return reason  # a repeat: see REPEATS_ARE_NOT_NEW
        depth_m = self.depth_of(r.pressure_pa)
        self._last_depth = (t_s, depth_m)
        self.depth_valid_s = t_s
        self._pending_depths.append(depth_m)
        self._pressures = [*self._pressures[-(self.p.zero_samples - 1) :], r.pressure_pa]
        return ""

    def add_imu(self, s: ImuSample, t_s: float) -> str:
        """Check and queue one IMU sample taken at t_s; returns why it is invalid ("" if ok)."""
        frozen_s = self._imu_freeze.unchanged_for((s.accel_mps2, s.mag_ut, s.gyro_radps), t_s)
        reason = self._check_imu(s, t_s, frozen_s)
        if reason or frozen_s > 0.0:
            return reason  # a repeat: see REPEATS_ARE_NOT_NEW
        # A heading that went stale restarts from the compass: predicted on the last yaw rate
        # through a 40 s outage it came back 66 deg off, and took 2 s to converge while valid.
        self._restart_heading = self._restart_heading or t_s - self.imu_valid_s > self.p.fresh_s
        self.imu_valid_s = t_s
        self._pending_imu = s
        return ""

    def add_env(self, temp_c: float, rh_pct: float, t_s: float) -> str:
        """Check one hull reading taken at t_s; returns why it is invalid ("" if ok)."""
        lo, hi = HULL_TEMP_RANGE_C
        if not (lo <= temp_c <= hi and 0.0 <= rh_pct <= 100.0):
            return f"hull {temp_c:.1f} C, {rh_pct:.1f} %RH out of the sensor's range"
        frozen_s = self._env_freeze.unchanged_for((temp_c, rh_pct), t_s)
        if frozen_s >= ENV_FROZEN_S:
            return f"temperature and humidity unchanged for {frozen_s:.0f} s"
        self.env = HullReading(temp_c, rh_pct, t_s)
        return ""

    def recent_surface_pressure(self) -> float | None:
        """Mean of the last zero_samples valid pressures (Pa), for a ZERO_DEPTH command."""
        return sum(self._pressures) / len(self._pressures) if self._pressures else None

    # -- output ----------------------------------------------------------------------------
    def step(self, now_s: float, dt_s: float, vert_accel_mps2: float) -> Estimate | None:
        """Advance the filters to now_s; None until depth and heading have both been seen."""
        # Samples since the last tick are fused one by one (the depth sensor runs faster than
        # the tick); their time offsets within one tick are below the filters' resolution.
        self.depth_filter.fuse(dt_s, vert_accel_mps2, self._pending_depths)
        self._pending_depths = []
        imu, self._pending_imu = self._pending_imu, None
        mag_ut = None
        if imu is not None:
            self.roll_rad, self.pitch_rad = tilt_from_accel(imu.accel_mps2)
            rate = yaw_rate_from_gyro(imu.gyro_radps, self.roll_rad, self.pitch_rad)
            if self._restart_heading:
                self.heading_filter.heading_deg = None  # the next fix initialises it
                self._restart_heading = False
            self.heading_filter.predict(dt_s, rate)
            mag_ut = self.compass.correct(imu.mag_ut)
            self.heading_filter.update(self._measured_heading(imu, mag_ut))
        else:
            self.heading_filter.predict(dt_s, self.heading_filter.yaw_rate_radps)
        heading_deg = self.heading_filter.heading_deg
        if not self.depth_filter.ready or heading_deg is None:
            return None
        return Estimate(
            depth_m=self.depth_filter.depth_m,
            vz_mps=self.depth_filter.vz_mps,
            heading_deg=heading_deg,
            yaw_rate_radps=self.heading_filter.yaw_rate_radps,
            roll_rad=self.roll_rad,
            pitch_rad=self.pitch_rad,
            depth_ok=now_s - self.depth_valid_s <= self.p.fresh_s,
            heading_ok=now_s - self.imu_valid_s <= self.p.fresh_s,
            mag_raw_ut=None if imu is None else imu.mag_ut,
            mag_ut=mag_ut,
        )

    # -- checks ----------------------------------------------------------------------------
    def _check_depth(self, r: DepthReading, t_s: float, frozen_s: float) -> str:
        if r.d1 in ADC_RAIL or r.d2 in ADC_RAIL:
            return f"ADC at its rail (D1 {r.d1:#08x}, D2 {r.d2:#08x})"
        if frozen_s >= DEPTH_FROZEN_S:
            return f"raw D1 and D2 unchanged for {frozen_s:.1f} s"
        if self.zero is None:
            return "no depth zero"
        depth_m = self.depth_of(r.pressure_pa)
        deepest_m = self.p.max_depth_m + DEPTH_BEYOND_LIMIT_M
        if not (math.isfinite(depth_m) and DEPTH_MIN_M <= depth_m <= deepest_m):
            return f"depth {depth_m:.2f} m outside {DEPTH_MIN_M} .. {deepest_m:.1f} m"
        if self._last_depth is not None:
            t0_s, d0_m = self._last_depth
            if t_s - t0_s > DEPTH_CONFIRM_AFTER_S:
                return self._confirm_depth(depth_m, t_s, t_s - t0_s)
            if not _within_depth_rate(depth_m - d0_m, t_s - t0_s):
                return (
                    f"depth jumped {depth_m - d0_m:+.2f} m in {t_s - t0_s:.2f} s "
                    f"(the robot moves < {MAX_DEPTH_RATE_MPS} m/s)"
                )
        return ""

    def _confirm_depth(self, depth_m: float, t_s: float, gap_s: float) -> str:
        """After a gap in valid depth: "" once DEPTH_CONFIRM_SAMPLES samples in a row agree."""
        chain = self._depth_candidates
        if chain:
            t0_s, d0_m = chain[-1]
            near = t_s - t0_s <= DEPTH_CONFIRM_AFTER_S
            if not (near and _within_depth_rate(depth_m - d0_m, t_s - t0_s)):
                chain.clear()
        chain.append((t_s, depth_m))
        if len(chain) < DEPTH_CONFIRM_SAMPLES:
            return (
                f"depth {depth_m:.2f} m after {gap_s:.1f} s without a valid sample: "
                f"{len(chain)} of {DEPTH_CONFIRM_SAMPLES} agreeing samples"
            )
        chain.clear()
        return ""

    def _check_imu(self, s: ImuSample, t_s: float, frozen_s: float) -> str:
        ax, ay, az = s.accel_mps2
        accel = math.sqrt(ax * ax + ay * ay + az * az)
        if abs(accel - G_MPS2) > ACCEL_TOLERANCE_MPS2:
            return f"accelerometer magnitude {accel:.2f} m/s^2, want g +- {ACCEL_TOLERANCE_MPS2}"
        field_ut = math.hypot(*self._without_motors(self.compass.correct(s.mag_ut)))
        lo, hi = MAG_RANGE_UT
        if not lo <= field_ut <= hi:
            return f"magnetometer magnitude {field_ut:.1f} uT outside {lo:.0f}..{hi:.0f} uT"
        if frozen_s >= IMU_FROZEN_S:
            return f"raw IMU data unchanged for {frozen_s:.1f} s"
        return ""

    def _measured_heading(self, s: ImuSample, mag_ut: tuple[float, float, float]) -> float:
        if self.p.heading_source == "fusion" and s.fusion_heading_deg is not None:
            return (s.fusion_heading_deg + self.p.declination_deg) % 360.0
        return tilt_compensated_heading_deg(
            self._without_motors(mag_ut), self.roll_rad, self.pitch_rad, self.p.declination_deg
        )

    def _without_motors(self, mag_ut: tuple[float, float, float]) -> tuple[float, float, float]:
        """A corrected reading with the motors' stray field at their last throttles taken out."""
        field = self.motor_field
        if field is None or not self.throttles:
            return mag_ut
        x, y, z = mag_ut
        for t, (fx, fy, fz) in zip(self.throttles, field):
            if t:
                x, y, z = x - t * fx, y - t * fy, z - t * fz
        return x, y, z
