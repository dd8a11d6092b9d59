"""The I2C budget on the timed bus (hw_sim/bus_worker.py): 50 Hz control fits, the old traffic
did not.

At 50 Hz (control.rate_hz from the scenario's config:) square, depth-step and heading-step keep
their bars with the bus at most 70 % busy and under 1 % of ticks late. The traffic of before
(MotorKit rewriting both inputs of every changed motor, a temperature conversion with every
pressure sample at 40 Hz) overloads the same bus: late ticks. Figures are recomputed from the
telemetry CSV (tick_late_ms, i2c_busy_ms).
"""

from __future__ import annotations

import dataclasses
from functools import cache
from typing import Any

import numpy as np
import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import load_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.logs import read_telemetry

SEEDS = (1, 2, 3, 4, 5)
FIFTY_HZ = {"control": {"rate_hz": 50}}
OLD_TRAFFIC = {
    "motors": {"writer": "motorkit"},
    "sensors": {"depth": {"rate_hz": 40, "temperature_every": 1}},
}


@cache
def summary(name: str, seed: int, old_traffic: bool = False) -> dict[str, Any]:
    scn = load_scenario(name)
    config = {**FIFTY_HZ, **(OLD_TRAFFIC if old_traffic else {})}
    suffix = "-50hz-old" if old_traffic else "-50hz"
    scn = dataclasses.replace(scn, name=scn.name + suffix, config_overrides=config)
    return run_scenario(scn, seed=seed, log_dir=RUNS_DIR)


def fits_50_hz(s: dict[str, Any]) -> None:
    assert s["ticks"] >= 49 * s["sim_s"], "50 ticks a second"
    assert s["i2c_busy_pct"] <= 70.0, s["i2c_by_device"]
    assert s["tick_late_pct"] < 1.0, s["tick_late_pct"]


@pytest.mark.parametrize("seed", SEEDS)
def test_square_at_50_hz(seed: int) -> None:
    s = summary("square", seed)
    fits_50_hz(s)
    assert s["depth_err_max_m"] <= 0.01 and s["heading_err_max_deg"] <= 3.0
    assert s["max_throttle"] <= 0.8 + 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_depth_step_at_50_hz(seed: int) -> None:
    s = summary("depth-step", seed)
    fits_50_hz(s)
    (step,) = s["steps"]
    assert step["settle_s"] is not None and step["settle_s"] <= 30.0 and step["overshoot"] <= 0.02


@pytest.mark.parametrize("seed", SEEDS)
def test_heading_step_at_50_hz(seed: int) -> None:
    s = summary("heading-step", seed)
    fits_50_hz(s)
    (step,) = s["steps"]
    assert step["settle_s"] is not None and step["settle_s"] <= 22.0 and step["overshoot"] <= 5.0


def test_the_old_traffic_overloads_the_bus_at_50_hz() -> None:
    old, lean = summary("square", 1, old_traffic=True), summary("square", 1)
    assert old["i2c_busy_pct"] > 80.0, old["i2c_by_device"]
    assert old["tick_late_pct"] > 0.5, old["tick_late_pct"]
    # The lean traffic: within the bar (< 1 %) and a tenth of the old traffic's at most
    # (one tick in 8,750 can start 2 ms late, behind a bus job that ran long).
    assert lean["tick_late_pct"] < min(1.0, 0.1 * old["tick_late_pct"]), lean["tick_late_pct"]
    assert lean["i2c_busy_pct"] < 0.5 * old["i2c_busy_pct"], lean["i2c_by_device"]


def test_bus_figures_are_recomputed_from_the_csv() -> None:
    for s in (summary("square", 1, old_traffic=True), summary("square", 1)):
        log = read_telemetry(s["log"])
        run_s = float(log["t_s"][-1] - log["t_s"][0])
        busy_pct = 100.0 * float(np.sum(log["i2c_busy_ms"][1:])) / 1000.0 / run_s
        assert busy_pct == pytest.approx(s["i2c_busy_pct"], abs=0.02)
        late_pct = 100.0 * float(np.mean(log["tick_late_ms"] > 0.1 * 20.0))  # 10 % of 20 ms
        assert late_pct == pytest.approx(s["tick_late_pct"], abs=0.01)
