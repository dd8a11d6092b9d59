"""The acoustic command set: typed commands, the codec of their arguments, and limit checks.

Each command is a frozen dataclass whose ``encode_args``/``decode_args`` convert its arguments to
the bytes a command frame carries after its sequence number (frames.py owns the frame around them).
Values travel as big-endian scaled integers:

| command       | id | args (bytes)                                       | arg bytes |
|---------------|----|----------------------------------------------------|-----------|
| STATUS        |  1 | -                                                  | 0         |
| HOLD          |  2 | -                                                  | 0         |
| STOP          |  3 | - (motors off: IDLE)                               | 0         |
| SURFACE       |  4 | -                                                  | 0         |
| DEPTH         |  5 | depth, mm, uint16 (0..65.535 m)                    | 2         |
| HEADING       |  6 | compass heading, 0.01 deg, uint16 (0..359.99)      | 2         |
| ROTATE        |  7 | delta, 0.1 deg, int16 (+-3276.7; positive = CW)    | 2         |
| ACCEL         |  8 | x, y: 1e-4 m/s^2, int16 each; [duration 0.1 s u16] | 4 or 6    |
| MOTORS        |  9 | motor bitmask u16 (bit i = M(i+1)); int8 per set   | 2 + k     |
|               |    | bit, ascending, throttle * 127 (-127..127)         |           |
| MISSION_START | 10 | MissionId, uint8                                   | 1         |
| MISSION_ABORT | 11 | -                                                  | 0         |
| ZERO_DEPTH    | 12 | -                                                  | 0         |
| CAMERA        | 13 | CameraAction, uint8                                | 1         |
| CLEAR         | 14 | - (unlatch failsafes whose cause is gone)          | 0         |
| CALIBRATE     | 15 | CalibrationKind, uint8                             | 1         |
| MOTOR_STATE   | 16 | motor 1..12, uint8; MotorStateKind, uint8          | 2         |
| REPORT        | 17 | - (its reply adds frames.Report)                   | 0         |

ROTATE uses 0.1 deg, not 0.01 deg: an int16 of 0.01 deg spans only +-327.67 deg, short of the
+-720 deg a rotation may ask for (the heading sensor resolves 1/16 deg anyway).

Each numeric argument is described once, as a ``Field`` (name, unit, scale, wire type, raw range,
help); the codec packs and checks values with it, and the command registry (registry.py) derives the
console's and the scenario loader's limits from the same objects. Encoding raises ValueError for a
value the field cannot hold (NaN, beyond lo..hi). It rounds magnitude-limited values toward zero,
so a command that passes ``validate`` before encoding still passes after decoding (a throttle at
the cap 0.8 becomes 101/127, not 102/127 = 0.803).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar, Self, TypeVar

from zodiaq_fw.errors import FrameError
from zodiaq_fw.geometry import N_MOTORS

DEPTH_SCALE = 1000  # raw units per metre
HEADING_SCALE = 100  # per degree
ROTATE_SCALE = 10  # per degree
ACCEL_SCALE = 10_000  # per m/s^2
DURATION_SCALE = 10  # per second
THROTTLE_SCALE = 127  # per unit throttle (fraction of omega_max)

_U8 = struct.Struct(">B")
_U16 = struct.Struct(">H")
_MOTOR_MASK_ALL = (1 << N_MOTORS) - 1


class CommandId(IntEnum):
    STATUS = 1
    HOLD = 2
    STOP = 3
    SURFACE = 4
    DEPTH = 5
    HEADING = 6
    ROTATE = 7
    ACCEL = 8
    MOTORS = 9
    MISSION_START = 10
    MISSION_ABORT = 11
    ZERO_DEPTH = 12
    CAMERA = 13
    CLEAR = 14
    CALIBRATE = 15
    MOTOR_STATE = 16
    REPORT = 17


# Commands that jump the console's queue and preempt a command being retried (link/delivery.py);
# each of their attempts goes into the water twice (tools/surface_client.py).
URGENT_IDS = frozenset(
    {CommandId.STOP, CommandId.SURFACE, CommandId.HOLD, CommandId.CLEAR, CommandId.MISSION_ABORT}
)


class NakReason(IntEnum):
    """Why the robot refused a command (carried in the reply header, so 1..31)."""

    BAD_VALUE = 1  # not a number, unknown enum value, malformed arguments
    OUT_OF_RANGE = 2  # a number beyond the limits (depth, cap, acceleration, duration, rotation)
    NOT_AT_SURFACE = 3
    BUSY = 4
    UNKNOWN_COMMAND = 5
    FAILSAFE_ACTIVE = 6
    UNSUPPORTED = 7  # known command, absent hardware (e.g. no camera)
    # Pre-arm checks (control/safety.py prearm): why the robot will not leave IDLE.
    PREARM_DEPTH_ZERO = 8  # no depth zero, or one older than safety.zero_max_age_s
    PREARM_DEPTH = 9  # no fresh, valid depth sample
    PREARM_IMU = 10  # no fresh, valid IMU sample, or the magnetometer is not calibrated
    PREARM_HULL = 11  # leak or hull temperature out of range
    PREARM_MOTORS = 12  # a motor HAT does not answer
    PREARM_LINK = 13  # no link key loaded
    CAMERA_FAULT = 14  # the camera failed (its set-up or a recording; the event log says how)
    DISK_FULL = 15  # free disk below camera.min_free_mb: no recording, no still


class MissionId(IntEnum):
    SQUARE = 1
    STRAIGHT = 2
    CRAWL = 3
    DESCEND_SCAN = 4


class CameraAction(IntEnum):
    RECORD = 1
    STOP = 2
    STILL = 3


class CalibrationKind(IntEnum):
    COMPASS = 1  # turn once in HOLD, fit hard and soft iron (control/compass_cal.py)
    MOTORS = 2  # pulse each motor each way, judge its response (control/motor_selftest.py)


class MotorStateKind(IntEnum):
    OK = 1  # used by the allocation again
    FAILED = 2  # left out of the allocation (control/allocation_ft.py), kept across restarts


_MISSION_IDS = frozenset(MissionId)
_CAMERA_ACTIONS = frozenset(CameraAction)
_CALIBRATION_KINDS = frozenset(CalibrationKind)
_MOTOR_STATES = frozenset(MotorStateKind)


@dataclass(frozen=True)
class Field:
    """One numeric argument as a frame carries it: a big-endian integer raw, value = raw / scale."""

    name: str  # the command's attribute and the scenario key, unit in the name (depth_m)
    unit: str  # as the operator reads it: "m", "deg", "m/s^2", "s"; "" for a fraction
    scale: int  # raw units per unit
    code: str  # struct code of the raw integer: "H" uint16, "h" int16, "b" int8
    raw_lo: int
    raw_hi: int
    help: str
    wraps: bool = False  # any finite value travels, modulo (raw_hi + 1) / scale (a heading)

    def __post_init__(self) -> None:
        bits = 8 * struct.calcsize(self.code)
        lo, hi = (
            (-(1 << bits - 1), (1 << bits - 1) - 1) if self.code.islower() else (0, 2**bits - 1)
        )
        if not lo <= self.raw_lo <= self.raw_hi <= hi:
            raise ValueError(
                f"Field {self.name}: {self.raw_lo}..{self.raw_hi} beyond {self.code!r}"
            )
        # Rounding toward zero stays inside lo..hi only when 0 is inside.
        if not (self.wraps or self.raw_lo <= 0 <= self.raw_hi):
            raise ValueError(f"Field {self.name}: {self.raw_lo}..{self.raw_hi} excludes 0")

    @property
    def packer(self) -> struct.Struct:
        return struct.Struct(">" + self.code)

    @property
    def lo(self) -> float:
        """Smallest value the field holds, in unit (no limit if it wraps)."""
        return self.raw_lo / self.scale

    @property
    def hi(self) -> float:
        """Largest value the field holds, in unit (the wrap point less one raw step if it wraps)."""
        return self.raw_hi / self.scale

    def with_unit(self, value: float) -> str:
        """value as the operator reads it, e.g. "1.5 m"."""
        return f"{value:g} {self.unit}" if self.unit else f"{value:g}"

    def problem(self, value: float) -> str | None:
        """Why the field cannot hold value, e.g. "70 m outside 0..65.535 m"; None if it can."""
        if not math.isfinite(value):
            return f"{value!r} is not a finite number"
        if self.wraps or self.lo <= value <= self.hi:
            return None
        return f"{self.with_unit(value)} outside {self.lo:g}..{self.with_unit(self.hi)}"

    def to_raw(self, value: float, what: str) -> int:
        """The raw integer for value; ValueError naming `what` if the field cannot hold it.

        Nearest for a wrapping field (it has no limit to protect: 359.996 deg wraps to 0), else
        the raw r of largest magnitude with |r / scale| <= |value| (r / scale is the decoder).
        """
        if (problem := self.problem(value)) is not None:
            raise ValueError(f"{what}: {problem} (the frame field)")
        if self.wraps:
            period = self.raw_hi + 1
            return round((value % (period / self.scale)) * self.scale) % period
        mag = abs(value)
        raw = math.floor(mag * self.scale)
        # mag * scale may round either way in floating point (0.9 * 10 = 8.999...): fix up by one
        # so the decoder's raw / scale is exactly the largest grid value not above mag.
        if (raw + 1) / self.scale <= mag:
            raw += 1
        elif raw / self.scale > mag:
            raw -= 1
        return -raw if value < 0 else raw

    def from_raw(self, raw: int, what: str) -> float:
        """The value of a received raw integer; FrameError if it is outside raw_lo..raw_hi."""
        if not self.raw_lo <= raw <= self.raw_hi:
            raise FrameError(
                f"{what} args: {self.name} raw {raw} outside {self.raw_lo}..{self.raw_hi}"
            )
        return raw / self.scale


@dataclass(frozen=True)
class Choice:
    """One enumerated argument, a uint8 of enum on the wire; words are the members' names."""

    name: str  # the command's attribute and the scenario key
    enum: type[IntEnum]
    help: str

    @property
    def words(self) -> tuple[str, ...]:
        return tuple(member.name.lower() for member in self.enum)


