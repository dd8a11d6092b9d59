"""The motor self-test: the pure analysis on synthetic responses, the mission's sequence, the
helm's refusals and the calibration file."""

from __future__ import annotations

import asyncio
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hw_sim.scenario import SHIPPED_CONFIG
from zodiaq_fw.config import SafetyConfig, load_config
from zodiaq_fw.control.allocation_ft import FtModel
from zodiaq_fw.control.estimation import Estimate, Estimator
from zodiaq_fw.control.helm import MISSION_MODE_CODE, Helm
from zodiaq_fw.control.missions import (
    SELFTEST_PULSE_S,
    SELFTEST_QUIET_S,
    SELFTEST_RETRIES,
    SELFTEST_THROTTLE,
    SELFTEST_UNDRIVEN_AFTER_S,
    MotorSelfTest,
)
from zodiaq_fw.control.modes import Mode
from zodiaq_fw.control.motor_monitor import MotorMonitor
from zodiaq_fw.control.motor_selftest import (
    END_WINDOW_S,
    Model,
    MotorCal,
    Pulse,
    Sample,
    SelftestReport,
    analyse,
)
from zodiaq_fw.control.pilot import Pilot
from zodiaq_fw.control.safety import Action, FailsafeKind, Snapshot
from zodiaq_fw.daemon import Daemon, estimator_params, monitor_model, monitor_params, pilot_params
from zodiaq_fw.geometry import face_normals_rule
from zodiaq_fw.hal import read_motor_cal, save_motor_cal
from zodiaq_fw.link.commands import (
    CalibrateCommand,
    CalibrationKind,
    CommandLimits,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MotorsCommand,
    NakReason,
)

NORMALS = face_normals_rule()
MODEL = Model(
    normals_z=tuple(float(n[2]) for n in NORMALS),
    k_f_nspr=3.313e-3,
    k_q_nmspr=3.231e-4,
    omega_max_radps=13.614,
    inertia_zz_kgm2=0.17,
    mass_kg=15.1,
)
TICK_S = 0.05


def pulses(
    gains: dict[int, float] | None = None,
    reversed_: tuple[int, ...] = (),
    noise: float = 0.02,
    seed: int = 0,
    heave_noise: float = 0.3,
) -> list[Pulse]:
    """One pulse each way per motor; the response is the model's times the motor's gain (sign
    flipped for a reversed motor's yaw), plus noise as a fraction of a side motor's response."""
    rng = np.random.default_rng(seed)
    gains = gains or {}
    out = []
    for motor in range(1, 13):
        for throttle in (SELFTEST_THROTTLE, -SELFTEST_THROTTLE):
            p = Pulse(motor, throttle, SELFTEST_PULSE_S)
            yaw, heave = MODEL.predicted(p)
            g = gains.get(motor, 1.0)
            yaw *= g * (-1.0 if motor in reversed_ else 1.0)
            heave *= g
            side_yaw, side_heave = (abs(v) for v in MODEL.predicted(Pulse(3, 0.7, p.duration_s)))
            for t in np.arange(-1.0, SELFTEST_PULSE_S, TICK_S):
                at_end = t >= SELFTEST_PULSE_S - END_WINDOW_S
                p.samples.append(
                    Sample(
                        float(t),
                        (yaw if at_end else 0.0) + rng.normal() * noise * side_yaw,
                        (heave if at_end else 0.0) + rng.normal() * heave_noise * side_heave,
                    )
                )
            out.append(p)
    return out


def verdicts(report: SelftestReport | str) -> dict[int, str]:
    assert isinstance(report, SelftestReport), report
    return {r.motor: r.verdict for r in report.motors if r.verdict != "ok"}


@pytest.mark.parametrize("seed", range(5))
def test_a_healthy_robot_has_twelve_ok_motors(seed: int) -> None:
    report = analyse(pulses(seed=seed), MODEL)
    assert verdicts(report) == {}
    assert isinstance(report, SelftestReport) and report.not_ok_mask == 0
    assert all(r.gain == pytest.approx(1.0, abs=0.05) for r in report.motors)
    assert report.describe().startswith("all 12 motors ok")


