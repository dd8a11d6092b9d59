"""Every failsafe from a realistic fault, on the simulated robot in simulated time, seeds 1..5.

Each shipped failsafe-* scenario triggers one row of the table in zodiaq_fw/control/safety.py.
Figures come from the summary (failsafes, surfaced_at_s) and are re-checked from the telemetry
CSV alone where the row's action shows there (mode, fs_action, thr_*, health_*, true_*).
"""

from __future__ import annotations

import json
import threading
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from adafruit_motorkit import MotorKit

from hw_sim.runner import SimRunError, run_scenario
from hw_sim.scenario import load_scenario
from hw_sim.world import SimWorld
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.config import SafetyConfig
from zodiaq_fw.control.estimation import ENV_FROZEN_S
from zodiaq_fw.control.safety import ENV_MAX_AGE_S
from zodiaq_fw.logs import read_telemetry

SEEDS = (1, 2, 3, 4, 5)
CSV_TIME_STEP_S = 0.001  # the telemetry CSV's resolution of t_s
SAFETY = SafetyConfig()
SURFACED_M = 0.15
LOW_THROTTLE = 0.45  # motors at the surface: the bounded upward push, far below the 0.8 cap


@cache
def summary(name: str, seed: int, tmp: Path = RUNS_DIR) -> dict:
    return run_scenario(load_scenario(name), seed=seed, log_dir=Path(tmp))


def telemetry(s: dict) -> dict:
    return read_telemetry(s["log"])


def fired(s: dict) -> list[tuple[str, str]]:
    return [(f["kind"], f["action"]) for f in s["failsafes"]]


def first_latched_s(log: dict) -> float:
    """CSV time (s, loop time) of the first row with a failsafe latched."""
    rows = np.nonzero(log["failsafes"] > 0)[0]
    assert rows.size, "want a failsafe in the CSV"
    return float(log["t_s"][rows[0]])


def last_hull_change_s(log: dict, before_s: float) -> float:
    """CSV time of the last row before before_s whose hull humidity differs from the row before
    (the first tick after a new valid SHT31 reading: its noise makes every live reading new)."""
    t, rh = log["t_s"], log["rh_pct"]
    new = np.nonzero(np.diff(rh) != 0)[0] + 1
    return float(t[new[t[new] < before_s][-1]])


def max_throttle(log: dict, rows: np.ndarray) -> float:
    thr = np.array([log[f"thr_{i}"][rows] for i in range(1, 13)])
    return float(np.nanmax(np.abs(thr))) if thr.size else 0.0


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(
    ("name", "want"),
    [
        ("failsafe-leak", [("leak", "SURFACE")]),
        ("failsafe-over-temperature", [("over_temperature", "SURFACE")]),
        ("failsafe-max-depth", [("max_depth", "ASCEND")]),
        ("failsafe-link-loss", [("link_loss", "SURFACE")]),
        ("failsafe-endurance", [("endurance", "SURFACE"), ("endurance", "MOTORS_OFF")]),
        ("failsafe-depth-sensor-lost", [("depth_sensor_lost", "SURFACE")]),
        ("failsafe-imu-lost", [("imu_lost", "NO_HEADING")]),
        ("failsafe-motor-hat-lost", [("motor_hat_lost", "SURFACE")]),
        ("failsafe-unclean-restart", [("unclean_restart", "SURFACE")]),
        ("failsafe-hull-sensor-lost", [("hull_sensor_lost", "SURFACE")]),
    ],
)
def test_each_failsafe_fires_once_with_its_action(name: str, want: list, seed: int) -> None:
    s = summary(name, seed)
    assert fired(s) == want, f"{name} seed {seed}: want {want}, got {fired(s)}"
    if any(action == "SURFACE" for _, action in want):
        assert s["surfaced_at_s"] is not None, f"{name} seed {seed}: never surfaced"


@pytest.mark.parametrize("seed", SEEDS)
def test_leak_found_within_8_min_and_at_the_surface_within_90_s(seed: int) -> None:
    s = summary("failsafe-leak", seed)
    leak_s = 60.0
    at_s = s["failsafes"][0]["at_s"]
    assert at_s - leak_s <= 480.0, f"want the leak found within 8 min, got {at_s - leak_s:.0f} s"
    assert s["surfaced_at_s"] - at_s <= 90.0, (
        f"want at 0.15 m within 90 s, got {s['surfaced_at_s'] - at_s:.1f} s"
    )
    replies = [(e["command"], e["reply"]) for e in s["link"]["exchanges"]]
    assert ("depth", "NAK FAILSAFE_ACTIVE") in replies, f"want the dive refused, got {replies}"
    log = telemetry(s)
    up = np.nonzero(log["true_depth_m"] <= SURFACED_M)[0][0]
    later = np.arange(up + 400, len(log["t_s"]))  # 20 s after reaching the top
    assert set(log["mode"][i] for i in later) == {"SURFACE"}
    assert max_throttle(log, later) <= LOW_THROTTLE, "want low thrust once at the surface"


