"""The summary's `recoveries` on whole runs, checked against a recomputation from the logs.

The recomputation reads only the run's telemetry CSV (zodiaq_fw.logs.read_telemetry) and the
'ready' line of its events.jsonl (mission time 0), row by row, without hw_sim.summary's code.
Definition (README, "The summary"): a push's window runs from its start until the next entry of
the scenario's events: (any kind), the first row whose depth setpoint differs from the one held
when the push began, or the end of the log; its excursion is the largest |true depth - setpoint| in
the window; recovered_s runs from the END of the push to the first row after which the true depth
stays within 2 cm of that setpoint until the window ends.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path
from typing import Any

import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import parse_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.logs import read_telemetry

TOLERANCE_M = 0.02
TICK_S = 0.05

HOLD = {"at_s": 0, "cmd": "hold"}
UP_THEN_DOWN = {  # the case: 0.4 N up at 20 s, 0.5 N down at 110 s
    "name": "two-pushes",
    "duration_s": 200,
    "start": {"depth_m": 1.0, "heading_deg": 0},
    "commands": [HOLD],
    "events": [
        {"at_s": 20, "push_n": [0, 0, 0.4], "duration_s": 3},
        {"at_s": 110, "push_n": [0, 0, -0.5], "duration_s": 3},
    ],
    "score_from_s": 5,
}
PUSH_THEN_DEPTH = {  # a new depth setpoint after the push: the window ends with it
    "name": "push-then-depth",
    "duration_s": 130,
    "start": {"depth_m": 1.0, "heading_deg": 0},
    "commands": [HOLD, {"at_s": 50, "cmd": "depth", "depth_m": 1.3}],
    "events": [
        {"at_s": 20, "push_n": [0, 0, -0.5], "duration_s": 3},
        {"at_s": 90, "push_n": [0, 0, 0.3], "duration_s": 2},
    ],
    "score_from_s": 5,
}


@cache
def run(name: str, seed: int) -> dict[str, Any]:
    body = {"two-pushes": UP_THEN_DOWN, "push-then-depth": PUSH_THEN_DEPTH}[name]
    scn = parse_scenario(body, f"{name}.yaml")
    return run_scenario(scn, seed=seed, log_dir=RUNS_DIR / "recoveries")


def recompute(log_path: str, body: dict[str, Any]) -> list[dict[str, Any]]:
    """Each push's window, excursion and recovery from the CSV, row by row."""
    log = read_telemetry(log_path)
    lines = (Path(log_path).parent / "events.jsonl").read_text().splitlines()
    ready_s = next(e["t_s"] for e in map(json.loads, lines) if e["kind"] == "ready")
    rows = [
        (float(t) - ready_s, float(sp), float(true))
        for t, sp, true in zip(log["t_s"], log["depth_sp_m"], log["true_depth_m"])
    ]
    starts = [float(e["at_s"]) for e in body["events"]]
    out = []
    for e in body["events"]:
        if "push_n" not in e:
            continue
        at_s, end_s = float(e["at_s"]), float(e["at_s"]) + float(e["duration_s"])
        next_event_s = min((s for s in starts if s > at_s), default=math.inf)
        after = [r for r in rows if r[0] >= at_s]
        held = after[0][1]
        window, until_s = [], after[-1][0]  # the end of the log, unless something comes first
        for t, sp, true in after:
            if t >= next_event_s or not sp == held:
                until_s = min(t, next_event_s)
                break
            window.append((t, abs(true - held)))
        back_s = None
        for t, err in window:
            if t < end_s:
                continue
            if not err <= TOLERANCE_M:
                back_s = None  # out again (or never in): not back for good yet
            elif back_s is None:
                back_s = t - end_s
        out.append(
            {
                "until_s": until_s,
                "max_excursion_m": max(err for _, err in window),
                "recovered_s": back_s,
            }
        )
    return out


def assert_matches(got: dict[str, Any], want: dict[str, Any]) -> None:
    assert got["max_excursion_m"] == pytest.approx(want["max_excursion_m"], abs=1e-4), (got, want)
    assert want["recovered_s"] is not None, f"the CSV shows no recovery: {want}"
    assert got["recovered_s"] == pytest.approx(want["recovered_s"], abs=TICK_S + 1e-6), (got, want)
    assert got["until_s"] == pytest.approx(want["until_s"], abs=TICK_S + 1e-6), (got, want)


@pytest.mark.parametrize("seed", (1, 2))
def test_two_pushes_each_measured_in_its_own_window(seed: int) -> None:
    s = run("two-pushes", seed)
    first, second = s["recoveries"]
    want_first, want_second = recompute(s["log"], UP_THEN_DOWN)
    assert (first["at_s"], first["push_n"]) == (20.0, [0.0, 0.0, 0.4])
    assert (second["at_s"], second["push_n"]) == (110.0, [0.0, 0.0, -0.5])
    assert first["until_s"] == 110.0 and second["until_s"] == pytest.approx(200.0, abs=TICK_S)
    assert_matches(first, want_first)
    assert_matches(second, want_second)
    # The symptoms: the first push reported with the second's figures, and a recovery
    # timed to the last excursion of the whole run.
    assert first["max_excursion_m"] != second["max_excursion_m"], s["recoveries"]
    assert first["recovered_s"] <= 30.0, f"the first push's own recovery, got {first}"


def test_a_new_depth_setpoint_ends_the_window() -> None:
    s = run("push-then-depth", 1)
    first, second = s["recoveries"]
    want_first, want_second = recompute(s["log"], PUSH_THEN_DEPTH)
    # The depth command is sent at 50 s and ends the window when the robot executes it.
    assert 50.0 <= first["until_s"] < 55.0, first
    assert second["until_s"] == pytest.approx(130.0, abs=TICK_S), second
    assert_matches(first, want_first)
    assert_matches(second, want_second)