DEPTH_M = Field("depth_m", "m", DEPTH_SCALE, "H", 0, 0xFFFF, "positive down")
HEADING_DEG = Field(
    "heading_deg",
    "deg",
    HEADING_SCALE,
    "H",
    0,
    360 * HEADING_SCALE - 1,
    "compass, clockwise from north",
    wraps=True,
)
DELTA_DEG = Field("delta_deg", "deg", ROTATE_SCALE, "h", -0x8000, 0x7FFF, "positive clockwise")
X_MPS2 = Field("x_mps2", "m/s^2", ACCEL_SCALE, "h", -0x8000, 0x7FFF, "mission frame x")
Y_MPS2 = Field(
    "y_mps2", "m/s^2", ACCEL_SCALE, "h", -0x8000, 0x7FFF, "mission frame y, 90 deg left of x"
)
DURATION_S = Field("duration_s", "s", DURATION_SCALE, "H", 0, 0xFFFF, "until changed if omitted")
THROTTLES = Field(
    "throttles",
    "",
    THROTTLE_SCALE,
    "b",
    -THROTTLE_SCALE,
    THROTTLE_SCALE,
    "fraction of full speed, positive = right-handed about the face normal",
)
MISSION = Choice("mission", MissionId, "a built-in mission")
CAMERA_ACTION = Choice("action", CameraAction, "record: start recording, stop, still: one picture")
CALIBRATION = Choice(
    "what",
    CalibrationKind,
    "compass: one slow turn in HOLD, at depth; motors: the motor self-test (7-9 min, at depth)",
)
MOTOR = Field("motor", "", 1, "B", 0, N_MOTORS, f"motor number 1..{N_MOTORS}")
MOTOR_STATE = Choice("state", MotorStateKind, "failed: left out of the allocation; ok: used again")


