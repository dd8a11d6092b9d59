"""Depth Kalman filter, heading complementary filter and the gyro's Euler yaw rate."""

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zodiaq_fw.control.estimation import DepthFilter, HeadingFilter, yaw_rate_from_gyro

DT_S = 0.025  # 40 Hz depth samples (config/zodiaq.yaml)
DEPTH_NOISE_M = 0.002


def _depth_filter() -> DepthFilter:
    # The shipped configuration's values (config/zodiaq.yaml, control.depth and sensors.depth).
    return DepthFilter(accel_noise_mps2=0.001, bias_walk_mps2=0.001, depth_noise_m=DEPTH_NOISE_M)


def _run(
    f: DepthFilter,
    true_depth_m: Callable[[float], float],
    input_accel_mps2: float,
    duration_s: float,
    seed: int | None,
) -> np.ndarray:
    """Predict/update at 40 Hz; returns the depth error after each update (m)."""
    rng = np.random.default_rng(seed)
    errors = []
    for i in range(1, int(round(duration_s / DT_S)) + 1):
        t_s = i * DT_S
        f.predict(DT_S, input_accel_mps2)
        noise = rng.normal(0.0, DEPTH_NOISE_M) if seed is not None else 0.0
        f.update(true_depth_m(t_s) + noise)
        errors.append(f.depth_m - true_depth_m(t_s))
    return np.array(errors)


def test_first_sample_initialises() -> None:
    f = _depth_filter()
    assert not f.ready and math.isnan(f.depth_m), "want no estimate before the first sample"
    f.predict(DT_S, 0.01)  # ignored before the first sample
    f.update(1.25)
    assert f.ready and f.depth_m == 1.25 and f.vz_mps == 0.0, f"want (1.25, 0), got {f.x}"


def test_converges_to_constant_depth() -> None:
    f = _depth_filter()
    f.reset(0.9)  # 10 cm off
    errors = _run(f, lambda t: 1.0, 0.0, 60.0, seed=1)
    settled = errors[int(20.0 / DT_S) :]
    assert abs(settled.mean()) < 3e-4, (
        f"want mean error < 0.3 mm, got {settled.mean() * 1e3:.3f} mm"
    )
    assert settled.std() < DEPTH_NOISE_M, f"want less noise than one sample, got {settled.std()}"
    assert abs(f.vz_mps) < 2e-3, f"want vz ~ 0, got {f.vz_mps}"


def test_tracks_constant_velocity_ramp() -> None:
    f = _depth_filter()
    f.reset(0.5)
    v_mps = 0.03  # close to the robot's top speed
    errors = _run(f, lambda t: 0.5 + v_mps * t, 0.0, 60.0, seed=2)
    settled = errors[int(20.0 / DT_S) :]
    assert abs(settled.mean()) < 5e-4, f"want lag < 0.5 mm, got {settled.mean() * 1e3:.3f} mm"
    assert f.vz_mps == pytest.approx(v_mps, abs=2e-3), f"want vz {v_mps}, got {f.vz_mps}"


def _unexplained_accel_bias(f: DepthFilter, seed: int | None = 3) -> float:
    """Robot held still at 1 m while the input claims 0.002 m/s^2 (say, thrust against buoyancy)."""
    errors = _run(f, lambda t: 1.0, 0.002, 300.0, seed=seed)
    return float(errors[-int(60.0 / DT_S) :].mean())


def test_unexplained_acceleration_does_not_bias_depth() -> None:
    f = _depth_filter()
    f.reset(1.0)
    bias = _unexplained_accel_bias(f)
    assert abs(bias) < 5e-4, f"want unbiased depth (< 0.5 mm), got {bias * 1e3:.3f} mm"


def test_bias_state_learns_the_unexplained_acceleration() -> None:
    f = _depth_filter()
    f.reset(1.0)
    bias = _unexplained_accel_bias(f, seed=None)  # noise-free: the steady state itself
    assert abs(bias) < 1e-6, f"want depth error ~0, got {bias * 1e3:.4f} mm"
    assert f.x[2] == pytest.approx(-0.002, abs=1e-5), f"want bias state -0.002, got {f.x[2]}"


