"""The surface console against the simulator at wall-clock speed, through a real pty."""

from __future__ import annotations

import re
import signal
from pathlib import Path

import numpy as np

from hw_sim.runner import SURFACE_STATION_M
from zodiaq_fw.logs import read_telemetry

from .realtime import run_console, start_realtime_idle

RANGE_TOL_M = 0.3
"""Wall-clock ranges come from the simulated time of flight, not the loop's lag (1 ms = 1.5 m)."""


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
    # Each line's range against the true distance from the surface transducer to the robot's
    # over the run (it hardly moves: IDLE, then HOLD).
    ranges_m = [
        float(m) for m in re.findall(r"\| range (\d+\.\d) m \|", held.stdout + refused.stdout)
    ]
    assert len(ranges_m) == 2, f"want a range on both lines, got {held.stdout + refused.stdout!r}"
    rows = read_telemetry(tmp_path / "idle-seed1" / "telemetry.csv")
    robot_m = np.column_stack(
        [rows["true_x_m"], rows["true_y_m"], -np.asarray(rows["true_depth_m"])]
    )
    true_m = np.linalg.norm(robot_m - SURFACE_STATION_M, axis=1)
    lo_m, hi_m = float(true_m.min()), float(true_m.max())
    for got in ranges_m:
        assert lo_m - RANGE_TOL_M <= got <= hi_m + RANGE_TOL_M, (
            f"want the true {lo_m:.2f}..{hi_m:.2f} m within {RANGE_TOL_M} m, got {got} m"
        )
