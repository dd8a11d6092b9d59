"""Frame codec and command set: round trips, sizes, rejection of corrupted frames, validate().

Also the version 2 additions: the seq layout, the reply's history and the broadcast tag domain.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zodiaq_fw.drivers.nanomodem_protocol import air_time_s
from zodiaq_fw.errors import AuthError, FrameError
from zodiaq_fw.link.auth import compute_tag
from zodiaq_fw.link.commands import (
    AccelCommand,
    CalibrateCommand,
    CalibrationKind,
    CameraAction,
    CameraCommand,
    Command,
    CommandLimits,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MissionAbortCommand,
    MissionId,
    MissionStartCommand,
    MotorsCommand,
    NakReason,
    ReportCommand,
    RotateCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
    ZeroDepthCommand,
    validate,
)
from zodiaq_fw.link.frames import (
    ATTEMPT_BITS,
    BROADCAST,
    MAX_ATTEMPTS,
    NUMBER_MAX,
    REPLY_LEN,
    REPORT_REPLY_LEN,
    SEQ_MAX,
    History,
    MotorVerdict,
    Reply,
    Report,
    Status,
    UndecodableCommandError,
    decode_command,
    decode_reply,
    encode_command,
    encode_reply,
    make_seq,
    split_seq,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
ADDR = 7
LIMITS = CommandLimits(max_depth_m=2.5, cap=0.8, max_accel_mps2=0.1)
CRAWL = MotorsCommand.of({6: 0.5, 8: 0.5, 10: -0.5, 12: -0.5})
REJECTED = (FrameError, AuthError)
SEQ = make_seq(1, 0)  # the first seq of a fresh key


def grid(lo_raw: int, hi_raw: int, scale: int) -> st.SearchStrategy[float]:
    """Values the codec represents exactly (raw / scale, as the decoder computes them)."""
    return st.integers(lo_raw, hi_raw).map(lambda raw: raw / scale)


EXACT_COMMANDS: st.SearchStrategy[Command] = st.one_of(
    st.sampled_from(
        [
            StatusCommand(),
            HoldCommand(),
            StopCommand(),
            SurfaceCommand(),
            MissionAbortCommand(),
            ZeroDepthCommand(),
            ReportCommand(),
        ]
    ),
    st.builds(DepthCommand, grid(0, 0xFFFF, 1000)),
    st.builds(HeadingCommand, grid(0, 35999, 100)),
    st.builds(RotateCommand, grid(-0x8000, 0x7FFF, 10)),
    st.builds(
        AccelCommand,
        grid(-0x8000, 0x7FFF, 10_000),
        grid(-0x8000, 0x7FFF, 10_000),
        st.none() | grid(0, 0xFFFF, 10),
    ),
    st.builds(MotorsCommand, st.tuples(*[grid(-127, 127, 127)] * 12)),
    st.builds(MissionStartCommand, st.sampled_from(MissionId)),
    st.builds(CameraCommand, st.sampled_from(CameraAction)),
)
SEQS = st.integers(1 << ATTEMPT_BITS, SEQ_MAX)  # command number >= 1
STATUSES = st.builds(
    Status,
    depth_m=st.none() | grid(0, 0xFFFE, 1000),
    heading_deg=st.none() | grid(0, 35999, 100),
    mode=st.integers(0, 63),
    failsafes=st.integers(0, 0xFFFF),
    supply_v=st.none() | grid(0, 0xFFFE, 100),
    recording=st.booleans(),
    camera_fault=st.booleans(),
)
REASONS = st.none() | st.sampled_from(NakReason)
REPORTS = st.builds(
    Report,
    failed_motors=st.frozensets(st.integers(1, 12)),
    motors=st.tuples(*[st.tuples(st.sampled_from(MotorVerdict), grid(0, 31, 20))] * 12),
    shares=st.tuples(*[st.none() | grid(0, 100, 100)] * 3),
    suspect=st.integers(0, 12),
)
HISTORIES = st.integers(0, 8).flatmap(
    lambda known: st.builds(History, st.integers(0, (1 << known) - 1), st.just(known))
)


def flips(frame: bytes) -> list[bytes]:
    out = []
    for bit in range(8 * len(frame)):
        mutated = bytearray(frame)
        mutated[bit // 8] ^= 1 << (bit % 8)
        out.append(bytes(mutated))
    return out


# ---- round trips and layout ------------------------------------------------------------------


@given(EXACT_COMMANDS, SEQS)
def test_every_command_round_trips(cmd: Command, seq: int) -> None:
    frame = encode_command(cmd, seq, KEY, ADDR)
    got = decode_command(frame, KEY, ADDR)
    assert got == (seq, cmd), f"want {(seq, cmd)}, got {got}"
    assert 8 <= len(frame) <= 64, f"want 8..64 bytes, got {len(frame)}"


@given(SEQS, REASONS, STATUSES, HISTORIES)
def test_every_reply_round_trips(
    seq: int, reason: NakReason | None, status: Status, history: History
) -> None:
    frame = encode_reply(seq, reason is None, reason, status, KEY, ADDR, history)
    got = decode_reply(frame, KEY, ADDR)
    want = Reply(seq=seq, ack=reason is None, reason=reason, status=status, history=history)
    assert got == want, f"want {want}, got {got}"
    assert len(frame) == REPLY_LEN == 19


def test_depth_frame_layout_and_tag_are_the_documented_ones() -> None:
    frame = encode_command(DepthCommand(1.5), 0x010203, KEY, ADDR)
    # header 0x85 = version 2 << 6 | command kind 0 << 5 | DEPTH id 5; seq; 1500 mm = 0x05DC
    body = bytes([0x85, 0x01, 0x02, 0x03, 0x05, 0xDC])
    want_tag = hmac.new(KEY, bytes([ADDR]) + body, hashlib.sha256).digest()[:4]
    assert frame == body + want_tag, f"want {(body + want_tag).hex()}, got {frame.hex()}"


def test_reply_layout_is_the_documented_one() -> None:
    status = Status(depth_m=1.234, heading_deg=270.5, mode=2, failsafes=0x0102, supply_v=12.34)
    history = History(executed=0b101, known=3)
    frame = encode_reply(0x0A0B0C, False, NakReason.BUSY, status, KEY, ADDR, history)
    # header 0xA4 = 2 << 6 | reply kind 1 << 5 | BUSY 4; depth 1234; heading 27050; mode; mask;
    # supply 1234; history mask 0x05, known 3
    body = bytes.fromhex("a40a0b0c04d269aa02010204d20503")
    assert frame[:-4] == body, f"want {body.hex()}, got {frame[:-4].hex()}"


@pytest.mark.parametrize(
    ("cmd", "want_len"),
    [
        (StatusCommand(), 8),
        (HoldCommand(), 8),
        (StopCommand(), 8),
        (SurfaceCommand(), 8),
        (MissionAbortCommand(), 8),
        (ZeroDepthCommand(), 8),
        (ReportCommand(), 8),
        (MissionStartCommand(MissionId.CRAWL), 9),
        (CameraCommand(CameraAction.RECORD), 9),
        (CalibrateCommand(CalibrationKind.COMPASS), 9),
        (DepthCommand(2.5), 10),
        (HeadingCommand(359.99), 10),
        (RotateCommand(-720.0), 10),
        (AccelCommand(0.05, -0.05), 12),
        (AccelCommand(0.05, -0.05, 40.0), 14),
        (CRAWL, 14),
        (MotorsCommand((0.8,) * 12), 22),
    ],
)
def test_frame_sizes_match_the_docstring_table(cmd: Command, want_len: int) -> None:
    got = len(encode_command(cmd, SEQ_MAX, KEY, ADDR))
    assert got == want_len, f"{cmd}: want {want_len} bytes, got {got}"


def test_typical_commands_fit_in_12_bytes() -> None:
    for cmd in (
        DepthCommand(2.5),
        HeadingCommand(90.0),
        RotateCommand(720.0),
        AccelCommand(-0.1, 0.1),
        HoldCommand(),
        StopCommand(),
    ):
        got = len(encode_command(cmd, SEQ_MAX, KEY, ADDR))
        assert got <= 12, f"{cmd}: want <= 12 bytes, got {got}"


@pytest.mark.parametrize(
    ("n_bytes", "want_s"),
    [(2, 0.33), (8, 0.405), (10, 0.43), (12, 0.455), (19, 0.5425), (22, 0.58), (64, 1.105)],
)
def test_airtime_table_matches_hardware_md(n_bytes: int, want_s: float) -> None:
    got = air_time_s(n_bytes)
    assert got == pytest.approx(want_s, abs=1e-12), f"{n_bytes} B: want {want_s}, got {got}"


def test_crawl_gait_round_trips_with_both_spin_directions() -> None:
    _, got = decode_command(encode_command(CRAWL, SEQ, KEY, ADDR), KEY, ADDR)
    assert isinstance(got, MotorsCommand)
    want = [0, 0, 0, 0, 0, 63, 0, 63, 0, -63, 0, -63]  # 0.5 * 127 = 63.5 toward zero
    assert [round(t * 127) for t in got.throttles] == want, f"want {want}, got {got.throttles}"


def test_heading_wraps_to_0_360() -> None:
    for heading_deg, want in [(359.996, 0.0), (-90.0, 270.0), (720.25, 0.25)]:
        frame = encode_command(HeadingCommand(heading_deg), SEQ, KEY, ADDR)
        _, got = decode_command(frame, KEY, ADDR)
        assert got == HeadingCommand(want), f"{heading_deg}: want {want}, got {got}"


@pytest.mark.parametrize(
    "cmd",
    [
        DepthCommand(math.nan),
        DepthCommand(-0.01),
        DepthCommand(65.536),
        HeadingCommand(math.inf),
        RotateCommand(3276.9),
        AccelCommand(math.nan, 0.0),
        AccelCommand(0.0, 0.0, -1.0),
        MotorsCommand((1.01,) + (0.0,) * 11),
        MotorsCommand((0.1,) * 11),
        MissionStartCommand(9),  # type: ignore[arg-type]
    ],
)
def test_encode_refuses_values_the_fields_cannot_hold(cmd: Command) -> None:
    with pytest.raises(ValueError):
        encode_command(cmd, SEQ, KEY, ADDR)


@pytest.mark.parametrize("seq", [0, 1, (1 << ATTEMPT_BITS) - 1, SEQ_MAX + 1, -1])
def test_encode_refuses_seq_outside_the_field(seq: int) -> None:
    with pytest.raises(ValueError, match="seq"):
        encode_command(StopCommand(), seq, KEY, ADDR)


@given(
    st.floats(-3276.8, 3276.7),
    st.floats(-3.2767, 3.2767),
    st.floats(0.0, 6553.5),
    st.lists(st.floats(-1.0, 1.0), min_size=12, max_size=12),
)
def test_quantization_never_grows_a_value(
    rotate_deg: float, accel_mps2: float, duration_s: float, throttles: list[float]
) -> None:
    """Toward zero: whatever passed validate() on the surface passes on the robot too."""
    pairs: list[tuple[Command, str, float]] = [
        (RotateCommand(rotate_deg), "delta_deg", 0.1),
        (AccelCommand(accel_mps2, -accel_mps2, duration_s), "x_mps2", 1e-4),
        (AccelCommand(accel_mps2, -accel_mps2, duration_s), "duration_s", 0.1),
    ]
    for cmd, name, lsb in pairs:
        _, got = decode_command(encode_command(cmd, SEQ, KEY, ADDR), KEY, ADDR)
        sent, received = getattr(cmd, name), getattr(got, name)
        assert abs(received) <= abs(sent), f"{name}: sent {sent!r}, got larger {received!r}"
        assert abs(sent) - abs(received) < lsb, f"{name}: sent {sent!r}, got {received!r}"
    motors = MotorsCommand(tuple(throttles))
    _, got_motors = decode_command(encode_command(motors, SEQ, KEY, ADDR), KEY, ADDR)
    assert isinstance(got_motors, MotorsCommand)
    for sent_t, got_t in zip(throttles, got_motors.throttles):
        assert abs(got_t) <= abs(sent_t) and abs(sent_t) - abs(got_t) < 1 / 127, (sent_t, got_t)


# ---- rejection of corrupted, forged and misdirected frames ----------------------------------


@settings(max_examples=150)
@given(EXACT_COMMANDS, SEQS)
def test_every_single_bit_flip_of_a_command_is_rejected(cmd: Command, seq: int) -> None:
    frame = encode_command(cmd, seq, KEY, ADDR)
    for i, mutated in enumerate(flips(frame)):
        with pytest.raises(REJECTED):
            decode_command(mutated, KEY, ADDR)
            pytest.fail(f"{cmd} seq {seq}: flip of bit {i} accepted")


@settings(max_examples=150)
@given(SEQS, REASONS, STATUSES, HISTORIES)
def test_every_single_bit_flip_of_a_reply_is_rejected(
    seq: int, reason: NakReason | None, status: Status, history: History
) -> None:
    frame = encode_reply(seq, reason is None, reason, status, KEY, ADDR, history)
    for i, mutated in enumerate(flips(frame)):
        with pytest.raises(REJECTED):
            decode_reply(mutated, KEY, ADDR)
            pytest.fail(f"reply seq {seq}: flip of bit {i} accepted")


@given(EXACT_COMMANDS, SEQS, REASONS, STATUSES)
def test_every_truncation_and_extension_is_rejected(
    cmd: Command, seq: int, reason: NakReason | None, status: Status
) -> None:
    command = encode_command(cmd, seq, KEY, ADDR)
    reply = encode_reply(seq, reason is None, reason, status, KEY, ADDR)
    for frame, decode in ((command, decode_command), (reply, decode_reply)):
        for n in range(len(frame)):
            with pytest.raises(REJECTED):
                decode(frame[:n], KEY, ADDR)
                pytest.fail(f"{frame.hex()} truncated to {n} bytes accepted")
        for extra in (b"\x00", b"\xff\xff"):
            with pytest.raises(REJECTED):
                decode(frame + extra, KEY, ADDR)


@given(EXACT_COMMANDS, SEQS)
def test_wrong_key_or_robot_address_is_an_auth_error(cmd: Command, seq: int) -> None:
    frame = encode_command(cmd, seq, KEY, ADDR)
    with pytest.raises(AuthError):
        decode_command(frame, OTHER_KEY, ADDR)
    with pytest.raises(AuthError):
        decode_command(frame, KEY, ADDR + 1)


def test_reply_with_wrong_key_or_address_is_an_auth_error() -> None:
    status = Status(1.0, 90.0, 1, 0, 12.0)
    frame = encode_reply(SEQ, True, None, status, KEY, ADDR)
    with pytest.raises(AuthError):
        decode_reply(frame, OTHER_KEY, ADDR)
    with pytest.raises(AuthError):
        decode_reply(frame, KEY, 0)


def test_a_reply_never_passes_for_a_command_nor_the_reverse() -> None:
    """Reflection: an eavesdropper sending the robot's own replies back to it."""
    status = Status(1.0, 90.0, 1, 0, 12.0)
    reply = encode_reply(SEQ, True, None, status, KEY, ADDR)
    with pytest.raises(FrameError, match="other direction"):
        decode_command(reply, KEY, ADDR)
    # A 19-byte command (MOTORS with 9 motors) has a reply's length but a command header.
    command = encode_command(MotorsCommand.of({m: 0.5 for m in range(1, 10)}), SEQ, KEY, ADDR)
    assert len(command) == REPLY_LEN
    with pytest.raises(FrameError, match="other direction"):
        decode_reply(command, KEY, ADDR)