def test_bias_scenario_discriminates() -> None:
    """The scenario above does catch the old bug: with the bias state frozen (a 2-state filter)."""
    f = _depth_filter()
    f.reset(1.0)
    f.bias_walk_mps2 = 0.0
    cov = f.p
    cov[2, :] = cov[:, 2] = 0.0
    f.p = cov
    bias = _unexplained_accel_bias(f)
    assert bias > 2e-3, f"want a 2-state filter biased by > 2 mm, got {bias * 1e3:.3f} mm"


def test_heading_first_fix_initialises() -> None:
    h = HeadingFilter(mag_gain=0.1)
    assert not h.ready
    h.predict(1.0, 0.5)  # nothing to integrate yet
    assert h.heading_deg is None, f"want no heading before a fix, got {h.heading_deg}"
    h.update(370.0)
    assert h.heading_deg == pytest.approx(10.0), f"want 10, got {h.heading_deg}"


def test_heading_wraps_through_north_the_short_way() -> None:
    h = HeadingFilter(mag_gain=0.1, heading_deg=359.0)
    h.update(1.0)
    assert h.heading_deg == pytest.approx(359.2), f"want 359 + 0.1 x 2 = 359.2, got {h.heading_deg}"
    seen = []
    for _ in range(200):
        h.update(1.0)
        seen.append(h.heading_deg)
    off_arc = [x for x in seen if 1.0 + 1e-9 < x < 359.0]
    assert not off_arc, f"want every estimate on the short arc 359..1, got {off_arc[:3]}"
    assert h.heading_deg == pytest.approx(1.0, abs=1e-6), f"want 1.0, got {h.heading_deg}"


def test_heading_integrates_gyro_and_ccw_lowers_heading() -> None:
    h = HeadingFilter(mag_gain=0.1, heading_deg=90.0)
    for _ in range(20):
        h.predict(0.05, math.radians(10.0))  # 1 s at +10 deg/s, counter-clockwise
    assert h.heading_deg == pytest.approx(80.0), f"want 80 after CCW 10 deg, got {h.heading_deg}"
    assert h.yaw_rate_radps == pytest.approx(math.radians(10.0))
    h.predict(1.0, math.radians(-100.0))  # clockwise
    assert h.heading_deg == pytest.approx(180.0), f"want 180 after CW 100 deg, got {h.heading_deg}"
    h = HeadingFilter(mag_gain=0.1, heading_deg=5.0)
    h.predict(1.0, math.radians(10.0))
    assert h.heading_deg == pytest.approx(355.0), f"want 355 through north, got {h.heading_deg}"


def test_level_yaw_rate_is_gyro_z() -> None:
    got = yaw_rate_from_gyro(np.array([0.3, -0.2, 0.05]), 0.0, 0.0)
    assert got == pytest.approx(0.05), f"want r = 0.05, got {got}"


@settings(max_examples=200)
@given(
    st.floats(min_value=-0.5, max_value=0.5),
    st.floats(min_value=-0.5, max_value=0.5),
    st.floats(min_value=-1.0, max_value=1.0),
    st.floats(min_value=-1.0, max_value=1.0),
    st.floats(min_value=-1.0, max_value=1.0),
)
def test_yaw_rate_inverts_euler_kinematics(
    roll: float, pitch: float, roll_rate: float, pitch_rate: float, yaw_rate: float
) -> None:
    # Body rates of Z-Y-X Euler angles with the given Euler rates.
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    gyro = np.array(
        [
            roll_rate - yaw_rate * sp,
            pitch_rate * cr + yaw_rate * sr * cp,
            -pitch_rate * sr + yaw_rate * cr * cp,
        ]
    )
    got = yaw_rate_from_gyro(gyro, roll, pitch)
    assert got == pytest.approx(yaw_rate, abs=1e-9), f"want yaw rate {yaw_rate}, got {got}"


