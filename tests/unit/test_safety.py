"""Failsafe rules and pre-arm checks on state snapshots: pure, no hardware, no time."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from zodiaq_fw.config import SafetyConfig
from zodiaq_fw.control.safety import (
    ENV_MAX_AGE_S,
    Action,
    FailsafeKind,
    Safety,
    Snapshot,
    prearm,
    unclean_restart,
)
from zodiaq_fw.link.commands import NakReason

CFG = SafetyConfig()  # the shipped defaults (config/zodiaq.yaml repeats them)


def snap(now_s: float = 100.0, **changes: object) -> Snapshot:
    """A healthy robot holding 1.5 m, armed for 60 s, link heard 10 s ago."""
    base = Snapshot(
        now_s=now_s,
        depth_m=1.5,
        depth_age_s=0.05,
        imu_age_s=0.05,
        hull_temp_c=30.0,
        hull_rh_pct=40.0,
        link_age_s=10.0,
        armed_s=60.0,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


# The daemon's snapshot of a hull sensor silent for just over ENV_MAX_AGE_S: no values either.
HULL_LOST = {"hull_age_s": ENV_MAX_AGE_S + 0.05, "hull_temp_c": None, "hull_rh_pct": None}


def kinds(safety: Safety) -> set[str]:
    return {k.label for k in safety.latched}


@pytest.mark.parametrize(
    ("changes", "kind", "action"),
    [
        ({"hull_rh_pct": 85.0}, FailsafeKind.LEAK, Action.SURFACE),
        ({"depth_m": 2.71}, FailsafeKind.MAX_DEPTH, Action.ASCEND),
        ({"link_age_s": 600.0}, FailsafeKind.LINK_LOSS, Action.SURFACE),
        ({"armed_s": 3000.0}, FailsafeKind.ENDURANCE, Action.SURFACE),
        ({"armed_s": 3600.0}, FailsafeKind.ENDURANCE, Action.MOTORS_OFF),
        ({"depth_age_s": 1.0}, FailsafeKind.DEPTH_SENSOR_LOST, Action.SURFACE),
        ({"imu_age_s": 1.0}, FailsafeKind.IMU_LOST, Action.NO_HEADING),
        ({"hats_lost": (0x61,)}, FailsafeKind.MOTOR_HAT_LOST, Action.SURFACE),
        ({"loop_stalled": True}, FailsafeKind.LOOP_STALL, Action.SURFACE),
        (HULL_LOST, FailsafeKind.HULL_SENSOR_LOST, Action.SURFACE),
    ],
)
def test_each_rule_fires_once_with_its_action(
    changes: dict[str, object], kind: FailsafeKind, action: Action
) -> None:
    safety = Safety(CFG)
    assert safety.update(snap(100.0)) == [], "want a healthy robot to fire nothing"
    fired = safety.update(snap(101.0, **changes))
    assert [(f.kind, f.action) for f in fired] == [(kind, action)], fired
    assert fired[0].cause, "want the cause in words"
    assert safety.update(snap(102.0, **changes)) == [], "want it to fire once, not every tick"
    assert safety.action is action and safety.mask == 1 << kind


def test_just_below_each_threshold_nothing_fires() -> None:
    safety = Safety(CFG)
    near = snap(
        depth_m=2.69,
        link_age_s=599.0,
        armed_s=2999.0,
        depth_age_s=0.99,
        imu_age_s=0.99,
        hull_rh_pct=84.9,
        hull_temp_c=59.9,
        hull_age_s=ENV_MAX_AGE_S,
    )
    assert safety.update(near) == []


def test_endurance_escalates_from_surface_to_motors_off() -> None:
    safety = Safety(CFG)
    first = safety.update(snap(armed_s=3100.0))
    second = safety.update(snap(101.0, armed_s=3600.0))
    assert [f.action for f in first + second] == [Action.SURFACE, Action.MOTORS_OFF]
    assert safety.action is Action.MOTORS_OFF


def test_over_temperature_needs_ten_seconds() -> None:
    safety = Safety(CFG)
    for t in np.arange(0.0, 10.0, 0.5):
        assert safety.update(snap(float(t), hull_temp_c=61.0)) == [], t
    fired = safety.update(snap(10.0, hull_temp_c=61.0))
    assert [f.kind for f in fired] == [FailsafeKind.OVER_TEMPERATURE]


def test_a_cool_moment_restarts_the_temperature_clock() -> None:
    safety = Safety(CFG)
    for t in np.arange(0.0, 9.0, 0.5):
        safety.update(snap(float(t), hull_temp_c=61.0))
    safety.update(snap(9.0, hull_temp_c=59.0))
    for t in np.arange(9.5, 19.0, 0.5):
        assert safety.update(snap(float(t), hull_temp_c=61.0)) == [], t


def _humidity_run(rh_of_t: object, seconds: float, seed: int = 1) -> tuple[Safety, float | None]:
    """Feed the SHT31's 0.5 Hz samples (noise 0.1 %RH); when did the leak rule fire?"""
    rng = np.random.default_rng(seed)
    safety = Safety(CFG)
    for t in np.arange(0.0, seconds, 2.0):
        rh = rh_of_t(float(t)) + 0.1 * float(rng.standard_normal())  # type: ignore[operator]
        fired = safety.update(snap(float(t), hull_rh_pct=rh, env_sample_new=True))
        if fired:
            return safety, float(t)
    return safety, None