def test_100000_random_and_mutated_frames_are_all_rejected() -> None:
    rng = random.Random(20250101)
    commands: list[Command] = [
        HoldCommand(),
        DepthCommand(1.0),
        HeadingCommand(45.0),
        RotateCommand(-90.0),
        AccelCommand(0.01, 0.0),
        AccelCommand(0.0, -0.01, 20.0),
        CRAWL,
        MotorsCommand((0.3,) * 12),
        MissionStartCommand(MissionId.SQUARE),
        CameraCommand(CameraAction.STILL),
        CalibrateCommand(CalibrationKind.COMPASS),
    ]
    valid = [
        encode_command(cmd, make_seq(number, 0), KEY, ADDR)
        for number, cmd in enumerate(commands, start=1)
    ]
    accepted = []
    for i in range(100_000):
        if i % 2:
            frame = rng.randbytes(rng.randrange(0, 70))
            if i % 4 == 1 and len(frame) > 0:
                frame = bytes([0x80 | frame[0] & 0x1F]) + frame[1:]  # valid header: reach the tag
        else:
            mutated = bytearray(rng.choice(valid))
            for _ in range(rng.randrange(1, 4)):
                op = rng.randrange(4)
                pos = rng.randrange(len(mutated))
                if op == 0:
                    mutated[pos] ^= rng.randrange(1, 256)
                elif op == 1:
                    mutated.insert(pos, rng.randrange(256))
                elif op == 2 and len(mutated) > 1:
                    del mutated[pos]
                else:
                    mutated[pos], mutated[-1] = mutated[-1], mutated[pos]
            frame = bytes(mutated)
            if frame in valid:
                continue
        try:
            accepted.append((frame.hex(), decode_command(frame, KEY, ADDR)))
        except REJECTED:
            pass
    assert accepted == [], f"want no frame accepted, got {accepted[:5]}"