@pytest.mark.parametrize("seed", range(5))
def test_a_reversed_a_dead_and_a_weak_motor_are_found(seed: int) -> None:
    report = analyse(pulses({8: 0.0, 11: 0.6}, reversed_=(3,), seed=seed), MODEL)
    assert verdicts(report) == {3: "reversed", 8: "dead", 11: "weak"}
    assert isinstance(report, SelftestReport)
    assert report.motors[10].gain == pytest.approx(0.6, abs=0.05)
    assert report.motors[2].gain == pytest.approx(1.0, abs=0.05)
    assert report.not_ok_mask == (1 << 2) | (1 << 7) | (1 << 10)
    assert "dead M8; reversed M3; weak M11" in report.describe()


def test_the_gain_is_relative_to_the_median_motor() -> None:
    # A robot whose every motor is 30 % short of the model: a shared model error, not a fault.
    report = analyse(pulses({m: 0.7 for m in range(1, 13)}), MODEL)
    assert verdicts(report) == {}
    assert isinstance(report, SelftestReport)
    assert report.model_ratio == pytest.approx(0.7, abs=0.03)


def test_a_motor_whose_directions_disagree_is_uncertain() -> None:
    ps = pulses()
    backward = ps[2 * 4 + 1]  # M5 backward: pushed during it (its response halved)
    assert backward.motor == 5 and backward.throttle < 0
    for i, s in enumerate(backward.samples):
        if s.t_s >= SELFTEST_PULSE_S - END_WINDOW_S:
            backward.samples[i] = dataclasses.replace(s, yaw_rate_radps=s.yaw_rate_radps * 0.5)
    report = analyse(ps, MODEL)
    assert verdicts(report) == {5: "uncertain"}
    assert isinstance(report, SelftestReport) and "directions differ" in report.motors[4].why


def test_no_yaw_but_a_vertical_response_is_uncertain_not_dead() -> None:
    ps = pulses()
    for p in ps[2 * 6 : 2 * 6 + 2]:  # M7: its yaw gone, its heave kept
        p.samples = [dataclasses.replace(s, yaw_rate_radps=0.0) for s in p.samples]
    report = analyse(ps, MODEL)
    assert verdicts(report) == {7: "uncertain"}


def test_too_noisy_pulses_are_refused_with_the_reason() -> None:
    report = analyse(pulses(noise=1.0), MODEL)
    assert isinstance(report, str) and report.startswith("too noisy"), report


def test_missing_pulses_or_samples_are_refused() -> None:
    ps = pulses()
    assert "want all 12" in str(analyse(ps[:-2], MODEL))
    assert "one pulse each way" in str(analyse(ps[:-1] + [ps[-2]], MODEL))
    ps[0].samples = ps[0].samples[-3:]
    assert "too few samples" in str(analyse(ps, MODEL))


# -- the calibration --------------------------------------------------------------------------


def test_the_calibration_flips_reversed_motors_and_takes_the_measured_gains() -> None:
    report = analyse(pulses({8: 0.0, 11: 0.6}, reversed_=(3,)), MODEL)
    assert isinstance(report, SelftestReport)
    before = MotorCal(polarity=(1, 1, 1, -1) + (1,) * 8, gains=(1.0,) * 7 + (0.9,) + (1.0,) * 4)
    after = before.updated(report)
    assert after.polarity == (1, 1, -1, -1) + (1,) * 8  # M3 flipped, M4's earlier fix kept
    assert after.gains[10] == pytest.approx(0.6, abs=0.05)
    assert after.gains[7] == 0.9  # dead: keeps what it had (it is declared failed instead)


