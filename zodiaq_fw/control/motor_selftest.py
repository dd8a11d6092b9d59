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
pulses); an uncertain motor changes nothing. The whole test is refused
when the motors' response does not stand out of the sensors' noise.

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
END_WINDOW_S = 0.5  # the response, at the end of the pulse


@dataclass(frozen=True)
class Sample:
    """One control tick's reading: seconds from the pulse's start (negative: before it)."""

    t_s: float
    yaw_rate_radps: float  # gyro, counter-clockwise positive
    vz_mps: float  # depth filter, down positive


@dataclass
class Pulse:
    motor: int  # 1..12
    throttle: float  # signed, as commanded (before the wiring polarity)
    duration_s: float
    samples: list[Sample] = field(default_factory=list)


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
            f"{self.model_ratio:.2f} of the model's, signal/noise {self.snr:.0f})"
        )


def _window(samples: Sequence[Sample], lo: float, hi: float) -> list[Sample]:
    return [s for s in samples if lo <= s.t_s < hi]


def _mean(values: Sequence[float]) -> float:
    return math.fsum(values) / len(values)


def _response(pulse: Pulse) -> tuple[float, float, float] | str:
    """(yaw-rate change, vertical-speed change, yaw-rate noise std) of one pulse."""
    before = _window(pulse.samples, -BASE_WINDOW_S, 0.0)
    end = _window(pulse.samples, pulse.duration_s - END_WINDOW_S, pulse.duration_s)
    if len(before) < MIN_SAMPLES or len(end) < MIN_SAMPLES:
        return f"M{pulse.motor} {pulse.throttle:+.2f}: {len(before)}/{len(end)} samples"
    yaw = _mean([s.yaw_rate_radps for s in end]) - _mean([s.yaw_rate_radps for s in before])
    heave = _mean([s.vz_mps for s in end]) - _mean([s.vz_mps for s in before])
    noise = statistics.pstdev([s.yaw_rate_radps for s in before])
    se = noise * math.sqrt(1.0 / len(before) + 1.0 / len(end))
    return yaw, heave, se


def analyse(pulses: Sequence[Pulse], model: Model) -> SelftestReport | str:
    """The report from one pulse each way per motor, or why the pulses cannot give one."""
    by_motor: dict[int, list[Pulse]] = {}
    for p in pulses:
        by_motor.setdefault(p.motor, []).append(p)
    if sorted(by_motor) != list(range(1, N_MOTORS + 1)):
        return f"pulses of motors {sorted(by_motor)}, want all {N_MOTORS}"
    yaw_ratio: dict[int, list[float]] = {}
    heave_ratio: dict[int, list[float]] = {}
    errors: list[float] = []
    for motor, ps in sorted(by_motor.items()):
        if sorted(math.copysign(1.0, p.throttle) for p in ps) != [-1.0, 1.0]:
            return f"M{motor}: want one pulse each way, got {[p.throttle for p in ps]}"
        for p in sorted(ps, key=lambda p: -p.throttle):
            got = _response(p)
            if isinstance(got, str):
                return f"too few samples ({got})"
            yaw, heave, se = got
            pred_yaw, pred_heave = model.predicted(p)
            if pred_yaw == 0.0 or pred_heave == 0.0:
                return f"M{motor}: the model predicts no response (pulse too short?)"
            yaw_ratio.setdefault(motor, []).append(yaw / pred_yaw)
            heave_ratio.setdefault(motor, []).append(heave / pred_heave)
            errors.append(abs(se / pred_yaw))
    magnitude = {m: abs(_mean(r)) for m, r in yaw_ratio.items()}
    scale = statistics.median(magnitude.values())
    noise = statistics.median(errors)
    snr = scale / noise if noise > 0.0 else (math.inf if scale > 0.0 else 0.0)
    if snr < MIN_SNR:
        return (
            f"too noisy: the median motor's response is {snr:.1f} standard errors, "
            f"want {MIN_SNR:g} (the robot disturbed, or the motors not turning)"
        )
    heave_scale = statistics.median(abs(_mean(r)) for r in heave_ratio.values())
    if heave_scale <= 0.0:
        return "no vertical response from any motor"
    reports = tuple(
        _verdict(m, [r / scale for r in yaw_ratio[m]], _mean(heave_ratio[m]) / heave_scale)
        for m in range(1, N_MOTORS + 1)
    )
    return SelftestReport(reports, model_ratio=scale, snr=snr)


def _verdict(motor: int, directions: list[float], heave: float) -> MotorReport:
    forward, backward = directions
    gain = abs(forward + backward) / 2.0

    def report(verdict: str, why: str = "") -> MotorReport:
        return MotorReport(motor, verdict, gain, heave, (forward, backward), why)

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
@dataclass(frozen=True)
class MotorCal:
    """Per-motor corrections: polarity (times the config's wiring) and thrust gain (allocator)."""

    polarity: tuple[int, ...] = (1,) * N_MOTORS
    gains: tuple[float, ...] = (1.0,) * N_MOTORS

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

    def updated(self, report: SelftestReport) -> MotorCal:
        """This calibration with a self-test's findings: a reversed motor's polarity flipped,
        the gains of those that turn measured; dead and uncertain motors keep theirs."""
        polarity, gains = list(self.polarity), list(self.gains)
        for r in report.motors:
            i = r.motor - 1
            if r.verdict == "reversed":
                polarity[i] = -polarity[i]
            if r.verdict in ("ok", "weak", "reversed"):
                gains[i] = round(min(max(r.gain, 0.05), 2.0), 3)
        return MotorCal(tuple(polarity), tuple(gains))

    def to_json(self) -> str:
        return json.dumps({"polarity": self.polarity, "gains": self.gains}) + "\n"

    @classmethod
    def from_json(cls, text: str) -> MotorCal:
        """Parse to_json's output; ValueError naming what is wrong."""
        try:
            data = json.loads(text)
            return cls(tuple(data["polarity"]), tuple(data["gains"]))
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise ValueError(f"motor calibration: not a calibration ({err})") from err
