"""Long unattended runs: no false alarm in two hours of normal work; a random soak survives;
an idle robot's simulation keeps its memory flat.

The full acceptance runs (five seeds of `no-false-alarm`, two-hour soaks with the memory check,
two idle hours) are measurements: `./dev bench --scenarios no-false-alarm`, `python -m hw_sim.soak`
and `python -m hw_sim.soak --idle`. These tests run one shorter case of each so CI notices a
regression.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import SHIPPED_CONFIG, load_scenario, parse_scenario
from hw_sim.soak import (
    IDLE_GROWTH_LIMIT_MB_PER_H,
    idle_growth,
    random_scenario,
    safety_violations,
)
from zodiaq_fw.config import load_config
from zodiaq_fw.logs import read_telemetry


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
    safety = load_config(SHIPPED_CONFIG).safety
    assert safety_violations(read_telemetry(s["log"]), safety) == []


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="reads Linux /proc")
def test_idle_memory_grows_less_than_2_mb_per_simulated_hour(tmp_path: Path) -> None:
    # Half an hour, measured from 6 to 27 min: 2 MB/h would be 0.7 MB there, against page-sized
    # (4 kB) noise; a per-tick record of Python objects (20 MB/h) would be 7 MB.
    growth_mb_per_h, s = idle_growth(hours=0.5, log_dir=tmp_path)
    assert s["loop_errors"] == [], s["loop_errors"]
    assert growth_mb_per_h < IDLE_GROWTH_LIMIT_MB_PER_H, f"{growth_mb_per_h:.3f} MB per simulated h"
