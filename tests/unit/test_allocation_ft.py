"""Fault-tolerant allocation over the 12 motors (docs/model.md 3-4, control/allocation_ft.py)."""

import dataclasses
import math

import numpy as np
import pytest

from zodiaq_fw.control.allocation import allocate
from zodiaq_fw.control.allocation_ft import (
    FtAllocation,
    FtModel,
    SpinParams,
    SpinState,
    _solve,
    allocate_ft,
    motor_speeds,
)
from zodiaq_fw.geometry import PAIR_SPIN_SIGNS, PairMixingModel, face_normals_rule

K_F, K_Q = 3.313e-3, 3.231e-4  # N s/rad, N m s/rad (model.md 3, this project's values)
CM_OFFSET_M = np.array([0.0, 0.0, -0.035])
CAP_RADPS = 0.8 * 13.614
NORMALS = face_normals_rule()
MODEL = FtModel.build(NORMALS, K_F, K_Q, CM_OFFSET_M, CAP_RADPS)
PAIRS = PairMixingModel.build(NORMALS, K_F, K_Q, CM_OFFSET_M)
# What 1e-10 of the wrench at the cap is, per component [tau_z, Fx, Fy, Fz] (N m, N).
EXACT = 1e-10 * np.array([K_Q, K_F, K_F, K_F]) * CAP_RADPS
SLOW = SpinParams().reverse_below * CAP_RADPS
# Largest pure wrenches over every choice of the 12 spins, the other components held at zero
# (an LP per spin pattern, scipy's linprog over all 4096, when this allocator was written;
# model.md 4): tau_z, Fx, Fy, Fz; and Fx with M5 failed.
BEST_TAU_Z_NM, BEST_FX_N, BEST_FY_N, BEST_FZ_N = 0.0227751, 0.0993267, 0.1044383, 0.1044383
BEST_FX_M5_FAILED_N = 0.0686331


def _physics_wrench(speeds_radps: np.ndarray, law: str = "linear") -> np.ndarray:
    """[tau_z, Fx, Fy, Fz] about the CM from signed motor speeds, the per-flagellum model of
    model.md 3 written out: f = -k_f |w| n (linear) or -k_f w^2 / cap n (quadratic, matched at the
    cap), reaction torque -k_q w n or -k_q w |w| / cap n; thrust adds -r_G x f about the CM."""
    force, torque = np.zeros(3), np.zeros(3)
    for n_i, w in zip(NORMALS, speeds_radps):
        if law == "linear":
            thrust, spin = abs(w), w
        else:
            thrust, spin = w * w / CAP_RADPS, w * abs(w) / CAP_RADPS
        f_i = -K_F * thrust * n_i
        force += f_i
        torque += -np.cross(CM_OFFSET_M, f_i) - K_Q * spin * n_i
    return np.array([torque[2], *force])


def _run(
    demands: list[list[np.ndarray]], failed: tuple[int, ...] = (), state: SpinState | None = None
) -> list[FtAllocation]:
    state = state or SpinState.initial()
    out = []
    for layers in demands:
        result = allocate_ft(MODEL, layers, state, failed)
        state = result.state
        out.append(result)
    return out


def _largest(axis: int, top: float, failed: tuple[int, ...] = (), levels: int = 150) -> float:
    """The largest pure wrench along the axis, towards top's sign (returned as a magnitude): a
    demand ramped slowly past the limit, each level held 6 ticks (time for reversals)."""
    demands = []
    for k in range(levels):
        w = np.zeros(4)
        w[axis] = top * (k + 1) / levels
        demands += [[w]] * 6
    results = _run(demands, failed)
    for r in results:
        others = np.delete(r.wrench, axis)
        assert np.all(np.abs(others) <= 10 * np.delete(EXACT, axis)), f"leak: {r.wrench}"
    assert results[-1].scales[0] < 1.0, "the ramp should end beyond the limit"
    return max(math.copysign(1.0, top) * float(r.wrench[axis]) for r in results)


# The pair law's limits at the cap (model.md 4): tau_z N m, Fx, Fy, Fz N.
PAIR_LIMITS = np.array([0.00647, 0.0887, 0.0767, 0.0818])


