"""Surface console, pure parts: operator syntax, the one-line report, and command-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from zodiaq_fw.link import frames
from zodiaq_fw.link.commands import (
    AccelCommand,
    CameraAction,
    CameraCommand,
    ClearCommand,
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
    RotateCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
    ZeroDepthCommand,
)
from zodiaq_fw.tools.surface import (
    SYNTAX,
    Exchange,
    default_seq_path,
    describe_command,
    format_exchange,
    parse_command_line,
    surface_main,
)

LIMITS = CommandLimits(max_depth_m=10.0, cap=0.8, max_accel_mps2=0.5)
CRAWL = MotorsCommand.of({6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5})

GOOD = [
    ("status", StatusCommand()),
    ("hold", HoldCommand()),
    ("stop", StopCommand()),
    ("surface", SurfaceCommand()),
    ("zero-depth", ZeroDepthCommand()),
    ("clear", ClearCommand()),
    ("depth 1.5", DepthCommand(1.5)),
    ("depth 0", DepthCommand(0.0)),
    ("  DEPTH   2e0 ", DepthCommand(2.0)),
    ("heading 90", HeadingCommand(90.0)),
    ("heading -90.5", HeadingCommand(-90.5)),
    ("rotate +45", RotateCommand(45.0)),
    ("rotate -720", RotateCommand(-720.0)),
    ("rotate .5", RotateCommand(0.5)),
    ("accel 0.1 -0.2", AccelCommand(0.1, -0.2)),
    ("accel 0.1 -0.2 5", AccelCommand(0.1, -0.2, 5.0)),
    ("motors 6=-0.5 8=-0.5 10=0.5 12=0.5", CRAWL),
    ("motors 12=0.5 10=0.5 8=-0.5 6=-0.5", CRAWL),
    ("motors 1=0", MotorsCommand((0.0,) * 12)),
    ("mission start square", MissionStartCommand(MissionId.SQUARE)),
    ("mission start straight", MissionStartCommand(MissionId.STRAIGHT)),
    ("mission start crawl", MissionStartCommand(MissionId.CRAWL)),
    ("Mission Start DESCEND_SCAN", MissionStartCommand(MissionId.DESCEND_SCAN)),
    ("mission abort", MissionAbortCommand()),
    ("camera start", CameraCommand(CameraAction.START)),
    ("camera stop", CameraCommand(CameraAction.STOP)),
    ("camera still", CameraCommand(CameraAction.STILL)),
]


@pytest.mark.parametrize(("text", "want"), GOOD, ids=[t for t, _ in GOOD])
def test_every_command_form_parses(text: str, want: Command) -> None:
    got = parse_command_line(text)
    assert got == want, f"{text!r}: want {want!r}, got {got!r}"
    # Within the limits too, and every parsed command fits a frame.
    assert parse_command_line(text, LIMITS) == want
    assert frames.encode_command(got, 1, bytes(32), 1)


def test_every_command_word_of_the_help_is_covered() -> None:
    words = {text.split()[0].lower() for text, _ in GOOD}
    assert words == set(SYNTAX), f"want tests for {set(SYNTAX) - words}"


BAD = [
    ("", "empty command"),
    ("   ", "empty command"),
    ("dive 3", "unknown command 'dive'"),
    ("status now", "status: want 0 arguments, got 1"),
    ("hold 1", "hold: want 0 arguments"),
    ("zero-depth 0", "zero-depth: want 0 arguments"),
    ("depth", "depth: want 1 argument, got 0"),
    ("depth 1 2", "depth: want 1 argument, got 2"),
    ("depth deep", "depth: M 'deep' is not a number"),
    ("depth nan", "depth: M 'nan' is not a number"),
    ("depth inf", "depth: M 'inf' is not a number"),
    ("depth 1e999", "depth: M '1e999' is not a finite number"),
    ("depth 0x10", "depth: M '0x10' is not a number"),
    ("depth 1_0", "depth: M '1_0' is not a number"),
    ("depth -0.5", "depth: M -0.5 m outside 0..65.535 m"),
    ("depth 70", "depth: M 70 m outside 0..65.535 m"),
    ("heading", "heading: want 1 argument"),
    ("heading NaN", "heading: DEG 'nan' is not a number"),
    ("rotate", "rotate: want 1 argument"),
    ("rotate 4000", "rotate: DEG 4000 deg outside -3276.7..3276.7 deg"),
    ("accel 0.1", "accel: want 2 to 3 arguments, got 1"),
    ("accel 0.1 0 5 6", "accel: want 2 to 3 arguments, got 4"),
    ("accel x 0", "accel: X 'x' is not a number"),
    ("accel 0 4", "accel: Y 4 m/s^2 outside -3.2767..3.2767 m/s^2"),
    ("accel 0.1 0 0", "accel: SECONDS 0 must be above 0"),
    ("accel 0.1 0 -1", "accel: SECONDS -1 must be above 0"),
    ("accel 0.1 0 inf", "accel: SECONDS 'inf' is not a number"),
    ("accel 0.1 0 7000", "accel: SECONDS 7000 s outside 0..6553.5 s"),
    ("motors", "motors: want at least one N=T"),
    ("motors 6", "motors: '6' is not N=T"),
    ("motors six=0.5", "motors: 'six=0.5' is not N=T"),
    ("motors 0=0.5", "motors: motor 0 not in 1..12"),
    ("motors 13=0.5", "motors: motor 13 not in 1..12"),
    ("motors 6=0.5 6=0.4", "motors: motor 6 given twice"),
    ("motors 6=", "motors: M6 throttle '' is not a number"),
    ("motors 6=nan", "motors: M6 throttle 'nan' is not a number"),
    ("motors 6=1.5", "motors: M6 throttle 1.5 outside -1..1"),
    ("mission", "mission: want 'start NAME' or 'abort'"),
    ("mission go", "mission: want 'start NAME' or 'abort'"),
    ("mission start", "mission: want 2 arguments, got 1"),
    ("mission start spiral", "mission: unknown mission 'spiral'"),
    ("mission abort now", "mission: want 1 argument, got 2"),
    ("camera", "camera: want 1 argument, got 0"),
    ("camera zoom", "camera: unknown camera action 'zoom'"),
]


@pytest.mark.parametrize(("text", "want"), BAD, ids=[t or "<empty>" for t, _ in BAD])
def test_bad_lines_raise_one_clear_line(text: str, want: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_command_line(text)
    message = str(info.value)
    assert message.startswith(want), f"{text!r}: want {want!r}..., got {message!r}"
    assert "\n" not in message, f"want one line, got {message!r}"
    word = text.split()[0].lower() if text.split() else ""
    if word in SYNTAX:
        assert message.endswith(f"; syntax: {SYNTAX[word]}"), f"want the syntax, got {message!r}"
    else:
        assert "commands: status, hold, depth" in message, f"want the command list: {message!r}"


LIMITED = [
    ("depth 10.5", "depth 10.5 m: beyond the robot's limits (OUT_OF_RANGE); want depth 0..10 m"),
    ("rotate -721", "rotate -721 deg: beyond the robot's limits (OUT_OF_RANGE); want rotation"),
    ("accel 0.4 0.4", "accel 0.4 0.4 m/s^2: beyond the robot's limits (OUT_OF_RANGE)"),
    ("accel 0.1 0 601", "accel 0.1 0 m/s^2 for 601 s: beyond the robot's limits"),
    ("motors 6=0.81", "motors 6=0.81: beyond the robot's limits (OUT_OF_RANGE); want |throttle|"),
]


@pytest.mark.parametrize(("text", "want"), LIMITED, ids=[t for t, _ in LIMITED])
def test_limits_refuse_what_the_robot_would(text: str, want: str) -> None:
    parse_command_line(text)  # fine without limits
    with pytest.raises(ValueError) as info:
        parse_command_line(text, LIMITS)
    message = str(info.value)
    assert message.startswith(want) and "\n" not in message, f"want {want!r}..., got {message!r}"


def test_values_at_the_limits_pass() -> None:
    assert parse_command_line("depth 10", LIMITS) == DepthCommand(10.0)
    assert parse_command_line("motors 1=-0.8", LIMITS) == MotorsCommand.of({1: -0.8})
    assert parse_command_line("accel 0.3 -0.4 600", LIMITS) == AccelCommand(0.3, -0.4, 600.0)


@pytest.mark.parametrize(
    ("cmd", "want"),
    [
        (DepthCommand(1.5), "depth 1.5 m"),
        (HeadingCommand(90.0), "heading 90 deg"),
        (RotateCommand(45.0), "rotate +45 deg"),
        (AccelCommand(0.1, -0.2), "accel 0.1 -0.2 m/s^2"),
        (AccelCommand(0.1, -0.2, 5.0), "accel 0.1 -0.2 m/s^2 for 5 s"),
        (CRAWL, "motors 6=-0.5 8=-0.5 10=0.5 12=0.5"),
        (MotorsCommand((0.0,) * 12), "motors all=0"),
        (MissionStartCommand(MissionId.DESCEND_SCAN), "mission start descend_scan"),
        (MissionAbortCommand(), "mission abort"),
        (ZeroDepthCommand(), "zero-depth"),
        (CameraCommand(CameraAction.STILL), "camera still"),
        (StatusCommand(), "status"),
        (SurfaceCommand(), "surface"),
    ],
)
def test_describe_command(cmd: Command, want: str) -> None:
    assert describe_command(cmd) == want, f"want {want!r}, got {describe_command(cmd)!r}"


STATUS = frames.Status(depth_m=1.02, heading_deg=90.0, mode=1, failsafes=0, supply_v=12.1)


def test_format_exchange_ack() -> None:
    ex = Exchange(DepthCommand(1.5), 42, frames.Reply(42, True, None, STATUS), 1, 14.2, 2.4)
    want = (
        "seq 42 depth 1.5 m -> ACK | depth 1.02 m heading 90.0 deg mode HOLD failsafes none "
        "supply 12.1 V | range 14.2 m | 1 attempt, 2.4 s"
    )
    assert format_exchange(ex) == want, f"got {format_exchange(ex)!r}"


def test_format_exchange_nak_unknown_values_and_failsafes() -> None:
    status = frames.Status(depth_m=None, heading_deg=None, mode=9, failsafes=0x8005, supply_v=None)
    reply = frames.Reply(7, False, NakReason.NOT_AT_SURFACE, status)
    ex = Exchange(ZeroDepthCommand(), 7, reply, 3, None, 12.04)
    want = (
        "seq 7 zero-depth -> NAK NOT_AT_SURFACE | depth unknown heading unknown mode 9 "
        "failsafes leak,max_depth,0x8000 supply unknown | range unknown | 3 attempts, 12.0 s"
    )
    got = format_exchange(ex)
    assert got == want, f"want {want!r}, got {got!r}"


@pytest.mark.parametrize(
    ("mode", "name"),
    [(0, "IDLE"), (1, "HOLD"), (2, "SURFACE"), (3, "DIRECT"), (4, "MISSION"), (5, "BLIND")],
)
def test_format_exchange_mode_names(mode: int, name: str) -> None:
    # 359.99 deg shows as 0.0 deg, as a compass would, not as 360.0.
    status = frames.Status(depth_m=0.0, heading_deg=359.99, mode=mode, failsafes=0, supply_v=11.0)
    ex = Exchange(StatusCommand(), 1, frames.Reply(1, True, None, status), 1, 3.0, 1.0)
    want = f"depth 0.00 m heading 0.0 deg mode {name} failsafes none supply 11.0 V"
    assert want in format_exchange(ex), f"want {want!r} in {format_exchange(ex)!r}"


def test_format_exchange_no_reply() -> None:
    ex = Exchange(StopCommand(), 3, None, 4, 20.0, 17.64)
    want = "seq 3 stop -> no reply | range 20.0 m | 4 attempts, 17.6 s"
    assert format_exchange(ex) == want, f"got {format_exchange(ex)!r}"


# --- command-line errors: one line on stderr, exit 2, nothing opened -----------------------------


@pytest.fixture(autouse=True)
def _home(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """A HOME of our own, so no test can touch the real default sequence file."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    return home


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "link.key"
    path.write_text("ab" * 32 + "\n")
    path.chmod(0o600)
    return path