@pytest.mark.parametrize("seed", SEEDS)
def test_over_temperature_after_ten_seconds_at_60_c(seed: int) -> None:
    log = telemetry(summary("failsafe-over-temperature", seed))
    hot = np.nonzero(log["temp_c"] >= SAFETY.max_hull_temp_c)[0][0]
    delay_s = first_latched_s(log) - log["t_s"][hot]
    assert 10.0 <= delay_s <= 12.5, f"want 10 s at 60 C (+ one 2 s sample), got {delay_s:.2f} s"


@pytest.mark.parametrize("seed", SEEDS)
def test_max_depth_ascends_to_the_limit_and_refuses_deeper(seed: int) -> None:
    s = summary("failsafe-max-depth", seed)
    log = telemetry(s)
    end = log["t_s"] >= log["t_s"][-1] - 30.0
    depth = log["true_depth_m"][end]
    assert np.all(np.abs(depth - SAFETY.max_depth_m) <= 0.02), (
        f"want 2.5 m +- 2 cm at the end, got {depth.min():.3f}..{depth.max():.3f} m"
    )
    replies = [e["reply"] for e in s["link"]["exchanges"]]
    assert replies == ["ACK", "NAK OUT_OF_RANGE"], replies


@pytest.mark.parametrize("seed", SEEDS)
def test_link_loss_an_open_ended_accel_ends_and_the_robot_surfaces(seed: int) -> None:
    s = summary("failsafe-link-loss", seed)
    exchanges = s["link"]["exchanges"]
    assert exchanges[-1]["command"] == "stop" and exchanges[-1]["reply"] is None, exchanges
    accel_acked_s = exchanges[1]["sent_s"] + exchanges[1]["elapsed_s"]
    delay_s = s["failsafes"][0]["at_s"] - accel_acked_s
    assert 599.0 <= delay_s <= 605.0, f"want link_loss 600 s after the last frame, got {delay_s}"
    log = telemetry(s)
    t = log["t_s"] - log["t_s"][0]
    x, y = log["true_x_m"], log["true_y_m"]
    travelled = float(np.hypot(x[-1] - x[0], y[-1] - y[0]))
    assert travelled <= 6.0, f"want the accel ended after 120 s (< 6 m), got {travelled:.1f} m"
    late = (t > 300.0) & (t < 590.0)
    drift = float(np.hypot(np.ptp(x[late]), np.ptp(y[late])))
    assert drift <= 0.3, f"want the robot stopped after max_accel_s, moved {drift:.2f} m"


@pytest.mark.parametrize("seed", SEEDS)
def test_endurance_surfaces_then_stops_the_motors(seed: int) -> None:
    s = summary("failsafe-endurance", seed)
    times = [round(f["at_s"]) for f in s["failsafes"]]
    assert times == [300, 480], f"want 300 s (SURFACE) and 480 s (MOTORS_OFF), got {times}"
    log = telemetry(s)
    off = np.nonzero(log["fs_action"] == np.array("MOTORS_OFF"))[0]
    assert off.size and max_throttle(log, off) == 0.0, "want every motor off at the hard limit"


@pytest.mark.parametrize("seed", SEEDS)
def test_depth_sensor_lost_surfaces_blind_on_low_thrust_then_stops(seed: int) -> None:
    s = summary("failsafe-depth-sensor-lost", seed)
    assert 30.0 < s["failsafes"][0]["at_s"] <= 31.5, s["failsafes"]
    log = telemetry(s)
    blind = np.nonzero(np.array(log["mode"]) == "BLIND")[0]
    span_s = log["t_s"][blind[-1]] - log["t_s"][blind[0]]
    # The CSV keeps t_s to the millisecond (logs.py), so two rounded times may span the limit.
    assert span_s <= SAFETY.blind_ascent_s + CSV_TIME_STEP_S, (
        f"want a bounded blind ascent, got {span_s:.1f} s"
    )
    assert max_throttle(log, blind) <= SAFETY.blind_ascent_throttle + 1e-9
    after = np.arange(blind[-1] + 1, len(log["t_s"]))
    assert after.size and max_throttle(log, after) == 0.0, "want motors off after the ascent"
    assert np.all(log["health_ms5837"][blind] == 2), "want the depth sensor reported lost"
    assert np.all(np.isnan(log["depth_m"][blind])), "want the depth logged unknown, not a guess"