@dataclass(frozen=True)
class CommandLimits:
    """What the robot accepts; validate() answers OUT_OF_RANGE beyond these."""

    max_depth_m: float
    cap: float  # largest |throttle| for MOTORS, fraction of omega_max (model.md 3: 0.8)
    max_accel_mps2: float  # largest planar acceleration magnitude hypot(x, y)
    max_rotate_deg: float = 720.0
    max_duration_s: float = 600.0

    def __post_init__(self) -> None:
        for name in ("max_depth_m", "cap", "max_accel_mps2", "max_rotate_deg", "max_duration_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"CommandLimits.{name}: {value!r} must be a positive number")
        if self.cap > 1.0:
            raise ValueError(f"CommandLimits.cap: {self.cap!r} must be at most 1.0")


_E = TypeVar("_E", bound=IntEnum)


def _member(enum: type[_E], args: bytes, what: str, noun: str) -> _E:
    """The enum member a one-byte argument names; FrameError for a wrong length or value."""
    (raw,) = _unpack(_U8, args, what)
    try:
        return enum(raw)
    except ValueError as err:
        raise FrameError(f"{what} args: unknown {noun} {raw}") from err


def _unpack(fmt: struct.Struct, args: bytes, what: str) -> tuple[int, ...]:
    if len(args) != fmt.size:
        raise FrameError(f"{what} args: want {fmt.size} bytes, got {len(args)}")
    return fmt.unpack(args)


@dataclass(frozen=True)
class _NoArgs:
    """A command that is its id alone."""

    ID: ClassVar[CommandId]

    def encode_args(self) -> bytes:
        return b""

    @classmethod
    def decode_args(cls, args: bytes) -> Self:
        if args:
            raise FrameError(f"{cls.ID.name} args: want 0 bytes, got {len(args)}")
        return cls()


@dataclass(frozen=True)
class StatusCommand(_NoArgs):
    """Ask for a reply (every reply carries the status)."""

    ID: ClassVar[CommandId] = CommandId.STATUS


@dataclass(frozen=True)
class ReportCommand(_NoArgs):
    """Ask for a reply with the report (frames.Report): failed motors, the last self-test's
    verdicts and gains, the allocator's shares, the monitor's suspect."""

    ID: ClassVar[CommandId] = CommandId.REPORT


@dataclass(frozen=True)
class HoldCommand(_NoArgs):
    """Hold the depth and heading measured now."""

    ID: ClassVar[CommandId] = CommandId.HOLD


@dataclass(frozen=True)
class StopCommand(_NoArgs):
    """Motors off (IDLE)."""

    ID: ClassVar[CommandId] = CommandId.STOP


@dataclass(frozen=True)
class SurfaceCommand(_NoArgs):
    """Climb to the surface (depth control only: the heading is left free)."""

    ID: ClassVar[CommandId] = CommandId.SURFACE


@dataclass(frozen=True)
class DepthCommand:
    """Hold depth_m (m, positive down)."""

    ID: ClassVar[CommandId] = CommandId.DEPTH
    depth_m: float

    def encode_args(self) -> bytes:
        return DEPTH_M.packer.pack(DEPTH_M.to_raw(self.depth_m, "DEPTH depth_m"))

    @classmethod
    def decode_args(cls, args: bytes) -> DepthCommand:
        (raw,) = _unpack(DEPTH_M.packer, args, cls.ID.name)
        return cls(DEPTH_M.from_raw(raw, cls.ID.name))


@dataclass(frozen=True)
class HeadingCommand:
    """Hold compass heading_deg (clockwise from north); any finite value, sent modulo 360."""

    ID: ClassVar[CommandId] = CommandId.HEADING
    heading_deg: float

    def encode_args(self) -> bytes:
        return HEADING_DEG.packer.pack(HEADING_DEG.to_raw(self.heading_deg, "HEADING heading_deg"))

    @classmethod
    def decode_args(cls, args: bytes) -> HeadingCommand:
        (raw,) = _unpack(HEADING_DEG.packer, args, cls.ID.name)
        return cls(HEADING_DEG.from_raw(raw, cls.ID.name))


@dataclass(frozen=True)
class RotateCommand:
    """Turn by delta_deg (positive clockwise, as the compass), more than one turn allowed."""

    ID: ClassVar[CommandId] = CommandId.ROTATE
    delta_deg: float

    def encode_args(self) -> bytes:
        return DELTA_DEG.packer.pack(DELTA_DEG.to_raw(self.delta_deg, "ROTATE delta_deg"))

    @classmethod
    def decode_args(cls, args: bytes) -> RotateCommand:
        (raw,) = _unpack(DELTA_DEG.packer, args, cls.ID.name)
        return cls(DELTA_DEG.from_raw(raw, cls.ID.name))


_ACCEL = struct.Struct(">" + X_MPS2.code + Y_MPS2.code)
_ACCEL_TIMED = struct.Struct(_ACCEL.format + DURATION_S.code)


@dataclass(frozen=True)
class AccelCommand:
    """Open-loop planar acceleration in the mission frame; duration_s None = until changed."""

    ID: ClassVar[CommandId] = CommandId.ACCEL
    x_mps2: float
    y_mps2: float
    duration_s: float | None = None

    def encode_args(self) -> bytes:
        x = X_MPS2.to_raw(self.x_mps2, "ACCEL x_mps2")
        y = Y_MPS2.to_raw(self.y_mps2, "ACCEL y_mps2")
        if self.duration_s is None:
            return _ACCEL.pack(x, y)
        return _ACCEL_TIMED.pack(x, y, DURATION_S.to_raw(self.duration_s, "ACCEL duration_s"))

    @classmethod
    def decode_args(cls, args: bytes) -> AccelCommand:
        what = cls.ID.name
        if len(args) == _ACCEL.size:
            x, y = _ACCEL.unpack(args)
            return cls(X_MPS2.from_raw(x, what), Y_MPS2.from_raw(y, what))
        x, y, t = _unpack(_ACCEL_TIMED, args, what)
        return cls(X_MPS2.from_raw(x, what), Y_MPS2.from_raw(y, what), DURATION_S.from_raw(t, what))


@dataclass(frozen=True)
class MotorsCommand:
    """Direct throttles: throttles[i] drives M(i+1); 12 entries; motors at 0 are stopped.

    Throttle = omega / omega_max before the wiring polarity, positive = right-handed about the
    face's outward normal (model.md 1). Only non-zero motors travel, so the crawling gait
    (M6, M8 one way, M10, M12 the other) costs 2 + 4 argument bytes.
    """

    ID: ClassVar[CommandId] = CommandId.MOTORS
    throttles: tuple[float, ...]

    @classmethod
    def of(cls, throttle_by_motor: Mapping[int, float]) -> MotorsCommand:
        """Build from {motor number 1..12: throttle}; unlisted motors are stopped."""
        bad = sorted(m for m in throttle_by_motor if not 1 <= m <= N_MOTORS)
        if bad:
            raise ValueError(f"MOTORS: motor numbers {bad} not in 1..{N_MOTORS}")
        return cls(tuple(float(throttle_by_motor.get(m, 0.0)) for m in range(1, N_MOTORS + 1)))

    def encode_args(self) -> bytes:
        if len(self.throttles) != N_MOTORS:
            raise ValueError(f"MOTORS: want {N_MOTORS} throttles, got {len(self.throttles)}")
        raws = [THROTTLES.to_raw(t, f"MOTORS M{i + 1}") for i, t in enumerate(self.throttles)]
        mask = sum(1 << i for i, raw in enumerate(raws) if raw)
        sent = [raw for raw in raws if raw]
        return _U16.pack(mask) + struct.pack(f">{len(sent)}{THROTTLES.code}", *sent)

    @classmethod
    def decode_args(cls, args: bytes) -> MotorsCommand:
        if len(args) < _U16.size:
            raise FrameError(f"MOTORS args: want at least 2 bytes, got {len(args)}")
        (mask,) = _U16.unpack_from(args)
        if mask & ~_MOTOR_MASK_ALL:
            raise FrameError(f"MOTORS args: mask {mask:#06x} names motors beyond M{N_MOTORS}")
        motors = [i for i in range(N_MOTORS) if mask >> i & 1]
        if len(args) != _U16.size + len(motors):
            raise FrameError(
                f"MOTORS args: mask {mask:#06x} wants {_U16.size + len(motors)} bytes, "
                f"got {len(args)}"
            )
        raws = struct.unpack(f">{len(motors)}{THROTTLES.code}", args[_U16.size :])
        throttles = [0.0] * N_MOTORS
        for i, raw in zip(motors, raws):
            throttles[i] = THROTTLES.from_raw(raw, cls.ID.name)
        return cls(tuple(throttles))


@dataclass(frozen=True)
class MissionStartCommand:
    """Start a built-in mission."""

    ID: ClassVar[CommandId] = CommandId.MISSION_START
    mission: MissionId

    def encode_args(self) -> bytes:
        return _U8.pack(MissionId(self.mission))

    @classmethod
    def decode_args(cls, args: bytes) -> MissionStartCommand:
        return cls(_member(MissionId, args, cls.ID.name, "mission id"))


@dataclass(frozen=True)
class MissionAbortCommand(_NoArgs):
    """Abort the running mission."""

    ID: ClassVar[CommandId] = CommandId.MISSION_ABORT


@dataclass(frozen=True)
class ZeroDepthCommand(_NoArgs):
    """Take the present pressure as depth 0 (only sensible at the surface)."""

    ID: ClassVar[CommandId] = CommandId.ZERO_DEPTH


@dataclass(frozen=True)
class ClearCommand(_NoArgs):
    """Unlatch the failsafes whose cause is gone (an operator's acknowledgement)."""

    ID: ClassVar[CommandId] = CommandId.CLEAR


@dataclass(frozen=True)
class CameraCommand:
    """Start or stop recording, or take a still."""

    ID: ClassVar[CommandId] = CommandId.CAMERA
    action: CameraAction

    def encode_args(self) -> bytes:
        return _U8.pack(CameraAction(self.action))

    @classmethod
    def decode_args(cls, args: bytes) -> CameraCommand:
        return cls(_member(CameraAction, args, cls.ID.name, "action"))


@dataclass(frozen=True)
class CalibrateCommand:
    """Calibrate a sensor by moving the robot (a mission: MISSION_ABORT or a motion ends it)."""

    ID: ClassVar[CommandId] = CommandId.CALIBRATE
    what: CalibrationKind

    def encode_args(self) -> bytes:
        return _U8.pack(CalibrationKind(self.what))

    @classmethod
    def decode_args(cls, args: bytes) -> CalibrateCommand:
        return cls(_member(CalibrationKind, args, cls.ID.name, "calibration"))


_MOTOR_STATE_ARGS = struct.Struct(">" + MOTOR.code + "B")


@dataclass(frozen=True)
class MotorStateCommand:
    """Declare a motor failed (the allocation leaves it out) or ok again; any mode."""

    ID: ClassVar[CommandId] = CommandId.MOTOR_STATE
    motor: float  # 1..12 (a Field value, so a float; validate checks it is whole)
    state: MotorStateKind

    def encode_args(self) -> bytes:
        raw = MOTOR.to_raw(self.motor, "MOTOR_STATE motor")
        return _MOTOR_STATE_ARGS.pack(raw, MotorStateKind(self.state))

    @classmethod
    def decode_args(cls, args: bytes) -> MotorStateCommand:
        what = cls.ID.name
        raw, _ = _unpack(_MOTOR_STATE_ARGS, args, what)
        return cls(MOTOR.from_raw(raw, what), _member(MotorStateKind, args[1:], what, "state"))


Command = (
    StatusCommand
    | HoldCommand
    | StopCommand
    | SurfaceCommand
    | DepthCommand
    | HeadingCommand
    | RotateCommand
    | AccelCommand
    | MotorsCommand
    | MissionStartCommand
    | MissionAbortCommand
    | ZeroDepthCommand
    | CameraCommand
    | ClearCommand
    | CalibrateCommand
    | MotorStateCommand
    | ReportCommand
)

COMMAND_TYPES: Mapping[CommandId, type[Command]] = {
    cls.ID: cls
    for cls in (
        StatusCommand,
        HoldCommand,
        StopCommand,
        SurfaceCommand,
        DepthCommand,
        HeadingCommand,
        RotateCommand,
        AccelCommand,
        MotorsCommand,
        MissionStartCommand,
        MissionAbortCommand,
        ZeroDepthCommand,
        CameraCommand,
        ClearCommand,
        CalibrateCommand,
        MotorStateCommand,
        ReportCommand,
    )
}


def decode_args(command_id: CommandId, args: bytes) -> Command:
    """Parse the argument bytes of command_id; raises FrameError when they are malformed."""
    return COMMAND_TYPES[command_id].decode_args(args)


def _number(value: float, lo: float, hi: float) -> NakReason | None:
    if not math.isfinite(value):
        return NakReason.BAD_VALUE
    if not lo <= value <= hi:
        return NakReason.OUT_OF_RANGE
    return None


def validate(cmd: Command, limits: CommandLimits) -> NakReason | None:
    """The NAK reason for cmd's values against limits, or None when they are acceptable.

    Only value checks live here; refusals that depend on the robot's state (BUSY, NOT_AT_SURFACE,
    FAILSAFE_ACTIVE, UNSUPPORTED) are the daemon's.
    """
    match cmd:
        case DepthCommand(depth_m=depth_m):
            return _number(depth_m, 0.0, limits.max_depth_m)
        case HeadingCommand(heading_deg=heading_deg):
            return None if math.isfinite(heading_deg) else NakReason.BAD_VALUE
        case RotateCommand(delta_deg=delta_deg):
            return _number(delta_deg, -limits.max_rotate_deg, limits.max_rotate_deg)
        case AccelCommand(x_mps2=x, y_mps2=y, duration_s=duration_s):
            if not (math.isfinite(x) and math.isfinite(y)):
                return NakReason.BAD_VALUE
            if math.hypot(x, y) > limits.max_accel_mps2:
                return NakReason.OUT_OF_RANGE
            if duration_s is None:
                return None
            if not math.isfinite(duration_s):
                return NakReason.BAD_VALUE
            if not 0.0 < duration_s <= limits.max_duration_s:
                return NakReason.OUT_OF_RANGE
            return None
        case MotorsCommand(throttles=throttles):
            if len(throttles) != N_MOTORS:
                return NakReason.BAD_VALUE
            reasons = [_number(t, -limits.cap, limits.cap) for t in throttles]
            if NakReason.BAD_VALUE in reasons:
                return NakReason.BAD_VALUE
            return NakReason.OUT_OF_RANGE if NakReason.OUT_OF_RANGE in reasons else None
        case MissionStartCommand(mission=mission):
            return None if mission in _MISSION_IDS else NakReason.BAD_VALUE
        case CameraCommand(action=action):
            return None if action in _CAMERA_ACTIONS else NakReason.BAD_VALUE
        case CalibrateCommand(what=what):
            return None if what in _CALIBRATION_KINDS else NakReason.BAD_VALUE
        case MotorStateCommand(motor=motor, state=state):
            if state not in _MOTOR_STATES or not math.isfinite(motor) or motor != int(motor):
                return NakReason.BAD_VALUE
            return None if 1 <= motor <= N_MOTORS else NakReason.OUT_OF_RANGE
    return None