def _forge(header: int, seq: int, args: bytes, address: int = ADDR) -> bytes:
    """An authentic frame with arbitrary content, as only a key holder could make it."""
    body = bytes([header]) + seq.to_bytes(3, "big") + args
    return body + compute_tag(KEY, address, body)


@pytest.mark.parametrize(
    ("header", "args", "want_reason"),
    [
        (0x80 | 31, b"", NakReason.UNKNOWN_COMMAND),
        (0x80 | 0, b"", NakReason.UNKNOWN_COMMAND),
        (0x85, b"\x01", NakReason.BAD_VALUE),  # DEPTH with 1 arg byte
        (0x86, (36000).to_bytes(2, "big"), NakReason.BAD_VALUE),  # heading 360.00
        (0x82, b"\x00", NakReason.BAD_VALUE),  # HOLD with an argument
        (0x88, b"\x00\x00\x00", NakReason.BAD_VALUE),  # ACCEL with 3 bytes
        (0x89, b"\x10\x00\x01", NakReason.BAD_VALUE),  # MOTORS bit 12 (no M13)
        (0x89, b"\x00\x03\x01", NakReason.BAD_VALUE),  # MOTORS mask wants 2 throttles
        (0x89, b"\x00\x01\x80", NakReason.BAD_VALUE),  # MOTORS throttle -128
        (0x8A, b"\x05", NakReason.BAD_VALUE),  # unknown mission
        (0x8D, b"\x00", NakReason.BAD_VALUE),  # unknown camera action
        (0x8F, b"\x03", NakReason.BAD_VALUE),  # unknown calibration
        (0x8F, b"", NakReason.BAD_VALUE),  # CALIBRATE without its argument
    ],
)
def test_authentic_but_undecodable_frames_carry_seq_and_nak_reason(
    header: int, args: bytes, want_reason: NakReason
) -> None:
    with pytest.raises(UndecodableCommandError) as info:
        decode_command(_forge(header, 4242, args), KEY, ADDR)
    assert (info.value.seq, info.value.reason) == (4242, want_reason), (
        f"want (4242, {want_reason!r}), got ({info.value.seq}, {info.value.reason!r})"
    )