def test_the_motors_stray_field_is_taken_out_before_the_heading() -> None:
    """M2 adds (4, 0, 0) uT per unit throttle at the magnetometer: at 0.8 and facing east the
    raw reading turns the heading by about 8 deg; with the field and throttles known, none."""
    from dataclasses import dataclass

    from hw_sim.scenario import SHIPPED_CONFIG
    from zodiaq_fw.config import load_config
    from zodiaq_fw.control.depth_zero import DepthZero
    from zodiaq_fw.control.estimation import DepthReading, Estimator
    from zodiaq_fw.daemon import estimator_params

    @dataclass(frozen=True)
    class Imu:
        accel_mps2: tuple[float, float, float]
        mag_ut: tuple[float, float, float]
        gyro_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
        fusion_heading_deg: float | None = None

    stray = ((0.0, 0.0, 0.0), (4.0, 0.0, 0.0)) + ((0.0, 0.0, 0.0),) * 10
    throttles = (0.0, 0.8) + (0.0,) * 10
    # Level, the field's 22 uT horizontal part along the body's -y; the heading of the reading
    # without motors is the reference.
    earth = (0.0, -22.0, -42.0)
    biased = (earth[0] + 0.8 * 4.0, earth[1], earth[2])

    def heading(mag: tuple[float, float, float], compensate: bool) -> float:
        est = Estimator(estimator_params(load_config(SHIPPED_CONFIG)))
        est.set_zero(DepthZero(101325.0, None))
        if compensate:
            est.motor_field, est.throttles = stray, throttles
        est.add_depth(DepthReading(111000.0, 20.0, 1000, 2000), 0.0)
        assert est.add_imu(Imu((0.0, 0.0, 9.80665), mag), 0.0) == ""
        out = est.step(0.05, 0.05, 0.0)
        assert out is not None
        return out.heading_deg

    reference = heading(earth, compensate=False)
    off = (heading(biased, compensate=False) - reference + 180.0) % 360.0 - 180.0
    assert abs(off) > 7.0, f"the stray field should turn the heading, got {off:.2f} deg"
    fixed = (heading(biased, compensate=True) - reference + 180.0) % 360.0 - 180.0
    assert abs(fixed) < 1e-9, f"want the heading of the field without motors, got {fixed}"


def test_after_a_gap_depth_is_back_only_on_samples_that_agree() -> None:
    """After DEPTH_CONFIRM_AFTER_S without a valid sample, one plausible value among garbage is
    not believed (it once was: 7.5 m at a true 0.2 m, after 100 s of garbage); three in a row
    that agree are."""
    from hw_sim.scenario import SHIPPED_CONFIG
    from zodiaq_fw.config import load_config
    from zodiaq_fw.control.depth_zero import DepthZero
    from zodiaq_fw.control.estimation import (
        DEPTH_CONFIRM_AFTER_S,
        DEPTH_CONFIRM_SAMPLES,
        DepthReading,
        Estimator,
    )
    from zodiaq_fw.daemon import estimator_params

    est = Estimator(estimator_params(load_config(SHIPPED_CONFIG)))
    est.set_zero(DepthZero(101325.0, None))
    pa_per_m = est.p.water_pa_per_m
    raw = iter(range(1000, 100000))

    def add(depth_m: float, t_s: float) -> str:
        n = next(raw)  # raw values that change: not a frozen converter
        return est.add_depth(DepthReading(101325.0 + depth_m * pa_per_m, 20.0, n, n), t_s)

    assert add(0.2, 0.0) == "" and add(0.2, DT_S) == ""
    t = 100.0  # a long gap: the jump allowance alone would pass anything in range
    assert "1 of 3" in add(7.5, t), "want a lone plausible value after the gap held back"
    assert "1 of 3" in add(0.21, t + DT_S), "want a sample that disagrees to start again"
    for k in range(1, DEPTH_CONFIRM_SAMPLES - 1):
        assert add(0.21, t + (k + 1) * DT_S) != ""
    assert add(0.21, t + DEPTH_CONFIRM_SAMPLES * DT_S) == "", "want three that agree believed"
    assert est.depth_valid_s == t + DEPTH_CONFIRM_SAMPLES * DT_S
    # Without a gap, the usual check only: no wait.
    assert add(0.21, t + (DEPTH_CONFIRM_SAMPLES + 1) * DT_S) == ""
    assert DEPTH_CONFIRM_AFTER_S < t