def _main_err(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = surface_main(argv)
    out, err = capsys.readouterr()
    assert out == "", f"want nothing on stdout, got {out!r}"
    assert err.count("\n") == 1, f"want exactly one line on stderr, got {err!r}"
    return code, err


def test_key_file_with_open_mode_is_refused(
    tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    key_file.chmod(0o644)
    argv = ["--port", "/dev/null", "--robot", "1", "--key", str(key_file)]
    code, err = _main_err(argv + ["--seq-file", str(tmp_path / "s"), "status"], capsys)
    assert code == 2, f"got {code}"
    assert err.startswith(f"zodiaq-fw surface: link key file {key_file}: mode 0o644"), err


def test_missing_key_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--port", "/dev/null", "--robot", "1", "--key", str(tmp_path / "none.key")]
    code, err = _main_err(argv + ["--seq-file", str(tmp_path / "s"), "status"], capsys)
    assert code == 2
    assert err == f"zodiaq-fw surface: link key file {tmp_path / 'none.key'}: missing\n"


def test_missing_port(tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    port = str(tmp_path / "ttyUSB9")
    argv = ["--port", port, "--robot", "1", "--key", str(key_file)]
    code, err = _main_err(argv + ["--seq-file", str(tmp_path / "s"), "status"], capsys)
    assert code == 2
    assert err == f"zodiaq-fw surface: --port {port}: no such device\n", err


def test_port_that_is_not_a_serial_device(
    tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--port", str(key_file), "--robot", "1", "--key", str(key_file)]
    code, err = _main_err(argv + ["--seq-file", str(tmp_path / "s"), "status"], capsys)
    assert code == 2
    assert err.startswith(f"zodiaq-fw surface: --port {key_file}: cannot open ("), err


@pytest.mark.parametrize("robot", ["256", "-1", "one", "1.5"])
def test_bad_robot_address(
    robot: str, tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--port", "/dev/null", f"--robot={robot}", "--key", str(key_file), "status"]
    code, err = _main_err(argv, capsys)
    assert code == 2
    assert err == f"zodiaq-fw surface: --robot {robot!r}: want a modem address 0..255\n", err


def test_malformed_one_shot_command(
    _home: Path, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--port", "/dev/null", "--robot", "1", "--key", str(key_file), "depth", "nan"]
    code, err = _main_err(argv, capsys)
    assert code == 2
    assert err.startswith("zodiaq-fw surface: depth: M 'nan' is not a number; syntax:"), err
    assert list(_home.iterdir()) == [], "want no sequence file created for a malformed command"


@pytest.mark.parametrize(
    ("extra", "want"),
    [
        (["--retries", "-1"], "--retries -1: want 0 or more"),
        (["--timeout", "0"], "--timeout 0: want a positive number of seconds"),
        (["--timeout", "nan"], "--timeout nan: want a positive number of seconds"),
        (["--retries", "x"], "argument --retries: invalid int value: 'x' (see --help)"),
    ],
)
def test_bad_options(
    extra: list[str], want: str, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--port", "/dev/null", "--robot", "1", "--key", str(key_file), *extra, "status"]
    code, err = _main_err(argv, capsys)
    assert code == 2
    assert err == f"zodiaq-fw surface: {want}\n", err


def test_missing_required_option(capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _main_err(["--port", "/dev/null", "status"], capsys)
    assert code == 2
    assert "the following arguments are required: --robot, --key" in err, err


def test_corrupt_seq_file(
    tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seq_file = tmp_path / "surface.seq"
    seq_file.write_text("41 00000000\n")
    seq_file.chmod(0o600)
    argv = ["--port", "/dev/null", "--robot", "1", "--key", str(key_file)]
    code, err = _main_err(argv + ["--seq-file", str(seq_file), "status"], capsys)
    assert code == 2
    assert err.startswith(f"zodiaq-fw surface: sequence file {seq_file}: corrupt"), err


def test_default_seq_path(_home: Path) -> None:
    want = _home / ".local" / "state" / "zodiaq" / "surface-7.seq"
    assert default_seq_path(7) == want, f"got {default_seq_path(7)}"