def test_tag_is_checked_before_the_command_id_and_args() -> None:
    forged = bytearray(_forge(0x80 | 31, SEQ, b"\x01\x02"))
    forged[-1] ^= 1
    with pytest.raises(AuthError):
        decode_command(bytes(forged), KEY, ADDR)


@pytest.mark.parametrize("header", [0x05, 0x45, 0xC5])
def test_other_versions_are_frame_errors(header: int) -> None:
    with pytest.raises(FrameError, match="version"):
        decode_command(_forge(header, SEQ, b"\x00\x01"), KEY, ADDR)


def test_a_version_1_frame_is_malformed() -> None:
    """A v1 DEPTH frame as a v1 console made it (header 0x45, seq 1, tag over addr || body)."""
    body = bytes([0x45, 0x00, 0x00, 0x01, 0x05, 0xDC])
    v1 = body + hmac.new(KEY, bytes([ADDR]) + body, hashlib.sha256).digest()[:4]
    with pytest.raises(FrameError, match="version 1, want 2"):
        decode_command(v1, KEY, ADDR)


@pytest.mark.parametrize("seq", [0, 1, 15])
def test_authentic_command_number_zero_is_rejected(seq: int) -> None:
    with pytest.raises(FrameError, match="number 0"):
        decode_command(_forge(0x82, seq, b""), KEY, ADDR)


