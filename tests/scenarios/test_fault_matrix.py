"""The fault matrix: every fault kind on every part, for 0.2 s and for 5 s, and every reset.

Acceptance item of the safety issue: "Each `fault` kind on each device, for 0.2 s: no failsafe;
for 5 s: the right failsafe or a recovery, logged; each `reset`: set up again within 1 s of the
chip answering, heading and depth still held (HAT reset: heading error back under 3 deg within
20 s)."

One scenario (hold at 1.5 m, turn to 30 deg, keep holding) takes one fault at FAULT_AT_S. Times
are made relative to the fault from the run's own logs: events.jsonl and telemetry.csv are both in
loop time, and the fault went in at the `ready` event's time + FAULT_AT_S. Each case runs once and
is shared by the tests that look at it (72 runs, about 100 s of wall time on one core).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hw_sim.chips.bno055 import SimBNO055
from hw_sim.chips.ms5837 import SimMS5837
from hw_sim.chips.pca9685 import SimPCA9685
from hw_sim.chips.sht31 import SimSHT31
from hw_sim.runner import run_scenario
from hw_sim.scenario import load_scenario
from hw_sim.world import SimWorld
from zodiaq_fw.command_link import RETRY_POLL_S
from zodiaq_fw.drivers.nanomodem import ACK_TIMEOUT_S
from zodiaq_fw.logs import read_telemetry

DEVICES = ("ms5837", "bno055", "sht31", "hat0", "hat1", "hat2", "modem")
KINDS = ("nack", "stuck", "garbage", "gone", "reset")
HATS = ("hat0", "hat1", "hat2")
SHORT_S, LONG_S = 0.2, 5.0
FAULT_AT_S = 30.0  # mission time of the fault (s after the daemon is ready)
SCENARIO_S = 90.0
# From power-up to the first ACK (s); the modem is back as soon as its fault window ends.
BOOT_S = {
    "ms5837": SimMS5837.BOOT_TIME_S,
    "bno055": SimBNO055.BOOT_TIME_S,
    "sht31": SimSHT31.BOOT_TIME_S,
    **dict.fromkeys(HATS, SimPCA9685.BOOT_TIME_S),
    "modem": 0.0,
}
DEPTH_HELD_M = 0.01  # the square path's bar
HEADING_HELD_DEG = 3.0
HAT_HEADING_BACK_S = 20.0  # a HAT reset: heading error under HEADING_HELD_DEG from then on
RESET_SET_UP_S = 1.0  # a reset part: 'recovered' this soon after it answers again
LONG_RECOVERED_S = 2.5  # a 5 s fault: 'recovered' this soon after (the SHT31 reads every 2 s)
HAT_ASLEEP_MAX_S = 0.1  # a HAT's outputs may not be switched off longer than this by a read fault

SCENARIO = """\
name: {name}
duration_s: {duration_s}
seed: 1
start: {{depth_m: 1.5, heading_deg: 0}}
plant: {{}}
commands:
  - {{at_s: 0, cmd: hold}}
  - {{at_s: 5, cmd: heading, heading_deg: 30, settle_s: 20}}
events:
  - {{at_s: {at_s}, fault: {{device: {device}, kind: {kind}, duration_s: {fault_s}}}}}
score_from_s: 5
"""
# The fault exploration's findings F3 and F3b (a stuck HAT falsely reported as recovered): a
# descent, where a heave motor sits at the cap, a heading motor barely moves and two are braked,
# so a chip frozen in it reads back what it is told for seconds; and the BLIND ascent after the
# depth sensor is gone, whose throttles are constant but for the heading hold's 0.003.
DESCENT = """\
name: {name}
duration_s: {duration_s}
seed: 1
start: {{depth_m: 0.8, heading_deg: 0}}
commands:
  - {{at_s: 0, cmd: hold}}
  - {{at_s: 10, cmd: depth, depth_m: 1.9}}
events:
  - {{at_s: {at_s}, fault: {{device: {device}, kind: {kind}, duration_s: {fault_s}}}}}
score_from_s: 5
"""
BLIND = """\
name: {name}
duration_s: {duration_s}
seed: 1
start: {{depth_m: 2.0, heading_deg: 0}}
commands:
  - {{at_s: 0, cmd: hold}}
