"""Long unattended runs: no false alarm in two hours of normal work; a random soak survives.

The full acceptance runs (five seeds of `no-false-alarm`, two-hour soaks with the memory check)
are measurements: `./dev bench --scenarios no-false-alarm` and `python -m hw_sim.soak`. These tests
run one seed of each so CI notices a regression.
"""

from __future__ import annotations

import json
from pathlib import Path

from hw_sim.runner import run_scenario
from hw_sim.scenario import load_scenario, parse_scenario
from hw_sim.soak import random_scenario


def test_two_hours_of_normal_work_raise_no_false_alarm(tmp_path: Path) -> None:
    s = run_scenario(load_scenario("no-false-alarm"), seed=1, log_dir=tmp_path)
    assert s["failsafes"] == [], f"want no failsafe, got {s['failsafes']}"
    assert s["link"]["acked"] == s["link"]["sent"] == 24, s["link"]
    # The day's air pressure drifts (up to 1.5 hPa/h, drawn from the seed) and the depth sensor
    # cannot tell air from water: the weather's share of the depth error comes on top of 1 cm.
    # The allowance is the runner's figure: check it against the weather's own limit too
    # (1.5 hPa/h for two hours is 3 hPa, 3.1 cm of fresh water).
    assert s["weather"]["drift_m"] <= 300.0 / (997.0 * 9.80665), s["weather"]
    assert s["depth_err_max_m"] <= 0.01 + s["weather"]["drift_m"], (s["weather"], s)
    assert s["heading_err_max_deg"] <= 3.0, s
    assert s["loop_errors"] == []


def test_half_an_hour_of_random_commands_and_faults_survives(tmp_path: Path) -> None:
    data = random_scenario(seed=7, hours=0.5)
    s = run_scenario(parse_scenario(data, "soak seed 7"), log_dir=tmp_path)  # raises on a crash
    assert s["loop_errors"] == [], s["loop_errors"]
    events = [json.loads(line) for line in (Path(s["log"]).parent / "events.jsonl").open()]
    assert sum(e["kind"] == "failsafe" for e in events) == len(s["failsafes"])
    assert not any(e["kind"] == "crash" for e in events), [
        e for e in events if e["kind"] == "crash"
    ]
    assert sum(e["kind"] == "fault" for e in events) > 0, "want the faults to have been noticed"