def test_reply_with_unknown_nak_code_or_heading_is_a_frame_error() -> None:
    status_history = bytes.fromhex("0000000000000000000000")
    with pytest.raises(FrameError, match="NAK reason 31"):
        decode_reply(_forge(0xA0 | 31, SEQ, status_history), KEY, ADDR)
    bad_heading = bytes.fromhex("00008ca000000000000000")
    with pytest.raises(FrameError, match="heading 36000"):
        decode_reply(_forge(0xA0, SEQ, bad_heading), KEY, ADDR)


def test_unknown_status_values_travel_as_none() -> None:
    status = Status(depth_m=math.nan, heading_deg=None, mode=0, failsafes=0, supply_v=math.inf)
    got = decode_reply(encode_reply(SEQ, True, None, status, KEY, ADDR), KEY, ADDR).status
    want = Status(depth_m=None, heading_deg=None, mode=0, failsafes=0, supply_v=None)
    assert got == want, f"want {want}, got {got}"


def test_status_clamps_depth_above_the_surface_to_zero() -> None:
    status = Status(depth_m=-0.02, heading_deg=-0.5, mode=1, failsafes=1, supply_v=700.0)
    got = decode_reply(encode_reply(SEQ, True, None, status, KEY, ADDR), KEY, ADDR).status
    assert (got.depth_m, got.heading_deg, got.supply_v) == (0.0, 359.5, 655.34), f"got {got}"


def test_reply_refuses_an_ack_with_reason_and_a_nak_without() -> None:
    status = Status(1.0, 90.0, 1, 0, 12.0)
    with pytest.raises(ValueError):
        encode_reply(SEQ, True, NakReason.BUSY, status, KEY, ADDR)
    with pytest.raises(ValueError):
        encode_reply(SEQ, False, None, status, KEY, ADDR)


def test_a_wrong_size_key_is_a_programming_error() -> None:
    with pytest.raises(ValueError, match="31 bytes"):
        encode_command(StopCommand(), SEQ, KEY[:31], ADDR)
    with pytest.raises(ValueError, match="31 bytes"):
        decode_command(encode_command(StopCommand(), SEQ, KEY, ADDR), KEY[:31], ADDR)


# ---- version 2: seq layout, reply history, broadcast domain ----------------------------------


@given(st.integers(1, NUMBER_MAX), st.integers(0, MAX_ATTEMPTS - 1))
def test_seq_is_number_then_attempt(number: int, attempt: int) -> None:
    seq = make_seq(number, attempt)
    assert seq == number * 32 + attempt and 32 <= seq <= SEQ_MAX, f"got seq {seq}"
    assert split_seq(seq) == (number, attempt), f"want {(number, attempt)}, got {split_seq(seq)}"


