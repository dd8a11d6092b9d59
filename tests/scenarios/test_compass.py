"""Compass calibration in the pool: one slow turn fits the hard iron the firmware never knew.

compass-square: 10 uT of hard iron in the plant; calibrate, face north, fly the square. The same
run without the calibrate line is the "before". Heading errors are the plant's TRUE heading
against the firmware's setpoint, recomputed from the telemetry CSV.
"""

from __future__ import annotations

import dataclasses
import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import Scenario, TimedSignal, load_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.link.commands import CalibrateCommand
from zodiaq_fw.logs import read_telemetry

SEEDS = (1, 2, 3, 4, 5)
SQUARE_S = (120.0, 280.0)  # the square's legs in compass-square


def without_calibration(scn: Scenario) -> Scenario:
    kept = tuple(c for c in scn.commands if not isinstance(c.command, CalibrateCommand))
    assert len(kept) == len(scn.commands) - 1
    return dataclasses.replace(scn, name=f"{scn.name}-uncalibrated", commands=kept)


@cache
def summary(calibrated: bool, seed: int) -> dict:
    scn = load_scenario("compass-square")
    scn = scn if calibrated else without_calibration(scn)
    return run_scenario(scn, seed=seed, log_dir=RUNS_DIR)


def square_heading_err_deg(s: dict) -> float:
    """Largest |true heading - setpoint| over the square's legs, from the CSV alone."""
    log = read_telemetry(s["log"])
    mission_s = log["t_s"] - (log["t_s"][-1] - s["sim_s"])  # the CSV has the loop's clock
    legs = (mission_s >= SQUARE_S[0]) & (mission_s < SQUARE_S[1])
    err = (log["true_heading_deg"][legs] - log["heading_sp_deg"][legs] + 180.0) % 360.0 - 180.0
    return float(np.max(np.abs(err)))


def compass_events(run_dir: Path) -> list[dict]:
    events = [json.loads(line) for line in (run_dir / "events.jsonl").open()]
    return [e for e in events if e["kind"] == "compass"]


@pytest.mark.parametrize("seed", SEEDS)
def test_calibration_brings_the_square_s_heading_within_5_deg(seed: int) -> None:
    before, after = summary(False, seed), summary(True, seed)
    err_before, err_after = square_heading_err_deg(before), square_heading_err_deg(after)
    assert err_before > 10.0, err_before
    assert err_after <= 5.0, err_after
    assert after["heading_err_max_deg"] == pytest.approx(err_after, abs=0.05)  # summary == CSV
    assert after["depth_err_max_m"] <= 0.02 and after["failsafes"] == []


def test_the_fit_is_the_plant_s_hard_iron_and_a_restart_loads_it(tmp_path: Path) -> None:
    # Killed after the calibration, started again as systemd would: the new daemon loads the
    # saved fit (and, having died in a dive, surfaces: the heading stays true on the way).
    scn = load_scenario("compass-square")
    scn = dataclasses.replace(scn, signals=(TimedSignal(150.0, "KILL"),), duration_s=200.0)
    s = run_scenario(scn, seed=1, log_dir=tmp_path)
    run_dir, restarted = Path(s["log"]).parent, Path(s["log"]).parent / "restart-1"
    (calibrated,) = compass_events(run_dir)
    (loaded,) = compass_events(restarted)
    assert calibrated["msg"].startswith("compass calibrated"), calibrated
    assert calibrated["hard_iron_ut"][:2] == pytest.approx([6.0, -8.0], abs=0.2), calibrated
    assert loaded["msg"].startswith("compass calibration loaded"), loaded
    saved = json.loads((run_dir / "state" / "compass.json").read_text())
    assert saved["hard_iron_ut"] == pytest.approx(calibrated["hard_iron_ut"], abs=1e-3)
    log = read_telemetry(restarted / "telemetry.csv")
    after = log["t_s"] > 160.0
    err = (log["true_heading_deg"][after] - log["heading_deg"][after] + 180.0) % 360.0 - 180.0
    assert np.nanmax(np.abs(err)) < 2.0, "the restarted daemon's compass reads true"