events:
  - {{at_s: 20, fault: {{device: ms5837, kind: gone, duration_s: 50}}}}
  - {{at_s: {at_s}, fault: {{device: {device}, kind: {kind}, duration_s: {fault_s}}}}}
score_from_s: 5
"""
# name -> (template, duration_s)
SCENARIOS = {"turn": (SCENARIO, SCENARIO_S), "descent": (DESCENT, 35.0), "blind": (BLIND, 55.0)}


@dataclass(frozen=True)
class Outcome:
    """One run, every time in seconds after the fault went in."""

    case: str
    failsafes: tuple[tuple[str, str, float], ...]  # (kind, action, at_s) from the summary
    events: tuple[dict[str, Any], ...]  # fault / recovered / failsafe events from the fault on
    t_s: np.ndarray  # telemetry rows from the fault on
    depth_err_m: np.ndarray  # |true depth - depth setpoint| (nan: no setpoint)
    heading_err_deg: np.ndarray  # |true heading - heading setpoint| wrapped (nan: none)
    hat_asleep_s: dict[str, float]  # time each HAT had its outputs off (SLEEP), from the fault on
    mode: np.ndarray  # telemetry rows from the fault on
    driven_mask: np.ndarray  # telemetry rows from the fault on
    answers_s: float  # when the faulty part answers again

    def fired(self) -> list[tuple[str, str]]:
        return [(kind, action) for kind, action, _ in self.failsafes]

    def of(self, kind: str, part: str) -> list[float]:
        """Times of this part's events of this kind."""
        return [e["t_s"] for e in self.events if e["kind"] == kind and e.get("part") == part]

    def logged_failsafes(self) -> list[str]:
        return [e["failsafe"] for e in self.events if e["kind"] == "failsafe"]

    def max_after(self, err: np.ndarray, from_s: float = 0.0) -> float:
        window = err[self.t_s >= from_s]
        return float(np.nanmax(window)) if np.isfinite(window).any() else math.nan

    def shown(self) -> str:
        ev = [
            (round(e["t_s"], 3), e["kind"], e.get("part", e.get("failsafe"))) for e in self.events
        ]
        return f"{self.case}: failsafes {list(self.failsafes)}, events {ev}"


def _answers_s(device: str, kind: str, fault_s: float) -> float:
    boot = BOOT_S[device]
    if kind == "gone":
        return fault_s + boot
    if kind == "reset":
        return max(fault_s, boot)
    return fault_s


def _asleep_s(samples: list[tuple[float, bool]], from_s: float, until_s: float) -> float:
    """Time spent asleep on [from_s, until_s] from (time, asleep) samples at every change."""
    total, asleep, since = 0.0, False, from_s
    for t, now_asleep in samples:
        t = min(max(t, from_s), until_s)
        if asleep:
            total += t - since
        asleep, since = now_asleep, t
    if asleep:
        total += until_s - since
    return total


RUNS: dict[tuple[str, str, float, float, str], Outcome] = {}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Outcome]:
    base = tmp_path_factory.mktemp("fault-matrix")

    def get(
        device: str, kind: str, fault_s: float, at_s: float = FAULT_AT_S, scenario: str = "turn"
    ) -> Outcome:
        key = (device, kind, fault_s, at_s, scenario)
        if key not in RUNS:
            RUNS[key] = _run(base, *key)
        return RUNS[key]

    return get