def test_seq_layout_constants() -> None:
    got = (ATTEMPT_BITS, MAX_ATTEMPTS, NUMBER_MAX, make_seq(NUMBER_MAX, 31))
    assert got == (5, 32, 524_287, SEQ_MAX), f"got {got}"


@pytest.mark.parametrize(
    ("number", "attempt", "what"),
    [
        (0, 0, "number 0"),
        (NUMBER_MAX + 1, 0, "number"),
        (-1, 0, "number"),
        (1, 32, "attempt 32"),
        (1, -1, "attempt -1"),
    ],
)
def test_make_seq_refuses_numbers_and_attempts_outside_their_fields(
    number: int, attempt: int, what: str
) -> None:
    with pytest.raises(ValueError, match=what):
        make_seq(number, attempt)


def test_every_attempt_at_a_command_is_a_different_frame() -> None:
    frames = [encode_command(StopCommand(), make_seq(77, a), KEY, ADDR) for a in range(16)]
    assert len(set(frames)) == 16 and len({f[-4:] for f in frames}) == 16
    assert {len(f) for f in frames} == {8}, "seq stays 3 bytes: sizes as in version 1"
    got = [decode_command(f, KEY, ADDR) for f in frames]
    assert got == [(make_seq(77, a), StopCommand()) for a in range(16)], f"got {got}"


def test_history_reports_the_window_before_the_replys_number() -> None:
    # Reply to number 20: 19 executed, 18 not, 17 executed; 16 and below outside the window.
    history = History(executed=0b101, known=3)
    got = [history.executed_number(20, n) for n in (21, 20, 19, 18, 17, 16, 12)]
    assert got == [None, None, True, False, True, None, None], f"got {got}"
    assert history.last_executed(20) == 19
    assert History(0b100, 3).last_executed(20) == 17
    assert History(0, 8).last_executed(20) is None and History().last_executed(20) is None


@pytest.mark.parametrize(
    ("executed", "known", "what"), [(0, 9, "known 9"), (0b10, 1, "beyond"), (0x100, 8, "beyond")]
)
def test_history_refuses_bits_beyond_known(executed: int, known: int, what: str) -> None:
    with pytest.raises(ValueError, match=what):
        History(executed, known)


def test_reply_carries_the_last_executed_command_number() -> None:
    status = Status(1.0, 90.0, 1, 0, 12.0)
    ack = decode_reply(
        encode_reply(make_seq(30, 3), True, None, status, KEY, ADDR, History(0, 8)), KEY, ADDR
    )
    assert (ack.number, ack.attempt, ack.last_executed) == (30, 3, 30), f"got {ack}"
    nak = decode_reply(
        encode_reply(make_seq(30, 0), False, NakReason.BUSY, status, KEY, ADDR, History(0b100, 5)),
        KEY,
        ADDR,
    )
    assert nak.last_executed == 27, f"want 27 (bit 2 of a reply to 30), got {nak.last_executed}"


@pytest.mark.parametrize(
    ("executed", "known", "what"),
    [(0, 9, "known 9"), (0x03, 1, "beyond known 1"), (1, 0, "beyond")],
)
def test_reply_history_with_bits_beyond_known_is_a_frame_error(
    executed: int, known: int, what: str
) -> None:
    body = bytes.fromhex("000000000000000000") + bytes([executed, known])
    with pytest.raises(FrameError, match=what):
        decode_reply(_forge(0xA0, SEQ, body), KEY, ADDR)


def test_broadcast_surface_round_trips_in_its_own_domain() -> None:
    frame = encode_command(SurfaceCommand(), SEQ, KEY, BROADCAST)
    body = frame[:-4]
    want_tag = hmac.new(KEY, b"\x01\x00" + body, hashlib.sha256).digest()[:4]
    assert frame[-4:] == want_tag, f"want tag {want_tag.hex()}, got {frame[-4:].hex()}"
    assert decode_command(frame, KEY, BROADCAST) == (SEQ, SurfaceCommand())
    for address in range(256):
        with pytest.raises(AuthError):
            decode_command(frame, KEY, address)
            pytest.fail(f"broadcast frame accepted as a unicast to {address}")
    unicast = encode_command(SurfaceCommand(), SEQ, KEY, 1)
    with pytest.raises(AuthError):
        decode_command(unicast, KEY, BROADCAST)


def test_only_surface_may_be_broadcast() -> None:
    with pytest.raises(ValueError, match="only SURFACE"):
        encode_command(StopCommand(), SEQ, KEY, BROADCAST)
    # Authentic in the broadcast domain (a key holder), yet not SURFACE: silent, not a NAK.
    for header, args in ((0x83, b""), (0x80 | 31, b""), (0x85, b"\x05\xdc")):
        with pytest.raises(FrameError, match="only SURFACE") as info:
            decode_command(_forge(header, SEQ, args, BROADCAST), KEY, BROADCAST)
        assert not isinstance(info.value, UndecodableCommandError)