def test_a_leak_ramp_of_1_5_pct_per_min_is_found_by_its_rate_within_three_minutes() -> None:
    start_s = 300.0

    def ramp(t: float) -> float:
        return 40.0 + max(0.0, t - start_s) * 1.5 / 60.0

    safety, fired_s = _humidity_run(ramp, 3600.0)
    assert fired_s is not None and fired_s - start_s <= 180.0, f"fired at {fired_s}"
    assert "rising" in safety.latched[FailsafeKind.LEAK].cause


def test_humidity_above_the_baseline_is_a_leak() -> None:
    _, fired_s = _humidity_run(lambda t: 40.0 if t < 100.0 else 50.5, 200.0)
    assert fired_s is not None and 100.0 <= fired_s <= 102.0, fired_s


@pytest.mark.parametrize("seed", range(1, 6))
def test_no_false_leak_on_two_hours_of_noise(seed: int) -> None:
    _, fired_s = _humidity_run(lambda t: 40.0, 7200.0, seed)
    assert fired_s is None, f"false leak at {fired_s} s"


def test_a_slowly_drying_hull_is_no_leak() -> None:
    # The electronics warm the hull: humidity falls 0.5 %RH/min for an hour.
    _, fired_s = _humidity_run(lambda t: 60.0 - 0.5 * t / 60.0 if t < 3600 else 30.0, 7200.0)
    assert fired_s is None, fired_s


def test_latched_until_the_cause_is_gone_and_cleared() -> None:
    safety = Safety(CFG)
    safety.update(snap(hull_rh_pct=90.0, depth_age_s=2.0))
    assert kinds(safety) == {"leak", "depth_sensor_lost"}
    cleared, kept = safety.clear(snap(hull_rh_pct=90.0))
    assert [k.label for k in cleared] == ["depth_sensor_lost"] and [k.label for k in kept] == [
        "leak"
    ]
    safety.update(snap(hull_rh_pct=40.0))
    assert kinds(safety) == {"leak"}, "want it latched while nobody cleared it"
    cleared, kept = safety.clear(snap(hull_rh_pct=40.0))
    assert kept == [] and safety.action is Action.NONE


def test_the_strongest_action_wins() -> None:
    safety = Safety(CFG)
    safety.update(snap(imu_age_s=5.0, depth_m=2.8))
    assert safety.action is Action.ASCEND
    safety.update(snap(101.0, imu_age_s=5.0, depth_m=2.8, link_age_s=700.0))
    assert safety.action is Action.SURFACE


def test_no_depth_known_means_no_max_depth_rule() -> None:
    safety = Safety(CFG)
    fired = safety.update(snap(depth_m=30.0, depth_age_s=5.0))
    assert [f.kind for f in fired] == [FailsafeKind.DEPTH_SENSOR_LOST]


def test_prearm_names_the_first_failed_check() -> None:
    assert prearm(snap(), CFG) is None
    cases = [
        ({"zero_age_s": None}, NakReason.PREARM_DEPTH_ZERO),
        ({"zero_age_s": CFG.zero_max_age_s + 1.0}, NakReason.PREARM_DEPTH_ZERO),
        ({"depth_age_s": 1.5}, NakReason.PREARM_DEPTH),
        ({"imu_age_s": 1.5}, NakReason.PREARM_IMU),
        ({"mag_calibrated": False}, NakReason.PREARM_IMU),
        ({"hull_rh_pct": 90.0}, NakReason.PREARM_HULL),
        ({"hull_temp_c": None}, NakReason.PREARM_HULL),
        ({"hats_lost": (0x62,)}, NakReason.PREARM_MOTORS),
        ({"link_key_loaded": False}, NakReason.PREARM_LINK),
    ]
    for changes, want in cases:
        got = prearm(snap(**changes), CFG)
        assert got is want, f"{changes}: want {want.name}, got {got}"