def _random_layers(rng: np.random.Generator, scale: float) -> list[np.ndarray]:
    """One to three layers, each component up to scale times the pair law's limit."""
    n = int(rng.integers(1, 4))
    return [scale * rng.uniform(-1.0, 1.0, 4) * PAIR_LIMITS for _ in range(n)]


def test_model_columns_are_the_per_flagellum_physics() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        speeds = rng.uniform(-CAP_RADPS, CAP_RADPS, 12)
        got = MODEL.wrench(speeds)
        want = _physics_wrench(speeds)
        assert np.allclose(got, want, rtol=0.0, atol=1e-15), f"want {want}, got {got}"


def test_model_with_the_cm_off_the_axis() -> None:
    """With r_G off the z axis thrust makes yaw too: the columns still match the physics."""
    r_g = np.array([0.01, -0.02, -0.035])
    model = FtModel.build(NORMALS, K_F, K_Q, r_g, CAP_RADPS)
    speeds = np.linspace(-CAP_RADPS, CAP_RADPS, 12)
    force, torque = np.zeros(3), np.zeros(3)
    for n_i, w in zip(NORMALS, speeds):
        f_i = -K_F * abs(w) * n_i
        force += f_i
        torque += -np.cross(r_g, f_i) - K_Q * w * n_i
    want = np.array([torque[2], *force])
    assert np.allclose(model.wrench(speeds), want, atol=1e-15), f"want {want}"
    demand = np.array([0.002, 0.02, -0.01, 0.03])
    result = allocate_ft(model, [demand], SpinState.initial())
    assert result.scales == (1.0,), f"want it granted, got {result.scales}"
    assert np.allclose(model.wrench(result.speeds_radps), demand, atol=1e-12)


def test_exact_wrench_when_feasible() -> None:
    """Any stack the pair law grants in full fits the 12 motors with the pair law's spins (the
    starting spins): granted in full, to 1e-10 of the cap's wrench, made by the speeds."""
    rng = np.random.default_rng(1)
    checked = 0
    while checked < 200:
        layers = _random_layers(rng, 0.5)
        if min(allocate(PAIRS, layers, CAP_RADPS).scales) < 1.0:
            continue
        checked += 1
        result = allocate_ft(MODEL, layers, SpinState.initial())
        want = np.sum(layers, axis=0)
        assert result.scales == (1.0,) * len(layers), f"want all granted, got {result.scales}"
        assert np.all(np.abs(result.wrench - want) <= EXACT), f"want {want}, got {result.wrench}"
        assert np.all(np.abs(result.unallocated) <= EXACT), f"got {result.unallocated}"
        made = _physics_wrench(result.speeds_radps)
        assert np.all(np.abs(made - want) <= EXACT), f"the speeds make {made}, want {want}"
        made = _physics_wrench(motor_speeds(result.speeds_radps, CAP_RADPS, "quadratic"), "quad")
        assert np.all(np.abs(made - want) <= EXACT), f"quadratic: the speeds make {made}"


def test_each_layer_is_scaled_not_bent() -> None:
    """Over a run of random stacks, fitting or not: achieved = sum of share x layer."""
    rng = np.random.default_rng(2)
    stacks = [_random_layers(rng, 3.0) for _ in range(300)]
    for layers, result in zip(stacks, _run(stacks)):
        assert len(result.scales) == len(layers)
        assert all(0.0 <= a <= 1.0 for a in result.scales), f"got {result.scales}"
        want = sum(a * w for a, w in zip(result.scales, layers))
        assert np.all(np.abs(result.wrench - want) <= EXACT), f"want {want}, got {result.wrench}"
        assert np.allclose(result.unallocated, np.sum(layers, axis=0) - result.wrench)
        assert np.all(np.abs(MODEL.wrench(result.speeds_radps) - result.wrench) <= 1e-15)


