"""Bad input never ends in a traceback: one clear line and a non-zero exit, or a safe stop."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from hw_sim import cli as sim_cli
from hw_sim.runner import SimRunError, run_scenario
from hw_sim.scenario import load_scenario
from hw_sim.world import SimWorld
from zodiaq_fw import cli as fw_cli
from zodiaq_fw.command_link import CommandLink
from zodiaq_fw.config import load_config
from zodiaq_fw.daemon import Daemon
from zodiaq_fw.errors import DeviceNotFoundError

from .realtime import start_realtime_idle

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "zodiaq.yaml"


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from zodiaq_fw.cli import main; sys.exit(main())",
            *args,
        ],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=60,
    )


def sim(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "import sys; from hw_sim.cli import main; sys.exit(main())", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )


def one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, f"want one line, got {lines}"
    assert "Traceback" not in text
    return lines[0]


def after_brake(text: str) -> str:
    """stderr of `zodiaq-fw run` without the start-up brake's log lines, which must come first."""
    lines = text.strip().splitlines()
    ours = [i for i, line in enumerate(lines) if " zodiaq_fw.brake: " in line]
    assert ours and ours == list(range(len(ours))), f"want the brake's lines first, got {lines}"
    return "\n".join(lines[len(ours) :])


def in_process(
    main: Callable[[list[str]], int], capsys: pytest.CaptureFixture[str], *args: str
) -> tuple[int, str]:
    """(exit code, the one line on stderr) of a CLI entry point called in this process."""
    try:
        code = main(list(args))
    except SystemExit as exit_:  # argparse exits on a usage error
        assert isinstance(exit_.code, int), exit_.code
        code = exit_.code
    out, err = capsys.readouterr()
    assert out == "", f"want nothing on stdout, got {out!r}"
    return code, one_line(err)


def write_config(tmp_path: Path, key_mode: int = 0o600, **link: str) -> Path:
    data = yaml.safe_load(CONFIG.read_text())
    key = tmp_path / "link.key"
    key.write_text("ab" * 32 + "\n")
    key.chmod(key_mode)
    data["link"].update(key_file=str(key), sequence_file=str(tmp_path / "robot.seq"), **link)
    data["logging"]["dir"] = str(tmp_path / "logs")
    path = tmp_path / "zodiaq.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_run_refuses_a_broken_config_with_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(CONFIG.read_text().replace("cap: 0.8", "cap: 1.5"))
    result = cli("run", "--config", str(bad))
    assert result.returncode == 2
    assert "motors.cap" in one_line(after_brake(result.stderr)) and "1.5" in result.stderr


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604])
def test_run_refuses_a_key_others_can_read(tmp_path: Path, mode: int) -> None:
    result = cli("run", "--config", str(write_config(tmp_path, key_mode=mode)))
    assert result.returncode == 2
    assert "link.key" in one_line(after_brake(result.stderr)) and "chmod 600" in result.stderr


def test_run_refuses_a_missing_key(tmp_path: Path) -> None:
    config = write_config(tmp_path)
    (tmp_path / "link.key").unlink()
    result = cli("run", "--config", str(config))
    assert result.returncode == 2 and "missing" in one_line(after_brake(result.stderr))


def test_run_off_the_robot_names_the_missing_bus(tmp_path: Path) -> None:
    if Path("/dev/i2c-1").exists():
        pytest.skip("this machine has an I2C bus")
    result = cli("run", "--config", str(write_config(tmp_path)))
    assert result.returncode == 1 and "/dev/i2c-1" in one_line(after_brake(result.stderr))


def test_daemon_names_a_wrong_serial_device(tmp_path: Path) -> None:
    def wrong_port(world: SimWorld) -> None:
        world.modem_port_override = "/dev/ttyNOPE0"

    with pytest.raises(SimRunError, match=r"Nanomodem: serial device /dev/ttyNOPE0 does not exist"):
        run_scenario(load_scenario("square"), log_dir=tmp_path, prepare_world=wrong_port)


