"""The helm: who decides what the robot does (failsafes, operator commands, stored missions).

Pure: the time, the estimate and the safety snapshot come as arguments. Failsafes come first:
each tick the safety rules (control/safety.py) run on the snapshot, and the strongest latched
action overrides the operator and any mission. A command is either refused (with the NAK
reason, and nothing changes) or carried out; leaving IDLE needs the pre-arm checks. ZERO_DEPTH and
CALIBRATE have effects outside the setpoints (the sensor's zero, the compass correction): the
helm asks its caller for the zero through `zero_depth`, and hands a finished compass calibration
over through `take_compass`, a finished motor self-test through `take_selftest`. MOTOR_STATE
changes the declared failed motors (`failed_motors`, any mode, even under a failsafe: it is
knowledge, not motion); the caller applies and keeps them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from zodiaq_fw.config import SafetyConfig
from zodiaq_fw.control.compass_cal import CompassCal, CompassFit
from zodiaq_fw.control.estimation import Estimate
from zodiaq_fw.control.missions import (
    CAL_MIN_DEPTH_M,
    SELFTEST_THROTTLE,
    CompassCalibration,
    DescendScan,
    Mission,
    MotorSelfTest,
    build_mission,
)
from zodiaq_fw.control.modes import MOTION_COMMANDS, Mode, ModeManager, Setpoints
from zodiaq_fw.control.motor_selftest import Model, SelftestReport
from zodiaq_fw.control.pilot import SURFACE_NEAR_M
from zodiaq_fw.control.safety import Action, FailsafeKind, Firing, Safety, Snapshot, prearm
from zodiaq_fw.link.commands import (
    AccelCommand,
    CalibrateCommand,
    CalibrationKind,
    CameraAction,
    CameraCommand,
    ClearCommand,
    Command,
    CommandLimits,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MissionAbortCommand,
    MissionStartCommand,
    MotorsCommand,
    MotorStateCommand,
    MotorStateKind,
    NakReason,
    ReportCommand,
    RotateCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
    ZeroDepthCommand,
    validate,
)

# Zeroing the depth sensor is allowed only this close to the surface (m, by the current zero).
ZERO_DEPTH_MAX_M = 0.3
# Mode numbers in the acoustic status (link/frames.py Status.mode).
MODE_CODES = {Mode.IDLE: 0, Mode.HOLD: 1, Mode.SURFACE: 2, Mode.DIRECT: 3, Mode.BLIND: 5}
MISSION_MODE_CODE = 4
# What the operator may still command under each failsafe action (the failsafe has the helm).
_ALLOWED_UNDER = {
    Action.MOTORS_OFF: (StopCommand,),
    Action.SURFACE: (StopCommand, SurfaceCommand),
    # Under ASCEND the closed-loop commands are kept to max_depth_m; open-loop throttles are not.
    Action.ASCEND: tuple(c for c in MOTION_COMMANDS if c is not MotorsCommand),
    Action.NO_HEADING: tuple(
        c
        for c in MOTION_COMMANDS
        if c not in (HeadingCommand, RotateCommand, AccelCommand, HoldCommand)
    ),
}


def _no_camera(_action: CameraAction) -> NakReason | None:
    return NakReason.UNSUPPORTED


@dataclass
class Helm:
    limits: CommandLimits
    safety_cfg: SafetyConfig
    zero_depth: Callable[[], bool]  # re-zero the depth sensor now; False if it cannot
    compass: Callable[[], CompassCal] = CompassCal  # the correction in use (default: none)
    # Hand a camera action to the camera; returns the refusal reason (default: no camera).
    camera: Callable[[CameraAction], NakReason | None] = _no_camera
    failed_motors: frozenset[int] = frozenset()  # declared failed (config, then MOTOR_STATE)
    selftest_model: Model | None = None  # what the motor self-test compares with (None: refused)
    modes: ModeManager = field(init=False)
    safety: Safety = field(init=False)
    mission: Mission | None = None
    notes: list[str] = field(default_factory=list)  # what this tick decided on its own (the log)
    firings: list[Firing] = field(default_factory=list)  # failsafes that fired this tick
    armed_since_s: float | None = None  # when the robot last left IDLE
    _blind_since_s: float | None = None
    _pending: list[Firing] = field(default_factory=list)
    _compass_result: CompassFit | str | None = None
    _selftest_result: SelftestReport | str | None = None

    def __post_init__(self) -> None:
        c = self.safety_cfg
        self.modes = ModeManager(
            self.limits,
            surface_depth_m=c.surface_depth_m,
            max_accel_s=c.max_accel_s,
            max_direct_s=c.max_direct_s,
        )
        self.safety = Safety(c)

    @property
    def mode_code(self) -> int:
        """The mode as the status reply reports it."""
        if self.mission is not None:
            return MISSION_MODE_CODE
        blind = self._blind_since_s is not None and self.modes.mode is not Mode.IDLE
        return MODE_CODES[Mode.BLIND if blind else self.modes.mode]

    def armed_s(self, now_s: float) -> float | None:
        """Seconds since leaving IDLE (None while IDLE)."""
        return None if self.armed_since_s is None else now_s - self.armed_since_s

    def execute(
        self, cmd: Command, now_s: float, est: Estimate | None, snap: Snapshot
    ) -> NakReason | None:
        """Carry out one command; returns the refusal reason (then nothing changed)."""
        match cmd:
            case StatusCommand() | ReportCommand():
                return None
            case ClearCommand():
                cleared, kept = self.safety.clear(snap)
                if cleared:
                    names = ", ".join(k.label for k in cleared)
                    self.notes.append(f"failsafes cleared by the operator: {names}")
                return NakReason.FAILSAFE_ACTIVE if kept else None
            case CameraCommand(action=camera_action):
                return self.camera(camera_action)
            case MotorStateCommand(motor=motor, state=state):
                if (reason := validate(cmd, self.limits)) is not None:
                    return reason
                failed = state is MotorStateKind.FAILED
                before = self.failed_motors
                change = before.union if failed else before.difference
                self.failed_motors = change({int(motor)})
                if self.failed_motors != before:
                    word = "failed: left out of the allocation" if failed else "ok: used again"
                    self.notes.append(f"M{int(motor)} declared {word}")
                return None
            case ZeroDepthCommand():
                # Only on a fresh depth: the zero would be taken from the last valid pressures,
                # however old (a robot surfacing blind is not at the surface it last measured).
                at_surface = (
                    est is not None and est.depth_ok and abs(est.depth_m) <= ZERO_DEPTH_MAX_M
                )
                if not at_surface or not self.zero_depth():
                    return NakReason.NOT_AT_SURFACE
                return None
            case MissionAbortCommand():
                if self.mission is not None:
                    self._drop_mission()
                    self._hold_here(now_s, est)
                return None
        if not self._allowed(type(cmd)):
            return NakReason.FAILSAFE_ACTIVE
        if self.modes.mode is Mode.IDLE and not isinstance(cmd, (StopCommand, SurfaceCommand)):
            if (reason := validate(cmd, self.limits)) is not None:
                return reason
            if (reason := prearm(snap, self.safety_cfg)) is not None:
                return reason
        if isinstance(cmd, CalibrateCommand):
            return self._start_calibration(cmd, est)
        if isinstance(cmd, MissionStartCommand):
            if (reason := validate(cmd, self.limits)) is not None:
                return reason
            if est is None:
                return NakReason.BUSY  # a mission starts from known depth and heading
            self._drop_mission()
            self.mission = build_mission(cmd.mission)
            self.step(now_s, est, snap)
            return None
        reason = self._motion(cmd, now_s, est)
        if reason is None:
            self._drop_mission()  # an operator's motion command overrides a mission
        return reason

    def step(self, now_s: float, est: Estimate | None, snap: Snapshot) -> Setpoints:
        """Failsafes, then a running mission, then the setpoints for this tick."""
        self.firings = [*self._pending, *self.safety.update(snap)]
        self._pending = []
        action = self.safety.action
        if self.firings and self.mission is not None:
            if isinstance(self.mission, MotorSelfTest) and self.modes.mode is Mode.DIRECT:
                # Its pulse would run on for max_direct_s under a failsafe that keeps the mode
                # (NO_HEADING, ASCEND): hold instead (the stronger actions follow below).
                self._hold_here(now_s, est)
            self._drop_mission()
            self.notes.append("mission aborted by a failsafe")
        heading_ok = est is not None and est.heading_ok
        if action is Action.MOTORS_OFF:
            self.modes.idle()
        elif any(f.action is Action.SURFACE for f in self.firings):
            # On firing only: the operator may still STOP the motors afterwards.
            self.modes.surface(est.heading_deg if est is not None and heading_ok else math.nan)
        if self.modes.mode is Mode.DIRECT and not self._allowed(MotorsCommand):
            # DIRECT goes on only while a MOTORS command would be taken: under ASCEND the closed
            # loop takes over, and the setpoints' clamp to max_depth_m brings the robot up.
            self._hold_here(now_s, est)
            self.notes.append("DIRECT throttles ended by a failsafe: holding depth")
        if action is Action.NO_HEADING or not heading_ok:
            self.modes.drop_heading()
        if self.mission is not None and est is not None:
            for cmd in self.mission.step(now_s, est, self.limits.max_depth_m):
                if isinstance(cmd, CameraCommand):
                    self._mission_camera(cmd.action)
                else:
                    self._motion(cmd, now_s, est)
            self.notes += self.mission.notes
            self.mission.notes.clear()
            if self.mission.done:
                if isinstance(self.mission, CompassCalibration):
                    self._compass_result = self.mission.result
                elif isinstance(self.mission, MotorSelfTest):
                    self._selftest_result = self.mission.result
                else:
                    self.notes.append("mission complete")
                self.mission = None
        sp = self.modes.setpoints(now_s, est.heading_deg if heading_ok and est else None)
        if self.modes.note:
            self.notes.append(self.modes.note)
        sp = self._blind(now_s, est, sp)
        if not heading_ok or action is Action.NO_HEADING:
            sp = dataclasses.replace(sp, heading_hold=False)
        elif (
            sp.mode is Mode.SURFACE
            and est is not None
            and est.depth_m < sp.depth_m + SURFACE_NEAR_M
        ):
            # At the top the heading is let go, for the rest of SURFACE (the robot bounces off the
            # water line): holding it against the sensors' noise there would run the motors near
            # the cap (0.7-0.8 throttle) beside the small upward push.
            self.modes.drop_heading()
            sp = dataclasses.replace(sp, heading_hold=False)
        if sp.mode is Mode.IDLE:
            self.armed_since_s = None
        elif self.armed_since_s is None:
            self.armed_since_s = now_s
        return sp

    def _mission_camera(self, action: CameraAction) -> None:
        reason = self.camera(action)
        if reason is not None:
            self.notes.append(f"mission: camera {action.name.lower()} refused ({reason.name})")

    def _drop_mission(self) -> None:
        """End the mission early; a recording it started is stopped."""
        if isinstance(self.mission, DescendScan) and self.mission.recording:
            self._mission_camera(CameraAction.STOP)
        self.mission = None

    def fire(self, kind: FailsafeKind, action: Action, cause: str, now_s: float) -> None:
        """Latch a failsafe decided by the caller (an unclean restart); acted on next step."""
        firing = self.safety.fire(kind, action, cause, now_s)
        if firing is not None:
            self._pending.append(firing)

    def take_compass(self) -> CompassFit | str | None:
        """A compass calibration finished since the last call: the fit, or why there is none."""
        result, self._compass_result = self._compass_result, None
        return result

    def driven(self, now_s: float, throttles: Sequence[float]) -> None:
        """What reached the motors this tick (motor 1 first, NaN: not driven): a self-test does
        not judge a pulse whose motor was not driven."""
        if isinstance(self.mission, MotorSelfTest):
            self.mission.driven(now_s, throttles)

    def take_selftest(self) -> SelftestReport | str | None:
        """A motor self-test finished since the last call: the report, or why there is none."""
        result, self._selftest_result = self._selftest_result, None
        return result

    def take_notes(self) -> list[str]:
        """What the helm decided on its own since the last call (for the event log)."""
        notes, self.notes = self.notes, []
        return notes

    def _start_calibration(self, cmd: CalibrateCommand, est: Estimate | None) -> NakReason | None:
        """Start a calibration: only from HOLD (no mission), with depth and heading, at depth."""
        if (reason := validate(cmd, self.limits)) is not None:
            return reason
        holding = self.modes.mode is Mode.HOLD and self.mission is None
        if not holding or est is None or not (est.heading_ok and est.depth_ok):
            return NakReason.BUSY
        if est.depth_m < CAL_MIN_DEPTH_M:
            return NakReason.BUSY
        if cmd.what is CalibrationKind.MOTORS:
            if self.selftest_model is None:
                return NakReason.UNSUPPORTED
            throttle = min(SELFTEST_THROTTLE, self.limits.cap)
            self.mission = MotorSelfTest(model=self.selftest_model, throttle=throttle)
        else:
            self.mission = CompassCalibration(previous=self.compass())
        return None

    def _blind(self, now_s: float, est: Estimate | None, sp: Setpoints) -> Setpoints:
        """Closed-loop modes with no valid depth: surface on a fixed thrust, for a bounded time
        counted from the first blind tick since depth was lost (a later failsafe's SURFACE, or
        the operator's, does not start the count again)."""
        if est is not None and est.depth_ok:
            self._blind_since_s = None  # a later loss of depth gets an ascent of its own
            return sp
        if sp.mode not in (Mode.HOLD, Mode.SURFACE):
            return sp
        if self.safety.action < Action.SURFACE:
            return sp  # within sensor_lost_s: ride through on the filter's prediction
        if self._blind_since_s is None:
            self._blind_since_s = now_s
            self.notes.append("surfacing without depth: fixed upward thrust")
        if now_s - self._blind_since_s < self.safety_cfg.blind_ascent_s:
            return dataclasses.replace(sp, mode=Mode.BLIND, heading_hold=False)
        self.modes.idle()
        self.notes.append("blind ascent ended after safety.blind_ascent_s: motors off")
        return self.modes.setpoints(now_s, None)

    def _allowed(self, kind: type) -> bool:
        """A command of this kind is allowed under every latched failsafe, not the strongest
        one's alone (under ASCEND and NO_HEADING together: neither DIRECT nor a heading)."""
        for held in {f.action for f in self.safety.latched.values()}:
            allowed = _ALLOWED_UNDER.get(held)
            if allowed is not None and not issubclass(kind, allowed):
                return False
        return True

    def _hold_here(self, now_s: float, est: Estimate | None) -> None:
        """Hold where the robot is: depth and heading, depth alone without a heading, motors off
        with no depth (never leave the motors as they were because a hold was refused)."""
        if est is None or not est.depth_ok:
            self.modes.idle()
            return
        if est.heading_ok:
            cmd: Command = HoldCommand()
        else:
            cmd = DepthCommand(min(max(est.depth_m, 0.0), self.limits.max_depth_m))
        if self._motion(cmd, now_s, est) is not None:
            self.modes.idle()

    def _motion(self, cmd: Command, now_s: float, est: Estimate | None) -> NakReason | None:
        assert isinstance(cmd, MOTION_COMMANDS), cmd
        depth_m = est.depth_m if est else math.nan
        heading_deg = est.heading_deg if est and est.heading_ok else math.nan
        if isinstance(cmd, SurfaceCommand) and est is not None:
            self.modes.surface(heading_deg)  # surfacing needs depth only
            return None
        return self.modes.apply(cmd, now_s, depth_m, heading_deg)
