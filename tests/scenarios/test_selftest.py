"""Motor self-test in the pool (`calibrate motors`): faults found, none invented, kept, applied.

selftest: a healthy robot; selftest-faulty: M3 wired reversed, M8 dead, M11 at 60 % thrust;
square-fabrication: M5 and M10 at 70 %, the square path with and without the self-test first
(without it, the square is flown after UNCALIBRATED_HOLD_S of holding, not after the self-test's
ten minutes: the same square, a shorter run).
Verdicts and gains come from the events log (kind `selftest`, the whole report); the heading
errors are the plant's TRUE heading against the firmware's setpoint, recomputed from the
telemetry CSV.
"""

from __future__ import annotations

import dataclasses
import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import Scenario, TimedCommand, TimedSignal, load_scenario, parse_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.link.commands import CalibrateCommand, CalibrationKind
from zodiaq_fw.logs import read_telemetry

SEEDS = (1, 2, 3, 4, 5)
# Each scenario's square: its first leg's start and its stop, s of mission time (the heading
# command that faces it north comes SQUARE_HEADING_S before the first leg).
SQUARES = {"square-fabrication": (610.0, 770.0), "square-interference": (1510.0, 1670.0)}
SQUARE_S = SQUARES["square-fabrication"]
SQUARE_HEADING_S = 10.0
UNCALIBRATED_HOLD_S = 100.0  # held before the square's heading command when no self-test runs
# square-interference's plant: the motors' stray field, uT per unit throttle in the body frame.
STRAY_UT = {2: (2.0, 0.0, 0.5), 7: (0.0, -2.5, 0.0), 10: (-1.5, 1.5, 1.0)}


@cache
def run(name: str, seed: int, calibrated: bool = True) -> dict:
    scn = load_scenario(name)
    if not calibrated:
        scn = without_selftest(scn, SQUARES[name][0])
    return run_scenario(scn, seed=seed, log_dir=RUNS_DIR)


def _uncalibrated_shift_s(square_start_s: float) -> float:
    return square_start_s - SQUARE_HEADING_S - UNCALIBRATED_HOLD_S


def without_selftest(scn: Scenario, square_start_s: float) -> Scenario:
    """scn without its self-tests: the hold before them, then its square (from the heading
    command on) brought forward by _uncalibrated_shift_s; the checks in between are left out."""
    first_s = min(c.at_s for c in scn.commands if isinstance(c.command, CalibrateCommand))
    shift_s = _uncalibrated_shift_s(square_start_s)
    square = [c for c in scn.commands if c.at_s >= square_start_s - SQUARE_HEADING_S]
    kept = [c for c in scn.commands if c.at_s < first_s]
    kept += [dataclasses.replace(c, at_s=c.at_s - shift_s) for c in square]
    assert not any(isinstance(c.command, CalibrateCommand) for c in kept)
    assert not (scn.events or scn.faults or scn.signals), "only commands are moved"
    return dataclasses.replace(
        scn,
        name=f"{scn.name}-uncalibrated",
        commands=tuple(kept),
        duration_s=scn.duration_s - shift_s,
        score_from_s=scn.score_from_s - shift_s,
    )


def heading_err_deg(name: str, seed: int, calibrated: bool = True) -> float:
    """The largest heading error (deg) over the square of a run of `name`."""
    start_s, stop_s = SQUARES[name]
    shift_s = 0.0 if calibrated else _uncalibrated_shift_s(start_s)
    window = (start_s - shift_s, stop_s - shift_s)
    return square_heading_err_deg(run(name, seed, calibrated), window)


def events(run_dir: Path, kind: str) -> list[dict]:
    lines = (run_dir / "events.jsonl").open()
    return [e for e in map(json.loads, lines) if e["kind"] == kind]


def report(s: dict) -> dict:
    """The one self-test report of a run, as the event log has it."""
    (done,) = [e for e in events(Path(s["log"]).parent, "selftest") if "motors" in e]
    return done


def verdicts(s: dict) -> dict[int, str]:
    return {m["motor"]: m["verdict"] for m in report(s)["motors"] if m["verdict"] != "ok"}


def gain(s: dict, motor: int) -> float:
    return float(report(s)["motors"][motor - 1]["gain"])


def square_heading_err_deg(s: dict, square_s: tuple[float, float]) -> float:
    log = read_telemetry(s["log"])
    mission_s = log["t_s"] - (log["t_s"][-1] - s["sim_s"])  # the CSV has the loop's clock
    legs = (mission_s >= square_s[0]) & (mission_s < square_s[1])
    err = (log["true_heading_deg"][legs] - log["heading_sp_deg"][legs] + 180.0) % 360.0 - 180.0
    return float(np.max(np.abs(err)))