@pytest.mark.parametrize("seed", SEEDS)
def test_imu_lost_keeps_depth_and_stops_heading_and_planar_motion(seed: int) -> None:
    s = summary("failsafe-imu-lost", seed)
    assert 40.0 < s["failsafes"][0]["at_s"] <= 41.5, s["failsafes"]
    replies = [(e["command"], e["reply"]) for e in s["link"]["exchanges"]]
    assert replies[-1] == ("accel", "NAK FAILSAFE_ACTIVE"), replies
    log = telemetry(s)
    lost = log["failsafes"] > 0
    assert np.all(np.abs(log["true_depth_m"][lost] - 1.5) <= 0.02), "want depth held at 1.5 m"
    assert np.all(np.isnan(log["heading_sp_deg"][lost])), "want no heading setpoint"
    assert np.all(log["accel_x_mps2"][lost] == 0.0), "want planar motion stopped"


@pytest.mark.parametrize("seed", SEEDS)
def test_motor_hat_lost_its_motors_undriven_and_the_robot_surfaces(seed: int) -> None:
    s = summary("failsafe-motor-hat-lost", seed)
    assert 30.0 < s["failsafes"][0]["at_s"] <= 33.0, s["failsafes"]
    log = telemetry(s)
    lost = log["failsafes"] > 0
    assert np.all(log["health_hat1"][lost] == 2)
    driven = log["driven_mask"][lost].astype(int)
    assert np.all(driven & 0x0F0 == 0), "want M5..M8 reported undriven"
    assert np.all(driven & 0xF0F == 0xF0F), "want the other eight driven"


@pytest.mark.parametrize("seed", SEEDS)
def test_hull_sensor_lost_surfaces_10_s_after_its_last_reading_and_clears_once_back(
    seed: int,
) -> None:
    s = summary("failsafe-hull-sensor-lost", seed)
    log = telemetry(s)
    latched_s = first_latched_s(log)
    silent_s = latched_s - last_hull_change_s(log, latched_s)
    # One control tick (0.05 s) past ENV_MAX_AGE_S, give or take the CSV's rounding.
    assert ENV_MAX_AGE_S <= silent_s + CSV_TIME_STEP_S <= ENV_MAX_AGE_S + 1.0, silent_s
    assert s["surfaced_at_s"] is not None and s["surfaced_at_s"] - s["failsafes"][0]["at_s"] <= 90
    replies = [(e["command"], e["reply"]) for e in s["link"]["exchanges"]]
    assert replies == [
        ("hold", "ACK"),
        ("clear", "NAK FAILSAFE_ACTIVE"),  # at 90 s: the SHT31 is still gone
        ("clear", "ACK"),  # at 150 s: it answers again
        ("depth", "ACK"),
    ], replies
    latched = log["failsafes"] > 0
    assert np.any(log["health_sht31"][latched] == 2), "want the SHT31 reported lost"
    assert log["failsafes"][-1] == 0 and np.all(log["health_sht31"][-100:] == 0)


@pytest.mark.parametrize(
    ("kind", "silent_max_s"),
    [
        ("gone", ENV_MAX_AGE_S + 1.0),
        # Frozen: the readings are the same from the fault on, but refused only once unchanged
        # for ENV_FROZEN_S, so the last one taken counts from up to that much after the change.
        ("stuck", ENV_MAX_AGE_S + ENV_FROZEN_S),
    ],
)
def test_a_leak_with_the_hull_sensor_lost_mid_dive_still_surfaces(
    kind: str, silent_max_s: float, tmp_path: Path
) -> None:
    """The exploration's finding F5: the SHT31 lost at 1.6 m, then a leak of 3 %RH/min that it
    cannot see. Before hull_sensor_lost nothing fired until link_loss at 600 s."""
    path = tmp_path / f"hull-{kind}-then-leak.yaml"
    path.write_text(
        f"""\
name: hull-{kind}-then-leak
duration_s: 150
seed: 1
start: {{depth_m: 1.6, heading_deg: 30}}
commands:
  - {{at_s: 0, cmd: hold}}
events:
  - {{at_s: 30, fault: {{device: sht31, kind: {kind}, duration_s: 120}}}}
  - {{at_s: 60, leak: {{rh_pct_per_min: 3}}}}
score_from_s: 5
"""
    )
    s = run_scenario(load_scenario(str(path)), log_dir=tmp_path)
    assert fired(s) == [("hull_sensor_lost", "SURFACE")], fired(s)
    log = telemetry(s)
    latched_s = first_latched_s(log)
    silent_s = latched_s - last_hull_change_s(log, latched_s)
    assert ENV_MAX_AGE_S <= silent_s + CSV_TIME_STEP_S <= silent_max_s, silent_s
    assert s["surfaced_at_s"] is not None and s["surfaced_at_s"] - s["failsafes"][0]["at_s"] <= 90