def test_the_calibration_file_round_trips_and_a_broken_one_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "state" / "motors.json"
    assert read_motor_cal(path) is None
    cal = MotorCal(polarity=(1, 1, -1) + (1,) * 9, gains=(1.0,) * 10 + (0.6, 1.05))
    save_motor_cal(path, cal)
    assert read_motor_cal(path) == cal
    assert path.stat().st_mode & 0o777 == 0o600
    field = dataclasses.replace(cal, mag_ut_per_throttle=((1.5, -2.0, 0.25),) * 12)
    save_motor_cal(path, field)
    assert read_motor_cal(path) == field
    path.write_text('{"polarity": [1,1,1,1,1,1,1,1,1,1,1,1], "gains": [1,1,1,1,1,1,1,1,1,1,1,1]}')
    assert read_motor_cal(path) == MotorCal()  # a file from before the stray field: none
    broken_field = '{"polarity": [1,1,1,1,1,1,1,1,1,1,1,1], "gains": [1,1,1,1,1,1,1,1,1,1,1,1], '
    broken_field += '"mag_ut_per_throttle": [[1, 2]]}'
    for text in ("{", '{"polarity": [1]}', '{"polarity": [1], "gains": [1]}', "[]", broken_field):
        path.write_text(text)
        with pytest.raises(ValueError, match=str(path)):
            read_motor_cal(path)
    with pytest.raises(ValueError, match="gains"):
        MotorCal(gains=(0.0,) * 12)
    with pytest.raises(ValueError, match="polarity"):
        MotorCal(polarity=(2,) * 12)


def test_the_ft_allocator_scales_each_motor_s_column_by_its_gain() -> None:
    args = (NORMALS, 3.313e-3, 3.231e-4, np.array([0.0, 0.0, -0.035]), 10.891)
    gains = np.linspace(0.6, 1.2, 12)
    nominal, scaled = FtModel.build(*args), FtModel.build(*args, gains=gains)
    speeds = np.where(np.arange(12) % 2 == 0, 5.0, -3.0)
    for i in range(12):
        one = np.zeros(12)
        one[i] = speeds[i]
        assert scaled.wrench(one) == pytest.approx(gains[i] * nominal.wrench(one))


# -- the mission and the helm -----------------------------------------------------------------
LIMITS = CommandLimits(max_depth_m=2.5, cap=0.8, max_accel_mps2=0.1)
CALIBRATE = CalibrateCommand(CalibrationKind.MOTORS)


def still(depth_m: float = 1.0, **flags: bool) -> Estimate:
    return Estimate(depth_m, 0.0, 40.0, 0.0, 0.0, 0.0, **flags)


def snap(now_s: float) -> Snapshot:
    return Snapshot(now_s, 1.0, 0.05, 0.05, 30.0, 40.0, 1.0, None)


def test_the_mission_pulses_each_motor_alone_each_way_between_holds() -> None:
    mission = MotorSelfTest(model=MODEL)
    t, issued = 0.0, []
    while not mission.done and t < 1000.0:
        issued += [(t, c) for c in mission.step(t, still(), 2.5)]
        t += TICK_S
    direct = [(t, c) for t, c in issued if isinstance(c, MotorsCommand)]
    quiet = [t for t, c in direct if not any(c.throttles)]
    motors = [(t, c) for t, c in direct if any(c.throttles)]
    assert len(motors) == 24 and len(quiet) == 24
    # Every pulse starts from all motors off, SELFTEST_QUIET_S after they stopped.
    assert [t for t, _ in motors] == pytest.approx([t + SELFTEST_QUIET_S for t in quiet], abs=0.06)
    for k, (_, cmd) in enumerate(motors):
        (on,) = [i for i, v in enumerate(cmd.throttles) if v != 0.0]
        assert on == k // 2
        assert cmd.throttles[on] == (SELFTEST_THROTTLE if k % 2 == 0 else -SELFTEST_THROTTLE)
    holds = [c for _, c in issued if not isinstance(c, MotorsCommand)]
    assert set(holds) == {DepthCommand(1.0), HeadingCommand(40.0)}
    # A robot that never moves: no response, so the test is refused with the reason.
    assert isinstance(mission.result, str) and mission.result.startswith("too noisy")
    assert all(len(p.samples) >= (1.0 + SELFTEST_PULSE_S) / TICK_S - 2 for p in mission.pulses)


