"""A HAT that fails again and again, each time for less than the 1 s that makes it lost.

NACKing 0.9 s of every 1.1 s its motors are undriven most of the time, yet no single run of
failures lasts HAT_LOST_S: it is lost once its runs fill half of the last HAT_FLAP_WINDOW_S. Short
brown-outs a few seconds apart are set up again each time and ridden through.
"""

from __future__ import annotations

from typing import Any

import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import parse_scenario
from zodiaq_fw.daemon import HAT_FLAP_WINDOW_S

FLAP_FROM_S = 20.0


def _run(kind: str, on_s: float, every_s: float, tmp_path: Any) -> dict[str, Any]:
    faults = [
        {
            "at_s": round(FLAP_FROM_S + k * every_s, 2),
            "fault": {"device": "hat1", "kind": kind, "duration_s": on_s},
        }
        for k in range(int(30.0 / every_s))
    ]
    name = f"flap-hat1-{kind}-{on_s}-of-{every_s}"
    scenario = {
        "name": name,
        "duration_s": 60,
        "seed": 1,
        "start": {"depth_m": 1.5, "heading_deg": 0},
        "commands": [{"at_s": 0, "cmd": "hold"}],
        "events": faults,
    }
    return run_scenario(parse_scenario(scenario, name), seed=1, log_dir=tmp_path)


def test_a_hat_failing_most_of_the_time_in_short_runs_is_lost(tmp_path: Any) -> None:
    s = _run("nack", 0.9, 1.1, tmp_path)
    fired = [(f["kind"], f["action"], f["at_s"]) for f in s["failsafes"]]
    assert [(k, a) for k, a, _ in fired] == [("motor_hat_lost", "SURFACE")], fired
    after_s = fired[0][2] - FLAP_FROM_S
    # Half the window's failing (0.9 of 1.1 s, as the 0.1 s checks time it) takes about 6 s.
    assert 0.5 * HAT_FLAP_WINDOW_S <= after_s <= 0.8 * HAT_FLAP_WINDOW_S, after_s


@pytest.mark.parametrize(("kind", "on_s", "every_s"), [("reset", 0.2, 3.0), ("nack", 0.5, 2.0)])
def test_short_faults_a_few_seconds_apart_are_ridden_through(
    kind: str, on_s: float, every_s: float, tmp_path: Any
) -> None:
    s = _run(kind, on_s, every_s, tmp_path)
    assert s["failsafes"] == [], s["failsafes"]
