"""The mode machine that turns operator commands into setpoints.

Modes: IDLE (motors off), HOLD (closed-loop depth and heading, open-loop planar acceleration in the
mission frame), SURFACE (rise at no more than the depth speed limit to surface_depth_m and hold it,
holding the heading measured when SURFACE began, no planar motion; with no valid heading then, or
once the heading is lost on the way, depth only and the heading free; the helm lets the heading
go at the top), DIRECT (per-motor
throttles, e.g. the paper's crawling gait), BLIND (set by the helm only: surfacing with no
valid depth, a fixed upward thrust). Motion does not run unbounded: an accel without a
duration ends after max_accel_s, DIRECT after max_direct_s unless renewed, and no depth
setpoint is deeper than the depth limit. The mission frame is the world turned to the heading
held when HOLD was entered from another mode (model.md section 5: "directions of motion are
determined by the initial orientation"). A refused command changes nothing.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass, field
from enum import StrEnum

from zodiaq_fw.control.attitude import wrap_deg
from zodiaq_fw.geometry import N_MOTORS
from zodiaq_fw.link.commands import (
    AccelCommand,
    CommandLimits,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MotorsCommand,
    NakReason,
    RotateCommand,
    StopCommand,
    SurfaceCommand,
    validate,
)

# While a long rotation runs, the heading setpoint leads the robot by at most this much.
TURN_LEAD_DEG = 60.0


class Mode(StrEnum):
    IDLE = "IDLE"
    HOLD = "HOLD"
    SURFACE = "SURFACE"
    DIRECT = "DIRECT"
    BLIND = "BLIND"


# The commands this machine acts on (the link's command objects: one vocabulary end to end).
MotionCommand = (
    HoldCommand
    | DepthCommand
    | HeadingCommand
    | RotateCommand
    | AccelCommand
    | StopCommand
    | SurfaceCommand
    | MotorsCommand
)
MOTION_COMMANDS = typing.get_args(MotionCommand)


@dataclass(frozen=True)
class Setpoints:
    mode: Mode
    depth_m: float
    heading_deg: float
    accel_x_mps2: float
    accel_y_mps2: float
    mission_heading_deg: float
    direct_throttles: tuple[float, ...]
    heading_hold: bool = True  # False: no heading control and no planar motion (depth only)


@dataclass
class ModeManager:
    """State machine from commands to setpoints. Pure: time and estimates come as arguments."""

    limits: CommandLimits
    surface_depth_m: float = 0.1  # SURFACE holds this depth (m)
    max_accel_s: float = 120.0  # an accel without a duration ends after this (s)
    max_direct_s: float = 120.0  # DIRECT throttles end after this unless renewed (s)
    mode: Mode = Mode.IDLE
    depth_sp_m: float = 0.0
    heading_sp_deg: float = 0.0
    mission_heading_deg: float = 0.0
    accel_xy_mps2: tuple[float, float] = (0.0, 0.0)
    accel_until_s: float | None = None
    direct: tuple[float, ...] = field(default=(0.0,) * N_MOTORS)
    direct_until_s: float = 0.0
    turn_remaining_deg: float = 0.0
    # SURFACE holds heading_sp_deg: it was measured when SURFACE began and the heading has been
    # valid since (a surfacing robot that keeps its heading keeps its bearings and does not spin
    # on the thrust of a motor set that lost a HAT).
    surface_heading: bool = False
    note: str = ""  # what the last setpoints() call ended on its own (a timeout), for the log
    _last_heading_deg: float | None = None

    def apply(
        self, cmd: MotionCommand, now_s: float, depth_m: float, heading_deg: float
    ) -> NakReason | None:
        """Apply cmd given the current estimates; returns the refusal reason or None."""
        reason = validate(cmd, self.limits)
        if reason is not None:
            return reason
        needs_depth = not isinstance(cmd, (StopCommand, MotorsCommand))
        needs_heading = isinstance(cmd, (HoldCommand, HeadingCommand, RotateCommand, AccelCommand))
        if (needs_depth and not math.isfinite(depth_m)) or (
            needs_heading and not math.isfinite(heading_deg)
        ):
            return NakReason.BUSY  # not known (yet): nothing to hold
        match cmd:
            case HoldCommand():
                self._enter_hold(depth_m, heading_deg)
                self.depth_sp_m, self.heading_sp_deg = depth_m, heading_deg % 360.0
                self.accel_xy_mps2, self.accel_until_s = (0.0, 0.0), None
                self.turn_remaining_deg = 0.0
            case DepthCommand(depth_m=d):
                self._enter_hold(depth_m, heading_deg)
                self.depth_sp_m = d
            case HeadingCommand(heading_deg=h):
                self._enter_hold(depth_m, heading_deg)
                self.heading_sp_deg, self.turn_remaining_deg = h % 360.0, 0.0
            case RotateCommand(delta_deg=d):
                self._enter_hold(depth_m, heading_deg)
                self.turn_remaining_deg = d
                self._last_heading_deg = heading_deg
                self._advance_turn(heading_deg)
            case AccelCommand(x_mps2=x, y_mps2=y, duration_s=t):
                self._enter_hold(depth_m, heading_deg)
                self.accel_xy_mps2 = (x, y)
                self.accel_until_s = now_s + (self.max_accel_s if t is None else t)
            case StopCommand():
                self.idle()
            case SurfaceCommand():
                self.surface(heading_deg)
            case MotorsCommand(throttles=thr):
                self.mode = Mode.DIRECT
                self.direct = tuple(float(t) for t in thr)
                self.direct_until_s = now_s + self.max_direct_s
        return None

    def surface(self, heading_deg: float) -> None:
        """Enter SURFACE (also the failsafes' way up): needs depth only. heading_deg (nan: not
        valid) is held on the way up; already surfacing, nothing changes."""
        if self.mode is not Mode.SURFACE:
            self.surface_heading = math.isfinite(heading_deg)
            if self.surface_heading:
                self.mission_heading_deg = self.heading_sp_deg = heading_deg % 360.0
        self.mode = Mode.SURFACE
        self.accel_xy_mps2, self.accel_until_s = (0.0, 0.0), None
        self.turn_remaining_deg = 0.0

    def idle(self) -> None:
        """Motors off (STOP, or a failsafe's MOTORS_OFF)."""
        self.mode = Mode.IDLE
        self.accel_xy_mps2, self.accel_until_s, self.turn_remaining_deg = (0.0, 0.0), None, 0.0

    def drop_heading(self) -> None:
        """No heading source: stop planar motion and turns (depth is still held); a SURFACE under
        way leaves the heading free from now on (the one it held may be stale when it is back)."""
        self.surface_heading = False
        self.accel_xy_mps2, self.accel_until_s, self.turn_remaining_deg = (0.0, 0.0), None, 0.0

    def _enter_hold(self, depth_m: float, heading_deg: float) -> None:
        """Switch to HOLD; coming from another mode, hold what is measured and set the frame."""
        if self.mode is not Mode.HOLD:
            self.depth_sp_m = depth_m
            if math.isfinite(heading_deg):  # a depth-only command may come without a heading
                self.heading_sp_deg = self.mission_heading_deg = heading_deg % 360.0
            self.accel_xy_mps2, self.accel_until_s = (0.0, 0.0), None
            self.turn_remaining_deg = 0.0
        self.mode = Mode.HOLD

    def _advance_turn(self, heading_deg: float) -> None:
        """Move the heading setpoint along a rotation that may exceed half a turn."""
        if self.turn_remaining_deg == 0.0:
            return
        if self._last_heading_deg is not None:
            progress = wrap_deg(heading_deg - self._last_heading_deg)
            if progress * self.turn_remaining_deg > 0.0:
                self.turn_remaining_deg -= math.copysign(
                    min(abs(progress), abs(self.turn_remaining_deg)), self.turn_remaining_deg
                )
        self._last_heading_deg = heading_deg
        lead = math.copysign(
            min(abs(self.turn_remaining_deg), TURN_LEAD_DEG), self.turn_remaining_deg
        )
        self.heading_sp_deg = (heading_deg + lead) % 360.0
        if abs(self.turn_remaining_deg) <= TURN_LEAD_DEG:
            self.turn_remaining_deg = 0.0

    def setpoints(self, now_s: float, heading_deg: float | None) -> Setpoints:
        """Setpoints for this tick (expires timed accelerations, advances long turns).

        heading_deg None: no fresh heading; a long turn waits instead of losing track.
        """
        self.note = ""
        if self.accel_until_s is not None and now_s >= self.accel_until_s:
            self.accel_xy_mps2, self.accel_until_s = (0.0, 0.0), None
            self.note = "acceleration ended (duration or safety.max_accel_s)"
        if self.mode is Mode.DIRECT and now_s >= self.direct_until_s:
            self.idle()
            self.note = "DIRECT throttles ended after safety.max_direct_s: motors off"
        if self.mode is Mode.HOLD and heading_deg is not None:
            self._advance_turn(heading_deg)
        surfacing = self.mode is Mode.SURFACE
        depth_sp = self.surface_depth_m if surfacing else self.depth_sp_m
        return Setpoints(
            mode=self.mode,
            depth_m=min(depth_sp, self.limits.max_depth_m),
            heading_deg=self.heading_sp_deg,
            accel_x_mps2=self.accel_xy_mps2[0],
            accel_y_mps2=self.accel_xy_mps2[1],
            mission_heading_deg=self.mission_heading_deg,
            direct_throttles=self.direct if self.mode is Mode.DIRECT else (0.0,) * N_MOTORS,
            heading_hold=not surfacing or self.surface_heading,
        )