def test_a_motor_not_driven_throughout_a_pulse_is_uncertain_and_sets_no_scale() -> None:
    # Its HAT browned out in both of M1's pulses: no response, which alone would read as dead.
    ps = pulses({1: 0.0})
    for p in ps[:2]:
        p.driven = False
    report = analyse(ps, MODEL)
    assert verdicts(report) == {1: "uncertain"}
    assert isinstance(report, SelftestReport)
    assert "not driven" in report.motors[0].why
    assert report.model_ratio == pytest.approx(1.0, abs=0.05)


def _not_driven(*motors: int) -> tuple[float, ...]:
    """What reached the motors, as the daemon passes it: NaN for the motors not driven."""
    return tuple(math.nan if m in motors else 0.0 for m in range(1, 13))


def _fly(mission: MotorSelfTest, undriven_in: set[int]) -> list[int]:
    """Fly the mission on a still robot; the pulses numbered in undriven_in (0, 1, ...: in the
    order flown) see their motor not driven for one tick in their middle. The motors pulsed."""
    t, mid_s, flown, pulsing = 0.0, 0.0, [], False
    while not mission.done and t < 2000.0:
        for c in mission.step(t, still(), 2.5):
            if isinstance(c, MotorsCommand) and any(c.throttles):
                (on,) = [i for i, v in enumerate(c.throttles) if v != 0.0]
                flown.append(on + 1)
                pulsing, mid_s = True, t + SELFTEST_PULSE_S / 2
        if pulsing and t >= mid_s:
            pulsing = False
            if len(flown) - 1 in undriven_in:
                mission.driven(t, _not_driven(flown[-1]))
        mission.driven(t, _not_driven())  # every tick: all driven
        t += TICK_S
    return flown


def test_a_pulse_not_driven_throughout_is_flown_again_a_few_times_at_most() -> None:
    mission = MotorSelfTest(model=MODEL)
    flown = _fly(mission, undriven_in={0, 3})
    # M1's first pulse and M2's first (the 4th flown) again: each motor twice each way in all.
    assert flown[:6] == [1, 1, 1, 2, 2, 2] and len(flown) == 26, flown
    assert mission.retries == 2 and all(p.driven for p in mission.pulses)
    stubborn = MotorSelfTest(model=MODEL)
    flown = _fly(stubborn, undriven_in=set(range(SELFTEST_RETRIES + 1)))
    assert flown[: SELFTEST_RETRIES + 2] == [1] * (SELFTEST_RETRIES + 2)
    assert stubborn.retries == SELFTEST_RETRIES and not stubborn.pulses[0].driven


def test_a_brown_out_found_just_after_a_pulse_counts_for_it() -> None:
    """The HAT check runs once a second: a brown-out in a pulse's last second is found after it."""
    mission = MotorSelfTest(model=MODEL)
    t = 0.0
    while not mission.pulses or mission._pulse is not None:
        mission.step(t, still(), 2.5)
        t += TICK_S
    too_late_s = t + SELFTEST_UNDRIVEN_AFTER_S + TICK_S  # another fault
    mission.driven(too_late_s, _not_driven(1))
    assert mission.pulses[0].driven
    mission.driven(t, _not_driven(2))  # another motor
    assert mission.pulses[0].driven
    mission.driven(t + SELFTEST_UNDRIVEN_AFTER_S / 2, _not_driven(1))
    assert not mission.pulses[0].driven


def test_the_mission_ends_when_the_depth_is_lost() -> None:
    mission = MotorSelfTest(model=MODEL)
    mission.step(0.0, still(), 2.5)
    assert mission.step(0.05, still(depth_ok=False), 2.5) == [
        DepthCommand(1.0),
        HeadingCommand(40.0),
    ]
    assert mission.done and mission.result == "lost the depth mid-test"


