"""The whole daemon on the simulated robot, in simulated time: the bars of issue 2, seeds 1..5.

Errors are measured from the plant's true state against the firmware's active setpoint; motor
throttles are read back from the SimPCA9685 registers, not from what the firmware believes.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import load_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.logs import read_telemetry

SEEDS = (1, 2, 3, 4, 5)
CAP = 0.8


@cache
def summary(name: str, seed: int, tmp: Path = RUNS_DIR) -> dict:
    return run_scenario(load_scenario(name), seed=seed, log_dir=Path(tmp))


def only_step(s: dict) -> dict:
    assert len(s["steps"]) == 1, f"want one step, got {s['steps']}"
    return s["steps"][0]


@pytest.mark.parametrize("seed", SEEDS)
def test_square_holds_depth_and_heading_within_the_cap(seed: int) -> None:
    s = summary("square", seed)
    assert s["depth_err_max_m"] <= 0.01, f"want depth error <= 0.01 m, got {s['depth_err_max_m']}"
    assert s["heading_err_max_deg"] <= 3.0, (
        f"want heading error <= 3 deg, got {s['heading_err_max_deg']}"
    )
    assert s["max_throttle"] <= CAP + 1e-9, f"want throttle <= {CAP}, got {s['max_throttle']}"
    # It really swims the square (about 1.4 m a side) and comes back near where it started.
    log = read_telemetry(s["log"])
    extent = [np.ptp(log["true_x_m"]), np.ptp(log["true_y_m"])]
    assert min(extent) >= 1.0, f"want a square over 1 m a side, got {extent} m"
    assert max(abs(d) for d in s["displacement_m"]) < 0.5, s["displacement_m"]


@pytest.mark.parametrize("seed", SEEDS)
def test_square_fits_a_quarter_of_the_50_khz_bus(seed: int) -> None:
    s = summary("square", seed)
    assert s["i2c_busy_pct"] <= 25.0, s["i2c_by_device"]
    assert s["tick_late_pct"] == 0.0, s["tick_late_pct"]
    assert s["thread_hops_per_tick"] <= 5.0, s["thread_hops_per_tick"]


@pytest.mark.parametrize("seed", SEEDS)
def test_straight_line_speed(seed: int) -> None:
    s = summary("straight", seed)
    assert s["mean_speed_mps"] >= 0.034, f"want >= 0.034 m/s, got {s['mean_speed_mps']}"
    assert s["max_throttle"] <= CAP + 1e-9
    assert s["depth_err_max_m"] <= 0.01 and s["heading_err_max_deg"] <= 3.0


@pytest.mark.parametrize("seed", SEEDS)
def test_depth_step(seed: int) -> None:
    step = only_step(summary("depth-step", seed))
    assert step["settle_s"] is not None and step["settle_s"] <= 30.0, f"want <= 30 s, got {step}"
    assert step["overshoot"] <= 0.02, f"want overshoot <= 0.02 m, got {step}"


@pytest.mark.parametrize("seed", SEEDS)
def test_heading_step(seed: int) -> None:
    step = only_step(summary("heading-step", seed))
    assert step["settle_s"] is not None and step["settle_s"] <= 22.0, f"want <= 22 s, got {step}"
    assert step["overshoot"] <= 5.0, f"want overshoot <= 5 deg, got {step}"


@pytest.mark.parametrize("seed", SEEDS)
def test_heading_wraps_the_short_way(seed: int) -> None:
    step = only_step(summary("heading-wrap", seed))
    assert 17.0 <= step["travelled"] <= 25.0, f"want a 20 deg turn, got {step['travelled']} deg"
    assert step["settle_s"] is not None


@pytest.mark.parametrize("seed", SEEDS)
def test_integral_action_removes_buoyancy_error(seed: int) -> None:
    s = summary("buoyant", seed)
    assert s["depth_err_max_m"] <= 0.005, f"want <= 5 mm steady, got {s['depth_err_max_m']}"


@pytest.mark.parametrize("seed", SEEDS)
def test_push_down_recovers(seed: int) -> None:
    (rec,) = summary("push", seed)["recoveries"]
    assert rec["until_s"] == 60.0, f"the twist at 60 s ends the push's window, got {rec}"
    assert rec["max_excursion_m"] > 0.1, f"the push should move the robot, got {rec}"
    assert rec["recovered_s"] is not None and rec["recovered_s"] <= 30.0, f"want <= 30 s, got {rec}"


def test_same_seed_same_summary(tmp_path: Path) -> None:
    scn = load_scenario("heading-step")
    a = run_scenario(scn, seed=3, log_dir=tmp_path / "a")
    b = run_scenario(scn, seed=3, log_dir=tmp_path / "b")
    wall = {"wall_s", "realtime_factor", "log"}
    assert {k: v for k, v in a.items() if k not in wall} == {
        k: v for k, v in b.items() if k not in wall
    }
    c = run_scenario(scn, seed=4, log_dir=tmp_path / "c")
    assert c["heading_err_rms_deg"] != a["heading_err_rms_deg"], "another seed should differ"
