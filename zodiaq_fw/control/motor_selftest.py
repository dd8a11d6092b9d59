"""Motor self-test: which motors turn, which way, and how hard, from the robot's own response.

Each motor in turn runs alone for a short pulse, once each way (the mission in missions.py,
MotorSelfTest), while the gyro's yaw rate and the depth filter's vertical speed are recorded.
The physics (docs/model.md section 3): a motor's reaction torque -k_q omega n_i follows its spin,
so the change of yaw rate over a pulse has the sign of -omega n_iz, and a motor wired the wrong
way round answers with the opposite sign in both directions; its thrust -k_f |omega| n_i does not
depend on the spin, so the vertical speed changes by +k_f |omega| n_iz / (m + added mass) (down
positive) whichever way it turns. Every face of the dodecahedron has n_iz = +-1 or +-0.447, so
every motor shows on both sensors.

Gain of a motor = its measured yaw response over the model's prediction, normalised by the
median over the motors: the median absorbs what every motor shares (the model's k_q, the
inertia, the motors' lag), so 1 is a motor like the others and 0.6 one that gives 60 % of their
torque (and, the flagellum being one part, of their thrust). Verdicts: dead (no yaw and no
vertical response), reversed (yaw against its spin both ways), weak (gain below WEAK_GAIN), ok.
The yaw response is the measurement (the gyro is quiet and the yaw rotational drag small at these
rates); the vertical one, spread by the quadratic drag the pulse's horizontal push couples in
and the depth loop's integral lost during it (in the simulated pool 0.3..1.6 of the median on
healthy motors), only confirms a motor that does not turn: one with no yaw response but a
vertical one is "uncertain", as is one whose two directions disagree (a disturbance during its
pulses), as is one with a pulse it was not driven throughout (its HAT failed: the mission
flies such a pulse again, a few times); an uncertain motor changes nothing. The whole test is
refused when the motors' response does not stand out of the sensors' noise.

The same pulses measure each motor's magnetic interference: the field its current adds at the
magnetometer, a body-frame vector per unit of throttle. Before a pulse every motor is off and
the robot still; during it the robot turns, so the field the Earth gives is predicted from the
field before, turned by the attitude change (the gyro's yaw integrated, roll and pitch from the
accelerometer), and what the magnetometer reads beyond that at the end of the pulse is the
motor's. Its effect on the heading at the cap (INTERFERENCE_DEG) decides whether it is kept and
taken out of the readings (MotorCal.mag_ut_per_throttle, control/estimation.py).

Pure: pulses in, a report (or the reason there is none) out; the mission records, the daemon
saves and applies (MotorCal, the calibration file).
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field

from zodiaq_fw.geometry import N_MOTORS

WEAK_GAIN = 0.8  # below this a motor is weak (flagellum damaged, a motor short of torque)
DEAD_GAIN = 0.3  # below this on the yaw response a motor does not turn
DEAD_HEAVE_GAIN = 0.5  # ... and the vertical response must agree (it is noisier)
MAX_DIRECTION_SPREAD = 0.35  # the two directions' gains may differ by this much (disturbance)
MIN_SNR = 10.0  # the median motor's yaw response, in standard errors of one measurement
MIN_SAMPLES = 5  # per window
BASE_WINDOW_S = 1.0  # the still robot just before a pulse
END_WINDOW_S = 1.0  # the response, at the end of the pulse (0.5 s: gains spread 1.7x as wide)
# A pulse that began with the robot still turning faster than this (mean gyro yaw rate over the
# base window) cannot be judged: its motor is uncertain. Still robots in the simulated pool stay
# under 0.0035 rad/s; a heading hold upset by the motors' stray field swings at 0.03-0.07.
MAX_BASE_RATE_RADPS = 0.01
# A motor's stray field is kept (and taken out of the readings) when at the cap it turns the
# heading by this much: about four times the measurement's own noise (0.1 uT per axis from
# 10-20 samples of 0.3 uT, over the 22 uT horizontal field).
INTERFERENCE_DEG = 1.0


@dataclass(frozen=True)
class Sample:
    """One control tick's reading: seconds from the pulse's start (negative: before it)."""

    t_s: float
    yaw_rate_radps: float  # gyro, counter-clockwise positive
    vz_mps: float  # depth filter, down positive
    mag_ut: tuple[float, float, float] | None = None  # compass-corrected field (body), if read
    roll_rad: float = 0.0
    pitch_rad: float = 0.0


@dataclass
class Pulse:
    motor: int  # 1..12
    throttle: float  # signed, as commanded (before the wiring polarity)
    duration_s: float
    samples: list[Sample] = field(default_factory=list)
    # False: for some of it the motor was not driven (its HAT did not answer, or browned out and
    # was not yet set up again): its response says nothing about the motor.
    driven: bool = True


@dataclass(frozen=True)
class Model:
    """What the firmware believes (config): per motor n_iz, and the constants of a prediction."""

    normals_z: tuple[float, ...]  # n_iz of motors 1..12
    k_f_nspr: float
    k_q_nmspr: float
    omega_max_radps: float
    inertia_zz_kgm2: float
    mass_kg: float  # with the added mass
    lag_s: float = 0.3  # the motors' spin-up
    cap: float = 0.8  # the largest throttle flown (motors.cap): where interference is judged

    def predicted(self, pulse: Pulse) -> tuple[float, float]:
        """(yaw-rate change rad/s, vertical-speed change m/s down) at the end of the pulse."""
        omega = pulse.throttle * self.omega_max_radps
        n_z = self.normals_z[pulse.motor - 1]
        t_eff = max(pulse.duration_s - END_WINDOW_S / 2.0 - self.lag_s, 0.0)
        yaw = -self.k_q_nmspr * omega * n_z / self.inertia_zz_kgm2 * t_eff
        heave = self.k_f_nspr * abs(omega) * n_z / self.mass_kg * t_eff
        return yaw, heave


@dataclass(frozen=True)
class MotorReport:
    motor: int
    verdict: str  # ok, weak, dead, reversed, uncertain
    gain: float  # yaw response over the median motor's (magnitude)
    heave_gain: float  # vertical response over the median motor's (signed: < 0 pushes wrongly)
    gains_by_direction: tuple[float, float]  # signed yaw gains, forward then backward
    why: str = ""  # for uncertain

    def describe(self) -> str:
        text = f"M{self.motor} {self.verdict} (gain {self.gain:.2f}, heave {self.heave_gain:.2f})"
        return f"{text}: {self.why}" if self.why else text


@dataclass(frozen=True)
class SelftestReport:
    motors: tuple[MotorReport, ...]  # motors 1..12
    model_ratio: float  # the median motor's yaw response over the model's (the as-built robot)
    snr: float
    # Each motor's stray field (uT in B per unit throttle) and its heading effect at the cap
    # (deg); None when the pulses held too few magnetometer readings.
    mag_ut_per_throttle: tuple[tuple[float, float, float], ...] | None = None
    mag_effect_deg: tuple[float, ...] | None = None

    def of(self, verdict: str) -> tuple[int, ...]:
        return tuple(r.motor for r in self.motors if r.verdict == verdict)

    @property
    def not_ok_mask(self) -> int:
        """Bit i-1 set for each motor i that is not ok (12 bits)."""
        return sum(1 << (r.motor - 1) for r in self.motors if r.verdict != "ok")

    def describe(self) -> str:
        counts = {v: self.of(v) for v in ("dead", "reversed", "weak", "uncertain")}
        found = [f"{v} {', '.join(f'M{m}' for m in ms)}" for v, ms in counts.items() if ms]
        return (
            f"{'; '.join(found) if found else 'all 12 motors ok'} (median response "
            f"{self.model_ratio:.2f} of the model's, signal/noise {self.snr:.0f}); "
            f"{self.describe_interference()}"
        )

    def describe_interference(self) -> str:
        if self.mag_effect_deg is None:
            return "magnetic interference not measured (too few magnetometer readings)"
        strong = [
            f"M{m} {deg:.1f} deg"
            for m, deg in enumerate(self.mag_effect_deg, start=1)
            if deg >= INTERFERENCE_DEG
        ]
        if not strong:
            worst = max(self.mag_effect_deg)
            return f"no significant magnetic interference (at most {worst:.1f} deg at the cap)"
        return f"magnetic interference at the cap: {', '.join(strong)} (compensated)"


def _window(samples: Sequence[Sample], lo: float, hi: float) -> list[Sample]:
    return [s for s in samples if lo <= s.t_s < hi]


def _mean(values: Sequence[float]) -> float:
    return math.fsum(values) / len(values)


def _response(pulse: Pulse) -> tuple[float, float, float, float] | str:
    """(yaw-rate change, vertical-speed change, yaw-rate noise std, yaw rate before) of one
    pulse."""
    before = _window(pulse.samples, -BASE_WINDOW_S, 0.0)
    end = _window(pulse.samples, pulse.duration_s - END_WINDOW_S, pulse.duration_s)
    if len(before) < MIN_SAMPLES or len(end) < MIN_SAMPLES:
        return f"M{pulse.motor} {pulse.throttle:+.2f}: {len(before)}/{len(end)} samples"
    base_rate = _mean([s.yaw_rate_radps for s in before])
    yaw = _mean([s.yaw_rate_radps for s in end]) - base_rate
    heave = _mean([s.vz_mps for s in end]) - _mean([s.vz_mps for s in before])
    noise = statistics.pstdev([s.yaw_rate_radps for s in before])
    se = noise * math.sqrt(1.0 / len(before) + 1.0 / len(end))
    return yaw, heave, se, base_rate


def analyse(pulses: Sequence[Pulse], model: Model) -> SelftestReport | str:
    """The report from one pulse each way per motor, or why the pulses cannot give one."""
    by_motor: dict[int, list[Pulse]] = {}
    for p in pulses:
        by_motor.setdefault(p.motor, []).append(p)
    if sorted(by_motor) != list(range(1, N_MOTORS + 1)):
        return f"pulses of motors {sorted(by_motor)}, want all {N_MOTORS}"
    yaw_ratio: dict[int, list[float]] = {}
    heave_ratio: dict[int, list[float]] = {}
    turning: dict[int, float] = {}  # motor -> the fastest yaw rate one of its pulses began at
    errors: list[float] = []
    undriven = {p.motor for p in pulses if not p.driven}
    for motor, ps in sorted(by_motor.items()):
        if sorted(math.copysign(1.0, p.throttle) for p in ps) != [-1.0, 1.0]:
            return f"M{motor}: want one pulse each way, got {[p.throttle for p in ps]}"
        for p in sorted(ps, key=lambda p: -p.throttle):
            got = _response(p)
            if isinstance(got, str):
                return f"too few samples ({got})"
            yaw, heave, se, base_rate = got
            if abs(base_rate) > MAX_BASE_RATE_RADPS:
                turning[motor] = max(turning.get(motor, 0.0), abs(base_rate))
            pred_yaw, pred_heave = model.predicted(p)
            if pred_yaw == 0.0 or pred_heave == 0.0:
                return f"M{motor}: the model predicts no response (pulse too short?)"
            yaw_ratio.setdefault(motor, []).append(yaw / pred_yaw)
            heave_ratio.setdefault(motor, []).append(heave / pred_heave)
            errors.append(abs(se / pred_yaw))
    # The motors all of whose pulses were driven set the scale (an undriven one reads as dead).
    magnitude = {m: abs(_mean(r)) for m, r in yaw_ratio.items() if m not in undriven}
    if not magnitude:
        return "no motor was driven throughout its pulses (the HATs failed)"
    scale = statistics.median(magnitude.values())
    noise = statistics.median(errors)
    snr = scale / noise if noise > 0.0 else (math.inf if scale > 0.0 else 0.0)
    if snr < MIN_SNR:
        return (
            f"too noisy: the median motor's response is {snr:.1f} standard errors, "
            f"want {MIN_SNR:g} (the robot disturbed, or the motors not turning)"
        )
    heave_scale = statistics.median(abs(_mean(heave_ratio[m])) for m in magnitude)
    if heave_scale <= 0.0:
        return "no vertical response from any motor"
    reports = tuple(
        _verdict(
            m,
            [r / scale for r in yaw_ratio[m]],
            _mean(heave_ratio[m]) / heave_scale,
            turning.get(m),
            undriven=m in undriven,
        )
        for m in range(1, N_MOTORS + 1)
    )
    fields = [_stray_field(by_motor[m]) for m in range(1, N_MOTORS + 1)]
    if any(f is None for f in fields):
        return SelftestReport(reports, model_ratio=scale, snr=snr)
    vectors = tuple(f[0] for f in fields if f is not None)
    horizontal_ut = statistics.median(f[1] for f in fields if f is not None)
    effect = tuple(
        math.degrees(math.atan2(math.hypot(x, y) * model.cap, horizontal_ut)) for x, y, _ in vectors
    )
    return SelftestReport(reports, scale, snr, vectors, effect)


def _rotation(yaw: float, pitch: float, roll: float) -> tuple[tuple[float, ...], ...]:
    """R (body -> world) = Rz(yaw) Ry(pitch) Rx(roll), rows."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def _stray_field(
    pulses: Sequence[Pulse],
) -> tuple[tuple[float, float, float], float] | None:
    """(a motor's stray field, uT per unit throttle in B; the horizontal field before its
    pulses, uT) from its pulses, or None without enough magnetometer readings.

    Per pulse, with the yaw integrated from the gyro over all its samples (the robot may still
    turn a little before it): the Earth's field in a world frame from the readings before the
    pulse, each end-window reading against that field seen at the reading's attitude, the
    difference over the throttle; then the pulses' mean."""
    per_pulse: list[tuple[float, float, float]] = []
    horizontal: list[float] = []
    for p in pulses:
        yaw = 0.0  # since the first sample (rad, CCW)
        before: list[list[float]] = []  # readings in the world frame
        end: list[tuple[tuple[tuple[float, ...], ...], tuple[float, float, float]]] = []
        prev: Sample | None = None
        for s in p.samples:
            if prev is not None:
                yaw += 0.5 * (prev.yaw_rate_radps + s.yaw_rate_radps) * (s.t_s - prev.t_s)
            prev = s
            if s.mag_ut is None:
                continue
            r = _rotation(yaw, s.pitch_rad, s.roll_rad)
            if -BASE_WINDOW_S <= s.t_s < 0.0:
                before.append([sum(r[i][k] * s.mag_ut[k] for k in range(3)) for i in range(3)])
            elif s.t_s >= p.duration_s - END_WINDOW_S:
                end.append((r, s.mag_ut))
        if len(before) < MIN_SAMPLES or len(end) < MIN_SAMPLES:
            return None
        world = [_mean([b[i] for b in before]) for i in range(3)]
        horizontal.append(math.hypot(world[0], world[1]))
        residuals = [
            [m[k] - sum(r[i][k] * world[i] for i in range(3)) for k in range(3)]  # m - R^T b
            for r, m in end
        ]
        x, y, z = (_mean([d[k] for d in residuals]) / p.throttle for k in range(3))
        per_pulse.append((x, y, z))
    x, y, z = (_mean([v[k] for v in per_pulse]) for k in range(3))
    return (x, y, z), _mean(horizontal)