def test_replies_are_never_broadcast() -> None:
    status = Status(1.0, 90.0, 1, 0, 12.0)
    with pytest.raises(ValueError, match="robot address"):
        encode_reply(SEQ, True, None, status, KEY, BROADCAST)
    with pytest.raises(ValueError, match="robot address"):
        decode_reply(encode_reply(SEQ, True, None, status, KEY, 1), KEY, BROADCAST)


@given(st.binary(max_size=30))
def test_broadcast_and_unicast_domains_meet_only_on_a_zero_first_byte(message: bytes) -> None:
    """The broadcast MAC input of m is the unicast-to-1 input of 0x00 + m; no version 2 frame
    starts with 0x00 (its header is >= 0x80), so no frame is valid in both domains."""
    assert compute_tag(KEY, BROADCAST, message) == compute_tag(KEY, 1, b"\x00" + message)


# ---- validate() ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cmd", "want"),
    [
        (DepthCommand(math.nan), NakReason.BAD_VALUE),
        (DepthCommand(2.501), NakReason.OUT_OF_RANGE),
        (DepthCommand(-0.1), NakReason.OUT_OF_RANGE),
        (DepthCommand(2.5), None),
        (DepthCommand(0.0), None),
        (HeadingCommand(math.nan), NakReason.BAD_VALUE),
        (HeadingCommand(359.9), None),
        (RotateCommand(720.0), None),
        (RotateCommand(-720.1), NakReason.OUT_OF_RANGE),
        (RotateCommand(math.inf), NakReason.BAD_VALUE),
        (AccelCommand(0.06, 0.08), None),  # |a| = 0.1 exactly
        (AccelCommand(0.08, 0.08), NakReason.OUT_OF_RANGE),
        (AccelCommand(0.0, math.nan), NakReason.BAD_VALUE),
        (AccelCommand(0.01, 0.0, 0.0), NakReason.OUT_OF_RANGE),
        (AccelCommand(0.01, 0.0, 600.1), NakReason.OUT_OF_RANGE),
        (AccelCommand(0.01, 0.0, math.nan), NakReason.BAD_VALUE),
        (AccelCommand(0.01, 0.0, 60.0), None),
        (CRAWL, None),
        (MotorsCommand.of({3: 0.8}), None),
        (MotorsCommand.of({3: 0.81}), NakReason.OUT_OF_RANGE),
        (MotorsCommand.of({12: -0.9}), NakReason.OUT_OF_RANGE),
        (MotorsCommand.of({1: 0.9, 2: math.nan}), NakReason.BAD_VALUE),
        (MotorsCommand((0.1,) * 11), NakReason.BAD_VALUE),
        (MissionStartCommand(MissionId.DESCEND_SCAN), None),
        (MissionStartCommand(0), NakReason.BAD_VALUE),  # type: ignore[arg-type]
        (CameraCommand(7), NakReason.BAD_VALUE),  # type: ignore[arg-type]
        (StopCommand(), None),
    ],
)
def test_validate(cmd: Command, want: NakReason | None) -> None:
    got = validate(cmd, LIMITS)
    assert got == want, f"{cmd}: want {want!r}, got {got!r}"


def test_a_throttle_exactly_at_the_cap_is_still_accepted_after_the_link() -> None:
    cmd = MotorsCommand.of({5: 0.8, 6: -0.8})
    _, got = decode_command(encode_command(cmd, SEQ, KEY, ADDR), KEY, ADDR)
    assert validate(got, LIMITS) is None, f"want accepted, got {validate(got, LIMITS)!r} for {got}"


@given(
    st.one_of(
        st.builds(DepthCommand, st.floats(0.0, 2.5)),
        st.builds(RotateCommand, st.floats(-720.0, 720.0)),
        st.builds(
            AccelCommand,
            st.floats(-0.07, 0.07),
            st.floats(-0.07, 0.07),
            st.none() | st.floats(0.1, 600.0),
        ),
        st.builds(MotorsCommand, st.tuples(*[st.floats(-0.8, 0.8)] * 12)),
    )
)
def test_what_validates_before_the_link_validates_after(cmd: Command) -> None:
    assert validate(cmd, LIMITS) is None
    _, got = decode_command(encode_command(cmd, SEQ, KEY, ADDR), KEY, ADDR)
    assert validate(got, LIMITS) is None, f"sent {cmd}, got {got}: {validate(got, LIMITS)!r}"