def test_never_above_the_cap() -> None:
    rng = np.random.default_rng(3)
    stacks = [_random_layers(rng, float(rng.choice([0.3, 3.0, 100.0]))) for _ in range(300)]
    for failed in ((), (5,), (2, 9), (1, 4, 11)):
        for result in _run(stacks, failed):
            worst = float(np.max(np.abs(result.speeds_radps)))
            assert worst <= CAP_RADPS * (1.0 + 1e-12), f"want <= {CAP_RADPS}, got {worst}"
            quad = motor_speeds(result.speeds_radps, CAP_RADPS, "quadratic")
            assert np.max(np.abs(quad)) <= CAP_RADPS * (1.0 + 1e-12), f"got {quad}"


@pytest.mark.parametrize("failed", [(5,), (1,), (3, 8), (2, 6, 12)])
def test_failed_motors_stay_at_zero(failed: tuple[int, ...]) -> None:
    rng = np.random.default_rng(4)
    stacks = [_random_layers(rng, 2.0) for _ in range(200)]
    # The motors may have been running before they failed.
    before = _run(stacks[:20])[-1].state
    for layers, result in zip(stacks, _run(stacks, failed, before)):
        for motor in failed:
            assert result.speeds_radps[motor - 1] == 0.0, (
                f"M{motor}: want 0, got {result.speeds_radps}"
            )
        # What the reduced robot grants, it makes exactly.
        want = sum(a * w for a, w in zip(result.scales, layers))
        assert np.all(np.abs(result.wrench - want) <= EXACT), f"want {want}, got {result.wrench}"
        assert np.all(np.abs(_physics_wrench(result.speeds_radps) - want) <= EXACT)


def test_priority_order_under_saturation() -> None:
    depth = np.array([0.0, 0.0, 0.0, -0.05])
    heading = np.array([0.004, 0.0, 0.0, 0.0])
    planar = np.array([0.0, 10.0, 3.0, 0.0])
    results = _run([[depth, heading, planar]] * 40)
    for r in results:
        assert r.scales[:2] == (1.0, 1.0), f"want depth and heading granted, got {r.scales}"
        assert 0.0 < r.scales[2] < 1.0, f"want planar partly granted, got {r.scales}"
        assert np.all(np.abs(r.wrench[[0, 3]] - [0.004, -0.05]) <= EXACT[[0, 3]]), f"{r.wrench}"
    # A huge heading demand takes nothing from depth; planar gets only what fits beside both
    # (the facets that stop heading may still leave room along them).
    results = _run([[depth, np.array([1.0, 0.0, 0.0, 0.0]), planar]] * 40)
    for r in results:
        assert r.scales[0] == 1.0, f"want depth granted, got {r.scales}"
        assert 0.0 < r.scales[1] < 1.0, f"want heading cut, got {r.scales}"
        assert r.wrench[3] == pytest.approx(-0.05, abs=EXACT[3]), f"{r.wrench}"


def test_a_layer_share_does_not_depend_on_later_layers() -> None:
    rng = np.random.default_rng(5)
    for _ in range(100):
        layers = _random_layers(rng, 3.0)
        full = allocate_ft(MODEL, layers, SpinState.initial()).scales
        for i in range(len(layers)):
            prefix = allocate_ft(MODEL, layers[: i + 1], SpinState.initial()).scales
            assert prefix == pytest.approx(full[: i + 1], abs=1e-12), (
                f"want {prefix} whatever follows, got {full}"
            )


def test_no_worse_than_the_pair_law_from_its_spins() -> None:
    """The starting spins are the pair law's: its motors are a subset of these."""
    rng = np.random.default_rng(6)
    for _ in range(200):
        layers = _random_layers(rng, 3.0)
        pair = allocate(PAIRS, layers, CAP_RADPS).scales
        ft = allocate_ft(MODEL, layers, SpinState.initial()).scales
        assert ft[0] >= pair[0] - 1e-9, f"first layer: pair law {pair}, fault-tolerant {ft}"


def _reversals(results: list[FtAllocation]) -> list[list[int]]:
    """Per motor, the ticks where its speed changes sign against its last nonzero speed; each
    checked to come from low speed."""
    out: list[list[int]] = [[] for _ in range(12)]
    last = np.zeros(12)
    for t, r in enumerate(results):
        speeds = r.speeds_radps
        for i in range(12):
            if speeds[i] != 0.0 and last[i] != 0.0 and np.sign(speeds[i]) != np.sign(last[i]):
                previous = results[t - 1].speeds_radps[i]
                assert abs(previous) <= SLOW, f"M{i + 1} reversed from {previous} rad/s at {t}"
                out[i].append(t)
            if speeds[i] != 0.0:
                last[i] = speeds[i]
    return out