def _verdict(
    motor: int,
    directions: list[float],
    heave: float,
    turning_radps: float | None = None,
    undriven: bool = False,
) -> MotorReport:
    forward, backward = directions
    gain = abs(forward + backward) / 2.0

    def report(verdict: str, why: str = "") -> MotorReport:
        return MotorReport(motor, verdict, gain, heave, (forward, backward), why)

    if undriven:
        return report("uncertain", "not driven throughout its pulses (its HAT failed)")
    if turning_radps is not None:
        return report(
            "uncertain", f"the robot was turning before its pulse ({turning_radps:.3f} rad/s)"
        )

    if gain < DEAD_GAIN:
        if heave < DEAD_HEAVE_GAIN:
            return report("dead")
        return report("uncertain", f"no yaw response but a vertical one ({heave:.2f})")
    if forward * backward <= 0.0:
        return report("uncertain", f"its directions disagree ({forward:+.2f}, {backward:+.2f})")
    if abs(forward - backward) > MAX_DIRECTION_SPREAD * max(abs(forward), abs(backward)):
        return report("uncertain", f"its directions differ ({forward:+.2f}, {backward:+.2f})")
    if forward < 0.0:
        return report("reversed")
    return report("weak" if gain < WEAK_GAIN else "ok")


# -- the calibration kept on the robot --------------------------------------------------------
_NO_FIELD = ((0.0, 0.0, 0.0),) * N_MOTORS


