"""Binary frames of the acoustic link, version 2: one frame is one Nanomodem payload (2..64 bytes).

Command (surface -> robot):  [header][seq: 3][args: 0..14][tag: 4]
Reply (robot -> surface):    [header][seq: 3][status: 9][history: 2][tag: 4]   (19 bytes)
Reply to REPORT:             [header][seq: 3][status: 9][history: 2][report: 18][tag: 4] (37)

header = version (2 bits, 2) | kind (1 bit: 0 command, 1 reply) | code (5 bits): the command id
(commands.CommandId) or, in a reply, 0 for ACK or the NakReason. Folding the command id into the
header byte is what lets ACCEL fit in 12 bytes. A version 1 frame is malformed (FrameError).

seq (big-endian, 24 bits) = number << ATTEMPT_BITS | attempt (auth.py): the command number
1..NUMBER_MAX (524,287 commands per key) and the attempt 0..MAX_ATTEMPTS-1. Every transmission
of a command is a new frame, same number and the next attempt, so its bytes and tag differ from
every earlier one. A reply echoes the seq of the transmission it answers. Number 0 is never sent.
tag (auth.py) = HMAC-SHA256(key, prefix || header, seq, body)[:4], prefix = the robot's address
or, for the emergency broadcast (SURFACE only, robot_address = BROADCAST), 0x01 0x00.

status = depth mm u16 | heading 0.01 deg u16 | mode u8 | failsafe bitmask u16 | supply 0.01 V u16,
with 0xFFFF in depth, heading or supply meaning "unknown" (a stale sensor). The mode byte holds
the mode in bits 0..5 and the camera in bits 6 (the camera has failed or is absent) and 7
(recording), so the reply stays 19 bytes.
history = executed mask u8 | known u8 (auth.History): which of the 8 command numbers before the
reply's own the robot executed, and how many of them it has a record of.
report (only in the replies to REPORT, so every other reply stays 19 bytes, as older consoles
expect) = failed motors u16 (bit i = M(i+1) left out of the allocation: declared failed, or on
a lost HAT) | per motor M1..M12 one u8: the last motor self-test's verdict (bits 5..7: 0 not
tested since the daemon started, 1 ok, 2 weak, 3 dead, 4 reversed, 5 uncertain) and its thrust
gain (bits 0..4, 0.05 per step, 31 = 1.55 or more) | the allocator's shares of the depth,
heading and planar layers u8 each (percent, 0..100; 0xFF unknown) | the failed-motor monitor's
suspect u8 (0 none, else the motor).

Sizes and air time (drivers/nanomodem_protocol.air_time_s: 0.105 + (n + 16) * 0.0125 s; add
d / 1500 m/s propagation). Command sizes are those of version 1 (seq is still 3 bytes):

| frame                                                  | bytes  | air time (s)        |
|--------------------------------------------------------|--------|---------------------|
| STATUS, HOLD, STOP, SURFACE, MISSION_ABORT, ZERO_DEPTH | 8      | 0.4050              |
| MISSION_START, CAMERA                                  | 9      | 0.4175              |
| DEPTH, HEADING, ROTATE                                 | 10     | 0.4300              |
| ACCEL                                                  | 12     | 0.4550              |
| ACCEL with duration                                    | 14     | 0.4800              |
| MOTORS, k motors non-zero                              | 10 + k | 0.4300 + 0.0125 k   |
|   crawling gait (k = 4) / all twelve                   | 14, 22 | 0.4800, 0.5800      |
| reply (ACK or NAK, with status and history)            | 19     | 0.5425              |
| reply to REPORT (with the report)                      | 37     | 0.7675              |

A DEPTH command and its reply keep the half-duplex channel busy 0.9725 s plus twice d / c (plus
0.105 s for the modem's ack when the command went as an acknowledged unicast).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from zodiaq_fw.errors import AuthError, FrameError
from zodiaq_fw.geometry import N_MOTORS

# The seq layout and History live in auth.py (the replay guard needs them and frames.py needs the
# tags); they are re-exported here as part of the frame format.
from zodiaq_fw.link.auth import ATTEMPT_BITS as ATTEMPT_BITS
from zodiaq_fw.link.auth import BROADCAST as BROADCAST
from zodiaq_fw.link.auth import HISTORY_DEPTH as HISTORY_DEPTH
from zodiaq_fw.link.auth import KEY_LEN, TAG_LEN, compute_tag, tag_ok
from zodiaq_fw.link.auth import MAX_ATTEMPTS as MAX_ATTEMPTS
from zodiaq_fw.link.auth import NUMBER_MAX as NUMBER_MAX
from zodiaq_fw.link.auth import SEQ_LEN as SEQ_LEN
from zodiaq_fw.link.auth import SEQ_MAX as SEQ_MAX
from zodiaq_fw.link.auth import History as History
from zodiaq_fw.link.auth import completes_pair as completes_pair
from zodiaq_fw.link.auth import make_seq as make_seq
from zodiaq_fw.link.auth import split_seq as split_seq
from zodiaq_fw.link.commands import Command, CommandId, NakReason, decode_args

VERSION = 2
MAX_PAYLOAD_LEN = 64
_KIND_COMMAND = 0
_KIND_REPLY = 1
_ACK_CODE = 0
_PREFIX_LEN = 1 + SEQ_LEN
MIN_COMMAND_LEN = _PREFIX_LEN + TAG_LEN
_STATUS = struct.Struct(">HHBHH")
_HISTORY = struct.Struct(">BB")
REPLY_LEN = _PREFIX_LEN + _STATUS.size + _HISTORY.size + TAG_LEN
_REPORT = struct.Struct(">H12B3BB")
REPORT_REPLY_LEN = REPLY_LEN + _REPORT.size
_GAIN_SCALE = 20  # a verdict byte's gain codes per unit of gain (0.05 steps)
_GAIN_MAX_CODE = 0x1F
_VERDICT_SHIFT = 5
_UNKNOWN_SHARE = 0xFF
_UNKNOWN = 0xFFFF
_MODE_MASK = 0x3F
_CAMERA_FAULT_BIT = 0x40
_RECORDING_BIT = 0x80
_MIN_SEQ = 1 << ATTEMPT_BITS  # number 1, attempt 0
_NO_HISTORY = History()  # nothing known: a robot that has executed nothing since it started


class UndecodableCommandError(FrameError):
    """An authentic command frame whose id or arguments do not parse.

    Carries the (authenticated) seq and the reason, so the robot can NAK it instead of staying
    silent (a newer surface console sending a command this firmware lacks).
    """

    def __init__(self, message: str, seq: int, reason: NakReason) -> None:
        super().__init__(message)
        self.seq = seq
        self.reason = reason


@dataclass(frozen=True)
class Status:
    """What every reply reports; None = unknown (sent as 0xFFFF)."""

    depth_m: float | None
    heading_deg: float | None
    mode: int  # 0..63, the daemon's mode number
    failsafes: int  # bitmask of active failsafes, 0..0xFFFF
    supply_v: float | None
    recording: bool = False  # the camera is recording
    camera_fault: bool = False  # the camera is absent or has failed (camera commands are NAKed)


class MotorVerdict(IntEnum):
    """A motor's verdict in a report: the last motor self-test's (control/motor_selftest.py)."""

    UNTESTED = 0  # no self-test since the daemon started
    OK = 1
    WEAK = 2
    DEAD = 3
    REVERSED = 4
    UNCERTAIN = 5


_NO_VERDICTS = ((MotorVerdict.UNTESTED, 0.0),) * N_MOTORS


@dataclass(frozen=True)
class Report:
    """What a reply to REPORT adds to the status: the motors' state and the allocator's."""

    failed_motors: frozenset[int] = frozenset()  # 1..12, left out of the allocation
    # per motor M1..M12: (verdict, thrust gain) of the last self-test (gain 0.0 when untested)
    motors: tuple[tuple[MotorVerdict, float], ...] = _NO_VERDICTS
    shares: tuple[float | None, float | None, float | None] = (None, None, None)  # 0..1
    suspect: int = 0  # the monitor's suspect motor, 0 for none


@dataclass(frozen=True)
class Reply:
    seq: int  # the seq of the transmission answered
    ack: bool
    reason: NakReason | None  # None exactly when ack
    status: Status
    history: History = _NO_HISTORY
    report: Report | None = None  # only in a reply to REPORT

    @property
    def number(self) -> int:
        return split_seq(self.seq)[0]

    @property
    def attempt(self) -> int:
        return split_seq(self.seq)[1]

    @property
    def last_executed(self) -> int | None:
        """The newest command number the robot reports executed (None: none in the window)."""
        return self.number if self.ack else self.history.last_executed(self.number)


def _header(kind: int, code: int) -> int:
    return VERSION << 6 | kind << 5 | code


def _check_seq(seq: int) -> None:
    if not _MIN_SEQ <= seq <= SEQ_MAX:
        raise ValueError(
            f"seq {seq} outside {_MIN_SEQ}..{SEQ_MAX} (number 1..{NUMBER_MAX}; exhausted: new key)"
        )


def _check_key_address(key: bytes, robot_address: int, broadcast_ok: bool) -> None:
    if len(key) != KEY_LEN:
        raise ValueError(f"link key is {len(key)} bytes, want {KEY_LEN}")
    if not (0 <= robot_address <= 0xFF or (broadcast_ok and robot_address == BROADCAST)):
        raise ValueError(f"robot address {robot_address} outside 0..255")


def _open(frame: bytes, kind: int, what: str, key: bytes, robot_address: int) -> tuple[int, int]:
    """Check header and tag of a length-checked frame; return (code, seq)."""
    header = frame[0]
    if header >> 6 != VERSION:
        raise FrameError(f"{what} frame: version {header >> 6}, want {VERSION}")
    if (header >> 5) & 1 != kind:
        raise FrameError(f"{what} frame: header {header:#04x} is of the other direction")
    body, tag = frame[:-TAG_LEN], frame[-TAG_LEN:]
    if not tag_ok(key, robot_address, body, tag):
        raise AuthError(f"{what} frame: bad tag (wrong key, robot address or corrupted)")
    seq = int.from_bytes(frame[1:_PREFIX_LEN], "big")
    if seq < _MIN_SEQ:
        raise FrameError(f"{what} frame: seq {seq} has command number 0, never sent")
    return header & 0x1F, seq


def encode_command(cmd: Command, seq: int, key: bytes, robot_address: int) -> bytes:
    """The tagged command frame for cmd; robot_address BROADCAST for the emergency SURFACE.

    ValueError if a value does not fit its field, or for a broadcast of anything but SURFACE.
    """
    _check_seq(seq)
    _check_key_address(key, robot_address, broadcast_ok=True)
    if robot_address == BROADCAST and cmd.ID != CommandId.SURFACE:
        raise ValueError(f"only SURFACE may be broadcast, not {cmd.ID.name}")
    body = bytes((_header(_KIND_COMMAND, cmd.ID),)) + seq.to_bytes(SEQ_LEN, "big")
    body += cmd.encode_args()
    return body + compute_tag(key, robot_address, body)


def decode_command(frame: bytes, key: bytes, robot_address: int) -> tuple[int, Command]:
    """(seq, command) of a received frame; robot_address BROADCAST for a broadcast packet.

    Raises FrameError (length, header, number 0, a broadcast that is not SURFACE) or AuthError
    (tag) for frames that may be anyone's, and UndecodableCommandError (a FrameError) for
    authentic frames with an unknown id or bad args. The tag is checked before anything but length
    and header is parsed.
    """
    _check_key_address(key, robot_address, broadcast_ok=True)
    frame = bytes(frame)
    if not MIN_COMMAND_LEN <= len(frame) <= MAX_PAYLOAD_LEN:
        raise FrameError(
            f"command frame: length {len(frame)} outside {MIN_COMMAND_LEN}..{MAX_PAYLOAD_LEN}"
        )
    code, seq = _open(frame, _KIND_COMMAND, "command", key, robot_address)
    if robot_address == BROADCAST and code != CommandId.SURFACE:
        # Authentic, but a broadcast may only surface every robot: no answer, no NAK.
        raise FrameError(f"broadcast frame seq {seq}: command id {code}, only SURFACE allowed")
    try:
        command_id = CommandId(code)
    except ValueError as err:
        raise UndecodableCommandError(
            f"command frame seq {seq}: unknown command id {code}", seq, NakReason.UNKNOWN_COMMAND
        ) from err
    try:
        return seq, decode_args(command_id, frame[_PREFIX_LEN:-TAG_LEN])
    except FrameError as err:
        raise UndecodableCommandError(
            f"command frame seq {seq}: {err}", seq, NakReason.BAD_VALUE
        ) from err


def _raw_or_unknown(value: float | None, scale: int) -> int:
    """Telemetry never fails to encode: non-finite -> unknown, otherwise clamped to the field."""
    if value is None or not math.isfinite(value):
        return _UNKNOWN
    return min(max(round(value * scale), 0), _UNKNOWN - 1)


def encode_reply(
    seq: int,
    ack: bool,
    reason: NakReason | None,
    status: Status,
    key: bytes,
    robot_address: int,
    history: History = _NO_HISTORY,
    report: Report | None = None,
) -> bytes:
    """The tagged reply to the transmission with seq: ACK (reason None) or NAK (reason given);
    with report (the reply to REPORT) REPORT_REPLY_LEN bytes, else REPLY_LEN.

    Replies are always unicast: robot_address is the robot's own, never BROADCAST.
    """
    _check_seq(seq)
    _check_key_address(key, robot_address, broadcast_ok=False)
    if ack != (reason is None):
        raise ValueError(f"reply: ack={ack} with reason {reason!r}; an ACK has none, a NAK one")
    if not 0 <= status.mode <= _MODE_MASK:
        raise ValueError(f"reply: mode {status.mode} outside 0..{_MODE_MASK}")
    if not 0 <= status.failsafes <= 0xFFFF:
        raise ValueError(f"reply: failsafe mask {status.failsafes:#x} wider than 16 bits")
    if status.heading_deg is None or not math.isfinite(status.heading_deg):
        heading_raw = _UNKNOWN
    else:
        heading_raw = round((status.heading_deg % 360.0) * 100) % 36000
    body = bytes((_header(_KIND_REPLY, _ACK_CODE if reason is None else NakReason(reason)),))
    body += seq.to_bytes(SEQ_LEN, "big")
    body += _STATUS.pack(
        _raw_or_unknown(status.depth_m, 1000),
        heading_raw,
        status.mode
        | (_RECORDING_BIT if status.recording else 0)
        | (_CAMERA_FAULT_BIT if status.camera_fault else 0),
        status.failsafes,
        _raw_or_unknown(status.supply_v, 100),
    )
    body += _HISTORY.pack(history.executed, history.known)
    if report is not None:
        body += _encode_report(report)
    return body + compute_tag(key, robot_address, body)


def _encode_report(report: Report) -> bytes:
    if len(report.motors) != N_MOTORS or len(report.shares) != 3:
        raise ValueError(f"report: {len(report.motors)} motors, {len(report.shares)} shares")
    if not all(1 <= m <= N_MOTORS for m in report.failed_motors):
        raise ValueError(f"report: failed motors {sorted(report.failed_motors)} outside 1..12")
    if not 0 <= report.suspect <= N_MOTORS:
        raise ValueError(f"report: suspect {report.suspect} outside 0..{N_MOTORS}")
    failed = sum(1 << (m - 1) for m in report.failed_motors)
    motors = [MotorVerdict(v) << _VERDICT_SHIFT | _gain_code(g) for v, g in report.motors]
    # Rounded down (the 1e-6 for binary fractions: 0.29 is 28.999... percent), so that 100 %
    # means the layer got all it asked for.
    shares = [
        _UNKNOWN_SHARE
        if s is None or not math.isfinite(s)
        else min(max(math.floor(100 * s + 1e-6), 0), 100)
        for s in report.shares
    ]
    return _REPORT.pack(failed, *motors, *shares, report.suspect)


def _gain_code(gain: float) -> int:
    """A gain in 0.05 steps, rounded, within 0..31 (a NaN: 0)."""
    return min(max(round(gain * _GAIN_SCALE), 0), _GAIN_MAX_CODE) if math.isfinite(gain) else 0


def _decode_report(raw: bytes, seq: int) -> Report:
    """The report block of a reply to REPORT; FrameError for a field no robot sends."""
    failed, *rest = _REPORT.unpack(raw)
    motors, shares, suspect = rest[:N_MOTORS], rest[N_MOTORS : N_MOTORS + 3], rest[-1]
    if failed >> N_MOTORS or suspect > N_MOTORS:
        raise FrameError(
            f"reply frame seq {seq}: report failed mask {failed:#06x}, suspect {suspect}"
        )
    try:
        verdicts = tuple(
            (MotorVerdict(b >> _VERDICT_SHIFT), (b & _GAIN_MAX_CODE) / _GAIN_SCALE) for b in motors
        )
    except ValueError as err:
        raise FrameError(f"reply frame seq {seq}: report: {err}") from None
    if any(v != _UNKNOWN_SHARE and v > 100 for v in shares):
        raise FrameError(f"reply frame seq {seq}: report shares {shares} above 100 %")
    depth, heading, planar = (None if v == _UNKNOWN_SHARE else v / 100 for v in shares)
    return Report(
        failed_motors=frozenset(m for m in range(1, N_MOTORS + 1) if failed >> (m - 1) & 1),
        motors=verdicts,
        shares=(depth, heading, planar),
        suspect=suspect,
    )


def decode_reply(frame: bytes, key: bytes, robot_address: int) -> Reply:
    """The reply in a received frame; FrameError (malformed) or AuthError (bad tag)."""
    _check_key_address(key, robot_address, broadcast_ok=False)
    frame = bytes(frame)
    if len(frame) not in (REPLY_LEN, REPORT_REPLY_LEN):
        raise FrameError(
            f"reply frame: length {len(frame)}, want {REPLY_LEN} (or {REPORT_REPLY_LEN}: REPORT)"
        )
    code, seq = _open(frame, _KIND_REPLY, "reply", key, robot_address)
    reason: NakReason | None = None
    if code != _ACK_CODE:
        try:
            reason = NakReason(code)
        except ValueError as err:
            raise FrameError(f"reply frame seq {seq}: unknown NAK reason {code}") from err
    status_end = _PREFIX_LEN + _STATUS.size
    depth_raw, heading_raw, mode, failsafes, supply_raw = _STATUS.unpack(
        frame[_PREFIX_LEN:status_end]
    )
    if heading_raw >= 36000 and heading_raw != _UNKNOWN:
        raise FrameError(f"reply frame seq {seq}: heading {heading_raw} not below 36000")
    history_end = status_end + _HISTORY.size
    try:
        history = History(*_HISTORY.unpack(frame[status_end:history_end]))
    except ValueError as err:  # History checks the window itself
        raise FrameError(f"reply frame seq {seq}: {err}") from None
    report = None
    if len(frame) == REPORT_REPLY_LEN:
        report = _decode_report(frame[history_end:-TAG_LEN], seq)
    status = Status(
        depth_m=None if depth_raw == _UNKNOWN else depth_raw / 1000,
        heading_deg=None if heading_raw == _UNKNOWN else heading_raw / 100,
        mode=mode & _MODE_MASK,
        failsafes=failsafes,
        supply_v=None if supply_raw == _UNKNOWN else supply_raw / 100,
        recording=bool(mode & _RECORDING_BIT),
        camera_fault=bool(mode & _CAMERA_FAULT_BIT),
    )
    return Reply(
        seq=seq,
        ack=reason is None,
        reason=reason,
        status=status,
        history=history,
        report=report,
    )