def _run(
    base: Path, device: str, kind: str, fault_s: float, at_s: float, scenario: str = "turn"
) -> Outcome:
    name = f"{device}-{kind}-{fault_s:g}s-at{at_s:g}"
    name = name if scenario == "turn" else f"{scenario}-{name}"
    template, duration_s = SCENARIOS[scenario]
    path = base / f"{name}.yaml"
    path.write_text(
        template.format(
            name=name, duration_s=duration_s, at_s=at_s, device=device, kind=kind, fault_s=fault_s
        )
    )
    changes: dict[str, list[tuple[float, bool]]] = {hat: [] for hat in HATS}

    def watch_hats(world: SimWorld) -> None:
        for hat_name, hat in zip(HATS, world.hats):

            def on_change(_motor: int, _throttle: float | None, h=hat, n=hat_name) -> None:
                changes[n].append((world.now_s(), h.sleeping))

            hat.add_listener(on_change)

    s = run_scenario(load_scenario(str(path)), seed=1, log_dir=base, prepare_world=watch_hats)
    log = Path(s["log"])
    lines = [json.loads(line) for line in (log.parent / "events.jsonl").read_text().splitlines()]
    ready_s = next(e["t_s"] for e in lines if e["kind"] == "ready")
    fault_loop_s = ready_s + at_s
    events = tuple(
        {**e, "t_s": e["t_s"] - fault_loop_s}
        for e in lines
        if e["kind"] in ("fault", "recovered", "failsafe") and e["t_s"] >= fault_loop_s - 1e-6
    )
    tel = read_telemetry(log)
    t = np.asarray(tel["t_s"], float) - fault_loop_s
    after = t >= 0.0
    true_d, sp_d = np.asarray(tel["true_depth_m"]), np.asarray(tel["depth_sp_m"])
    true_h, sp_h = np.asarray(tel["true_heading_deg"]), np.asarray(tel["heading_sp_deg"])
    end_s = float(t[-1])
    return Outcome(
        case=name,
        failsafes=tuple(
            (f["kind"], f["action"], round(f["at_s"] - at_s, 2)) for f in s["failsafes"]
        ),
        events=events,
        t_s=t[after],
        depth_err_m=np.abs(true_d - sp_d)[after],
        heading_err_deg=np.abs((true_h - sp_h + 180.0) % 360.0 - 180.0)[after],
        hat_asleep_s={
            hat: _asleep_s([(c - fault_loop_s, a) for c, a in samples], 0.0, end_s)
            for hat, samples in changes.items()
        },
        mode=np.asarray(tel["mode"])[after],
        driven_mask=np.asarray(tel["driven_mask"]).astype(int)[after],
        answers_s=_answers_s(device, kind, fault_s),
    )


def _cases(kinds: tuple[str, ...], xfail: dict[tuple[str, str], str]) -> Iterator[Any]:
    for device in DEVICES:
        for kind in kinds:
            reason = xfail.get((device, kind))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            yield pytest.param(device, kind, marks=marks, id=f"{device}-{kind}")


# -- 0.2 s: ridden out ------------------------------------------------------------------------


@pytest.mark.parametrize(("device", "kind"), list(_cases(KINDS, {})))
def test_short_fault_fires_no_failsafe_and_holds(
    run: Callable[..., Outcome], device: str, kind: str
) -> None:
    o = run(device, kind, SHORT_S)
    assert o.failsafes == (), f"{o.case}: want no failsafe, got {list(o.failsafes)}"
    depth = o.max_after(o.depth_err_m)
    heading = o.max_after(o.heading_err_deg)
    assert depth <= DEPTH_HELD_M, f"{o.case}: want depth error <= {DEPTH_HELD_M} m, got {depth:.4f}"
    assert heading < HEADING_HELD_DEG, (
        f"{o.case}: want heading error < {HEADING_HELD_DEG} deg, got {heading:.2f}"
    )
    for part in {e["part"] for e in o.events if e["kind"] == "fault"}:
        faulted, back = o.of("fault", part)[-1], o.of("recovered", part)
        assert back and back[-1] >= faulted, (
            f"{o.shown()}\nwant a 'recovered' for {part} after its fault at {faulted:.2f} s, "
            f"got {back}"
        )


# -- 5 s: the right failsafe, or a recovery; logged -------------------------------------------

WANT_LONG: dict[str, list[tuple[str, str]]] = {
    "ms5837": [("depth_sensor_lost", "SURFACE")],
    "bno055": [("imu_lost", "NO_HEADING")],
    "sht31": [],  # hull data go stale; hull_sensor_lost only after 10 s without a valid reading
    "modem": [],  # link_loss only after link_loss_s (600 s)
}


def _want_long(device: str, kind: str) -> list[tuple[str, str]]:
    if device in HATS:
        # A HAT that fails its read-back for 1 s is lost: one that does not answer, one that
        # does not take writes (stuck), one whose two read-backs disagree (garbage).
        return [("motor_hat_lost", "SURFACE")]
    return WANT_LONG[device]