def test_the_self_test_only_from_hold_at_depth_and_its_result_goes_to_the_caller() -> None:
    h = Helm(LIMITS, SafetyConfig(), zero_depth=lambda: True, selftest_model=MODEL)
    assert h.execute(CALIBRATE, 0.0, still(), snap(0.0)) is NakReason.BUSY  # IDLE
    assert h.execute(HoldCommand(), 0.0, still(), snap(0.0)) is None
    assert h.execute(CALIBRATE, 0.1, still(0.2), snap(0.1)) is NakReason.BUSY  # shallow
    assert h.execute(CALIBRATE, 0.1, still(heading_ok=False), snap(0.1)) is NakReason.BUSY
    assert h.execute(CALIBRATE, 0.1, still(depth_ok=False), snap(0.1)) is NakReason.BUSY
    assert h.execute(CALIBRATE, 0.1, still(), snap(0.1)) is None
    assert isinstance(h.mission, MotorSelfTest) and h.mode_code == MISSION_MODE_CODE
    assert h.execute(CALIBRATE, 0.2, still(), snap(0.2)) is NakReason.BUSY  # one at a time
    t, results = 0.2, []
    while h.mission is not None and t < 1000.0:
        h.step(t, still(), snap(t))
        if (result := h.take_selftest()) is not None:
            results.append(result)
        t += TICK_S
    assert len(results) == 1 and str(results[0]).startswith("too noisy")
    assert h.modes.mode.name == "HOLD" and h.modes.depth_sp_m == 1.0


def test_without_a_model_the_self_test_is_unsupported() -> None:
    h = Helm(LIMITS, SafetyConfig(), zero_depth=lambda: True)
    h.execute(HoldCommand(), 0.0, still(), snap(0.0))
    assert h.execute(CALIBRATE, 0.1, still(), snap(0.1)) is NakReason.UNSUPPORTED


def test_the_pulse_throttle_respects_a_lower_cap() -> None:
    limits = dataclasses.replace(LIMITS, cap=0.5)
    h = Helm(limits, SafetyConfig(), zero_depth=lambda: True, selftest_model=MODEL)
    h.execute(HoldCommand(), 0.0, still(), snap(0.0))
    h.execute(CALIBRATE, 0.1, still(), snap(0.1))
    assert isinstance(h.mission, MotorSelfTest) and h.mission.throttle == 0.5


# -- the daemon's loading -----------------------------------------------------------------------
class _Motors:
    def __init__(self) -> None:
        self.fix: tuple[int, ...] | None = None

    async def set_polarity_fix(self, fix: tuple[int, ...]) -> None:
        self.fix = fix


def _daemon(tmp_path: Path, text: str | None) -> tuple[Daemon, list[tuple[str, str, str]]]:
    path = tmp_path / "motors.json"
    if text is not None:
        path.write_text(text)
    cfg = load_config(SHIPPED_CONFIG)
    cfg = dataclasses.replace(
        cfg,
        motors=dataclasses.replace(cfg.motors, calibration_file=str(path)),
        control=dataclasses.replace(cfg.control, allocation="ft"),
    )
    daemon = Daemon.__new__(Daemon)  # only what loading the calibration touches
    logged: list[tuple[str, str, str]] = []
    daemon.cfg, daemon.motor_cal, daemon.motors = cfg, MotorCal(), _Motors()  # type: ignore[assignment]
    daemon.pilot = Pilot(pilot_params(cfg))
    daemon.estimator = Estimator(estimator_params(cfg))
    daemon.monitor = MotorMonitor(monitor_model(cfg), monitor_params(cfg))
    daemon._event = lambda kind, msg, level="info", **_: logged.append((kind, msg, level))  # type: ignore[method-assign]
    return daemon, logged


def test_the_daemon_loads_the_calibration_into_the_driver_and_the_allocator(
    tmp_path: Path,
) -> None:
    field = ((0.0, 0.0, 0.0), (4.0, 0.0, 1.0)) + ((0.0, 0.0, 0.0),) * 10
    cal = MotorCal(polarity=(1, 1, -1) + (1,) * 9, gains=(1.0,) * 10 + (0.6, 1.0))
    cal = dataclasses.replace(cal, mag_ut_per_throttle=field)
    daemon, logged = _daemon(tmp_path, cal.to_json())
    asyncio.run(daemon._load_motor_cal())
    assert daemon.motor_cal == cal and daemon.motors.fix == cal.polarity  # type: ignore[attr-defined]
    assert daemon.estimator.motor_field == field
    ft = daemon.pilot.params.ft
    assert ft is not None
    nominal = pilot_params(daemon.cfg).ft
    assert nominal is not None
    assert ft.thrust_cols[:, 10] == pytest.approx(0.6 * nominal.thrust_cols[:, 10])
    assert daemon.monitor.model.gains == cal.gains, "the failed-motor monitor predicts with them"
    ((kind, msg, level),) = logged
    assert kind == "selftest" and level == "info" and "reversed M3" in msg and "0.60" in msg
    assert "stray field compensated for M2" in msg