@dataclass(frozen=True)
class MotorCal:
    """Per-motor corrections: polarity (times the config's wiring), thrust gain (allocator) and
    stray magnetic field (uT in B per unit of commanded throttle, taken out of the compass)."""

    polarity: tuple[int, ...] = (1,) * N_MOTORS
    gains: tuple[float, ...] = (1.0,) * N_MOTORS
    mag_ut_per_throttle: tuple[tuple[float, float, float], ...] = _NO_FIELD

    def __post_init__(self) -> None:
        if len(self.polarity) != N_MOTORS or any(
            isinstance(p, bool) or p not in (1, -1) for p in self.polarity
        ):
            raise ValueError(f"motor calibration: polarity {self.polarity!r}: want 12 of +1/-1")
        if len(self.gains) != N_MOTORS or not all(
            isinstance(g, (int, float)) and not isinstance(g, bool) and 0.05 <= g <= 2.0
            for g in self.gains
        ):
            raise ValueError(f"motor calibration: gains {self.gains!r}: want 12 in 0.05..2")
        field = self.mag_ut_per_throttle
        if len(field) != N_MOTORS or not all(
            len(v) == 3
            and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
            and all(abs(c) <= 100.0 for c in v)
            for v in field
        ):
            raise ValueError(
                f"motor calibration: stray field {field!r}: want 12 [x, y, z] within 100 uT"
            )

    def updated(self, report: SelftestReport) -> MotorCal:
        """This calibration with a self-test's findings: a reversed motor's polarity flipped,
        the gains of those that turn measured, dead and uncertain motors keeping theirs; the
        stray fields measured, those under INTERFERENCE_DEG at the cap zero (a reversed motor's
        sign follows its polarity: the field goes with the current the driver sends)."""
        polarity, gains = list(self.polarity), list(self.gains)
        field = list(self.mag_ut_per_throttle)
        for r in report.motors:
            i = r.motor - 1
            if r.verdict == "reversed":
                polarity[i] = -polarity[i]
            if r.verdict in ("ok", "weak", "reversed"):
                gains[i] = round(min(max(r.gain, 0.05), 2.0), 3)
        if report.mag_ut_per_throttle is not None and report.mag_effect_deg is not None:
            for i, (vector, deg) in enumerate(
                zip(report.mag_ut_per_throttle, report.mag_effect_deg)
            ):
                sign = polarity[i] * self.polarity[i]
                x, y, z = (round(sign * c, 3) for c in vector)
                field[i] = (x, y, z) if deg >= INTERFERENCE_DEG else (0.0, 0.0, 0.0)
        return MotorCal(tuple(polarity), tuple(gains), tuple(field))

    def to_json(self) -> str:
        return (
            json.dumps(
                {
                    "polarity": self.polarity,
                    "gains": self.gains,
                    "mag_ut_per_throttle": self.mag_ut_per_throttle,
                }
            )
            + "\n"
        )

    @classmethod
    def from_json(cls, text: str) -> MotorCal:
        """Parse to_json's output (one without the stray field: none); ValueError naming what is
        wrong."""
        try:
            data = json.loads(text)
            field = tuple(tuple(v) for v in data.get("mag_ut_per_throttle", _NO_FIELD))
            return cls(tuple(data["polarity"]), tuple(data["gains"]), field)  # type: ignore[arg-type]
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as err:
            raise ValueError(f"motor calibration: not a calibration ({err})") from err
