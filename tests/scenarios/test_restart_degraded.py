"""Killed mid-dive, started again with a part dead: the new daemon starts without it and surfaces.

The daemon is killed at 1.8 m (as a crash or the watchdog would) and a part fails in the 2 s before
systemd starts it again. A start that insisted on every part would exit with code 1, and again at
every restart, leaving the robot at depth with its motors stopped. With the dive marker present it
runs without the part instead: the part is lost from the first tick (its failsafe fires), and the
unclean restart surfaces, blind when the dead part leaves no depth or heading estimate.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

import hw_sim
from hw_sim.runner import run_scenario
from hw_sim.scenario import parse_scenario
from zodiaq_fw.logs import read_telemetry

NAME = "failsafe-restart-part-dead"
SCENARIOS = Path(hw_sim.__file__).parent / "scenarios"
SURFACED_M = 0.15  # the summary's surfaced_at_s depth
# part -> the failsafes the restarted daemon fires (the unclean restart's, and the part's own)
WANT = {
    "ms5837": {"unclean_restart", "depth_sensor_lost"},
    "bno055": {"unclean_restart", "imu_lost"},
    "sht31": {"unclean_restart", "hull_sensor_lost"},
    "hat1": {"unclean_restart", "motor_hat_lost"},
    "modem": {"unclean_restart"},
}


def _run(device: str, preset: str | None, tmp_path: Path) -> dict[str, Any]:
    """The shipped scenario (its MS5837 dies between the kill and the restart), or the same with
    another part dying; preset: the plant's (as_built: a robot that is not the firmware's model)."""
    text = (SCENARIOS / f"{NAME}.yaml").read_text()
    assert text.count("device: ms5837") == 1
    name = f"{NAME}-{device}-{preset}"
    data = yaml.safe_load(text.replace("device: ms5837", f"device: {device}"))
    data["name"] = name
    if preset is not None:
        data["plant"] = {"preset": preset}
    return run_scenario(parse_scenario(data, name), seed=1, log_dir=tmp_path)


@pytest.mark.parametrize("preset", [None, "as_built"])
@pytest.mark.parametrize("device", list(WANT))
def test_a_restart_mid_dive_with_a_dead_part_starts_without_it_and_surfaces(
    device: str, preset: str | None, tmp_path: Path
) -> None:
    s = _run(device, preset, tmp_path)
    assert s["restarts"] == 1, f"want one restart (no failed starts), got {s['restarts']}"
    restarted = Path(s["log"]).parent / "restart-1"
    events = [json.loads(x) for x in (restarted / "events.jsonl").open()]
    fired = {e["failsafe"] for e in events if e["kind"] == "failsafe"}
    assert fired >= WANT[device], f"want {WANT[device]} fired, got {fired}"
    started = [e["msg"] for e in events if "started without it" in e["msg"]]
    if device != "modem":  # the modem's driver opens it later; nothing fails at the start
        assert started, f"want the start without {device} logged, got {events}"
    log = read_telemetry(restarted / "telemetry.csv")
    assert log["true_depth_m"][0] > 1.5, "the restart is at depth"
    up = np.nonzero(log["true_depth_m"] <= SURFACED_M)[0]
    assert up.size, f"want the robot surfaced, deepest at the end {log['true_depth_m'][-1]:.2f} m"
    assert log["t_s"][up[0]] - log["t_s"][0] <= 120.0, "want it up within the blind ascent's 120 s"