def test_failsafe_bits_fit_the_status_mask() -> None:
    assert max(FailsafeKind) < 16 and len({k.label for k in FailsafeKind}) == len(FailsafeKind)


@pytest.mark.parametrize(
    ("action", "holdable", "want"),
    [
        ("surface", True, Action.SURFACE),
        ("continue", False, Action.SURFACE),
        ("continue", True, Action.NONE),
    ],
)
def test_a_lost_hat_may_be_flown_on_when_the_rest_hold(
    action: str, holdable: bool, want: Action
) -> None:
    safety = Safety(dataclasses.replace(CFG, hat_lost_action=action))
    lost = {"hats_lost": (0x60,), "hats_lost_holdable": holdable}
    (fired,) = safety.update(snap(101.0, **lost))
    assert fired.kind is FailsafeKind.MOTOR_HAT_LOST and fired.action is want, fired
    assert safety.mask == 1 << FailsafeKind.MOTOR_HAT_LOST, "reported either way"
    if want is Action.NONE:  # another HAT lost, the rest no longer hold: it surfaces then
        (worse,) = safety.update(snap(102.0, hats_lost=(0x60, 0x62)))
        assert worse.action is Action.SURFACE, worse


@pytest.mark.parametrize(
    ("where", "fires"),
    [
        ({}, True),  # holding at 1.5 m
        ({"armed_s": None}, True),  # IDLE, but under water: it cannot see a leak either
        ({"armed_s": None, "depth_m": 0.2}, False),  # IDLE at the surface: pre-arm's job
        ({"armed_s": None, "depth_m": None}, False),  # IDLE, depth never known
        ({"depth_m": 0.1}, True),  # surfacing: still out of IDLE
    ],
)
def test_a_lost_hull_sensor_surfaces_out_of_idle_or_under_water(
    where: dict[str, object], fires: bool
) -> None:
    safety = Safety(CFG)
    fired = safety.update(snap(**{**HULL_LOST, **where}))
    want = [(FailsafeKind.HULL_SENSOR_LOST, Action.SURFACE)] if fires else []
    assert [(f.kind, f.action) for f in fired] == want, fired


def test_a_hull_sensor_never_heard_is_lost_too() -> None:
    safety = Safety(CFG)
    (fired,) = safety.update(snap(**{**HULL_LOST, "hull_age_s": float("inf")}))
    assert fired.kind is FailsafeKind.HULL_SENSOR_LOST and "ever" in fired.cause, fired


def test_a_lost_hull_sensor_clears_once_it_answers_again() -> None:
    safety = Safety(CFG)
    safety.update(snap(100.0, **HULL_LOST))
    cleared, kept = safety.clear(snap(101.0, **{**HULL_LOST, "hull_age_s": 11.0}))
    assert cleared == [] and kept == [FailsafeKind.HULL_SENSOR_LOST], "still lost: refused"
    back = snap(103.0, hull_age_s=0.5)
    assert safety.update(back) == [] and kinds(safety) == {"hull_sensor_lost"}, "latched"
    cleared, kept = safety.clear(back)
    assert cleared == [FailsafeKind.HULL_SENSOR_LOST] and kept == []
    assert safety.action is Action.NONE


def test_a_lost_hull_sensor_clears_in_idle_at_the_surface() -> None:
    """The robot came up and the operator stopped it: the sensor is still silent, but pre-arm
    refuses the next dive (PREARM_HULL), so nothing is left for the failsafe to guard."""
    safety = Safety(CFG)
    safety.update(snap(100.0, **HULL_LOST))
    up = snap(200.0, **{**HULL_LOST, "hull_age_s": 110.0, "armed_s": None, "depth_m": 0.1})
    cleared, kept = safety.clear(up)
    assert cleared == [FailsafeKind.HULL_SENSOR_LOST] and kept == []
    assert prearm(up, CFG) is NakReason.PREARM_HULL


@pytest.mark.parametrize(
    ("depth_m", "waited_s", "want"),
    [
        (1.8, 0.1, "restarted at 1.80 m"),  # an estimate under water: surface
        (0.2, 0.1, ""),  # out of the water: nothing to do
        (None, 0.5, None),  # no estimate yet: wait
        (None, 1.0, "the depth is unknown"),  # none after the wait: surface, blind if need be
        (0.2, 5.0, ""),  # an estimate decides, however late
    ],
)
def test_an_unclean_restart_surfaces_under_water_or_with_no_estimate_in_time(
    depth_m: float | None, waited_s: float, want: str | None
) -> None:
    cause = unclean_restart(depth_m, waited_s, wait_s=1.0)
    if want is None or want == "":
        assert cause == want
    else:
        assert cause is not None and want in cause, cause