def test_the_daemon_logs_a_broken_calibration_then_ignores_it(tmp_path: Path) -> None:
    daemon, logged = _daemon(tmp_path, '{"polarity": [1, 1]')
    asyncio.run(daemon._load_motor_cal())
    assert daemon.motor_cal == MotorCal() and daemon.motors.fix is None  # type: ignore[attr-defined]
    ((kind, msg, level),) = logged
    assert kind == "selftest" and level == "warning" and "not a calibration" in msg
    assert "using the config's wiring and model" in msg


def test_the_daemon_without_a_calibration_file_logs_nothing(tmp_path: Path) -> None:
    daemon, logged = _daemon(tmp_path, None)
    asyncio.run(daemon._load_motor_cal())
    assert logged == [] and daemon.motor_cal == MotorCal()


def _in_a_pulse() -> tuple[Helm, float]:
    """A helm in HOLD whose self-test has just started its first pulse, and the time then."""
    h = Helm(LIMITS, SafetyConfig(), zero_depth=lambda: True, selftest_model=MODEL)
    h.execute(HoldCommand(), 0.0, still(), snap(0.0))
    h.execute(CALIBRATE, 0.1, still(), snap(0.1))
    t = 0.1
    while h.modes.mode is not Mode.DIRECT or not any(h.modes.direct):
        h.step(t, still(), snap(t))
        t += TICK_S
    return h, t


@pytest.mark.parametrize("action", [Action.NO_HEADING, Action.ASCEND])
def test_a_failsafe_that_keeps_the_mode_still_ends_a_pulse(action: Action) -> None:
    h, t = _in_a_pulse()
    h.fire(FailsafeKind.LEAK, action, "a test", t)
    sp = h.step(t, still(), snap(t))
    assert h.mission is None and sp.mode is Mode.HOLD and h.take_selftest() is None


def test_the_imu_lost_during_a_pulse_ends_it_on_a_depth_hold() -> None:
    # imu_lost keeps the mode (NO_HEADING) and leaves no heading to hold: a hold of both would
    # be refused and the pulse run on for max_direct_s, taking the robot to the floor.
    h, t = _in_a_pulse()
    lost = still(1.2, heading_ok=False)
    no_imu = dataclasses.replace(snap(t), depth_m=1.2, imu_age_s=SafetyConfig().sensor_lost_s)
    sp = h.step(t, lost, no_imu)
    assert h.mission is None and h.safety.action is Action.NO_HEADING
    assert (sp.mode, sp.depth_m, sp.heading_hold) == (Mode.HOLD, 1.2, False), sp
    assert not any(sp.direct_throttles)


# -- magnetic interference --------------------------------------------------------------------
EARTH_UT = np.array([0.0, 22.0, -42.0])  # ENU, as the simulated pool's


