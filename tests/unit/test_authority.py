"""Full-authority moves (issue 10 item 5): axis limits from the allocators, the cascade limits
derived from them, and the pilot recomputing them per failed set."""

import itertools
import math

import numpy as np
import pytest

from zodiaq_fw.control.allocation import pair_axis_limits
from zodiaq_fw.control.allocation_ft import (
    FtModel,
    SpinState,
    _reaches,
    allocate_ft,
    axis_limits,
    present_limits,
    start_spins,
)
from zodiaq_fw.control.controllers import CascadeAxis, CascadeGains, authority_limits
from zodiaq_fw.control.pilot import Pilot, PilotParams
from zodiaq_fw.geometry import PairMixingModel, face_normals_rule

K_F, K_Q = 3.313e-3, 3.231e-4
CM_OFFSET_M = np.array([0.0, 0.0, -0.035])
OMEGA_MAX_RADPS, CAP = 13.614, 0.8
CAP_RADPS = CAP * OMEGA_MAX_RADPS
MODEL = FtModel.build(face_normals_rule(), K_F, K_Q, CM_OFFSET_M, CAP_RADPS)
MIXING = PairMixingModel.build(face_normals_rule(), K_F, K_Q, CM_OFFSET_M)
# config/zodiaq.yaml robot section: heave (N s/m, N s^2/m^2) and yaw (N m s/rad, N m s^2/rad^2).
HEAVE_DRAG, YAW_DRAG = (0.2, 50.47), (0.002, 0.2496)
HEAVE_INERTIA, YAW_INERTIA = 10.75 + 4.35, 0.17


def _exhaustive(failed: tuple[int, ...]) -> tuple[float, float, float]:
    """axis_limits' answer from all 4096 spin patterns (no local search)."""
    bound = np.ones(12)
    bound[[m - 1 for m in failed]] = 0.0
    patterns = np.array(list(itertools.product((1.0, -1.0), repeat=12)))
    reach = np.vstack([_reaches(MODEL, chunk, bound) for chunk in np.array_split(patterns, 16)])
    best = reach.max(axis=0)
    fz, tz = MODEL.row_scale[3], MODEL.row_scale[0]
    return best[0] * fz, best[1] * fz, min(best[2], best[3]) * tz


def test_limits_with_all_motors_are_model_md_figures() -> None:
    fz_up, fz_down, tz = axis_limits(MODEL)
    # model.md 6: LP over all spin choices, 0.1044 N of heave, 0.0228 N m of yaw.
    assert fz_up == pytest.approx(0.1044, abs=5e-5) and fz_down == pytest.approx(fz_up)
    assert tz == pytest.approx(0.0228, abs=5e-5)
    p_up, p_down, p_tz = pair_axis_limits(MIXING, CAP_RADPS)
    # model.md 4: the pair law's 0.0818 N and 0.00647 N m.
    assert p_up == pytest.approx(0.0818, abs=5e-5) and p_down == p_up
    assert p_tz == pytest.approx(0.00647, abs=5e-6)
    assert 3.3 < tz / p_tz < 3.7, f"want about 3.5x the pair law's yaw, got {tz / p_tz}"


@pytest.mark.parametrize("failed", [(), (5,), (2,), (1, 2, 3, 4), (5, 6, 7, 8), (3, 8, 11)])
def test_limits_are_the_best_of_every_spin_pattern(failed: tuple[int, ...]) -> None:
    got, want = axis_limits(MODEL, failed), _exhaustive(failed)
    assert got == pytest.approx(want, rel=1e-9), f"failed {failed}: want {want}, got {got}"


@pytest.mark.parametrize("motor", range(1, 13))
def test_a_failed_motor_lowers_the_limits(motor: int) -> None:
    full = np.array(axis_limits(MODEL))
    less = np.array(axis_limits(MODEL, (motor,)))
    assert np.all(np.isfinite(less)) and np.all(less > 0.0), less
    assert np.all(less <= full + 1e-12) and np.any(less < 0.9 * full), (motor, less, full)


def test_no_live_span_gives_no_authority() -> None:
    assert axis_limits(MODEL, tuple(range(1, 13))) == (0.0, 0.0, 0.0)


def test_authority_limits_balance_drag_and_give_the_acceleration() -> None:
    force, margin = 0.1, 0.8
    rate, accel = authority_limits(force, HEAVE_INERTIA, *HEAVE_DRAG, margin)
    lin, quad = HEAVE_DRAG
    assert lin * rate + quad * rate * rate == pytest.approx(margin * force, rel=1e-12)
    assert accel == pytest.approx(margin * force / HEAVE_INERTIA, rel=1e-12)
    assert authority_limits(0.0, HEAVE_INERTIA, *HEAVE_DRAG, margin) == (0.0, 0.0)


