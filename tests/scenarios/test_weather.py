"""The weather: the day's air pressure, its drift, and the zero the firmware takes on deck."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hw_sim.plant import G_MPS2
from hw_sim.runner import run_scenario
from hw_sim.scenario import load_scenario
from zodiaq_fw.logs import read_telemetry


def test_an_hour_under_a_rising_barometer_stays_within_the_drift(tmp_path: Path) -> None:
    s = run_scenario(load_scenario("weather-dive"), seed=1, log_dir=tmp_path)
    weather = s["weather"]
    assert weather["drift_hpa_per_h"] == 1.5, weather
    drift_m = 150.0 / (997.0 * G_MPS2)
    assert weather["drift_m"] == pytest.approx(drift_m, abs=1e-4), weather
    assert s["depth_err_max_m"] <= drift_m + 0.005, (s["depth_err_max_m"], weather)
    assert s["failsafes"] == [], s["failsafes"]
    # From the CSV: the firmware's depth reads the rising air as water, so over the last minute
    # the robot sits shallower than its setpoint by about the drift.
    log = read_telemetry(s["log"])
    last = log["t_s"] > log["t_s"][-1] - 60.0
    shallow_m = float(np.nanmean(log["depth_sp_m"][last] - log["true_depth_m"][last]))
    assert shallow_m == pytest.approx(drift_m, abs=0.003), shallow_m


def test_the_firmware_zeroes_on_deck_on_the_day_s_air(tmp_path: Path) -> None:
    pressures = []
    for seed in (1, 2, 3):
        s = run_scenario(load_scenario("depth-step"), seed=seed, log_dir=tmp_path)
        air_pa = s["weather"]["air_pressure_hpa"] * 100.0
        assert 99_000.0 <= air_pa <= 103_500.0, s["weather"]
        run_dir = Path(s["log"]).parent
        deck = [json.loads(line) for line in (run_dir / "deck" / "events.jsonl").open()]
        zeroed = [e["msg"] for e in deck if e["kind"] == "zero"]
        assert len(zeroed) == 1 and zeroed[0].startswith("depth zeroed at "), zeroed
        zero_pa = float(zeroed[0].split()[3])
        assert zero_pa == pytest.approx(air_pa, abs=5.0), (zero_pa, air_pa)  # its own reading
        events = [json.loads(line) for line in (run_dir / "events.jsonl").open()]
        kept = [e["msg"] for e in events if e["kind"] == "zero"]
        assert kept and "kept the saved zero" in kept[0], kept
        assert s["depth_err_max_m"] <= 0.01 + s["weather"]["drift_m"], s["depth_err_max_m"]
        pressures.append(air_pa)
    assert len(set(pressures)) == 3, "each seed its own day"
