"""Issue 10 in the simulator: the fault-tolerant allocator uses the 12 motors' redundancy.

Each scenario runs with `control.allocation: ft` put into its `config:` (the shipped default is
the pair law, which a lost HAT's surfacing is also run with); the plant's failed motors and a
MOTOR_STATE command are added where a case asks. `python -m tests.scenarios.test_redundancy
[hats]` prints the issue's figures (the lost HAT's with `hats`).
Figures come from the plant's true state in the telemetry CSV (true_x_m, true_depth_m,
true_heading_deg), so each can be recomputed from the run's log.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hw_sim.runner import run_scenario
from hw_sim.scenario import SHIPPED_CONFIG, parse_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.config import load_yaml
from zodiaq_fw.control.pilot import SURFACE_NEAR_M
from zodiaq_fw.logs import read_telemetry

SEEDS = (1, 2, 3, 4, 5)
SCENARIOS = Path(__file__).resolve().parents[2] / "hw_sim" / "scenarios"
# Motors 4i+1..4i+4 on HAT i (config/zodiaq.yaml motors.wiring).
HATS = {"hat0": (1, 2, 3, 4), "hat1": (5, 6, 7, 8), "hat2": (9, 10, 11, 12)}
# SURFACE aims at safety.surface_depth_m (0.1 m), but the last few centimetres are beyond a
# neutral robot (control/pilot.py SURFACE_HOLD_FORCE_N): it ends near this depth (m).
SURFACE_END_M = 0.15


def variant(
    name: str,
    allocation: str,
    failed: tuple[int, ...] = (),
    declared: tuple[int, ...] = (),
    config: tuple[tuple[str, str, Any], ...] = (),
    hat: str | None = None,
    kind: str | None = None,
    preset: str | None = None,
) -> Any:
    """The shipped scenario `name` with the allocator chosen, the plant's motors `failed`
    (flagellum gone), those `declared` failed by command at 0 s, config keys (section, key,
    value), the HAT its fault hits, the fault's kind (None: the scenario's), the plant's preset."""
    path = SCENARIOS / f"{name}.yaml"
    data = load_yaml(path.read_bytes(), str(path))
    tag = [allocation, *(f"m{m}" for m in failed), *(str(v) for _, _, v in config)]
    data["name"] = "-".join([name, *tag, *([hat] if hat else []), *([kind] if kind else [])])
    overrides: dict[str, dict[str, Any]] = {"control": {"allocation": allocation}}
    for section, key, value in config:
        overrides.setdefault(section, {})[key] = value
    data["config"] = overrides
    if failed:
        data["plant"] = {**(data.get("plant") or {}), "failed_motors": list(failed)}
    if preset:
        data["plant"] = {**(data.get("plant") or {}), "preset": preset}
        data["name"] += f"-{preset}"
    declare = [{"at_s": 0, "cmd": "motor_state", "motor": m, "state": "failed"} for m in declared]
    data["commands"] = declare + list(data["commands"])
    for event in data["events"] if hat or kind else []:
        event["fault"]["device"] = hat or event["fault"]["device"]
        event["fault"]["kind"] = kind or event["fault"]["kind"]
    return parse_scenario(data, str(path), SHIPPED_CONFIG)