@pytest.mark.parametrize(("device", "kind"), list(_cases(KINDS, {})))
def test_long_fault_fires_the_right_failsafe(
    run: Callable[..., Outcome], device: str, kind: str
) -> None:
    o = run(device, kind, LONG_S)
    want = _want_long(device, kind)
    assert o.fired() == want, f"{o.case}: want failsafes {want}, got {list(o.failsafes)}"
    for fs_kind, _, at_s in o.failsafes:
        # Sensor timeouts are 1 s; a frozen MS5837 is noticed after 2 s, a lost HAT after 2 checks.
        assert 0.0 < at_s <= 3.5, f"{o.case}: want {fs_kind} within 3.5 s of the fault, got {at_s}"
    logged = o.logged_failsafes()
    assert logged == [k for k, _ in want], (
        f"{o.case}: want failsafe events {[k for k, _ in want]}, got {logged}"
    )


@pytest.mark.parametrize(("device", "kind"), list(_cases(KINDS, {})))
def test_long_fault_is_logged_and_recovered(
    run: Callable[..., Outcome], device: str, kind: str
) -> None:
    o = run(device, kind, LONG_S)
    faults = o.of("fault", device)
    assert faults and faults[0] <= LONG_S, (
        f"{o.shown()}\nwant a 'fault' event for {device} during the fault, got {faults}"
    )
    back = [t for t in o.of("recovered", device) if t >= o.answers_s]
    limit = o.answers_s + LONG_RECOVERED_S
    assert back and back[0] <= limit, (
        f"{o.shown()}\nwant 'recovered' for {device} between {o.answers_s:.2f} s (it answers "
        f"again) and {limit:.2f} s, got {o.of('recovered', device)}"
    )


@pytest.mark.parametrize("hat", HATS)
def test_hat_garbage_does_not_switch_its_motors_off(run: Callable[..., Outcome], hat: str) -> None:
    o = run(hat, "garbage", LONG_S)
    asleep = o.hat_asleep_s[hat]
    assert asleep <= HAT_ASLEEP_MAX_S, (
        f"{o.case}: want {hat}'s outputs off <= {HAT_ASLEEP_MAX_S} s (its writes work), "
        f"got {asleep:.2f} s"
    )


@pytest.mark.parametrize("after_s", [float(k) for k in range(10)])
def test_a_stuck_hat_is_seen_whatever_the_phase_of_the_full_check(
    run: Callable[..., Outcome], after_s: float
) -> None:
    """A HAT that stops taking writes for 5 s, starting anywhere between two of the 10 s full
    read-backs: the once-a-second check (MODE1 and the motor told most since it was last read
    back) finds it, the HAT is then read back whole until it passes, so the failsafe always comes
    within the matrix's 3.5 s (measured 1.1-2.2 s over 20 phases 0.5 s apart; reading MODE1
    alone, 12 of those 20 freezes were never seen)."""
    o = run("hat1", "stuck", LONG_S, FAULT_AT_S + after_s)
    assert [k for k, _, _ in o.failsafes] == ["motor_hat_lost"], f"{o.case}: {list(o.failsafes)}"
    assert 0.0 < o.failsafes[0][2] <= 3.5, f"{o.case}: want it within 3.5 s, got {o.failsafes}"


HAT_MOTOR_BITS = {"hat0": 0x00F, "hat1": 0x0F0, "hat2": 0xF00}  # driven_mask bits of its motors


