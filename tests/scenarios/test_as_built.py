"""The bars of the shipped scenarios on robots that are not the firmware's model (as_built twins).

Each seed draws another robot (hw_sim/plant.py PlantParams.as_built): per-motor thrust gains
0.75..1.15, axes tilted up to 5 deg, CM offset and added mass 20 % off the design, a hard-iron
offset of 1..2 uT (heading-step-as-built calibrates the compass first). Errors are the plant's
TRUE state against the firmware's setpoint, so the compass bias that hard iron causes counts in
full.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import pytest

from hw_sim.plant import FACE_NORMALS_B, PlantParams
from hw_sim.runner import run_scenario
from hw_sim.scenario import load_scenario
from tests.scenarios.runs import RUNS_DIR

SEEDS = (1, 2, 3, 4, 5)
CAP = 0.8


@cache
def summary(name: str, seed: int) -> dict:
    return run_scenario(load_scenario(name), seed=seed, log_dir=RUNS_DIR)


def test_as_built_robots_differ_from_the_model_and_from_each_other() -> None:
    robots = [PlantParams.as_built(seed) for seed in SEEDS]
    design = PlantParams()
    for robot in robots:
        assert all(0.75 <= g <= 1.15 for g in robot.motor_gains), robot.motor_gains
        assert max(robot.motor_gains) - min(robot.motor_gains) > 0.1, "want a spread of gains"
        assert robot.motor_axes_b != FACE_NORMALS_B
        assert robot.added_mass_kg == pytest.approx(design.added_mass_kg * 1.2) or (
            robot.added_mass_kg == pytest.approx(design.added_mass_kg * 0.8)
        )
        hard_iron = sum(v * v for v in robot.mag_hard_iron_ut) ** 0.5
        assert 1.0 <= hard_iron <= 2.0, robot.mag_hard_iron_ut
    assert len({r.motor_gains for r in robots}) == len(SEEDS), "each seed its own robot"
    assert PlantParams.as_built(3) == PlantParams.as_built(3), "drawn from the seed alone"


def test_the_preset_is_drawn_per_run_seed_and_reported() -> None:
    a, b = summary("square-as-built", 1)["plant"], summary("square-as-built", 2)["plant"]
    assert a["preset"] == "as_built" and a["motor_gains"] != b["motor_gains"], (a, b)
    assert max(a["axis_tilt_deg"]) <= 5.0 and max(a["axis_tilt_deg"]) > 0.5, a


@pytest.mark.parametrize("seed", SEEDS)
def test_square_as_built(seed: int) -> None:
    s = summary("square-as-built", seed)
    assert s["depth_err_max_m"] <= 0.02, s["depth_err_max_m"]
    assert s["heading_err_max_deg"] <= 5.0, s["heading_err_max_deg"]
    assert s["max_throttle"] <= CAP + 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_straight_as_built(seed: int) -> None:
    s = summary("straight-as-built", seed)
    assert s["mean_speed_mps"] >= 0.030, s["mean_speed_mps"]
    assert s["max_throttle"] <= CAP + 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_depth_step_as_built(seed: int) -> None:
    (step,) = summary("depth-step-as-built", seed)["steps"]
    assert step["settle_s"] is not None and step["settle_s"] <= 30.0, step
    assert step["overshoot"] <= 0.02, step


@pytest.mark.parametrize("seed", SEEDS)
def test_heading_step_as_built(seed: int) -> None:
    # The robot calibrates its compass first (one slow turn: `calibrate compass`), as a lab
    # would with a new robot; uncalibrated, its hard iron biased the compass by up to ~4 deg.
    s = summary("heading-step-as-built", seed)
    (step,) = [st for st in s["steps"] if st["target"] == 90.0]
    assert step["settle_s"] is not None and step["settle_s"] <= 22.0, step
    assert step["overshoot"] <= 5.0, step
    fitted = _compass_fit_ut(Path(s["log"]).parent)
    true = PlantParams.as_built(seed).mag_hard_iron_ut
    assert fitted[:2] == pytest.approx(true[:2], abs=0.2), (fitted, true)


def _compass_fit_ut(run_dir: Path) -> list[float]:
    events = [json.loads(line) for line in (run_dir / "events.jsonl").open()]
    (fit,) = [e for e in events if e["msg"].startswith("compass calibrated")]
    return fit["hard_iron_ut"]