def test_sim_refuses_a_bad_scenario_with_one_line(tmp_path: Path) -> None:
    scn = tmp_path / "bad.yaml"
    scn.write_text("name: x\nduration_s: 10\ncommands:\n  - {at_s: 0, cmd: dive}\n")
    result = sim(str(scn), "--quiet", cwd=tmp_path)
    assert result.returncode == 2 and "commands[0].cmd" in one_line(result.stderr)
    result = sim("no-such-scenario", "--quiet", cwd=tmp_path)
    assert result.returncode == 2 and "shipped:" in one_line(result.stderr)


def test_sigterm_stops_the_motors_then_flushes_the_log(tmp_path: Path) -> None:
    proc, _ = start_realtime_idle(tmp_path)
    time.sleep(1.0)  # a second of wall-clock flight: some ticks in the log
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    events = [
        json.loads(x) for x in (tmp_path / "idle-seed1" / "events.jsonl").read_text().splitlines()
    ]
    kinds = [e["kind"] for e in events]
    assert kinds[-2:] == ["motors", "stop"], f"want motors stopped, then stop; got {kinds}"
    assert "SIGTERM" in events[-1]["msg"]
    rows = (tmp_path / "idle-seed1" / "telemetry.csv").read_text().splitlines()
    assert len(rows) - 1 >= summary["ticks"] > 0, "every tick's row reached the file"
    assert os.path.exists(summary["log"])