def _r(yaw: float, pitch: float, roll: float) -> np.ndarray:
    cy, sy, cp, sp, cr, sr = (f(a) for a in (yaw, pitch, roll) for f in (np.cos, np.sin))
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def with_field(
    base: list[Pulse], field: dict[int, tuple[float, float, float]], seed: int = 0
) -> list[Pulse]:
    """base's pulses with magnetometer readings: the robot turns at the pulse's measured yaw
    rate (a first-order rise, integrated finely here), tilted a little, the motor's stray field
    times its throttle added during the pulse, 0.3 uT of noise per axis."""
    rng = np.random.default_rng([seed, 7])
    out = []
    for p in base:
        rate_end = float(np.mean([s.yaw_rate_radps for s in p.samples if s.t_s >= 3.5]))
        heading0 = rng.uniform(0.0, 2.0 * np.pi)
        roll, pitch = 0.03, -0.02
        stray = np.array(field.get(p.motor, (0.0, 0.0, 0.0))) * p.throttle
        samples = []
        for s in p.samples:
            t = max(s.t_s, 0.0)
            rate = rate_end * (1.0 - np.exp(-t / 0.6))
            yaw = heading0 + rate_end * (t - 0.6 * (1.0 - np.exp(-t / 0.6)))
            mag = _r(yaw, pitch, roll).T @ EARTH_UT + (stray if s.t_s >= 0.0 else 0.0)
            mag = mag + rng.normal(size=3) * 0.3
            x, y, z = (float(v) for v in mag)
            samples.append(Sample(s.t_s, float(rate), s.vz_mps, (x, y, z), roll, pitch))
        out.append(Pulse(p.motor, p.throttle, p.duration_s, samples))
    return out


@pytest.mark.parametrize("seed", range(5))
def test_each_motor_s_stray_field_is_measured_from_its_pulses(seed: int) -> None:
    field = {2: (4.0, 0.0, 1.0), 7: (0.0, -5.0, 0.0), 10: (-3.0, 3.0, 2.0)}
    report = analyse(with_field(pulses(seed=seed), field, seed), MODEL)
    assert isinstance(report, SelftestReport) and report.mag_ut_per_throttle is not None
    assert report.mag_effect_deg is not None
    for motor in range(1, 13):
        want = np.array(field.get(motor, (0.0, 0.0, 0.0)))
        got = np.array(report.mag_ut_per_throttle[motor - 1])
        assert np.abs(got - want).max() < 0.35, f"M{motor}: want {want}, got {got}"
    strong = {m for m, deg in enumerate(report.mag_effect_deg, start=1) if deg >= 1.0}
    assert strong == set(field), f"want {sorted(field)} significant, got {report.mag_effect_deg}"
    assert "M2" in report.describe_interference() and "compensated" in report.describe()


def test_only_significant_stray_fields_are_kept_and_a_reversed_motor_s_follows_its_wiring() -> None:
    field = {3: (4.0, 0.0, 0.0), 9: (0.1, 0.1, 0.0)}
    report = analyse(with_field(pulses(reversed_=(3,)), field), MODEL)
    assert isinstance(report, SelftestReport) and verdicts(report) == {3: "reversed"}
    cal = MotorCal().updated(report)
    assert cal.mag_ut_per_throttle[2][0] == pytest.approx(-4.0, abs=0.35)  # the fix flips it
    assert cal.mag_ut_per_throttle[8] == (0.0, 0.0, 0.0)  # under INTERFERENCE_DEG at the cap
    assert sum(map(any, cal.mag_ut_per_throttle)) == 1


def test_pulses_without_magnetometer_readings_measure_no_field() -> None:
    report = analyse(pulses(), MODEL)
    assert isinstance(report, SelftestReport) and report.mag_ut_per_throttle is None
    assert "not measured" in report.describe()
    kept = MotorCal(mag_ut_per_throttle=((1.0, 2.0, 3.0),) * 12)
    assert kept.updated(report).mag_ut_per_throttle == kept.mag_ut_per_throttle


def test_a_motor_whose_pulse_began_with_the_robot_turning_is_uncertain() -> None:
    """A heading hold upset by the motors' stray field leaves the robot turning when a pulse
    begins: that motor is not judged (a weak verdict would change its gain)."""
    base = pulses(seed=3)
    for p in base:
        if p.motor == 6:
            p.samples = [
                dataclasses.replace(s, yaw_rate_radps=s.yaw_rate_radps + 0.03) if s.t_s < 0 else s
                for s in p.samples
            ]
    report = analyse(base, MODEL)
    assert verdicts(report) == {6: "uncertain"}
    assert isinstance(report, SelftestReport) and "turning" in report.motors[5].why
