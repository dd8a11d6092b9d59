"""systemd/zodiaq-fw.service: exposure <= 3.0, `systemd-analyze verify` clean, contract kept.

The systemd-analyze tests skip (with the reason) where the tool is missing. `verify` checks that
ExecStart's binary exists, and /opt/zodiaq/venv/bin/zodiaq-fw exists only on the robot, so it runs
with --root on a throwaway tree: this host's system units (for the default dependencies), a stub
executable at ExecStart's path and the unit byte for byte. verify exits 0 even for an unknown key
or a bad value (it only warns), so any output line naming the unit fails the test too;
test_verify_check_catches_a_broken_unit shows the check fails on such units.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from zodiaq_fw.config import load_config
from zodiaq_fw.notify import WATCHDOG_PING_S

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "systemd" / "zodiaq-fw.service"
INSTALL_SH = REPO / "systemd" / "install.sh"
PROTOTYPE_CONFIG = REPO / "config" / "zodiaq.yaml"
UNIT_NAME = UNIT.name
MAX_EXPOSURE = 3.0
# security --offline= and verify --root= came with systemd 250; the unit is written for 252
# (Raspberry Pi OS / Debian Bookworm).
MIN_SYSTEMD = 250
TIMEOUT_S = 10
SYSTEM_UNIT_DIRS = (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system"))


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        args,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        check=False,
        stdin=subprocess.DEVNULL,
    )


def _systemd_analyze() -> str:
    """The systemd-analyze to run, or skip the test saying why there is none."""
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip("systemd-analyze not found (systemd is not installed on this host)")
    first = _run(tool, "--version").stdout.splitlines()[:1]
    match = re.match(r"systemd (\d+)", first[0]) if first else None
    if match is None:
        pytest.skip(f"systemd-analyze --version says {first!r}, not 'systemd N'")
    if int(match.group(1)) < MIN_SYSTEMD:
        pytest.skip(f"systemd {match.group(1)}: security --offline and verify --root need >= 250")
    return tool


def _unit_settings(text: str) -> dict[str, list[str]]:
    """'Section.Key' -> values in order (a key may repeat); comments and blank lines dropped."""
    settings: dict[str, list[str]] = {}
    section = ""
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        settings.setdefault(f"{section}.{key}", []).append(value)
    return settings


def _verify_problems(tool: str, unit_text: str, root: Path, executable: bool = True) -> list[str]:
    """What `systemd-analyze verify` says against unit_text in a fresh root ([] = clean)."""
    unit_dir = next((d for d in SYSTEM_UNIT_DIRS if (d / "sysinit.target").exists()), None)
    if unit_dir is None:
        pytest.skip(f"no system unit directory with sysinit.target in {SYSTEM_UNIT_DIRS}")
    shutil.copytree(unit_dir, root / "usr/lib/systemd/system", symlinks=True)
    exec_start = _unit_settings(unit_text)["Service.ExecStart"][-1].split()[0]
    if executable:
        stub = root / exec_start.lstrip("/")
        stub.parent.mkdir(parents=True)
        stub.write_text("#!/bin/sh\nexit 0\n")
        stub.chmod(0o755)
    (root / "etc/systemd/system").mkdir(parents=True)
    (root / "etc/systemd/system" / UNIT_NAME).write_text(unit_text)
    result = _run(tool, "verify", f"--root={root}", UNIT_NAME)
    lines = (result.stdout + result.stderr).splitlines()
    problems = [line for line in lines if UNIT_NAME in line]
    if result.returncode != 0:
        problems.append(f"exit status {result.returncode}: {lines}")
    return problems


def test_security_exposure_is_at_most_3() -> None:
    tool = _systemd_analyze()
    result = _run(tool, "--no-pager", "security", "--offline=yes", str(UNIT))
    assert result.returncode == 0, f"want exit 0, got {result.returncode}: {result.stderr}"
    warnings = [line for line in result.stderr.splitlines() if UNIT_NAME in line]
    assert not warnings, f"want no warnings about the unit, got {warnings}"
    last = result.stdout.strip().splitlines()[-1]
    match = re.search(rf"Overall exposure level for {re.escape(UNIT_NAME)}: (\d+(?:\.\d+)?)", last)
    assert match, f"want the last line to give the exposure level, got {last!r}"
    exposed = [line for line in result.stdout.splitlines() if line.startswith("✗")]
    assert float(match.group(1)) <= MAX_EXPOSURE, (
        f"want exposure <= {MAX_EXPOSURE}, got {match.group(1)}; exposed:\n" + "\n".join(exposed)
    )


def test_verify_finds_nothing(tmp_path: Path) -> None:
    tool = _systemd_analyze()
    problems = _verify_problems(tool, UNIT.read_text(), tmp_path)
    assert problems == [], f"want verify clean, got {problems}"


@pytest.mark.parametrize(
    ("what", "old", "new", "executable"),
    [
        ("unknown key", "\nProtectSystem=strict\n", "\nProtectSystm=strict\n", True),
        ("bad value", "\nProtectSystem=strict\n", "\nProtectSystem=strikt\n", True),
        ("bad device", "\nDeviceAllow=char-i2c rw\n", "\nDeviceAllow=chr-i2c rw\n", True),
        ("no ExecStart binary", "", "", False),
    ],
)
def test_verify_check_catches_a_broken_unit(
    tmp_path: Path, what: str, old: str, new: str, executable: bool
) -> None:
    tool = _systemd_analyze()
    text = UNIT.read_text()
    assert old in text, f"{what}: want {old!r} in the unit to break it"
    problems = _verify_problems(tool, text.replace(old, new), tmp_path, executable)
    assert problems, f"{what}: want verify to object, got nothing"


def test_unit_keeps_the_daemon_contract() -> None:
    s = _unit_settings(UNIT.read_text())
    want = {
        "Service.Type": ["notify"],
        "Service.NotifyAccess": ["main"],
        "Service.WatchdogSec": ["2"],
        "Service.Restart": ["always"],
        "Service.RestartSec": ["2"],
        "Service.RestartPreventExitStatus": ["2"],
        "Service.KillSignal": ["SIGTERM"],
        "Service.User": ["zodiaq"],
        "Service.Group": ["zodiaq"],
        "Service.SupplementaryGroups": ["i2c dialout video"],
        "Service.ExecStart": [
            "/opt/zodiaq/venv/bin/zodiaq-fw run --config /etc/zodiaq/zodiaq.yaml"
        ],
        "Service.LogsDirectory": ["zodiaq"],
        "Service.StateDirectory": ["zodiaq"],
        "Service.ConfigurationDirectory": ["zodiaq"],
        "Install.WantedBy": ["multi-user.target"],
    }
    got = {key: s.get(key) for key in want}
    assert got == want, f"want {want}, got {got}"
    # systemd asks for a watchdog ping at least every WatchdogSec/2.
    assert WATCHDOG_PING_S <= float(s["Service.WatchdogSec"][0]) / 2


def test_install_sh_makes_what_the_unit_needs() -> None:
    s = _unit_settings(UNIT.read_text())
    script = INSTALL_SH.read_text()
    groups = s["Service.SupplementaryGroups"][0].split()
    assert f"for group in {' '.join(groups)}; do" in script, f"want install.sh to handle {groups}"
    assert 'groupadd --system "$group"' in script, "want install.sh to create a missing group"
    assert "useradd --system" in script and s["Service.User"][0] in script
    # The directories install.sh makes 0750 are the unit's; systemd keeps the same mode.
    made = re.search(r"install -d -m (0\d{3}) -o zodiaq -g zodiaq (.+)", script)
    assert made, "want install.sh to make the directories with install -d"
    mode, dirs = made.group(1), made.group(2).split()
    assert dirs == ['"$CONF"', "/var/lib/zodiaq", "/var/log/zodiaq"], dirs
    for kind in ("Logs", "State", "Configuration"):
        assert s[f"Service.{kind}DirectoryMode"] == [mode], f"{kind}DirectoryMode: want {mode}"
    assert f"/etc/systemd/system/{UNIT_NAME}" in script


def test_sandbox_lets_the_shipped_config_work() -> None:
    s = _unit_settings(UNIT.read_text())
    cfg = load_config(PROTOTYPE_CONFIG)
    writable = [f"/var/lib/{d}" for d in s["Service.StateDirectory"]] + [
        f"/var/log/{d}" for d in s["Service.LogsDirectory"]
    ]
    readable = [f"/etc/{d}" for d in s["Service.ConfigurationDirectory"]]
    paths = (cfg.sensors.depth.zero_file, cfg.link.sequence_file, cfg.logging.dir)
    for path in (*paths, cfg.camera.media_dir):
        assert any(path == d or path.startswith(d + "/") for d in writable), (
            f"{path}: want it in a writable directory {writable} (ProtectSystem=strict)"
        )
    assert any(cfg.link.key_file.startswith(d + "/") for d in readable), cfg.link.key_file
    assert s["Service.DevicePolicy"] == ["closed"]
    allowed = set(s["Service.DeviceAllow"])
    for device in (f"/dev/i2c-{cfg.sensors.i2c_bus}", cfg.link.serial_port):
        match = re.fullmatch(r"/dev/(i2c)-\d+|/dev/(tty[A-Z]+)\d+", device)
        assert match, f"{device}: want /dev/i2c-N or /dev/ttyXXXN"
        assert f"char-{match.group(1) or match.group(2)} rw" in allowed, (
            f"{device}: want its class allowed, got DeviceAllow={sorted(allowed)}"
        )
    for camera in ("video4linux", "media", "dma_heap"):  # picamera2's libcamera nodes
        assert f"char-{camera} rw" in allowed, f"want char-{camera} allowed for the camera"