def test_a_full_card_loses_telemetry_rows_not_the_dive(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The card fills for ten flushes (the file thread's writes fail with ENOSPC): the robot keeps
    holding, the fault is logged once and its end once, and the rows before and after are whole."""
    import errno

    from zodiaq_fw.logs import TelemetryLog, read_telemetry

    flushes = {"n": 0}
    append = TelemetryLog.append_rows

    def filling(self: TelemetryLog, data: bytes) -> None:
        flushes["n"] += 1
        if 20 <= flushes["n"] < 30:
            raise OSError(errno.ENOSPC, "No space left on device")
        append(self, data)

    monkeypatch.setattr(TelemetryLog, "append_rows", filling)
    scn = tmp_path / "full-card.yaml"
    scn.write_text(
        "name: full-card\nduration_s: 60\nstart: {depth_m: 1.0, heading_deg: 0}\n"
        "commands:\n  - {at_s: 0, cmd: hold}\n"
    )
    s = run_scenario(load_scenario(str(scn)), log_dir=tmp_path)
    events = [
        json.loads(x)
        for x in (tmp_path / "full-card-seed1" / "events.jsonl").read_text().splitlines()
    ]
    about = [e for e in events if e.get("part") == "telemetry"]
    assert [e["kind"] for e in about] == ["fault", "recovered"], f"got {about}"
    assert "No space left" in about[0]["msg"]
    log = read_telemetry(s["log"])
    t = np.asarray(log["t_s"])
    gaps = np.diff(t)[np.diff(t) > 0.5]
    assert len(gaps) == 1 and 9.0 < gaps[0] < 11.0, f"want one gap of ~10 s, got {gaps}"
    assert s["failsafes"] == [] and s["depth_err_max_m"] < 0.03, f"got {s}"


def test_summary_of_a_run_stopped_before_its_first_tick(tmp_path: Path) -> None:
    from hw_sim.summary import Records, summarize

    empty = Records(*(np.array([]) for _ in Records.__dataclass_fields__))
    s = summarize(empty, load_scenario("square"), 1, 0.1, 0, [], "x.csv", 0.05)
    assert s["ticks"] == 0 and s["displacement_m"] == [0.0, 0.0] and s["depth_err_max_m"] is None


@pytest.mark.parametrize(("zeroed", "want_offset_m"), [(True, 0.0), (False, -0.1355)])
def test_start_under_water_never_zeroes_at_the_current_depth(
    tmp_path: Path, zeroed: bool, want_offset_m: float
) -> None:
    """Air at 1000 hPa today: with the zero taken on deck depth is right; without one the daemon
    assumes 1013.25 hPa (about 13.5 cm off) rather than calling 1 m of water zero."""
    from zodiaq_fw.logs import read_telemetry

    scn = tmp_path / "wet-start.yaml"
    scn.write_text(
        f"""
name: wet-start
duration_s: 20
zeroed_on_deck: {str(zeroed).lower()}
start: {{depth_m: 1.0, heading_deg: 0}}
plant: {{surface_pressure_pa: 100000}}
commands:
  - {{at_s: 0, cmd: hold}}
"""
    )
    s = run_scenario(load_scenario(str(scn)), log_dir=tmp_path)
    log = read_telemetry(s["log"])
    offset = np.nanmean(log["depth_m"][-100:] - log["true_depth_m"][-100:])
    assert offset == pytest.approx(want_offset_m, abs=0.005), f"want {want_offset_m}, got {offset}"
    events = (tmp_path / "wet-start-seed1" / "events.jsonl").read_text()
    assert ("assuming 101325 Pa" in events) is not zeroed


# --------------------------------------------------------- deeply nested YAML (RecursionError)
NESTED = {"lists": "[" * 10_000, "mappings": "{a: " * 5_000}


@pytest.mark.parametrize("nesting", list(NESTED))
@pytest.mark.parametrize("command", ["check-config", "run"])
def test_deeply_nested_config_is_one_line_and_exit_2(
    tmp_path: Path, command: str, nesting: str
) -> None:
    """A RecursionError used to exit 1, which systemd restarts in a loop."""
    bad = tmp_path / "nested.yaml"
    bad.write_text(NESTED[nesting])
    result = (
        cli(command, str(bad)) if command == "check-config" else cli("run", "--config", str(bad))
    )
    assert result.returncode == 2, result.stderr
    line = one_line(result.stderr if command == "check-config" else after_brake(result.stderr))
    assert f"{bad}: invalid YAML: lists or mappings nested too deeply to read" in line, line


@pytest.mark.parametrize("nesting", list(NESTED))
def test_deeply_nested_scenario_is_one_line(tmp_path: Path, nesting: str) -> None:
    scn = tmp_path / "nested.yaml"
    scn.write_text(NESTED[nesting])
    result = sim(str(scn), "--quiet", cwd=tmp_path)
    assert result.returncode == 2
    assert "nested too deeply" in one_line(result.stderr)


# ----------------------------------------------------------------------- zodiaq-sim: bad input
def test_sim_refuses_a_binary_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scn = tmp_path / "photo.yaml"
    scn.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    code, line = in_process(sim_cli.main, capsys, str(scn), "--quiet")
    assert (code, line) == (2, f"zodiaq-sim: error: {scn}: not UTF-8 text: byte 0")


@pytest.mark.parametrize(
    ("seed", "want"),
    [("-1", "want 0..4294967295, got -1"), ("x", "want a whole number, got 'x'")],
    ids=["negative", "word"],
)
def test_sim_refuses_a_bad_seed(capsys: pytest.CaptureFixture[str], seed: str, want: str) -> None:
    code, line = in_process(sim_cli.main, capsys, "square", "--seed", seed)
    assert code == 2 and line == f"zodiaq-sim: error: argument --seed: {want} (see --help)", line


@pytest.mark.parametrize("option", ["--log-dir", "--summary"])
def test_sim_refuses_an_unwritable_output_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str
) -> None:
    """As root nothing is read-only, so the path goes through a regular file instead."""
    (tmp_path / "file").write_text("")
    bad = tmp_path / "file" / "sub" / ("out.json" if option == "--summary" else "")
    logs = tmp_path / "logs"
    args = ["--log-dir", str(logs)] if option == "--summary" else []
    code, line = in_process(sim_cli.main, capsys, "idle", "--quiet", *args, option, str(bad))
    assert code == 2 and line.startswith(f"zodiaq-sim: error: {option} {bad}"), line
    assert "Not a directory" in line, line
    assert not (logs / "idle-seed1").exists(), "want it refused before the run starts"


@pytest.mark.parametrize(
    ("command", "want"),
    [
        (
            "{at_s: 0, cmd: motors, throttles: {6: 1.5}}",
            "commands[0].throttles.6: 1.5 is beyond the robot's limits (it would answer NAK "
            "OUT_OF_RANGE); allowed: -0.8..0.8 (motors.cap)",
        ),
        (
            "{at_s: 0, cmd: rotate, delta_deg: 1e9}",
            "commands[0].delta_deg: 1e+09 is beyond the robot's limits",
        ),
        (
            "{at_s: 0, cmd: depth, depth_m: 1.0e300}",
            "commands[0].depth_m: 1e+300 is beyond the robot's limits",
        ),
        ("{at_s: 0, cmd: depth, depth_m: 3}", "allowed: 0..2.5 m (safety.max_depth_m)"),
        ("{at_s: 0, cmd: accel, x_mps2: 3.3e3, y_mps2: 0}", "commands[0].x_mps2: (3300, 0) is"),
        (
            "{at_s: 0, cmd: accel, x_mps2: 1e-3, y_mps2: 0, duration_s: 1e4}",
            "commands[0].duration_s: 10000 is beyond the robot's limits",
        ),
        ("{at_s: 61, cmd: hold}", "commands[0].at_s: must be <= 60 (duration_s), got 61"),
    ],
    ids=["throttle", "rotate", "depth-1e300", "depth", "accel", "accel-duration", "late"],
)
def test_sim_refuses_what_the_robot_would_refuse_at_load_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, want: str
) -> None:
    scn = tmp_path / "bad.yaml"
    scn.write_text(f"name: bad\nduration_s: 60\ncommands:\n  - {command}\n")
    logs = tmp_path / "logs"
    code, line = in_process(sim_cli.main, capsys, str(scn), "--quiet", "--log-dir", str(logs))
    assert code == 2 and line.startswith(f"zodiaq-sim: error: {scn}: "), line
    assert want in line, f"want {want!r} in {line!r}"
    assert not (logs / "bad-seed1").exists(), "want it refused before the run, not after"


def test_sim_refuses_an_event_after_the_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scn = tmp_path / "late.yaml"
    scn.write_text(
        "name: late\nduration_s: 60\ncommands: []\nevents:\n"
        "  - {at_s: 90, push_n: [0, 0, -0.5], duration_s: 3}\n"
    )
    code, line = in_process(sim_cli.main, capsys, str(scn), "--quiet")
    assert (code, line) == (
        2,
        f"zodiaq-sim: error: {scn}: events[0].at_s: must be <= 60 (duration_s), got 90",
    )


def test_sim_refuses_a_name_that_is_a_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scn = tmp_path / "escape.yaml"
    scn.write_text("name: ../../x\nduration_s: 10\ncommands: []\n")
    logs = tmp_path / "a" / "b"
    code, line = in_process(sim_cli.main, capsys, str(scn), "--quiet", "--log-dir", str(logs))
    assert code == 2 and f"{scn}: name: expected a plain file name" in line, line
    assert not (tmp_path / "x-seed1").exists()


def test_sim_reads_exponents_as_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """YAML 1.1 alone reads 1.0e300 as a string; the firmware's loader reads it as a number."""
    scn = tmp_path / "huge.yaml"
    scn.write_text("name: huge\nduration_s: 1.0e300\ncommands: []\n")
    code, line = in_process(sim_cli.main, capsys, str(scn), "--quiet")
    assert (code, line) == (
        2,
        f"zodiaq-sim: error: {scn}: duration_s: must be <= 86400, got 1e+300",
    )


def test_sim_checks_the_scenario_config_like_the_firmware(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scn = tmp_path / "long.yaml"
    scn.write_text(
        "name: long\nduration_s: 10\ncommands: []\nconfig: {safety: {endurance_s: 9000}}\n"
    )
    code, line = in_process(sim_cli.main, capsys, str(scn), "--quiet")
    assert code == 2
    assert line.startswith(
        f"zodiaq-sim: error: {scn}: config.safety.endurance_hard_s: not longer than "
        "safety.endurance_s: got 3600.0"
    ), line


def test_sim_refuses_a_broken_firmware_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(CONFIG.read_text().replace("omega_max_radps: 13.614", "omega_max_radps: 1e308"))
    code, line = in_process(sim_cli.main, capsys, "square", "--quiet", "--config", str(bad))
    assert code == 2 and f"{bad}: motors.omega_max_radps: out of range: got 1e+308" in line, line


# ------------------------------------------------------------------ zodiaq-fw: bad config values
@pytest.mark.parametrize(
    ("changes", "want"),
    [
        (
            {"omega_max_radps: 13.614": "omega_max_radps: 1e308"},
            "motors.omega_max_radps: out of range: got 1e+308; allowed: 0 < omega_max_radps "
            "<= 1000",
        ),
        (
            {"k_f_nspr: 3.313e-3": "k_f_nspr: 1e300"},
            "motors.k_f_nspr: out of range: got 1e+300; allowed: 0 < k_f_nspr <= 1",
        ),
        (
            {
                "rate_hz: 20.0               # Hz\n": "rate_hz: 5.0\n",  # the IMU
                "sensor_timeout_s: 1.0": "sensor_timeout_s: 0.1",
            },
            "control.sensor_timeout_s: not longer than the period of sensors.imu.rate_hz: "
            "got 0.1; allowed: more than 1 / sensors.imu.rate_hz = 0.2 s",
        ),
    ],
    ids=["omega", "k_f", "sensor-timeout"],
)
@pytest.mark.parametrize("command", ["check-config", "run"])
def test_fw_refuses_absurd_values_with_exit_2(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    command: str,
    changes: dict[str, str],
    want: str,
) -> None:
    text = CONFIG.read_text()
    for old, new in changes.items():
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    args = [command, str(bad)] if command == "check-config" else [command, "--config", str(bad)]
    code, line = in_process(fw_cli.main, capsys, *args)
    prefix = "" if command == "check-config" else "zodiaq-fw: "
    assert code == 2 and line.startswith(f"{prefix}{bad}: {want}"), line


def test_run_refuses_an_unwritable_log_dir_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before any hardware is touched, so off the robot too (no I2C bus here)."""
    config = write_config(tmp_path)
    (tmp_path / "file").write_text("")
    data = yaml.safe_load(config.read_text())
    data["logging"]["dir"] = str(tmp_path / "file" / "logs")
    config.write_text(yaml.safe_dump(data))
    code, line = in_process(fw_cli.main, capsys, "run", "--config", str(config))
    assert code == 2
    assert line == (
        f"zodiaq-fw: {config}: logging.dir: cannot write run logs in {tmp_path / 'file' / 'logs'}"
        ": Not a directory"
    ), line


def test_fw_usage_error_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    code, line = in_process(fw_cli.main, capsys, "run", "--bogus")
    assert code == 2 and line == "zodiaq-fw: error: unrecognized arguments: --bogus (see --help)"


def test_a_start_mid_dive_takes_a_missing_serial_device_and_the_driver_waits_for_it(
    tmp_path: Path,
) -> None:
    """On deck a missing modem stops the start (above); mid-dive (the dive marker present) the
    link is built anyway, and the driver opens the device once it is there."""
    daemon = Daemon.__new__(Daemon)  # only what building the link touches
    daemon.cfg = load_config(write_config(tmp_path))
    daemon.platform = SimpleNamespace(
        modem_port="/dev/ttyNOPE0", file_worker=SimpleNamespace(call=None)
    )  # type: ignore[assignment]
    daemon._unclean_start = False
    with pytest.raises(DeviceNotFoundError, match="/dev/ttyNOPE0 does not exist"):
        daemon._build_link()
    daemon._unclean_start = True
    assert isinstance(daemon._build_link(), CommandLink)