@cache
def run(
    name: str,
    seed: int,
    allocation: str = "ft",
    failed: tuple[int, ...] = (),
    declared: tuple[int, ...] = (),
    config: tuple[tuple[str, str, Any], ...] = (),
    hat: str | None = None,
    kind: str | None = None,
    preset: str | None = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    scn = variant(name, allocation, failed, declared, config, hat, kind, preset)
    summary = run_scenario(scn, seed=seed, log_dir=RUNS_DIR / "redundancy")
    return summary, read_telemetry(summary["log"])


def speed_mps(log: dict[str, np.ndarray], from_s: float, heading_deg: float = 0.0) -> float:
    """Mean speed (m/s) from from_s to the end along the compass heading heading_deg (the
    mission x of a run started there: world (sin h, cos h) in ENU, model.md 1)."""
    t = log["t_s"]
    i0 = int(np.searchsorted(t, from_s))
    h = math.radians(heading_deg)
    moved = math.sin(h) * (log["true_x_m"][-1] - log["true_x_m"][i0]) + math.cos(h) * (
        log["true_y_m"][-1] - log["true_y_m"][i0]
    )
    return float(moved / (t[-1] - t[i0]))


def monitor_declared(summary: dict[str, Any]) -> list[tuple[float, int]]:
    """(t_s, motor) of each motor the failed-motor monitor declared failed (the event log)."""
    events = Path(summary["log"]).parent / "events.jsonl"
    found = []
    for line in events.read_text().splitlines():
        event = json.loads(line)
        if event["kind"] == "monitor" and "motor" in event:
            found.append((float(event["t_s"]), int(event["motor"])))
    return found


def monitor_figures(
    summary: dict[str, Any], log: dict[str, np.ndarray]
) -> tuple[list[tuple[float, int]], float, float, float, float, float]:
    """The undeclared M5 run's figures: what the monitor declared, seconds from the first tick
    of the +x command (M5 driven hard) to its first declaration (inf: none), the speed from
    10 s and over the last 60 s (m/s), the depth (m) and heading (deg) errors from 10 s."""
    declared = monitor_declared(summary)
    driven_s = float(log["t_s"][np.argmax(log["accel_x_mps2"] > 0.0)])
    found_after_s = declared[0][0] - driven_s if declared else math.inf
    depth, heading = held_errors(log, 10.0)
    end_v = speed_mps(log, float(log["t_s"][-1]) - 60.0)
    return declared, found_after_s, speed_mps(log, 10.0), end_v, depth, heading


def held_errors(log: dict[str, np.ndarray], from_s: float) -> tuple[float, float]:
    """Largest |true depth - depth setpoint| (m) and |true heading - heading setpoint| (deg)
    from from_s on, over the ticks where each setpoint is held."""
    after = log["t_s"] >= from_s
    depth = np.abs(log["true_depth_m"] - log["depth_sp_m"])[after]
    heading = log["true_heading_deg"] - log["heading_sp_deg"]
    heading = np.abs((heading + 180.0) % 360.0 - 180.0)[after]
    depth, heading = depth[np.isfinite(depth)], heading[np.isfinite(heading)]
    return float(depth.max(initial=0.0)), float(heading.max(initial=0.0))


@pytest.mark.parametrize("seed", SEEDS)
def test_redundancy_experiment_m5_declared(seed: int) -> None:
    """The paper's experiment: straight at a command beyond the thrust limit, full robot and
    M5's flagellum gone, declared failed at the start (the scenario's motor_state command)."""
    _, full = run("straight", seed)
    _, m5 = run("straight-m5-failed", seed)
    full_v, m5_v = speed_mps(full, 10.0), speed_mps(m5, 10.0)
    assert m5_v >= 0.030 and m5_v >= 0.75 * full_v, f"M5 {m5_v:.4f} vs full {full_v:.4f} m/s"
    assert int(m5["failed_mask"][-1]) == 1 << 4, "M5 (bit 4) is reported failed, no other"
    assert np.all(m5["thr_5"][m5["t_s"] > 2.0] == 0.0), "M5 is left out once declared"
    depth, heading = held_errors(m5, 10.0)
    assert depth <= 0.03 and heading <= 5.0, (depth, heading)


@pytest.mark.parametrize("seed", SEEDS)
def test_redundancy_experiment_m5_found_by_the_monitor(seed: int) -> None:
    """The same with M5 NOT declared: the online monitor (motors.monitor) finds it within 60 s
    of driving it hard, declares nothing else, and the ft allocator then leaves it out."""
    summary, log = run("straight", seed, failed=(5,))
    declared, found_after_s, v, _, depth, heading = monitor_figures(summary, log)
    assert [m for _, m in declared] == [5], f"want M5 declared, got {declared}"
    assert found_after_s <= 60.0, f"want within 60 s of driving M5, got {found_after_s:.1f} s"
    assert int(log["failed_mask"][-1]) == 1 << 4, "M5 (bit 4) is reported failed, no other"
    after = log["t_s"] > declared[0][0] + 0.2
    assert np.all(log["thr_5"][after] == 0.0), "M5 is left out once found"
    assert v >= 0.028, f"want >= 0.028 m/s from 10 s, got {v:.4f}"
    assert depth <= 0.03 and heading <= 5.0, (depth, heading)


HEALTHY_2H_CONFIG = (("safety", "endurance_s", 8000), ("safety", "endurance_hard_s", 8400))


def test_the_monitor_flags_nothing_on_a_healthy_robot_over_two_hours() -> None:
    """Two hours of straight legs, the square's legs, depth steps, turns, DIRECT and holds on a
    robot drawn as built (hw_sim/scenarios/monitor-healthy-2h.yaml), ft allocation."""
    summary, log = run("monitor-healthy-2h", 1, config=HEALTHY_2H_CONFIG)
    assert summary["sim_s"] >= 7200.0 - 1.0, summary["sim_s"]
    assert monitor_declared(summary) == [], monitor_declared(summary)
    assert int(np.max(log["failed_mask"])) == 0, "no motor left out"
    assert summary["failsafes"] == [], summary["failsafes"]


def _square_one_failed(motor: int, seed: int) -> None:
    summary, log = run("square", seed, failed=(motor,), declared=(motor,))
    depth, heading = held_errors(log, 10.0)
    assert depth <= 0.03 and heading <= 6.0, (
        f"M{motor} seed {seed}: want depth <= 3 cm, heading <= 6 deg; "
        f"got {100 * depth:.2f} cm, {heading:.2f} deg"
    )
    assert summary["max_throttle"] <= 0.8 + 1e-9
    assert np.all(log[f"thr_{motor}"][log["t_s"] > 2.0] == 0.0), "a failed motor is never driven"


@pytest.mark.parametrize("motor", range(1, 13))
def test_square_with_any_one_motor_failed(motor: int) -> None:
    """The issue's bar on seed 1: any single motor failed and declared, the square path holds
    depth within 3 cm and heading within 6 deg."""
    _square_one_failed(motor, 1)


@pytest.mark.parametrize("seed", SEEDS[1:])
@pytest.mark.parametrize("motor", range(1, 13))
def test_square_with_any_one_motor_failed_seeds_2_to_5(motor: int, seed: int) -> None:
    """The same bar on the other four seeds: 48 runs of the 175 s square (seed 1 is the one
    above): 287 s in one process on a 2-core machine, about 14 minutes at a load average of 5."""
    _square_one_failed(motor, seed)


def _hat_lost(
    hat: str,
    action: str,
    seed: int,
    allocation: str,
    kind: str | None = None,
    preset: str | None = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    config = (("safety", "hat_lost_action", action),)
    name = "failsafe-motor-hat-lost"
    return run(name, seed, allocation, config=config, hat=hat, kind=kind, preset=preset)


HAT_LOST_AT_S = 30.0  # the scenario's fault


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("hat", sorted(HATS))
@pytest.mark.parametrize(
    ("allocation", "action"), [("ft", "surface"), ("ft", "continue"), ("pairs", "surface")]
)
def test_a_lost_hat(allocation: str, action: str, hat: str, seed: int) -> None:
    """A HAT unplugged at 30 s for good (1.5 m deep): its four motors are left out. With
    hat_lost_action: continue the daemon flies on where the other eight still hold
    (allocation_ft.can_hold with daemon.py's HOLD_FORCE_N and HOLD_TORQUE_NM: every HAT's), and
    depth and heading hold within 5 cm and 10 deg. With surface (the shipped action; with the
    pair law too, the shipped allocation, which only zeroes the lost motors' throttles) the
    robot surfaces without sinking first, holding the heading it had when SURFACE began within
    10 deg all the way up, and ends within 5 cm of where SURFACE ends. 45 runs of 300 s: 7-8 s
    each on a free core, 25 minutes in all measured at a load average of 6-7 on 2 cores."""
    summary, log = _hat_lost(hat, action, seed, allocation)
    lost = int(log["failed_mask"][-1])
    assert lost == sum(1 << (m - 1) for m in HATS[hat]), f"failed_mask {lost:#x}"
    assert np.all(np.array([log[f"thr_{m}"][-1] for m in HATS[hat]]) == 0.0)
    (firing,) = summary["failsafes"]
    assert firing["kind"] == "motor_hat_lost", firing
    if action == "continue":
        assert firing["action"] == "NONE", firing
        depth, heading = held_errors(log, 5.0)
        assert depth <= 0.05 and heading <= 10.0, (
            f"{allocation} {hat} seed {seed}: want depth <= 5 cm, heading <= 10 deg; "
            f"got {100 * depth:.2f} cm, {heading:.2f} deg"
        )
        return
    assert firing["action"] == "SURFACE", firing
    after = log["t_s"] >= HAT_LOST_AT_S
    # Rising: until the top (control/pilot.py SURFACE_NEAR_M), where the heading is let go.
    surfacing = np.asarray(log["mode"]) == "SURFACE"
    top = np.nonzero(surfacing & (log["depth_m"] < 0.1 + SURFACE_NEAR_M))[0]
    rising = surfacing & (np.arange(len(surfacing)) < (top[0] if top.size else len(surfacing)))
    assert rising.any() and np.all(np.isfinite(log["heading_sp_deg"][rising])), (
        "want SURFACE to hold a heading setpoint on the way up"
    )
    assert np.ptp(log["heading_sp_deg"][rising]) == 0.0, "want the heading SURFACE began with"
    _, heading = held_errors(log, HAT_LOST_AT_S)
    assert heading <= 10.0, (
        f"{allocation} {hat} seed {seed}: want heading <= 10 deg, got {heading:.2f}"
    )
    deepest = log["true_depth_m"][after].max()
    assert deepest <= 1.5 + 0.05, (
        f"{allocation} {hat} seed {seed}: sank to {deepest:.3f} m after the loss"
    )
    end = log["true_depth_m"][-1]
    assert end <= SURFACE_END_M + 0.05, f"{allocation} {hat} seed {seed}: ends at {end:.3f} m"


@pytest.mark.parametrize("preset", [None, "as_built"])
@pytest.mark.parametrize("hat", sorted(HATS))
def test_a_hat_that_stops_answering_with_its_motors_on_is_fought_by_the_other_eight(
    hat: str, preset: str | None
) -> None:
    """The HAT NACKs for good but its chip keeps driving (a broken bus wire to a powered HAT):
    its four motors keep their last throttles and nothing on the Pi can stop them. With `ft`
    the other eight surface the robot holding the heading it had when SURFACE began (the pair
    law's yaw authority is not enough for hat1: 106 deg, seed 1; README). Measured with ft, seed 1:
    0.24-0.38 deg; on a robot drawn as built, 1.93-2.61 deg, where the pair law turns 86 deg for
    hat2 and 145 deg for hat1."""
    summary, log = _hat_lost(hat, "surface", 1, "ft", kind="nack", preset=preset)
    (firing,) = summary["failsafes"]
    assert (firing["kind"], firing["action"]) == ("motor_hat_lost", "SURFACE"), firing
    _, heading = held_errors(log, HAT_LOST_AT_S)  # held on the way up, let go at the top
    assert heading <= 10.0, f"{hat}: want heading <= 10 deg, got {heading:.2f}"
    reached = log["true_depth_m"][log["t_s"] >= HAT_LOST_AT_S].min()
    assert reached <= 0.1 + SURFACE_NEAR_M, f"{hat}: want the top, got {reached:.3f} m"
    deepest = log["true_depth_m"][log["t_s"] >= HAT_LOST_AT_S].max()
    assert deepest <= 1.5 + 0.05, f"{hat}: sank to {deepest:.3f} m after the loss"


def figures(seeds: tuple[int, ...] = SEEDS) -> None:
    """The issue's figures for both allocators (not a test: python -m tests.scenarios.
    test_redundancy). Speeds along the mission x from 10 s; errors from 10 s on."""
    for seed in seeds:
        summary, log = run("straight", seed, failed=(5,))
        declared, after_s, v, end_v, depth, heading = monitor_figures(summary, log)
        print(
            f"ft    seed {seed}: M5 failed, not declared: monitor declared {declared}, "
            f"{after_s:.1f} s after driving it; {v:.4f} m/s from 10 s, {end_v:.4f} m/s over "
            f"the last 60 s; depth err {depth:.4f} m, heading err {heading:.2f} deg"
        )
    for allocation in ("pairs", "ft"):
        for seed in seeds:
            _, full = run("straight", seed, allocation)
            _, m5 = run("straight-m5-failed", seed, allocation)
            full_v, m5_v = speed_mps(full, 10.0), speed_mps(m5, 10.0)
            depth, heading = held_errors(m5, 10.0)
            turn, _ = run("heading-step-180", seed, allocation)
            (step,) = turn["steps"]
            print(
                f"{allocation:<5} seed {seed}: straight {full_v:.4f} m/s, M5 failed {m5_v:.4f} m/s"
                f" ({100 * m5_v / full_v:.1f} %), M5 depth err {depth:.4f} m, heading err"
                f" {heading:.2f} deg; 180 deg turn settles in {step['settle_s']} s"
                f" (overshoot {step['overshoot']} deg)"
            )


def hat_figures(seeds: tuple[int, ...] = SEEDS) -> None:
    """The lost HAT's figures (python -m tests.scenarios.test_redundancy hats): continue, the
    largest depth and heading errors from 5 s; surface, how far below 1.5 m it went after the
    loss, where it ends, the largest heading error against the heading held, and how far it
    fell back from the highest point it had reached (the bounce off the water line)."""
    for allocation, action in (("ft", "continue"), ("ft", "surface"), ("pairs", "surface")):
        for hat in sorted(HATS):
            for seed in seeds:
                summary, log = _hat_lost(hat, action, seed, allocation)
                fired = summary["failsafes"][0]["action"]
                if action == "continue" and fired == "NONE":
                    depth, heading = held_errors(log, 5.0)
                    print(
                        f"{allocation:<5} {action:<8} {hat} seed {seed}: {fired}, depth err"
                        f" {100 * depth:.2f} cm, heading err {heading:.2f} deg"
                    )
                    continue
                true = log["true_depth_m"][log["t_s"] >= HAT_LOST_AT_S]
                _, heading = held_errors(log, HAT_LOST_AT_S)
                print(
                    f"{allocation:<5} {action:<8} {hat} seed {seed}: {fired}, below 1.5 m"
                    f" {100 * max(0.0, true.max() - 1.5):.2f} cm, ends {true[-1]:.3f} m,"
                    f" fell back {100 * (true - np.minimum.accumulate(true)).max():.1f} cm,"
                    f" heading err {heading:.2f} deg"
                )


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["hats"]:
        hat_figures()
    else:
        figures()