def test_cascade_feeds_the_drag_forward_at_cruise() -> None:
    lin, quad = HEAVE_DRAG
    rate, accel = authority_limits(0.1, HEAVE_INERTIA, lin, quad, 0.8)
    gains = CascadeGains(0.4, 1.0, 0.05, rate, accel, HEAVE_INERTIA, 0.06, lin, quad)
    axis = CascadeAxis(gains)
    # Far from the target, moving at the limit: the output is the drag there, what holds it.
    out = axis.update(1.0, rate, 0.05, granted=True)
    assert out == pytest.approx(0.8 * 0.1, rel=1e-9), out
    assert axis.integral == 0.0, "no integration at the speed limit"
    # Braking: the setpoint is sqrt(2 a e) with the derived acceleration.
    assert axis.rate_setpoint(-0.1) == pytest.approx(-math.sqrt(2 * accel * 0.1))


def test_present_limits_are_the_present_spins_reach() -> None:
    state = allocate_ft(MODEL, [[0.0, 0.0, 0.0, -0.05]], SpinState.initial()).state
    reach = _reaches(MODEL, state.spins[None], np.ones(12))[0]
    want = (
        reach[0] * MODEL.row_scale[3],
        reach[1] * MODEL.row_scale[3],
        min(reach[2], reach[3]) * MODEL.row_scale[0],
    )
    assert present_limits(MODEL, state) == pytest.approx(want, rel=1e-9)
    assert present_limits(MODEL, SpinState.initial()) is None, "no facets before an allocation"


def test_start_spins_give_the_most_heave_both_ways() -> None:
    pair = _reaches(MODEL, SpinState.initial().spins[None], np.ones(12))[0]
    start = _reaches(MODEL, start_spins(MODEL)[None], np.ones(12))[0]
    best_up, best_down, _ = axis_limits(MODEL)
    assert start[0] * MODEL.row_scale[3] == pytest.approx(best_up, rel=1e-9)
    assert start[1] * MODEL.row_scale[3] == pytest.approx(best_down, rel=1e-9)
    assert np.all(start >= pair - 1e-12), f"no axis below the pair law spins': {start} {pair}"


def _pilot(ft: bool, rate_cap: float = 1.0) -> Pilot:
    def gains(inertia: float) -> CascadeGains:
        return CascadeGains(0.4, 1.0, 0.05, rate_cap, 1.0, inertia, 0.06)

    return Pilot(
        PilotParams(
            mixing=MIXING,
            mass_kg=10.75,
            omega_max_radps=OMEGA_MAX_RADPS,
            cap=CAP,
            thrust_curve="quadratic",
            depth=gains(HEAVE_INERTIA),
            heading=gains(YAW_INERTIA),
            ft=MODEL if ft else None,
            heave_drag=HEAVE_DRAG,
            yaw_drag=YAW_DRAG,
            authority_margin=0.8,
        )
    )


def test_pilot_derives_the_limits_per_allocator_and_failed_set() -> None:
    ft, pairs = _pilot(ft=True), _pilot(ft=False)
    for pilot, allocator_limits in (
        (ft, axis_limits(MODEL)),
        (pairs, pair_axis_limits(MIXING, CAP_RADPS)),
    ):
        _, _, tz = allocator_limits
        want_rate, _ = authority_limits(tz, YAW_INERTIA, *YAW_DRAG, 0.8)
        assert pilot.heading_axis.gains.rate_max == pytest.approx(want_rate, rel=1e-12)
    assert ft.heading_axis.gains.rate_max > 1.8 * pairs.heading_axis.gains.rate_max
    before = ft.heading_axis.gains.rate_max
    ft.set_failed([2])  # the bottom motor: less upward heave, the same downward
    assert ft.heading_axis.gains.rate_max < before
    fz_up, fz_down, _ = axis_limits(MODEL, (2,))
    rising, deeper = ft._depth_gains
    rate_up, _ = authority_limits(fz_up, HEAVE_INERTIA, *HEAVE_DRAG, 0.8)
    rate_down, _ = authority_limits(fz_down, HEAVE_INERTIA, *HEAVE_DRAG, 0.8)
    # Braking counts on braking_margin (0.6) of the force against the move.
    _, accel_up = authority_limits(fz_up, HEAVE_INERTIA, *HEAVE_DRAG, 0.6)
    _, accel_down = authority_limits(fz_down, HEAVE_INERTIA, *HEAVE_DRAG, 0.6)
    # Going deeper cruises on the downward force and brakes with the upward one.
    assert deeper.rate_max == pytest.approx(rate_down) and deeper.accel_max == pytest.approx(
        accel_up
    )
    assert rising.rate_max == pytest.approx(rate_up) and rising.accel_max == pytest.approx(
        accel_down
    )
    ft.set_failed([])
    assert ft.heading_axis.gains.rate_max == pytest.approx(before)


def test_config_values_cap_the_derived_limits() -> None:
    pilot = _pilot(ft=True, rate_cap=0.01)
    assert pilot.heading_axis.gains.rate_max == 0.01
    assert all(g.rate_max == 0.01 for g in pilot._depth_gains)