@pytest.mark.parametrize("bad", [{"cap": 1.5}, {"cap": 0.0}, {"max_depth_m": math.nan}])
def test_limits_refuse_nonsense(bad: dict[str, float]) -> None:
    fields = {"max_depth_m": 2.5, "cap": 0.8, "max_accel_mps2": 0.1} | bad
    with pytest.raises(ValueError, match=next(iter(bad))):
        CommandLimits(**fields)


def test_motors_of_refuses_motor_numbers_outside_1_12() -> None:
    with pytest.raises(ValueError, match=r"\[0, 13\]"):
        MotorsCommand.of({0: 0.1, 13: 0.1})


# ---- the report (replies to REPORT) ----------------------------------------------------------


@given(SEQS, REASONS, STATUSES, HISTORIES, REPORTS)
def test_every_report_reply_round_trips(
    seq: int, reason: NakReason | None, status: Status, history: History, report: Report
) -> None:
    frame = encode_reply(seq, reason is None, reason, status, KEY, ADDR, history, report)
    got = decode_reply(frame, KEY, ADDR)
    assert got == Reply(seq, reason is None, reason, status, history, report), got
    assert len(frame) == REPORT_REPLY_LEN == 37
    assert air_time_s(len(frame)) == pytest.approx(0.7675)


def test_report_layout_is_the_documented_one() -> None:
    report = Report(
        failed_motors=frozenset({5, 12}),
        motors=(
            (MotorVerdict.OK, 1.0),
            (MotorVerdict.OK, 0.98),
            (MotorVerdict.REVERSED, 1.02),
            *[(MotorVerdict.OK, 1.0)] * 4,
            (MotorVerdict.DEAD, 0.0),
            (MotorVerdict.OK, 1.0),
            (MotorVerdict.OK, 1.0),
            (MotorVerdict.WEAK, 0.61),
            (MotorVerdict.UNCERTAIN, 1.7),
        ),
        shares=(1.0, 0.999, None),
        suspect=7,
    )
    frame = encode_reply(SEQ, True, None, Status(1.0, 90.0, 1, 0, 12.0), KEY, ADDR, report=report)
    # failed 0x0810 (M5, M12); verdict << 5 | gain / 0.05: ok 1.0 = 0x34, ok 0.98 = 0x34 (20),
    # reversed 1.02 = 0x94, dead 0 = 0x60, weak 0.61 = 0x4c (12), uncertain 1.7 = 0xbf (31, the
    # most); shares floor(percent): 100, 99, unknown 0xff; suspect 7
    block = bytes.fromhex("0810343494343434346034344cbf6463ff07")
    assert frame[REPLY_LEN - 4 : -4] == block, frame[REPLY_LEN - 4 : -4].hex()


def test_a_short_reply_has_no_report_and_a_long_one_is_checked() -> None:
    status = Status(1.0, 90.0, 1, 0, 12.0)
    assert decode_reply(encode_reply(SEQ, True, None, status, KEY, ADDR), KEY, ADDR).report is None

    def reply_with(block: bytes) -> bytes:
        body = encode_reply(SEQ, True, None, status, KEY, ADDR)[:-4] + block
        return body + compute_tag(KEY, ADDR, body)

    good = bytes.fromhex("0000" + "20" * 12 + "646464" + "00")
    assert decode_reply(reply_with(good), KEY, ADDR).report == Report(
        motors=((MotorVerdict.OK, 0.0),) * 12, shares=(1.0, 1.0, 1.0)
    )
    bad = {
        "failed mask beyond M12": bytes.fromhex("1000") + good[2:],
        "suspect 13": good[:-1] + bytes([13]),
        "verdict 6": good[:2] + bytes([6 << 5]) + good[3:],
        "share 101 %": good[:14] + bytes([101]) + good[15:],
    }
    for what, block in bad.items():
        with pytest.raises(FrameError):
            decode_reply(reply_with(block), KEY, ADDR)
            pytest.fail(f"{what} accepted")


def test_a_report_that_cannot_be_framed_is_refused() -> None:
    status = Status(1.0, 90.0, 1, 0, 12.0)
    for report in (
        Report(failed_motors=frozenset({13})),
        Report(suspect=13),
        Report(motors=((MotorVerdict.OK, 1.0),) * 11),
    ):
        with pytest.raises(ValueError):
            encode_reply(SEQ, True, None, status, KEY, ADDR, report=report)
    # Out-of-range gains and shares are clamped, not refused: a report always goes out.
    odd = Report(motors=((MotorVerdict.WEAK, math.nan),) * 12, shares=(1.5, -0.2, math.inf))
    got = decode_reply(encode_reply(SEQ, True, None, status, KEY, ADDR, report=odd), KEY, ADDR)
    assert got.report == Report(motors=((MotorVerdict.WEAK, 0.0),) * 12, shares=(1.0, 0.0, None))