def test_no_spin_chatter_over_a_slow_yaw_sweep() -> None:
    """Yaw demand sweeping through zero over 60 s at 20 Hz, beside depth and planar demands
    (after 5 s at the start of the sweep, for the spins to settle)."""
    ticks = 1200
    demands = []
    for t in range(-100, ticks):
        yaw = 0.008 * (1.0 - 2.0 * max(t, 0) / (ticks - 1))
        demands.append(
            [
                np.array([0.0, 0.0, 0.0, -0.03]),
                np.array([yaw, 0.0, 0.0, 0.0]),
                np.array([0.0, 0.02, 0.01, 0.0]),
            ]
        )
    results = _run(demands)[100:]
    reversals = _reversals(results)
    for i, ticks_reversed in enumerate(reversals):
        assert len(ticks_reversed) <= 2, f"M{i + 1} reversed at ticks {ticks_reversed}"
    assert min(r.scales[0] for r in results) == 1.0
    assert min(r.scales[1] for r in results) == 1.0, "heading should be granted throughout"


def test_no_spin_chatter_with_a_noisy_demand_near_zero() -> None:
    """A demand wandering around zero (sensor noise through the controllers) for 60 s."""
    rng = np.random.default_rng(8)
    demands = [
        [
            np.array([0.0, 0.0, 0.0, 0.01 * rng.normal()]),
            np.array([0.0005 * rng.normal(), 0.0, 0.0, 0.0]),
            np.array([0.0, *(0.005 * rng.normal(size=2)), 0.0]),
        ]
        for _ in range(1200)
    ]
    results = _run(demands)
    reversals = _reversals(results)
    hold = SpinParams().hold_ticks
    for i, ticks_reversed in enumerate(reversals):
        gaps = np.diff(ticks_reversed)
        assert np.all(gaps > hold), f"M{i + 1} reversed again within {hold} ticks: {ticks_reversed}"
        assert len(ticks_reversed) <= 10, f"M{i + 1} reversed {len(ticks_reversed)} times"


def test_largest_pure_yaw_is_about_3_5_times_the_pair_law() -> None:
    pair = abs(allocate(PAIRS, [np.array([1.0, 0.0, 0.0, 0.0])], CAP_RADPS).wrench[0])
    assert pair == pytest.approx(0.00647, rel=1e-3), f"pair law: got {pair}"
    # All 12 at the cap, each spinning to help: k_q w_cap (2 + 10 sin eps) (model.md 4).
    every_motor = K_Q * CAP_RADPS * (2.0 + 10.0 * math.sin(math.atan(0.5)))
    assert every_motor == pytest.approx(BEST_TAU_Z_NM, rel=1e-5)
    for sign in (1.0, -1.0):
        got = _largest(0, sign * 0.03)
        assert got == pytest.approx(every_motor, rel=1e-6), f"want {every_motor}, got {got}"
        assert got / pair == pytest.approx(3.52, abs=0.02), f"ratio {got / pair:.3f}"


@pytest.mark.parametrize(
    ("axis", "best"), [(1, BEST_FX_N), (2, BEST_FY_N), (3, BEST_FZ_N), (3, -BEST_FZ_N)]
)
def test_largest_pure_forces_reach_the_best_spins(axis: int, best: float) -> None:
    got = _largest(axis, 1.2 * best)
    assert got == pytest.approx(abs(best), rel=1e-5), f"want {abs(best)}, got {got}"


def test_m5_failed_planar_x_reaches_the_lp_limit() -> None:
    full = _largest(1, 0.12)
    failed = _largest(1, 0.12, (5,))
    assert failed == pytest.approx(BEST_FX_M5_FAILED_N, rel=1e-5), f"got {failed}"
    ratio = failed / full
    # Measured 0.691: the "about 69 % of the full robot's".
    assert ratio == pytest.approx(0.691, abs=0.002), f"M5 failed / full: {ratio:.4f}"


