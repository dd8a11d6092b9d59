"""The surface console against the simulator at wall-clock speed, through a real pty."""

from __future__ import annotations

import signal
from pathlib import Path

from .realtime import run_console, start_realtime_idle


def test_console_commands_the_simulated_robot_over_a_pty(tmp_path: Path) -> None:
    sim, options = start_realtime_idle(tmp_path)
    try:
        assert "--port" in options, options
        held = run_console(options, "hold")
        assert held.returncode == 0 and ": executed |" in held.stdout, held.stdout + held.stderr
        assert "mode HOLD" in held.stdout, held.stdout
        refused = run_console(options, "depth", "9")
        assert refused.returncode == 1, refused.stdout + refused.stderr
        assert "refused (NAK OUT_OF_RANGE)" in refused.stdout, refused.stdout
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.communicate(timeout=30)
    assert sim.returncode == 0
