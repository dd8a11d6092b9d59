"""Prioritised, direction-preserving allocation and the pair-to-motor map (docs/model.md 3-4)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zodiaq_fw.control.allocation import allocate, pair_inputs_to_speeds
from zodiaq_fw.geometry import PAIR_SPIN_SIGNS, PairMixingModel, face_normals_rule

K_F, K_Q = 3.313e-3, 3.231e-4  # N s/rad, N m s/rad (model.md 3, this project's values)
CM_OFFSET_M = np.array([0.0, 0.0, -0.035])
OMEGA_MAX_RADPS = 13.614
CAP_RADPS = 0.8 * OMEGA_MAX_RADPS
MODEL = PairMixingModel.build(face_normals_rule(), K_F, K_Q, CM_OFFSET_M)
TOL = 1e-9


def _plant_wrench(speeds_radps: np.ndarray, law: str) -> np.ndarray:
    """[tau_z, Fx, Fy, Fz] about the CM from 12 motor speeds, per-flagellum physics of model.md 3.

    linear: f = -k_f |w| n, tau = -k_q w n. quadratic (matched at the cap):
    f = -k_f cap (w/cap)^2 n, tau = -k_q cap w|w|/cap^2 n. Thrust lines pass through the GC, so
    about the CM thrust adds -r_G x f.
    """
    n = face_normals_rule()
    force, torque = np.zeros(3), np.zeros(3)
    for i, w in enumerate(speeds_radps):
        if law == "linear":
            thrust, spin = abs(w), w
        else:
            thrust, spin = w * w / CAP_RADPS, w * abs(w) / CAP_RADPS
        f_i = -K_F * thrust * n[i]
        force += f_i
        torque += -np.cross(CM_OFFSET_M, f_i) - K_Q * spin * n[i]
    return np.array([torque[2], *force])


# Demands below 1e-12 of full scale become 0: a step of ~1e-308 only makes the allocator's
# (limit - b) / step overflow to inf (a RuntimeWarning; the result is still right).
component = st.floats(min_value=-1.0, max_value=1.0).map(lambda v: v if abs(v) > 1e-12 else 0.0)
# tau_z up to 3x its cap limit, forces up to 3x theirs, so both fitting and saturated layers occur.
wrench = st.tuples(component, component, component, component).map(
    lambda c: np.array([0.02 * c[0], 0.25 * c[1], 0.25 * c[2], 0.25 * c[3]])
)
layer_stacks = st.lists(wrench, min_size=1, max_size=4)


@settings(max_examples=300, deadline=None)
@given(layer_stacks)
def test_never_exceeds_the_cap(layers: list[np.ndarray]) -> None:
    result = allocate(MODEL, layers, CAP_RADPS)
    worst = np.max(np.abs(result.pair_inputs_radps))
    assert worst <= CAP_RADPS + TOL, f"want |Omega| <= {CAP_RADPS}, got {worst}"
    speeds = pair_inputs_to_speeds(result.pair_inputs_radps, CAP_RADPS, "quadratic")
    assert np.max(np.abs(speeds)) <= CAP_RADPS + TOL, f"want speeds <= cap, got {speeds}"


@settings(max_examples=300, deadline=None)
@given(layer_stacks)
def test_each_layer_is_scaled_not_bent(layers: list[np.ndarray]) -> None:
    result = allocate(MODEL, layers, CAP_RADPS)
    assert len(result.scales) == len(layers), f"want {len(layers)} scales, got {result.scales}"
    for alpha in result.scales:
        assert 0.0 <= alpha <= 1.0, f"want alpha in [0, 1], got {alpha}"
    want = sum(a * np.asarray(w) for a, w in zip(result.scales, layers))
    assert np.allclose(result.wrench, want, atol=1e-12), (
        f"want sum alpha_i w_i {want}, got {result.wrench}"
    )
    # The reported wrench is what the pair inputs really make.
    assert np.allclose(result.wrench, MODEL.ck2 @ result.pair_inputs_radps, atol=1e-15)


@settings(max_examples=300, deadline=None)
@given(wrench)
def test_single_layer_keeps_direction(demand: np.ndarray) -> None:
    result = allocate(MODEL, [demand], CAP_RADPS)
    alpha = result.scales[0]
    assert np.allclose(result.wrench, alpha * demand, atol=1e-12), (
        f"want achieved parallel to demand {demand}, got {result.wrench} (alpha {alpha})"
    )


@settings(max_examples=300, deadline=None)
@given(layer_stacks)
def test_each_share_is_the_largest_that_fits(layers: list[np.ndarray]) -> None:
    """Priority: a layer's share depends only on the layers before it, and is maximal."""
    full = allocate(MODEL, layers, CAP_RADPS)
    for i in range(len(layers)):
        prefix = allocate(MODEL, layers[: i + 1], CAP_RADPS)
        assert prefix.scales == full.scales[: i + 1], (
            f"layer {i}: want shares {prefix.scales} independent of later layers, got {full.scales}"
        )
        if prefix.scales[i] < 1.0:
            # Saturated: some pair is at the cap, moving outwards with this layer's step.
            step = MODEL.ck2_pinv @ layers[i]
            omega = prefix.pair_inputs_radps
            at_cap = (np.abs(omega) >= CAP_RADPS - 1e-7) & (omega * step > 0.0)
            assert at_cap.any(), (
                f"layer {i}: share {prefix.scales[i]} < 1 but no pair at the cap: {omega}"
            )