def test_deterministic() -> None:
    rng = np.random.default_rng(9)
    stacks = [_random_layers(rng, 2.0) for _ in range(150)]
    first, second = _run(stacks, (7,)), _run(stacks, (7,))
    for a, b in zip(first, second):
        assert np.array_equal(a.speeds_radps, b.speeds_radps) and a.scales == b.scales
        assert np.array_equal(a.spins, b.spins) and a.iterations == b.iterations


def test_a_layer_that_is_not_finite_gets_nothing() -> None:
    depth = np.array([0.0, 0.0, 0.0, -0.02])
    result = allocate_ft(MODEL, [depth, np.array([np.nan, 0.0, 0.0, 0.0])], SpinState.initial())
    assert result.scales == (1.0, 0.0), f"got {result.scales}"
    assert np.all(np.abs(result.wrench - depth) <= EXACT), f"got {result.wrench}"


def test_spins_that_make_the_zonotope_flat() -> None:
    """All spins equal: yaw is then (k_q / k_f) Fz, so a pure Fz gets nothing at first; pure Fx
    still fits; reversals then restore Fz."""
    flat = SpinState(np.ones(12), np.zeros(12), (0,) * 12, np.zeros(4))
    fx = allocate_ft(MODEL, [np.array([0.0, 0.05, 0.0, 0.0])], flat)
    assert fx.scales == (1.0,), f"got {fx.scales}"
    fz = [np.array([0.0, 0.0, 0.0, 0.03])]
    first = allocate_ft(MODEL, fz, flat)
    assert first.scales[0] < 1e-12 and np.all(np.abs(first.speeds_radps) < 1e-9), f"{first}"
    later = _run([fz] * 30, state=flat)
    assert later[-1].scales == (1.0,), f"want Fz granted after reversals, got {later[-1].scales}"


def test_initial_spins_are_the_pair_laws() -> None:
    state = SpinState.initial()
    assert np.array_equal(state.spins, np.repeat(PAIR_SPIN_SIGNS, 2))
    assert np.all(state.speeds_radps == 0.0)


def test_the_steady_tick_solves_as_the_full_newton_solve() -> None:
    """The one-step warm solve (same free motors as the tick before) gives what _solve gives."""
    rng = np.random.default_rng(3)
    state = SpinState.initial()
    warm_ticks = 0
    for k in range(300):
        layers = [np.array([0.0, 0.0, 0.0, 0.02 + 0.002 * math.sin(k / 9.0)])]
        layers.append(np.array([0.001, 0.0, 0.0, 0.0]) + 1e-5 * rng.normal(size=4))
        result = allocate_ft(MODEL, layers, state)
        cold = _solve(
            MODEL.columns(result.spins),
            np.ones(12),
            np.array(result.scales) @ (np.array(layers) / MODEL.row_scale),
            np.zeros(4),
        )[1]
        np.testing.assert_allclose(np.abs(result.speeds_radps) / CAP_RADPS, cold, atol=1e-9)
        warm_ticks += result.iterations == 1 and state.warm is not None
        state = result.state
    assert warm_ticks > 250, f"want the warm path in the steady state, got {warm_ticks} of 300"


def test_results_are_their_dataclasses() -> None:
    """The per-tick result and state (made without their dataclass __init__, for speed) have
    exactly their dataclass's fields, stay frozen and work with dataclasses.replace."""
    state = SpinState.initial()
    for layers in ([np.array([0.0, 0.0, 0.0, 0.02])], [(0.001, 0.01, 0.0, 0.0)] * 3):
        for _ in range(3):
            result = allocate_ft(MODEL, layers, state)
            state = result.state
            for obj, cls in ((result, FtAllocation), (state, SpinState)):
                assert type(obj) is cls
                assert list(vars(obj)) == [f.name for f in dataclasses.fields(cls)]
                with pytest.raises(dataclasses.FrozenInstanceError):
                    obj.spins = np.ones(12)  # type: ignore[misc]
            again = dataclasses.replace(state)
            assert again.streak == state.streak and again.cache is state.cache
