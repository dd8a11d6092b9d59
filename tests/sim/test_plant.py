"""Tests of hw_sim.plant against docs/model.md sections 1, 2, 4 and 6."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from hw_sim.plant import FACE_NORMALS_B, G_MPS2, Plant, PlantParams

OMEGA_MAX_RADPS = 13.614
CAP_RADPS = 0.8 * OMEGA_MAX_RADPS
PAIR_SIGNS = (1, -1, 1, -1, 1, -1)
# This project's firmware coefficients (model.md section 3), used only to build pair-law commands.
K_F_NSPRAD = 3.313e-3
K_Q_NMSPRAD = 3.231e-4
D_CG_M = 0.035


def _normals() -> npt.NDArray[np.float64]:
    return np.array(FACE_NORMALS_B)


def _pinv_ck2(k_f: float, k_q: float) -> npt.NDArray[np.float64]:
    """pinv of the pair-law input matrix rows (tau_z, Fx, Fy, Fz), model.md section 4."""
    normals = _normals()
    b_matrix = np.zeros((6, 6))
    for k in range(6):
        axis = normals[2 * k]
        lever = np.cross([0.0, 0.0, 1.0], axis)
        b_matrix[:3, k] = -k_f * D_CG_M * lever - k_q * PAIR_SIGNS[k] * axis
        b_matrix[3:, k] = -k_f * axis
    return np.linalg.pinv(b_matrix[[2, 3, 4, 5], :])


def _pair_throttles(column: int) -> list[float]:
    """Pair-law throttles for one pinv(CK2) column, scaled so the largest motor is at the cap."""
    pair_speeds = _pinv_ck2(K_F_NSPRAD, K_Q_NMSPRAD)[:, column]
    pair_speeds = pair_speeds * CAP_RADPS / np.abs(pair_speeds).max()
    throttles = [0.0] * 12
    for k, speed in enumerate(pair_speeds):
        motor_index = 2 * k if speed > 0 else 2 * k + 1
        throttles[motor_index] = PAIR_SIGNS[k] * abs(speed) / OMEGA_MAX_RADPS
    return throttles


Vector = npt.NDArray[np.float64]


def _plant_wrench(throttles: list[float]) -> tuple[Vector, Vector]:
    """Steady thrust and torque of the default plant at these throttles (model.md section 6)."""
    speeds = np.array(throttles) * OMEGA_MAX_RADPS
    normals = _normals()
    force_n = -3.042e-4 * (speeds**2) @ normals
    torque_nm = -2.967e-5 * (speeds * np.abs(speeds)) @ normals
    return force_n, torque_nm


def _terminal(load: float, lin: float, quad: float) -> float:
    """Speed at which lin v + quad v^2 balances load."""
    return (-lin + math.sqrt(lin * lin + 4.0 * quad * load)) / (2.0 * quad)


def _run(plant: Plant, throttles: list[float]) -> None:
    for motor, throttle in enumerate(throttles, start=1):
        plant.set_throttle(motor, throttle)


# ---------------------------------------------------------------- geometry


def test_face_normals_match_model_table() -> None:
    normals = _normals()
    want = {
        1: (0.0, 0.0, 1.0),
        3: (0.0, 0.89443, 0.44721),
        5: (-0.85065, 0.27639, 0.44721),
        8: (0.52573, 0.72361, -0.44721),
        12: (-0.85065, -0.27639, -0.44721),
    }
    for motor, normal in want.items():
        assert normals[motor - 1] == pytest.approx(normal, abs=1e-5), f"M{motor}"
    assert normals.T @ normals == pytest.approx(4.0 * np.eye(3), abs=1e-12)


def test_pair_law_pinv_matches_golden_authors_values() -> None:
    got = _pinv_ck2(0.06522, 0.00636)
    want = np.array(
        [
            [-60.5607, -0.8581, -1.1811, -5.3041],
            [45.1392, 0.6396, -5.9766, -5.1892],
            [-20.1869, 6.2353, -2.5126, -2.6411],
            [85.5130, 5.2422, 7.2152, -6.7641],
            [-20.1869, -4.3165, 5.1537, -2.6411],
            [45.1392, -5.8818, -1.2386, -5.1892],
        ]
    )
    assert got == pytest.approx(want, abs=2e-4)


# ---------------------------------------------------------------- at rest


def test_neutral_motors_off_holds_depth_attitude_and_sensor_truth() -> None:
    plant = Plant(PlantParams(), depth_m=1.2, heading_deg=37.0, position_xy_m=(0.5, -2.0))
    plant.advance_to(60.0)
    assert abs(plant.depth_m - 1.2) < 1e-3, f"depth want 1.2 got {plant.depth_m}"
    assert plant.position_m[:2] == pytest.approx([0.5, -2.0], abs=1e-3)
    assert plant.heading_deg == pytest.approx(37.0, abs=1e-6)
    assert abs(plant.roll_deg) < 1e-6 and abs(plant.pitch_deg) < 1e-6
    assert plant.accel_body_mps2 == pytest.approx([0.0, 0.0, G_MPS2], abs=1e-9)
    assert plant.pressure_pa == pytest.approx(101325.0 + 997.0 * G_MPS2 * 1.2, abs=1e-6)
    assert not plant.on_floor


def test_twisted_robot_settles_level() -> None:
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=90.0)
    plant.add_torque((0.5, 0.3, 0.0), start_s=0.0, duration_s=1.0)
    plant.advance_to(0.6)
    tilt0_deg = math.hypot(plant.roll_deg, plant.pitch_deg)
    assert tilt0_deg > 10.0, f"the twist should tilt it, got {tilt0_deg} deg"
    plant.advance_to(60.0)
    tilt_deg = math.hypot(plant.roll_deg, plant.pitch_deg)
    assert tilt_deg < 0.5, f"tilt after 60 s want < 0.5 deg got {tilt_deg}"
    assert abs(plant.depth_m - 1.0) < 1e-3


def test_passive_restoring_stiffness_is_mgd() -> None:
    stiffness_nmprad = 10.75 * G_MPS2 * D_CG_M
    assert stiffness_nmprad == pytest.approx(3.69, abs=0.005)
    # Static: a steady 0.1 N m roll torque (extra damping to settle) balances m g d sin(roll).
    damped = PlantParams.with_overrides({"rot_drag_lin": 1.0})
    plant = Plant(damped, depth_m=1.0, heading_deg=90.0)
    plant.add_torque((0.1, 0.0, 0.0), start_s=0.0, duration_s=100.0)
    plant.advance_to(30.0)
    want_roll_deg = math.degrees(math.asin(0.1 / stiffness_nmprad))
    assert plant.roll_deg == pytest.approx(want_roll_deg, rel=2e-3)
    # Dynamic: free pitch oscillation at sqrt(m g d / J), J the inertia with the added mass.
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=90.0)
    plant.add_torque((0.0, 0.05, 0.0), start_s=0.0, duration_s=0.05)
    crossings_s = []
    previous_deg = 0.0
    for k in range(1, 2001):
        plant.advance_to(k / 200.0)
        pitch_deg = plant.pitch_deg
        if previous_deg > 0.0 >= pitch_deg:
            crossings_s.append(k / 200.0)
        previous_deg = pitch_deg
    period_s = (crossings_s[-1] - crossings_s[0]) / (len(crossings_s) - 1)
    inertia_kgm2 = 0.17 + 10.75 * 4.35 / 15.1 * D_CG_M**2
    measured_nmprad = inertia_kgm2 * (2.0 * math.pi / period_s) ** 2
    assert measured_nmprad == pytest.approx(stiffness_nmprad, rel=0.01)


# ---------------------------------------------------------------- full cap


def test_full_cap_straight_line() -> None:
    throttles = _pair_throttles(column=1)
    force_n, torque_nm = _plant_wrench(throttles)
    want_mps = _terminal(float(np.linalg.norm(force_n)), 0.2, 50.47)
    assert 0.038 <= want_mps <= 0.040, f"drag-limited speed {want_mps}"
    # Heading held (as the firmware's loop would): cancel the plant's lopsided yaw torque.
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=90.0)
    plant.add_torque((0.0, 0.0, -float(torque_nm[2])), start_s=0.0, duration_s=100.0)
    _run(plant, throttles)
    plant.advance_to(40.0)
    velocity = plant.velocity_mps
    assert float(np.linalg.norm(velocity)) == pytest.approx(want_mps, rel=0.01)
    assert velocity[0] > 0.99 * float(np.linalg.norm(velocity)), f"heads +x (east): {velocity}"
    # The counter-torque is on while the motors still spin up (0.3 s lag): a few degrees of turn.
    assert plant.heading_deg == pytest.approx(90.0, abs=6.0)
    assert abs(plant.omega_body_radps[2]) < 0.005
    # Open loop the residual yaw torque turns it at the rate rotational drag predicts.
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=90.0)
    _run(plant, throttles)
    plant.advance_to(60.0)
    want_radps = -_terminal(-float(torque_nm[2]), 0.002, 0.2496)
    assert plant.omega_body_radps[2] == pytest.approx(want_radps, rel=0.01)
    assert 0.035 < float(np.linalg.norm(plant.velocity_mps)) < want_mps


def test_full_cap_yaw() -> None:
    throttles = _pair_throttles(column=0)
    _, torque_nm = _plant_wrench(throttles)
    want_radps = _terminal(float(torque_nm[2]), 0.002, 0.2496)
    assert 0.12 < want_radps < 0.16
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=90.0)
    _run(plant, throttles)
    plant.advance_to(40.0)
    assert plant.omega_body_radps[2] == pytest.approx(want_radps, rel=0.01)
    plant.advance_to(41.0)
    # +yaw is counter-clockwise from above, so the compass heading falls.
    heading_change_deg = (plant.heading_deg - _heading_at(40.0, throttles) + 180.0) % 360.0 - 180.0
    assert heading_change_deg == pytest.approx(-math.degrees(want_radps), rel=0.02)


def _heading_at(t_s: float, throttles: list[float]) -> float:
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=90.0)
    _run(plant, throttles)
    plant.advance_to(t_s)
    return plant.heading_deg


# ---------------------------------------------------------------- buoyancy, floor, surface


def test_positive_buoyancy_rises_at_drag_terminal_speed() -> None:
    params = PlantParams.with_overrides({"net_buoyancy_n": 0.03})
    plant = Plant(params, depth_m=2.5, heading_deg=0.0)
    plant.advance_to(60.0)
    want_mps = _terminal(0.03, 0.2, 50.47)
    assert want_mps == pytest.approx(0.02248, abs=1e-5)
    assert plant.velocity_mps[2] == pytest.approx(want_mps, rel=2e-3)


def test_floor_stops_a_sinking_robot_and_holds_it_by_friction() -> None:
    plant = Plant(PlantParams(net_buoyancy_n=-0.5), depth_m=2.5, heading_deg=0.0)
    plant.advance_to(15.0)
    assert plant.on_floor
    assert plant.depth_m == pytest.approx(3.0, abs=1e-3)
    assert abs(plant.velocity_mps[2]) < 1e-6
    # Friction mu N = 0.25 N: a 0.1 N push does not slide it, a 0.5 N push does.
    plant.add_force((0.1, 0.0, 0.0), start_s=15.0, duration_s=10.0)
    plant.advance_to(25.0)
    assert abs(plant.position_m[0]) < 1e-6, f"x want 0 got {plant.position_m[0]}"
    plant.add_force((0.5, 0.0, 0.0), start_s=25.0, duration_s=10.0)
    plant.advance_to(35.0)
    assert plant.position_m[0] > 0.1
    assert plant.depth_m == pytest.approx(3.0, abs=1e-3)


def test_buoyant_robot_floats_at_the_surface() -> None:
    plant = Plant(PlantParams(net_buoyancy_n=0.5), depth_m=1.0, heading_deg=0.0)
    plant.advance_to(150.0)
    weight_n = 10.75 * G_MPS2
    # Submerged fraction (depth + 0.15) / 0.3 carries exactly the weight.
    want_m = 0.15 * (2.0 * weight_n / (weight_n + 0.5) - 1.0)
    assert plant.depth_m == pytest.approx(want_m, abs=5e-3)
    assert plant.pressure_pa == pytest.approx(101325.0 + 997.0 * G_MPS2 * plant.depth_m)
    out_of_water = Plant(PlantParams(), depth_m=-0.5, heading_deg=0.0)
    assert out_of_water.pressure_pa == 101325.0
    assert out_of_water.accel_body_mps2[2] < 0.5 * G_MPS2, "no buoyancy out of the water"


# ---------------------------------------------------------------- motors


def test_motor_lag_and_dead_zone() -> None:
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=0.0)
    plant.set_throttle(3, 0.5)
    plant.set_throttle(4, 0.04)
    plant.advance_to(0.3)
    want_radps = 0.5 * OMEGA_MAX_RADPS * (1.0 - math.exp(-1.0))
    assert plant.motor_speed_radps[2] == pytest.approx(want_radps, rel=1e-9)
    assert plant.motor_speed_radps[3] == 0.0
    plant.set_throttle(3, None)
    plant.advance_to(0.6)
    assert plant.motor_speed_radps[2] == pytest.approx(want_radps * math.exp(-1.0), rel=1e-9)


def test_failed_motor_gives_no_thrust() -> None:
    working = Plant(PlantParams(), depth_m=1.0, heading_deg=0.0)
    failed = Plant(PlantParams.with_overrides({"failed_motors": [1]}), depth_m=1.0, heading_deg=0.0)
    for plant in (working, failed):
        plant.set_throttle(1, 1.0)
        plant.advance_to(10.0)
    # M1 pushes away from its top face: down.
    assert working.depth_m > 1.01, f"working M1 depth want > 1.01 got {working.depth_m}"
    assert failed.depth_m == 1.0
    assert failed.motor_speed_radps[0] == 0.0
    assert abs(failed.omega_body_radps[2]) == 0.0


def test_reversed_polarity_reverses_spin_not_thrust() -> None:
    normal = Plant(PlantParams(), depth_m=1.0, heading_deg=0.0)
    polarity = [1] * 12
    polarity[0] = -1
    reversed_ = Plant(PlantParams.with_overrides({"motor_polarity": polarity}), 1.0, 0.0)
    for plant in (normal, reversed_):
        plant.set_throttle(1, 0.8)
        plant.advance_to(10.0)
    assert normal.motor_speed_radps[0] == pytest.approx(-reversed_.motor_speed_radps[0])
    assert normal.motor_speed_radps[0] > 0.0
    assert normal.depth_m == pytest.approx(reversed_.depth_m, abs=1e-12)
    assert normal.depth_m > 1.01
    # Positive spin about +z reacts with -z torque: clockwise from above.
    assert normal.omega_body_radps[2] < -0.01
    assert reversed_.omega_body_radps[2] == pytest.approx(-normal.omega_body_radps[2], rel=1e-9)


def test_set_throttle_rejects_bad_input() -> None:
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=0.0)
    with pytest.raises(ValueError, match="motor 13"):
        plant.set_throttle(13, 0.5)
    with pytest.raises(ValueError, match="throttle 1.5"):
        plant.set_throttle(2, 1.5)


# ---------------------------------------------------------------- conventions


def test_heading_convention_and_magnetometer() -> None:
    plant = Plant(PlantParams(), depth_m=1.0, heading_deg=30.0)
    # Compass 30 deg: x_B points 30 deg east of north.
    assert plant.R_bw[:, 0] == pytest.approx([0.5, math.sqrt(3.0) / 2.0, 0.0], abs=1e-12)
    assert plant.heading_deg == pytest.approx(30.0, abs=1e-9)
    north = Plant(PlantParams(), depth_m=1.0, heading_deg=0.0)
    assert north.mag_body_ut == pytest.approx([22.0, 0.0, -42.0], abs=1e-9)
    assert north.heading_deg == pytest.approx(0.0, abs=1e-9)
    half_turn = math.pi / 4.0
    assert north.quat_wxyz == pytest.approx([math.cos(half_turn), 0.0, 0.0, math.sin(half_turn)])


def test_pushes_change_momentum_by_their_impulse() -> None:
    plant = Plant(PlantParams(drag_lin_nspm=0.0, drag_quad_ns2pm2=0.0), 1.0, 0.0)
    # 0.151 N s over a window that does not line up with the steps.
    plant.add_force((0.0, 0.151, 0.0), start_s=0.0123, duration_s=1.0)
    plant.advance_to(0.5)
    # Heading north, so a push north acts along x_B, above the CM: it pitches nose-down.
    assert plant.pitch_deg > 0.05, f"pitch want > 0.05 deg got {plant.pitch_deg}"
    plant.advance_to(2.0)
    # A push at the GC also tilts it (the CM hangs below), so check the linear momentum
    # (m + m_a) v_GC + m R (w x r_G), which gravity and buoyancy (vertical, balanced) keep.
    cm_velocity_mps = plant.R_bw @ np.cross(plant.omega_body_radps, [0.0, 0.0, -D_CG_M])
    momentum_nspm = 15.1 * plant.velocity_mps + 10.75 * cm_velocity_mps
    # abs 1e-6: the identity holds to the integrator's O(dt) error.
    assert momentum_nspm == pytest.approx([0.0, 0.151, 0.0], abs=1e-6)


def test_advance_is_deterministic_and_ignores_the_past() -> None:
    def run() -> Plant:
        plant = Plant(PlantParams(current_mps=(0.01, 0.0, 0.0)), 1.0, 45.0, t0_s=5.0)
        _run(plant, _pair_throttles(column=2))
        plant.add_torque((0.0, 0.0, 0.02), start_s=6.0, duration_s=0.5)
        for k in range(1, 301):
            plant.advance_to(5.0 + 0.0333 * k)
        return plant

    first, second = run(), run()
    for attribute in ("position_m", "velocity_mps", "quat_wxyz", "omega_body_radps"):
        assert np.array_equal(getattr(first, attribute), getattr(second, attribute)), attribute
    position = first.position_m
    t_s = first.t_s
    first.advance_to(t_s - 1.0)
    first.advance_to(t_s)
    assert first.t_s == t_s
    assert np.array_equal(first.position_m, position)


# ---------------------------------------------------------------- overrides


def test_overrides_reject_unknown_keys_and_bad_values() -> None:
    with pytest.raises(ValueError, match=r"plant\.bogus: unknown key; allowed: .*mass_kg"):
        PlantParams.with_overrides({"bogus": 1.0})
    with pytest.raises(ValueError, match=r"plant\.mass_kg: 'heavy'"):
        PlantParams.with_overrides({"mass_kg": "heavy"})
    with pytest.raises(ValueError, match=r"plant\.current_mps: \[0\.1, 0\.0\]"):
        PlantParams.with_overrides({"current_mps": [0.1, 0.0]})
    with pytest.raises(ValueError, match=r"plant\.failed_motors"):
        PlantParams.with_overrides({"failed_motors": [0]})
    with pytest.raises(ValueError, match=r"plant\.motor_polarity"):
        PlantParams.with_overrides({"motor_polarity": [1] * 11})
    with pytest.raises(ValueError, match=r"plant\.step_hz"):
        PlantParams.with_overrides({"step_hz": 10.0})
    with pytest.raises(ValueError, match=r"plant\.mag_soft_iron: .* 3 rows of 3"):
        PlantParams.with_overrides({"mag_soft_iron": [[1, 0, 0], [0, 1, 0]]})
    with pytest.raises(ValueError, match=r"plant\.mag_soft_iron: .* positive determinant"):
        PlantParams.with_overrides({"mag_soft_iron": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]})


def test_overrides_convert_lists_and_keep_sensor_keys() -> None:
    params = PlantParams.with_overrides(
        {
            "current_mps": [0.01, 0, 0],
            "failed_motors": [5],
            "depth_noise_m": 0.005,
            "heading_noise_deg": 1.5,
            "mag_hard_iron_ut": [3, -2, 1],
            "mag_soft_iron": [[1.1, 0, 0], [0, 0.9, 0], [0, 0, 1]],
            "thrust_scale": 0.9,
        }
    )
    assert params.current_mps == (0.01, 0.0, 0.0)
    assert params.failed_motors == (5,)
    assert params.mag_hard_iron_ut == (3.0, -2.0, 1.0)
    assert params.mag_soft_iron == ((1.1, 0.0, 0.0), (0.0, 0.9, 0.0), (0.0, 0.0, 1.0))
    assert params.depth_noise_m == 0.005
    assert params.heading_noise_deg == 1.5
    assert params.thrust_scale == 0.9
    assert PlantParams.with_overrides({}) == PlantParams()


def test_per_motor_shorthands_set_one_motor_over_the_tuples() -> None:
    params = PlantParams.with_overrides({"motor_gain": {7: 0.6}, "motor_reversed": [3]})
    assert params.motor_gains == (1.0,) * 6 + (0.6,) + (1.0,) * 5
    assert params.motor_polarity == (1, 1, -1) + (1,) * 9
    # Over a preset: the drawn gains of the other motors are kept.
    built = PlantParams.as_built(2)
    over = PlantParams.with_overrides({"motor_gain": {11: 0.6}}, base=built)
    assert over.motor_gains[10] == 0.6
    assert over.motor_gains[:10] == built.motor_gains[:10]
    # A reversal flips the wiring sign it is given.
    flipped = PlantParams.with_overrides({"motor_polarity": [-1] + [1] * 11, "motor_reversed": [1]})
    assert flipped.motor_polarity == (1,) * 12


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("motor_gain", [0.6], r"plant\.motor_gain: \[0\.6\] is not a mapping"),
        ("motor_gain", {13: 0.6}, r"plant\.motor_gain: 13 is not a motor"),
        ("motor_gain", {"7": 0.6}, r"plant\.motor_gain: '7' is not a motor"),
        ("motor_gain", {7: -0.1}, r"plant\.motor_gain: M7: -0\.1 is not a gain"),
        ("motor_gain", {7: float("inf")}, r"plant\.motor_gain: M7: inf is not finite"),
        ("motor_reversed", 3, r"plant\.motor_reversed: 3 is not a list"),
        ("motor_reversed", [0], r"plant\.motor_reversed: \[0\]: 0 is not a motor"),
        ("motor_reversed", [3, 3], r"plant\.motor_reversed: \[3, 3\] names a motor twice"),
    ],
)
def test_per_motor_shorthands_reject_bad_values(key: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PlantParams.with_overrides({key: value})
