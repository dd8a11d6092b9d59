"""Surface console, pure parts: operator syntax (link/registry.py), the status line, and
command-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from zodiaq_fw.link import frames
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
    MissionId,
    MissionStartCommand,
    MotorsCommand,
    MotorStateCommand,
    MotorStateKind,
    ReportCommand,
    RotateCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
    ZeroDepthCommand,
)
from zodiaq_fw.link.registry import (
    SYNTAX,
    describe_command,
    parse_command_line,
    parse_line,
)
from zodiaq_fw.tools.surface import default_seq_path, surface_main
from zodiaq_fw.tools.surface_client import format_status

LIMITS = CommandLimits(max_depth_m=10.0, cap=0.8, max_accel_mps2=0.5)
CRAWL = MotorsCommand.of({6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5})

GOOD = [
    ("status", StatusCommand()),
    ("report", ReportCommand()),
    ("hold", HoldCommand()),
    ("stop", StopCommand()),
    ("surface", SurfaceCommand()),
    ("zero-depth", ZeroDepthCommand()),
    ("zero_depth", ZeroDepthCommand()),
    ("clear", ClearCommand()),
    ("emergency", SurfaceCommand()),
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
    ("accel 0.1 -0.2 m/s^2 for 5 s", AccelCommand(0.1, -0.2, 5.0)),  # describe_command's form
    ("motors 6=-0.5 8=-0.5 10=0.5 12=0.5", CRAWL),
    ("motors 12=0.5 10=0.5 8=-0.5 6=-0.5", CRAWL),
    ("motors 1=0", MotorsCommand((0.0,) * 12)),
    ("motors all=0", MotorsCommand((0.0,) * 12)),
    ("motors all=0.2 6=-0.5", MotorsCommand.of({m: 0.2 for m in range(1, 13)} | {6: -0.5})),
    ("mission start square", MissionStartCommand(MissionId.SQUARE)),
    ("mission start straight", MissionStartCommand(MissionId.STRAIGHT)),
    ("mission start crawl", MissionStartCommand(MissionId.CRAWL)),
    ("Mission Start DESCEND_SCAN", MissionStartCommand(MissionId.DESCEND_SCAN)),
    ("mission descend-scan", MissionStartCommand(MissionId.DESCEND_SCAN)),
    ("mission abort", MissionAbortCommand()),
    ("mission-abort", MissionAbortCommand()),
    ("mission_abort", MissionAbortCommand()),
    ("camera record", CameraCommand(CameraAction.RECORD)),
    ("camera stop", CameraCommand(CameraAction.STOP)),
    ("camera still", CameraCommand(CameraAction.STILL)),
    ("calibrate compass", CalibrateCommand(CalibrationKind.COMPASS)),
    ("CALIBRATE Compass", CalibrateCommand(CalibrationKind.COMPASS)),
    ("calibrate motors", CalibrateCommand(CalibrationKind.MOTORS)),
    ("motor 5 failed", MotorStateCommand(5, MotorStateKind.FAILED)),
    ("motor-state 12 ok", MotorStateCommand(12, MotorStateKind.OK)),
    ("MOTOR_STATE 1 Failed", MotorStateCommand(1, MotorStateKind.FAILED)),
]


@pytest.mark.parametrize(("text", "want"), GOOD, ids=[t for t, _ in GOOD])
def test_every_command_form_parses(text: str, want: Command) -> None:
    got = parse_command_line(text)
    assert got == want, f"{text!r}: want {want!r}, got {got!r}"
    # Within the limits too, and every parsed command's arguments fit a frame (else ValueError).
    assert parse_command_line(text, LIMITS) == want
    got.encode_args()


def test_every_command_of_the_help_is_covered() -> None:
    names = {parse_line(text)[0].name for text, _ in GOOD}
    assert names == set(SYNTAX), f"want tests for {set(SYNTAX) - names}"


BAD = [
    # (line, start of the message, the command whose syntax ends it; None: the command list)
    ("", "empty command", None),
    ("   ", "empty command", None),
    ("dive 3", "unknown command 'dive'", None),
    ("status now", "status: want 0 arguments, got 1", "status"),
    ("hold 1", "hold: want 0 arguments", "hold"),
    ("zero-depth 0", "zero-depth: want 0 arguments", "zero-depth"),
    ("zero_depth 0", "zero-depth: want 0 arguments", "zero-depth"),
    ("emergency now", "emergency: want 0 arguments", "emergency"),
    ("depth", "depth: want 1 argument, got 0", "depth"),
    ("depth 1 2", "depth: want 1 argument, got 2", "depth"),
    ("depth m", "depth: M 'm' is not a number", "depth"),
    ("depth deep", "depth: M 'deep' is not a number", "depth"),
    ("depth nan", "depth: M 'nan' is not a number", "depth"),
    ("depth inf", "depth: M 'inf' is not a number", "depth"),
    ("depth 1e999", "depth: M '1e999' is not a finite number", "depth"),
    ("depth 0x10", "depth: M '0x10' is not a number", "depth"),
    ("depth 1_0", "depth: M '1_0' is not a number", "depth"),
    ("depth -0.5", "depth: M -0.5 m outside 0..65.535 m", "depth"),
    ("depth 70", "depth: M 70 m outside 0..65.535 m", "depth"),
    ("heading", "heading: want 1 argument", "heading"),
    ("heading NaN", "heading: DEG 'nan' is not a number", "heading"),
    ("rotate", "rotate: want 1 argument", "rotate"),
    ("rotate 4000", "rotate: DEG 4000 deg outside -3276.8..3276.7 deg", "rotate"),
    ("accel 0.1", "accel: want 2 to 3 arguments, got 1", "accel"),
    ("accel 0.1 0 5 6", "accel: want 2 to 3 arguments, got 4", "accel"),
    ("accel x 0", "accel: X 'x' is not a number", "accel"),
    ("accel 0 4", "accel: Y 4 m/s^2 outside -3.2768..3.2767 m/s^2", "accel"),
    ("accel 0.1 0 0", "accel: SECONDS 0 must be above 0", "accel"),
    ("accel 0.1 0 -1", "accel: SECONDS -1 must be above 0", "accel"),
    ("accel 0.1 0 inf", "accel: SECONDS 'inf' is not a number", "accel"),
    ("accel 0.1 0 7000", "accel: SECONDS 7000 s outside 0..6553.5 s", "accel"),
    ("motor 5", "motor: want 2 arguments, got 1", "motor-state"),
    ("motor 5 broken", "motor: unknown state 'broken'", "motor-state"),
    ("motor 13 failed", "motor: N 13 outside 0..12", "motor-state"),
    ("motors", "motors: want at least one N=T", "motors"),
    ("motors 6", "motors: '6' is not N=T", "motors"),
    ("motors six=0.5", "motors: 'six=0.5' is not N=T", "motors"),
    ("motors 0=0.5", "motors: motor 0 not in 1..12", "motors"),
    ("motors 13=0.5", "motors: motor 13 not in 1..12", "motors"),
    ("motors 6=0.5 6=0.4", "motors: motor 6 given twice", "motors"),
    ("motors 6=", "motors: M6 throttle '' is not a number", "motors"),
    ("motors 6=nan", "motors: M6 throttle 'nan' is not a number", "motors"),
    ("motors 6=1.5", "motors: M6 throttle 1.5 outside -1..1", "motors"),
    ("motors all=0 all=0.1", "motors: motor all given twice", "motors"),
    ("motors all=-2", "motors: all throttle -2 outside -1..1", "motors"),
    ("mission", "mission: want 1 argument, got 0", "mission"),
    ("mission go", "mission: unknown mission 'go'; allowed: square, straight, crawl", "mission"),
    ("mission start", "mission start: want 1 argument, got 0", "mission"),
    ("mission start spiral", "mission start: unknown mission 'spiral'", "mission"),
    ("mission abort now", "mission abort: want 0 arguments, got 1", "mission-abort"),
    ("camera", "camera: want 1 argument, got 0", "camera"),
    ("camera zoom", "camera: unknown action 'zoom'; allowed: record, stop, still", "camera"),
]


@pytest.mark.parametrize(("text", "want", "syntax"), BAD, ids=[t or "<empty>" for t, *_ in BAD])
def test_bad_lines_raise_one_clear_line(text: str, want: str, syntax: str | None) -> None:
    with pytest.raises(ValueError) as info:
        parse_command_line(text)
    message = str(info.value)
    assert message.startswith(want), f"{text!r}: want {want!r}..., got {message!r}"
    assert "\n" not in message, f"want one line, got {message!r}"
    if syntax is not None:
        assert message.endswith(f"; syntax: {SYNTAX[syntax]}"), f"want the syntax, got {message!r}"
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


def test_describe_command_parses_back() -> None:
    for text, cmd in GOOD:
        assert parse_command_line(describe_command(cmd)) == cmd, (
            f"{text!r}: {describe_command(cmd)!r}"
        )


def test_status_line_unknown_values_and_failsafes() -> None:
    status = frames.Status(depth_m=None, heading_deg=None, mode=9, failsafes=0x8005, supply_v=None)
    want = "depth unknown heading unknown mode 9 failsafes leak,max_depth,0x8000 supply unknown"
    assert format_status(status) == want, f"want {want!r}, got {format_status(status)!r}"


@pytest.mark.parametrize(
    ("mode", "name"),
    [(0, "IDLE"), (1, "HOLD"), (2, "SURFACE"), (3, "DIRECT"), (4, "MISSION"), (5, "BLIND")],
)
def test_status_line_mode_names(mode: int, name: str) -> None:
    # 359.99 deg shows as 0.0 deg, as a compass would, not as 360.0.
    status = frames.Status(depth_m=0.0, heading_deg=359.99, mode=mode, failsafes=0, supply_v=11.0)
    want = f"depth 0.00 m heading 0.0 deg mode {name} failsafes none supply 11.0 V"
    assert format_status(status) == want, f"want {want!r}, got {format_status(status)!r}"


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
        (["--retries", "-1"], "--retries -1: want 0..15"),
        (["--retries", "16"], "--retries 16: want 0..15"),
        (["--range", "0"], "--range 0: want a positive number of metres"),
        (["--range", "nan"], "--range nan: want a positive number of metres"),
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
