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

ROTATE uses 0.1 deg, not 0.01 deg: an int16 of 0.01 deg spans only +-327.67 deg, short of the
+-720 deg a rotation may ask for (the heading sensor resolves 1/16 deg anyway).

Encoding raises ValueError for a value the field cannot hold (NaN, beyond the field). It rounds
magnitude-limited values toward zero, so a command that passes ``validate`` before encoding still
passes after decoding (a throttle at the cap 0.8 becomes 101/127, not 102/127 = 0.803).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar, Self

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
_I16 = struct.Struct(">h")
_ACCEL = struct.Struct(">hh")
_ACCEL_TIMED = struct.Struct(">hhH")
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


class MissionId(IntEnum):
    SQUARE = 1
    STRAIGHT = 2
    CRAWL = 3
    DESCEND_SCAN = 4


class CameraAction(IntEnum):
    START = 1
    STOP = 2
    STILL = 3


_MISSION_IDS = frozenset(MissionId)
_CAMERA_ACTIONS = frozenset(CameraAction)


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


def _quantize(value: float, scale: int, lo: int, hi: int, name: str) -> int:
    """The raw r of largest magnitude with |r / scale| <= |value| (r / scale is the decoder)."""
    if not math.isfinite(value):
        raise ValueError(f"{name}: {value!r} is not a finite number")
    mag = abs(value)
    raw = math.floor(mag * scale)
    # mag * scale may round either way in floating point (0.9 * 10 = 8.999...): fix up by one so
    # the decoder's raw / scale is exactly the largest grid value not above mag.
    if (raw + 1) / scale <= mag:
        raw += 1
    elif raw / scale > mag:
        raw -= 1
    signed = -raw if value < 0 else raw
    if not lo <= signed <= hi:
        raise ValueError(
            f"{name}: {value!r} outside the frame field's {lo / scale:g}..{hi / scale:g}"
        )
    return signed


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
class HoldCommand(_NoArgs):
    """Hold the depth and heading measured now."""

    ID: ClassVar[CommandId] = CommandId.HOLD


@dataclass(frozen=True)
class StopCommand(_NoArgs):
    """Motors off (IDLE)."""

    ID: ClassVar[CommandId] = CommandId.STOP


@dataclass(frozen=True)
class SurfaceCommand(_NoArgs):
    """Climb to the surface holding heading."""

    ID: ClassVar[CommandId] = CommandId.SURFACE


@dataclass(frozen=True)
class DepthCommand:
    """Hold depth_m (m, positive down)."""

    ID: ClassVar[CommandId] = CommandId.DEPTH
    depth_m: float

    def encode_args(self) -> bytes:
        return _U16.pack(_quantize(self.depth_m, DEPTH_SCALE, 0, 0xFFFF, "DEPTH depth_m"))

    @classmethod
    def decode_args(cls, args: bytes) -> DepthCommand:
        (raw,) = _unpack(_U16, args, cls.ID.name)
        return cls(raw / DEPTH_SCALE)


@dataclass(frozen=True)
class HeadingCommand:
    """Hold compass heading_deg (clockwise from north); any finite value, sent modulo 360."""

    ID: ClassVar[CommandId] = CommandId.HEADING
    heading_deg: float

    def encode_args(self) -> bytes:
        if not math.isfinite(self.heading_deg):
            raise ValueError(f"HEADING heading_deg: {self.heading_deg!r} is not a finite number")
        # Nearest, not toward zero: a heading has no limit to protect; 359.996 wraps to 0.
        raw = round((self.heading_deg % 360.0) * HEADING_SCALE) % (360 * HEADING_SCALE)
        return _U16.pack(raw)

    @classmethod
    def decode_args(cls, args: bytes) -> HeadingCommand:
        (raw,) = _unpack(_U16, args, cls.ID.name)
        if raw >= 360 * HEADING_SCALE:
            raise FrameError(f"HEADING args: {raw} is not below {360 * HEADING_SCALE}")
        return cls(raw / HEADING_SCALE)


@dataclass(frozen=True)
class RotateCommand:
    """Turn by delta_deg (positive clockwise, as the compass), more than one turn allowed."""

    ID: ClassVar[CommandId] = CommandId.ROTATE
    delta_deg: float

    def encode_args(self) -> bytes:
        raw = _quantize(self.delta_deg, ROTATE_SCALE, -0x8000, 0x7FFF, "ROTATE delta_deg")
        return _I16.pack(raw)

    @classmethod
    def decode_args(cls, args: bytes) -> RotateCommand:
        (raw,) = _unpack(_I16, args, cls.ID.name)
        return cls(raw / ROTATE_SCALE)


@dataclass(frozen=True)
class AccelCommand:
    """Open-loop planar acceleration in the mission frame; duration_s None = until changed."""

    ID: ClassVar[CommandId] = CommandId.ACCEL
    x_mps2: float
    y_mps2: float
    duration_s: float | None = None

    def encode_args(self) -> bytes:
        x = _quantize(self.x_mps2, ACCEL_SCALE, -0x8000, 0x7FFF, "ACCEL x_mps2")
        y = _quantize(self.y_mps2, ACCEL_SCALE, -0x8000, 0x7FFF, "ACCEL y_mps2")
        if self.duration_s is None:
            return _ACCEL.pack(x, y)
        t = _quantize(self.duration_s, DURATION_SCALE, 0, 0xFFFF, "ACCEL duration_s")
        return _ACCEL_TIMED.pack(x, y, t)

    @classmethod
    def decode_args(cls, args: bytes) -> AccelCommand:
        if len(args) == _ACCEL.size:
            x, y = _ACCEL.unpack(args)
            return cls(x / ACCEL_SCALE, y / ACCEL_SCALE)
        x, y, t = _unpack(_ACCEL_TIMED, args, cls.ID.name)
        return cls(x / ACCEL_SCALE, y / ACCEL_SCALE, t / DURATION_SCALE)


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
        raws = [
            _quantize(t, THROTTLE_SCALE, -127, 127, f"MOTORS M{i + 1}")
            for i, t in enumerate(self.throttles)
        ]
        mask = sum(1 << i for i, raw in enumerate(raws) if raw)
        sent = [raw for raw in raws if raw]
        return _U16.pack(mask) + struct.pack(f">{len(sent)}b", *sent)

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
        raws = struct.unpack(f">{len(motors)}b", args[_U16.size :])
        if -128 in raws:
            raise FrameError("MOTORS args: throttle -128 is outside -127..127")
        throttles = [0.0] * N_MOTORS
        for i, raw in zip(motors, raws):
            throttles[i] = raw / THROTTLE_SCALE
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
        (raw,) = _unpack(_U8, args, cls.ID.name)
        try:
            return cls(MissionId(raw))
        except ValueError as err:
            raise FrameError(f"MISSION_START args: unknown mission id {raw}") from err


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
        (raw,) = _unpack(_U8, args, cls.ID.name)
        try:
            return cls(CameraAction(raw))
        except ValueError as err:
            raise FrameError(f"CAMERA args: unknown action {raw}") from err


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
    return None