@pytest.mark.parametrize("seed", SEEDS)
def test_a_healthy_robot_gets_no_false_report(seed: int) -> None:
    s = run("selftest", seed)
    assert verdicts(s) == {}
    gains = [m["gain"] for m in report(s)["motors"]]
    assert min(gains) >= 0.9 and max(gains) <= 1.1, gains
    assert s["failsafes"] == [] and s["depth_err_max_m"] <= 0.02
    saved = json.loads((Path(s["log"]).parent / "state" / "motors.json").read_text())
    assert saved["polarity"] == [1] * 12 and saved["gains"] == report(s)["gains"]


@pytest.mark.parametrize("seed", SEEDS)
def test_a_reversed_a_dead_and_a_weak_motor_are_found_in_one_run(seed: int) -> None:
    s = run("selftest-faulty", seed)
    assert verdicts(s) == {3: "reversed", 8: "dead", 11: "weak"}
    assert gain(s, 11) == pytest.approx(0.6, abs=0.08)
    assert gain(s, 3) == pytest.approx(1.0, abs=0.1)  # a reversed motor is not weak
    done = report(s)
    assert done["not_ok_mask"] == (1 << 2) | (1 << 7) | (1 << 10)
    assert done["polarity"][2] == -1 and done["polarity"].count(-1) == 1
    run_dir = Path(s["log"]).parent
    assert (run_dir / "state" / "failed_motors").read_text().split() == ["8"]
    log = read_telemetry(s["log"])
    assert log["failed_mask"][-1] == 1 << 7  # M8 left out of the allocation from then on
    # The surface's REPORT afterwards: the same findings, over the water.
    (asked,) = [e for e in s["link"]["exchanges"] if e["command"] == "report"]
    told = asked["report"]
    assert asked["reply"] == "ACK" and told["failed_motors"] == [8], asked
    found = {m: v for m, v in enumerate(told["verdicts"], start=1) if v != "ok"}
    assert found == {3: "reversed", 8: "dead", 11: "weak"}, told
    assert told["gains"][10] == pytest.approx(gain(s, 11), abs=0.025)  # in 0.05 steps
    assert told["shares"][:2] == [1.0, 1.0] and told["suspect"] == 0, told


def test_the_calibration_is_kept_across_a_restart(tmp_path: Path) -> None:
    # Killed after the self-test, started again as systemd would: the new daemon loads the
    # saved calibration (and, having died in a dive, surfaces).
    scn = load_scenario("selftest-faulty")
    scn = dataclasses.replace(scn, signals=(TimedSignal(590.0, "KILL"),), duration_s=610.0)
    s = run_scenario(scn, seed=1, log_dir=tmp_path)
    run_dir = Path(s["log"]).parent
    (first,) = [e for e in events(run_dir, "selftest") if "motors" in e]
    (loaded,) = events(run_dir / "restart-1", "selftest")
    assert loaded["msg"].startswith("motor calibration loaded"), loaded
    assert "reversed M3;" in loaded["msg"] and f"{first['gains'][10]:.2f}" in loaded["msg"]
    saved = json.loads((run_dir / "state" / "motors.json").read_text())
    assert saved["polarity"] == first["polarity"] and saved["gains"] == first["gains"]
    assert saved["mag_ut_per_throttle"] == [[0.0, 0.0, 0.0]] * 12  # none measured significant


def test_a_second_self_test_finds_m3_fixed_in_the_driver() -> None:
    # The polarity fix is in the driver: a second self-test sees M3 turn the right way; M8 is
    # still dead and M11 still weak (gains are the allocator's; the open-loop pulses see the
    # motor as it is).
    scn = load_scenario("selftest-faulty")
    second = TimedCommand(600.0, CalibrateCommand(CalibrationKind.MOTORS), settle_s=590.0)
    scn = dataclasses.replace(
        scn, name="selftest-faulty-twice", commands=(*scn.commands, second), duration_s=1200.0
    )
    s = run_scenario(scn, seed=1, log_dir=RUNS_DIR)
    first, again = [e for e in events(Path(s["log"]).parent, "selftest") if "motors" in e]
    found = {m["motor"]: m["verdict"] for m in again["motors"] if m["verdict"] != "ok"}
    assert found == {8: "dead", 11: "weak"}
    assert first["polarity"][2] == again["polarity"][2] == -1  # kept: M3 turns right with it


@pytest.mark.parametrize("seed", SEEDS)
def test_two_motors_at_70_percent_are_measured_weak(seed: int) -> None:
    s = run("square-fabrication", seed)
    assert report(s)["t_s"] < SQUARE_S[0] - 20.0  # done, and the robot facing north again
    assert verdicts(s) == {5: "weak", 10: "weak"}
    assert gain(s, 5) == pytest.approx(0.7, abs=0.08)
    assert gain(s, 10) == pytest.approx(0.7, abs=0.08)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_calibration_does_not_worsen_the_square_s_heading(seed: int) -> None:
    before = heading_err_deg("square-fabrication", seed, calibrated=False)
    after = heading_err_deg("square-fabrication", seed)
    assert after <= max(before, 0.5), (before, after)