@settings(max_examples=200, deadline=None)
@given(wrench, layer_stacks)
def test_first_layer_that_fits_gets_everything(first: np.ndarray, later: list[np.ndarray]) -> None:
    demand = first * 0.2  # at most 0.05 N, 0.004 N m: may or may not fit
    alone = allocate(MODEL, [demand], CAP_RADPS)
    stacked = allocate(MODEL, [demand, *later], CAP_RADPS)
    if alone.scales[0] == 1.0:
        assert stacked.scales[0] == 1.0, (
            f"want alpha 1 for a fitting first layer, got {stacked.scales}"
        )


def test_big_later_layer_cannot_starve_the_first() -> None:
    depth = np.array([0.0, 0.0, 0.0, -0.05])
    planar = np.array([0.0, 10.0, 0.0, 0.0])
    result = allocate(MODEL, [depth, planar], CAP_RADPS)
    assert result.scales[0] == 1.0, f"want depth alpha 1, got {result.scales}"
    assert 0.0 < result.scales[1] < 1.0, f"want planar partly granted, got {result.scales}"
    assert result.wrench[3] == pytest.approx(-0.05, abs=1e-12), (
        f"want Fz -0.05 N, got {result.wrench}"
    )


@pytest.mark.parametrize(
    ("axis", "name", "limit"),
    [(1, "Fx", 0.0887), (2, "Fy", 0.0767), (3, "Fz", 0.0818), (0, "tau_z", 0.00647)],
)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_limits_at_the_cap(axis: int, name: str, limit: float, sign: float) -> None:
    demand = np.zeros(4)
    demand[axis] = sign * 100.0 * limit
    result = allocate(MODEL, [demand], CAP_RADPS)
    got = abs(result.wrench[axis])
    assert got == pytest.approx(limit, rel=1e-3), f"{name}: want {limit}, got {got:.5f}"
    others = np.delete(result.wrench, axis)
    assert np.allclose(others, 0.0, atol=1e-12), f"{name}: want no leak, got {result.wrench}"
    peak = np.max(np.abs(result.pair_inputs_radps))
    assert peak == pytest.approx(CAP_RADPS), (
        f"want the largest pair at the cap {CAP_RADPS}, got {peak}"
    )


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(min_value=-CAP_RADPS, max_value=CAP_RADPS), min_size=6, max_size=6))
def test_quadratic_curve_speeds(omega: list[float]) -> None:
    omega_arr = np.array(omega)
    speeds = pair_inputs_to_speeds(omega_arr, CAP_RADPS, "quadratic")
    assert speeds.shape == (12,), f"want 12 speeds, got {speeds.shape}"
    for k, value in enumerate(omega_arr):
        upper, lower = speeds[2 * k], speeds[2 * k + 1]
        want = PAIR_SPIN_SIGNS[k] * np.sqrt(abs(value) * CAP_RADPS)
        running, idle = (upper, lower) if value >= 0.0 else (lower, upper)
        assert idle == 0.0, f"pair {k + 1}: want one motor idle, got {upper}, {lower}"
        assert running == pytest.approx(want, abs=1e-12), (
            f"pair {k + 1}: want {want}, got {running}"
        )


def test_pair_sign_picks_the_motor() -> None:
    omega = np.array([1.0, 1.0, -1.0, -1.0, 4.0, -4.0])
    speeds = pair_inputs_to_speeds(omega, CAP_RADPS, "linear")
    # Omega_k > 0 runs M(2k-1) at s_k Omega_k, Omega_k < 0 runs M(2k) at s_k |Omega_k| (model.md 4).
    want = np.array([1.0, 0, -1.0, 0, 0, 1.0, 0, -1.0, 4.0, 0, 0, -4.0])
    assert np.array_equal(speeds, want), f"want {want}, got {speeds}"


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(min_value=-CAP_RADPS, max_value=CAP_RADPS), min_size=6, max_size=6))
def test_thrust_linearisation(omega: list[float]) -> None:
    omega_arr = np.array(omega)
    for curve in ("quadratic", "linear"):
        speeds = pair_inputs_to_speeds(omega_arr, CAP_RADPS, curve)
        got = _plant_wrench(speeds, curve)
        want = MODEL.ck2 @ omega_arr
        assert np.allclose(got, want, atol=1e-12), f"{curve}: want ck2 @ Omega {want}, got {got}"