@dataclass(frozen=True)
class Imu:
    """An IMU sample as the estimator takes it (the driver's ImuReading has these fields)."""

    accel_mps2: tuple[float, float, float]
    mag_ut: tuple[float, float, float]
    gyro_radps: tuple[float, float, float]
    fusion_heading_deg: float | None = None


def _estimator():  # type: ignore[no-untyped-def]
    """The shipped config's estimator, zeroed at the standard atmosphere."""
    from hw_sim.scenario import SHIPPED_CONFIG
    from zodiaq_fw.config import load_config
    from zodiaq_fw.control.depth_zero import DepthZero
    from zodiaq_fw.control.estimation import Estimator
    from zodiaq_fw.daemon import estimator_params

    est = Estimator(estimator_params(load_config(SHIPPED_CONFIG)))
    est.set_zero(DepthZero(101325.0, None))
    return est


def test_a_heading_that_went_stale_restarts_from_the_compass() -> None:
    """Predicted through an outage on the last yaw rate, the heading drifts; the first fix after
    it is taken whole, not blended in at mag_gain (it once came back 66 deg off, valid)."""
    from zodiaq_fw.control.estimation import DepthReading

    est = _estimator()
    est.add_depth(DepthReading(111000.0, 20.0, 1000, 2000), 0.0)
    field = (0.0, -22.0, -42.0)
    turning = Imu((0.0, 0.0, 9.80665), field, (0.0, 0.0, 0.2))  # the gyro says it turns
    still = Imu((0.0, 0.0, 9.80665), field, (0.0, 0.0, 0.0))
    assert est.add_imu(turning, 0.0) == ""
    first = est.step(0.05, 0.05, 0.0)
    assert first is not None
    t = 0.05
    while t < 40.0:  # no IMU: predicted on the last yaw rate
        t += 0.05
        est.step(t, 0.05, 0.0)
    assert est.add_imu(still, t) == ""
    back = est.step(t + 0.05, 0.05, 0.0)
    assert back is not None and back.heading_ok
    off = (back.heading_deg - first.heading_deg + 180.0) % 360.0 - 180.0
    assert abs(off) < 1e-9, f"want the compass's heading after the outage, got {off:.2f} deg off"


def test_a_repeated_sample_is_nothing_new_not_fused_nor_valid_nor_a_fault() -> None:
    """A freeze just under the freeze limits, again and again, must not fly the loops on stale
    data: a repeat is predicted through, and the sample's age grows as for a silent sensor."""
    from zodiaq_fw.control.estimation import IMU_FROZEN_S, DepthReading

    est = _estimator()
    depth = DepthReading(111000.0, 20.0, 1000, 2000)
    assert est.add_depth(depth, 0.0) == ""
    assert est.add_depth(depth, DT_S) == "", "a repeat is not a fault"
    assert est.depth_valid_s == 0.0, "want a repeated depth sample not counted valid"
    assert est.add_depth(DepthReading(111001.0, 20.0, 1001, 2000), 2 * DT_S) == ""
    assert est.depth_valid_s == 2 * DT_S
    field = (0.0, -22.0, -42.0)
    turning = Imu((0.0, 0.0, 9.80665), field, (0.0, 0.0, 0.2))
    assert est.add_imu(turning, 0.0) == ""
    first = est.step(0.05, 0.05, 0.0)
    assert first is not None
    t = 0.05
    while t < IMU_FROZEN_S - 0.1:  # frozen: the same sample, the robot turning on
        t += 0.05
        assert est.add_imu(turning, t) == ""
        out = est.step(t, 0.05, 0.0)
    assert est.imu_valid_s == 0.0, "want a repeated IMU sample not counted valid"
    assert out is not None
    # Predicted on the gyro's last 0.2 rad/s, not held at the frozen compass's heading (fused,
    # the repeats kept pulling it back).
    turned = (out.heading_deg - first.heading_deg + 180.0) % 360.0 - 180.0
    assert abs(turned) > 0.8 * math.degrees(0.2) * (t - 0.05), turned