@pytest.mark.parametrize(
    ("scenario", "hat", "at_s", "bar_s"),
    [
        # Measured 2.35 s (seeds 1-5: 1.3-2.35 s): the once-a-second check sees the freeze once
        # a motor is told 2 PWM steps away from what it holds, and 1 s later it is lost.
        pytest.param("descent", "hat1", 18.0, 3.5, id="descent"),
        # Measured 1.70 s (seeds 1-5: 1.65-1.7 s), BLIND's ascent going on (its throttles
        # constant but for the heading hold's 0.003).
        pytest.param("blind", "hat2", 40.0, 3.5, id="blind"),
    ],
)
def test_a_stuck_hat_whose_read_back_matches_is_not_recovered_but_lost(
    run: Callable[..., Outcome], scenario: str, hat: str, at_s: float, bar_s: float
) -> None:
    """A stuck chip frozen with registers that equal what it is told reads back right, and the
    set-up's writes are ACKed: neither makes it recovered (the exploration's F3: recovered over
    and over, the failsafe 7.6 s late; F3b: never lost while BLIND). It passes again only once
    a set-up's writes were seen to take, and its motors are reported undriven until then."""
    o = run(hat, "stuck", 30.0, at_s, scenario)
    hat_lost = [at for kind, _, at in o.failsafes if kind == "motor_hat_lost"]
    assert hat_lost and 0.0 < hat_lost[0] <= bar_s, (
        f"{o.shown()}\nwant motor_hat_lost within {bar_s} s of the freeze"
    )
    if scenario == "blind":
        lost_row = np.searchsorted(o.t_s, hat_lost[0])
        assert o.mode[lost_row] == "BLIND", f"{o.case}: want it lost while BLIND"
    assert o.of("recovered", hat) == [], f"{o.shown()}\nwant no 'recovered' while it is stuck"
    faulted = o.of("fault", hat)
    assert faulted, f"{o.shown()}\nwant a 'fault' for {hat}"
    undriven = o.driven_mask[o.t_s > faulted[0] + 0.05] & HAT_MOTOR_BITS[hat]
    assert np.all(undriven == 0), f"{o.case}: want {hat}'s motors undriven once it failed"


# -- resets: set up again within 1 s of answering, depth and heading held ---------------------

# Parts whose set-up a reset loses and that are read often enough to always notice one.
MUST_NOTICE_RESET = ("ms5837", "bno055", *HATS)
RESET_CASES = [
    *[pytest.param(device, SHORT_S, FAULT_AT_S, id=f"{device}-0.2s") for device in DEVICES],
    # The BNO055 boots for 0.65 s: a reset as long as its boot.
    pytest.param("bno055", 0.7, FAULT_AT_S, id="bno055-0.7s"),
    # The SHT31 read at +0.1 s fails; the next read is 2 s later.
    pytest.param("sht31", SHORT_S, FAULT_AT_S + 1.82, id="sht31-0.2s-read-in-window"),
]


@pytest.mark.parametrize(("device", "fault_s", "at_s"), RESET_CASES)
def test_reset_is_set_up_again_and_holds(
    run: Callable[..., Outcome], device: str, fault_s: float, at_s: float
) -> None:
    o = run(device, "reset", fault_s, at_s)
    assert o.failsafes == (), f"{o.case}: want no failsafe, got {list(o.failsafes)}"
    faults = o.of("fault", device)
    if device in MUST_NOTICE_RESET:
        assert faults, f"{o.shown()}\nwant a 'fault' event for {device}, got none"
    if faults:
        back = [t for t in o.of("recovered", device) if t >= o.answers_s]
        # The modem needs no set-up; its health poll sent during the reset is only given up
        # after ACK_TIMEOUT_S, and the next one follows RETRY_POLL_S later.
        extra_s = ACK_TIMEOUT_S + RETRY_POLL_S if device == "modem" else 0.0
        limit = o.answers_s + RESET_SET_UP_S + extra_s
        assert back and back[0] <= limit, (
            f"{o.shown()}\nwant 'recovered' for {device} by {limit:.2f} s (it answers at "
            f"{o.answers_s:.2f} s), got {o.of('recovered', device)}"
        )
    depth = o.max_after(o.depth_err_m)
    assert depth <= DEPTH_HELD_M, f"{o.case}: want depth error <= {DEPTH_HELD_M} m, got {depth:.4f}"
    settled = o.max_after(o.heading_err_deg, HAT_HEADING_BACK_S)
    assert settled < HEADING_HELD_DEG, (
        f"{o.case}: want heading error < {HEADING_HELD_DEG} deg from {HAT_HEADING_BACK_S} s after "
        f"the reset, got {settled:.2f}"
    )
    heading = o.max_after(o.heading_err_deg)
    assert heading < HEADING_HELD_DEG, (
        f"{o.case}: want heading error < {HEADING_HELD_DEG} deg throughout, got {heading:.2f}"
    )
