"""Missions stored on the robot, started by one acoustic command (the link is slow and lossy).

A mission is a pure step machine: each control tick it sees the time and the estimate and returns
the commands to apply now. Missions end in HOLD (keep depth and heading where they are), the
careful end state for a robot under water; an operator command or MISSION_ABORT ends one early.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

from zodiaq_fw.control.attitude import wrap_deg
from zodiaq_fw.control.compass_cal import CompassCal, CompassFit, CompassSample, fit_compass
from zodiaq_fw.control.estimation import Estimate
from zodiaq_fw.control.motor_selftest import (
    BASE_WINDOW_S,
    Model,
    Pulse,
    Sample,
    SelftestReport,
    analyse,
)
from zodiaq_fw.geometry import N_MOTORS
from zodiaq_fw.link.commands import (
    AccelCommand,
    CameraAction,
    CameraCommand,
    Command,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MissionId,
    MotorsCommand,
    RotateCommand,
)

SQUARE_ACCEL_MPS2 = 0.006  # the paper's square: 40 s per side
SQUARE_SIDE_S = 40.0
STRAIGHT_ACCEL_MPS2 = 0.02  # beyond the thrust limit: full speed (model.md section 7)
STRAIGHT_S = 60.0
# The paper's crawling gait: M6 and M8 one way, M10 and M12 the other, robot ballasted to sink.
CRAWL_THROTTLES = {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}
# Descend-and-scan: the depth setpoint leads the robot down by this much until it stops sinking.
DESCEND_LEAD_M = 0.3
CONTACT_SPEED_MPS = 0.004  # slower than this for CONTACT_HOLD_S while pushing down = contact
CONTACT_HOLD_S = 5.0
DESCEND_START_GRACE_S = 10.0  # time to get moving before contact may be declared
# The scan: one full turn, a still every SCAN_STILL_STEP_DEG of it (the first as it starts);
# recording runs from the start of the descent to the end of the turn, or SCAN_TIMEOUT_S into
# it (a turn at the heading loop's 0.12 rad/s takes 52 s).
SCAN_TURN_DEG = 360.0
SCAN_STILL_STEP_DEG = 45.0
SCAN_STILLS = 8
SCAN_TIMEOUT_S = 150.0
# Compass calibration: a full turn and a little more, slowly (the heading controller could turn
# about twice as fast; slow keeps the tilt, and the motors' own field, steady).
CAL_TURN_DEG = 380.0
CAL_RATE_DPS = 5.0
CAL_SETTLE_S = 5.0  # hold still before turning
CAL_SLACK_S = 60.0  # the turn may lag its setpoint this long before the calibration gives up
TURN_DONE_MARGIN_DEG = 5.0  # the turn counts as done this close to CAL_TURN_DEG
CAL_MIN_DEPTH_M = 0.3  # deep enough that the surface's waves and the air do not move it
# Motor self-test: each motor alone for SELFTEST_PULSE_S, each way, then HOLD until the robot is
# still again (24 pulses: 7-8 min in the simulated pool). At 0.7 of omega_max a side motor turns
# the robot by about 1.3 deg/s in 4 s and moves it 8 mm vertically: clear of the gyro's and the
# depth sensor's noise, small enough that the robot stays where it is tested.
SELFTEST_THROTTLE = 0.7
SELFTEST_PULSE_S = 4.0
SELFTEST_SETTLE_S = 5.0  # HOLD at least this long after a pulse,
SELFTEST_SETTLE_MAX_S = 30.0  # and until still, but no longer than this (then pulse anyway):
STILL_RATE_RADPS = 0.0035  # still: yaw rate under 0.2 deg/s,
STILL_VZ_MPS = 0.002  # vertical speed under 2 mm/s,
STILL_HEADING_DEG = 2.0  # and back within 2 deg of the heading held at the start,
# then every motor off (DIRECT, all zero) this long before the pulse: the motors the loops were
# using spin down (their lag is 0.3 s), so the pulse starts from rest and the last second of
# this is the pulse's baseline.
SELFTEST_QUIET_S = 1.5
# A pulse whose motor was not driven throughout (its HAT browned out: a 0.7 pulse's inrush on a
# weak supply may do it) is flown again, this many times in one test; one still undriven after
# that leaves its motor uncertain (motor_selftest.analyse), never dead or weak.
SELFTEST_RETRIES = 4
# A brown-out in a pulse's last second is found by the daemon's HAT check up to this much after
# the pulse ended (its once-a-second check, daemon.HEALTH_CHECK_S): it counts for the pulse.
SELFTEST_UNDRIVEN_AFTER_S = 1.0


@dataclass
class Mission:
    """Base: a timed list of commands relative to the start, then HOLD."""

    plan: Sequence[tuple[float, Command]] = ()
    started_s: float | None = None
    next_index: int = 0
    done: bool = False
    notes: list[str] = field(default_factory=list)  # for the event log, taken by the helm

    def step(self, now_s: float, est: Estimate, max_depth_m: float) -> list[Command]:
        if self.started_s is None:
            self.started_s = now_s
        due = []
        while (
            self.next_index < len(self.plan)
            and now_s - self.started_s >= self.plan[self.next_index][0]
        ):
            due.append(self.plan[self.next_index][1])
            self.next_index += 1
        if self.next_index >= len(self.plan) and self.plan:
            self.done = True
        return due


def stills_due(turned_deg: float, taken: int) -> int:
    """How many scan stills to take now, turned_deg into the turn with `taken` taken: one at
    the start and one each SCAN_STILL_STEP_DEG after, SCAN_STILLS in all."""
    reached = min(SCAN_STILLS, int(max(turned_deg, 0.0) // SCAN_STILL_STEP_DEG) + 1)
    return max(0, reached - taken)


@dataclass
class DescendScan(Mission):
    """Descend until the depth stops changing (the bottom, or the maximum depth), then turn once;
    the camera records throughout and takes a still every SCAN_STILL_STEP_DEG of the turn."""

    phase: str = "descend"
    slow_since_s: float | None = None
    recording: bool = False  # asked the camera to record (the helm stops it if this ends early)
    stills: int = 0
    turned_deg: float = 0.0  # the robot's own progress through the turn (estimated heading)
    _scan_started_s: float = 0.0
    _last_heading_deg: float = 0.0

    def step(self, now_s: float, est: Estimate, max_depth_m: float) -> list[Command]:
        if self.started_s is None:
            self.started_s = now_s
            self.recording = True
            return [HoldCommand(), CameraCommand(CameraAction.RECORD)]
        if self.phase == "scan":
            return self._scan(now_s, est)
        depth_m = est.depth_m
        moving = abs(est.vz_mps) >= CONTACT_SPEED_MPS
        if moving or now_s - self.started_s < DESCEND_START_GRACE_S:
            self.slow_since_s = None
        elif self.slow_since_s is None:
            self.slow_since_s = now_s
        if self.slow_since_s is not None and now_s - self.slow_since_s >= CONTACT_HOLD_S:
            self.phase, self._scan_started_s = "scan", now_s
            self._last_heading_deg = est.heading_deg
            turn: list[Command] = [
                DepthCommand(min(depth_m, max_depth_m)),
                RotateCommand(SCAN_TURN_DEG),
            ]
            return turn + self._scan(now_s, est)
        return [DepthCommand(min(depth_m + DESCEND_LEAD_M, max_depth_m))]

    def _scan(self, now_s: float, est: Estimate) -> list[Command]:
        self.turned_deg += wrap_deg(est.heading_deg - self._last_heading_deg)
        self._last_heading_deg = est.heading_deg
        due = stills_due(self.turned_deg, self.stills)
        self.stills += due
        out: list[Command] = [CameraCommand(CameraAction.STILL)] * due
        turned = self.turned_deg >= SCAN_TURN_DEG - TURN_DONE_MARGIN_DEG
        if turned or now_s - self._scan_started_s >= SCAN_TIMEOUT_S:
            self.recording, self.done = False, True
            out.append(CameraCommand(CameraAction.STOP))
        return out


@dataclass
class CompassCalibration(Mission):
    """Turn once slowly in HOLD, recording the raw field, then fit the compass (compass_cal.py).

    The heading setpoint ramps at CAL_RATE_DPS from the heading held at the start, clockwise,
    through CAL_TURN_DEG; then the robot goes back to that heading. `result` holds the fit (or
    why there is none) once done; the helm hands it to its caller.
    """

    previous: CompassCal = CompassCal()
    samples: list[CompassSample] = field(default_factory=list)
    result: CompassFit | str | None = None
    _start_heading_deg: float = 0.0
    _turned_deg: float = 0.0  # the robot's own progress, unwrapped (estimated heading)
    _last_heading_deg: float | None = None

    def step(self, now_s: float, est: Estimate, max_depth_m: float) -> list[Command]:
        if self.started_s is None:
            self.started_s, self._start_heading_deg = now_s, est.heading_deg
        if self._last_heading_deg is not None:
            self._turned_deg += wrap_deg(est.heading_deg - self._last_heading_deg)
        self._last_heading_deg = est.heading_deg
        turning_s = now_s - self.started_s - CAL_SETTLE_S
        if turning_s < 0.0:
            return []
        if est.mag_raw_ut is not None:
            self.samples.append(CompassSample(est.mag_raw_ut, est.roll_rad, est.pitch_rad))
        setpoint_deg = min(CAL_RATE_DPS * turning_s, CAL_TURN_DEG)
        if self._turned_deg >= CAL_TURN_DEG - TURN_DONE_MARGIN_DEG:
            self.result = fit_compass(self.samples, self.previous)
        elif turning_s > CAL_TURN_DEG / CAL_RATE_DPS + CAL_SLACK_S:
            self.result = f"turned only {self._turned_deg:.0f} deg in {turning_s:.0f} s"
        else:
            return [HeadingCommand((self._start_heading_deg + setpoint_deg) % 360.0)]
        self.done = True
        return [HeadingCommand(self._start_heading_deg)]


@dataclass
class MotorSelfTest(Mission):
    """Each motor alone, each way, open loop (DIRECT), between holds; then analyse the response.

    The depth and heading loops are off during a pulse (DIRECT) so that the response is the
    motor's alone; after it the robot goes back to the depth and heading held at the start and,
    once still, all motors stop for SELFTEST_QUIET_S before the next pulse.
    `result` holds the report (control/motor_selftest.py) or why there is none once done.
    """

    model: Model | None = None
    throttle: float = SELFTEST_THROTTLE
    pulses: list[Pulse] = field(default_factory=list)
    result: SelftestReport | str | None = None
    _depth_m: float = 0.0
    _heading_deg: float = 0.0
    _next_s: float = 0.0  # settling: the next pulse may start from then on, once still
    _latest_s: float = 0.0  # ... and starts then at the latest
    _pulse: Pulse | None = None
    _pulse_start_s: float = 0.0
    _moved_s: float = 0.0  # the last tick the robot was not still
    _quiet_since_s: float | None = None  # all motors off before a pulse since then
    _recent: deque[tuple[float, Sample]] = field(default_factory=deque)
    retries: int = 0  # pulses flown again (not driven throughout)
    _ended_s: float = -math.inf  # when the last pulse ended

    def driven(self, now_s: float, throttles: Sequence[float]) -> None:
        """What reached the motors in this tick (the daemon's, after its write; motor 1 first,
        NaN: not driven): a pulse whose motor was not driven is marked so."""
        last = self.pulses[-1] if self.pulses else None
        if last is None or not math.isnan(throttles[last.motor - 1]):
            return
        if self._pulse is last or now_s - self._ended_s <= SELFTEST_UNDRIVEN_AFTER_S:
            last.driven = False

    def step(self, now_s: float, est: Estimate, max_depth_m: float) -> list[Command]:
        if self.started_s is None:
            self.started_s = now_s
            self._settle(now_s)
            self._depth_m, self._heading_deg = est.depth_m, est.heading_deg
        if not (est.depth_ok and est.heading_ok):
            return self._end(f"lost the {'depth' if not est.depth_ok else 'heading'} mid-test")
        sample = Sample(
            0.0, est.yaw_rate_radps, est.vz_mps, est.mag_ut, est.roll_rad, est.pitch_rad
        )
        if self._pulse is not None:
            t_s = now_s - self._pulse_start_s
            if t_s < self._pulse.duration_s:
                self._pulse.samples.append(dataclasses.replace(sample, t_s=t_s))
                return []
            self._pulse, self._ended_s = None, now_s
            self._settle(now_s)
            return self._hold()
        self._recent.append((now_s, sample))
        while self._recent and self._recent[0][0] < now_s - BASE_WINDOW_S:
            self._recent.popleft()
        if self._quiet_since_s is None:
            if now_s < self._next_s or not self._still(est):
                self._moved_s = now_s
            if now_s - self._moved_s < BASE_WINDOW_S and now_s < self._latest_s:
                return []
            if self.pulses and not self.pulses[-1].driven and self.retries < SELFTEST_RETRIES:
                again = self.pulses.pop()  # the next pulse is this one again
                self.retries += 1
                self.notes.append(
                    f"self-test: M{again.motor} {again.throttle:+.2f} flown again, its motor "
                    "not driven throughout (its HAT failed)"
                )
            if len(self.pulses) == 2 * N_MOTORS:
                assert self.model is not None
                return self._end(analyse(self.pulses, self.model))
            self._quiet_since_s = now_s
            return [MotorsCommand.of({})]
        if now_s - self._quiet_since_s < SELFTEST_QUIET_S:
            return []
        self._quiet_since_s = None
        motor, backward = divmod(len(self.pulses), 2)
        throttle = -self.throttle if backward else self.throttle
        self._pulse = Pulse(motor + 1, throttle, SELFTEST_PULSE_S)
        self._pulse.samples = [
            dataclasses.replace(s, t_s=t - now_s) for t, s in self._recent if t < now_s
        ]
        self._pulse_start_s = now_s
        self.pulses.append(self._pulse)
        return [MotorsCommand.of({motor + 1: throttle})]

    def _settle(self, now_s: float) -> None:
        self._next_s, self._latest_s = now_s + SELFTEST_SETTLE_S, now_s + SELFTEST_SETTLE_MAX_S

    def _still(self, est: Estimate) -> bool:
        return (
            abs(est.yaw_rate_radps) < STILL_RATE_RADPS
            and abs(est.vz_mps) < STILL_VZ_MPS
            and abs(wrap_deg(est.heading_deg - self._heading_deg)) < STILL_HEADING_DEG
        )

    def _hold(self) -> list[Command]:
        return [DepthCommand(self._depth_m), HeadingCommand(self._heading_deg)]

    def _end(self, result: SelftestReport | str) -> list[Command]:
        self.result, self.done = result, True
        return self._hold()


def _square() -> Mission:
    a, side = SQUARE_ACCEL_MPS2, SQUARE_SIDE_S
    legs = [(a, 0.0), (0.0, a), (-a, 0.0), (0.0, -a)]
    plan: list[tuple[float, Command]] = [(0.0, HoldCommand())]
    plan += [(10.0 + i * side, AccelCommand(x, y)) for i, (x, y) in enumerate(legs)]
    plan.append((10.0 + 4 * side, HoldCommand()))
    return Mission(plan=plan)


def build_mission(mission: MissionId) -> Mission:
    """A fresh mission of the given kind."""
    match mission:
        case MissionId.SQUARE:
            return _square()
        case MissionId.STRAIGHT:
            return Mission(
                plan=[
                    (0.0, HoldCommand()),
                    (5.0, AccelCommand(STRAIGHT_ACCEL_MPS2, 0.0)),
                    (5.0 + STRAIGHT_S, HoldCommand()),
                ]
            )
        case MissionId.CRAWL:
            return Mission(plan=[(0.0, MotorsCommand.of(CRAWL_THROTTLES))])
        case MissionId.DESCEND_SCAN:
            return DescendScan()
    raise ValueError(f"unknown mission {mission!r}")