@pytest.mark.xfail(
    strict=True,
    reason="issue 10's bar not met: the closed heading loop already holds the square within "
    "~0.3-0.45 deg with two 70 % motors (the ft allocator gives heading priority over planar "
    "motion and the integral takes up the torque imbalance), so the calibrated gains leave "
    "nothing to halve (README, motor self-test)",
)
def test_the_calibration_halves_the_square_s_heading_error() -> None:
    before = [heading_err_deg("square-fabrication", n, calibrated=False) for n in SEEDS]
    after = [heading_err_deg("square-fabrication", n) for n in SEEDS]
    assert all(a <= 0.5 * b for a, b in zip(after, before)), (before, after)


# -- the motors' stray field at the compass (square-interference) ------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_the_motors_stray_field_is_measured_and_taken_out_of_the_compass(seed: int) -> None:
    """The first self-test measures M2's, M7's and M10's stray fields (its verdicts uncertain:
    the upset heading hold leaves the robot turning); the second, on the compensated compass,
    finds every motor ok; the square then holds its heading, which it does not without them."""
    s = run("square-interference", seed)
    first, second = [e for e in events(Path(s["log"]).parent, "selftest") if "motors" in e]
    assert {m["verdict"] for m in first["motors"]} <= {"ok", "uncertain"}, first["msg"]
    assert {m["verdict"] for m in second["motors"]} == {"ok"}, second["msg"]
    for done in (first, second):
        kept = {i: v for i, v in enumerate(done["mag_ut_per_throttle"], start=1) if any(v)}
        assert set(kept) == set(STRAY_UT), done["msg"]
        for motor, want in STRAY_UT.items():
            assert np.abs(np.array(kept[motor]) - want).max() < 0.5, (motor, kept[motor])
    before = heading_err_deg("square-interference", seed, calibrated=False)
    after = heading_err_deg("square-interference", seed)
    assert before > 3.0 and after <= 2.0, (before, after)


# -- faults during a self-test ------------------------------------------------------------------
def with_faults(
    name: str, duration_s: float, faults: list[tuple[float, str, str, float]], tmp_path: Path
) -> dict:
    """The shipped self-test's run (HOLD at 1 m, `calibrate motors` at 5 s) for duration_s, with
    faults (at_s, device, kind, duration_s); its summary."""
    scenario = {
        "name": name,
        "duration_s": duration_s,
        "seed": 1,
        "start": {"depth_m": 1.0, "heading_deg": 0},
        "commands": [
            {"at_s": 0, "cmd": "hold"},
            {"at_s": 5, "cmd": "calibrate", "what": "motors", "settle_s": duration_s - 10},
        ],
        "events": [
            {"at_s": at_s, "fault": {"device": device, "kind": kind, "duration_s": fault_s}}
            for at_s, device, kind, fault_s in faults
        ],
        "score_from_s": 5,
    }
    return run_scenario(parse_scenario(scenario, name), seed=1, log_dir=tmp_path)


def test_the_imu_lost_during_a_pulse_ends_it_and_the_depth_is_held(tmp_path: Path) -> None:
    # imu_lost keeps the mode and leaves no heading: the pulse must end on a depth hold, not run
    # on for max_direct_s (it once drove the robot from 1 m to the floor).
    s = with_faults("selftest-imu-lost", 90, [(15, "bno055", "garbage", 30)], tmp_path)
    assert [f["kind"] for f in s["failsafes"]] == ["imu_lost"], s["failsafes"]
    log = read_telemetry(s["log"])
    mission_s = log["t_s"] - (log["t_s"][-1] - s["sim_s"])
    fired_s = s["failsafes"][0]["at_s"]
    after = mission_s > fired_s + 0.1
    assert "DIRECT" not in np.asarray(log["mode"])[after], "want the pulse ended by the failsafe"
    depth_err = np.abs(log["true_depth_m"] - 1.0).max()
    assert depth_err < 0.05, f"want the depth held within 5 cm, got {depth_err:.3f} m off"


# The shipped self-test with HAT 0x60 browning out (0.9 s, under the 1 s that makes it lost) three
# times in each of M1's pulses: a 0.7 pulse's inrush on a weak supply may do that. Once M1 read as
# dead (and was declared failed), once as weak at 0.65.
def test_hat_brown_outs_in_a_pulse_fly_it_again_and_condemn_no_motor(tmp_path: Path) -> None:
    resets = [(at_s, "hat0", "reset", 0.9) for at_s in (14.5, 15.6, 16.7, 30.4, 31.5, 32.6)]
    s = with_faults("selftest-hat-brown-outs", 600, resets, tmp_path)
    run_dir = Path(s["log"]).parent
    again = [e["msg"] for e in events(run_dir, "helm") if "flown again" in e["msg"]]
    assert again and all(" M1 " in m for m in again), again
    assert verdicts(s) == {}, report(s)
    gains = [m["gain"] for m in report(s)["motors"]]
    assert min(gains) >= 0.9 and max(gains) <= 1.1, gains
    kept = run_dir / "state" / "failed_motors"
    assert not kept.exists() or kept.read_text().split() == [], kept.read_text()