def test_loop_stall_the_watchdog_thread_stops_the_motors(tmp_path: Path) -> None:
    """The IMU hangs the bus for 1.5 s of wall time: the control task is blocked."""
    by_watchdog: dict[int, float | None] = {}

    def watch(world: SimWorld) -> None:
        def on_change(motor: int, throttle: float | None, first: int) -> None:
            if threading.current_thread().name == "loop-watchdog":
                by_watchdog[first + motor] = throttle

        for index, hat in enumerate(world.hats):
            hat.add_listener(lambda motor, thr, first=4 * index: on_change(motor, thr, first))

    s = run_scenario(load_scenario("failsafe-loop-stall"), log_dir=tmp_path, prepare_world=watch)
    assert fired(s) == [("loop_stall", "SURFACE")] and s["surfaced_at_s"] is not None, s
    # While the loop was blocked, the watchdog thread itself wrote the motors to zero (only the
    # motors that were turning change at the chip).
    assert by_watchdog, "want the watchdog thread to have stopped the turning motors"
    assert all(t == 0.0 for t in by_watchdog.values()), by_watchdog


@pytest.mark.parametrize("signal", ["TERM", "INT", "HUP", "QUIT"])
def test_a_signal_mid_mission_stops_the_motors_and_exits_0(signal: str, tmp_path: Path) -> None:
    base = (Path(__file__).parents[2] / "hw_sim" / "scenarios" / "signal-term.yaml").read_text()
    path = tmp_path / f"signal-{signal.lower()}.yaml"
    path.write_text(
        base.replace("name: signal-term", f"name: signal-{signal.lower()}").replace(
            "signal: TERM", f"signal: {signal}"
        )
    )
    s = run_scenario(load_scenario(str(path)), log_dir=tmp_path)  # raises unless exit 0
    (sig,) = s["signals"]
    assert sig["motors_zero_after_s"] is not None and sig["motors_zero_after_s"] <= 0.1, sig
    events = [json.loads(line) for line in (Path(s["log"]).parent / "events.jsonl").open()]
    assert events[-1]["kind"] == "stop" and f"SIG{signal}" in events[-1]["msg"], events[-1]


@pytest.mark.parametrize("seed", SEEDS)
def test_killed_mid_dive_every_line_parses_and_the_restart_surfaces(seed: int) -> None:
    s = summary("failsafe-unclean-restart", seed)
    assert s["restarts"] == 1, s["restarts"]
    killed = Path(s["log"]).parent
    log = read_telemetry(killed / "telemetry.csv")  # drops a cut last line, else raises
    assert log["t_s"].size > 0 and log["t_s"][-1] <= log["t_s"][0] + 45.0
    for line in (killed / "events.jsonl").read_text().splitlines():
        json.loads(line)
    assert not any(json.loads(x)["kind"] == "stop" for x in (killed / "events.jsonl").open())
    restarted = read_telemetry(killed / "restart-1" / "telemetry.csv")
    assert "SURFACE" in set(restarted["mode"]), "want the restarted daemon surfacing"


def test_a_missing_hat_at_start_leaves_no_motor_turning(tmp_path: Path) -> None:
    """A killed run left M1..M8 at +-0.8, then HAT 0x62 stops answering before the restart."""

    def killed_run_then_unplugged(world: SimWorld) -> None:
        for address in (0x60, 0x61):
            kit = MotorKit(i2c=world.bus, address=address)
            for channel in range(1, 5):
                getattr(kit, f"motor{channel}").throttle = 0.8 if channel % 2 else -0.8
        world.bus.detach(0x62)

    world_seen: list[SimWorld] = []

    def prepare(world: SimWorld) -> None:
        killed_run_then_unplugged(world)
        world_seen.append(world)

    with pytest.raises(SimRunError, match=r"@0x62"):
        run_scenario(load_scenario("square"), log_dir=tmp_path, prepare_world=prepare)
    turning = [t for t in world_seen[0].decoded_throttles()[:8] if t not in (0.0, None)]
    assert turning == [], f"want M1..M8 stopped, got {world_seen[0].decoded_throttles()}"
    events = [json.loads(x) for x in (tmp_path / "square-seed1" / "events.jsonl").open()]
    motors = [e["msg"] for e in events if e["kind"] == "motors"]
    assert motors and motors[0].startswith("motors stopped except M9, M10, M11, M12"), motors
    assert "all motors stopped" not in motors, motors
