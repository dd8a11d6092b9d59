"""Cascade controllers and one pilot step: setpoints and estimates -> 12 throttles."""

import math

import numpy as np
import pytest

from zodiaq_fw.control.allocation_ft import FtModel
from zodiaq_fw.control.controllers import CascadeAxis, CascadeGains
from zodiaq_fw.control.modes import Mode, Setpoints
from zodiaq_fw.control.pilot import Estimate, Pilot, PilotParams
from zodiaq_fw.geometry import PairMixingModel, face_normals_rule

# config/zodiaq.yaml values (control.depth, control.heading, robot, motors).
MASS_KG, ADDED_MASS_KG, IZZ_KGM2 = 10.75, 4.35, 0.17
K_F, K_Q = 3.313e-3, 3.231e-4
CM_OFFSET_M = np.array([0.0, 0.0, -0.035])
OMEGA_MAX_RADPS, CAP = 13.614, 0.8
CAP_RADPS = CAP * OMEGA_MAX_RADPS
DEPTH_GAINS = CascadeGains(
    kp_per_s=0.4,
    kv_per_s=1.0,
    ki_per_s=0.05,
    rate_max=0.035,
    accel_max=0.003,
    inertia=MASS_KG + ADDED_MASS_KG,
    integral_limit=0.06,
)
HEADING_GAINS = CascadeGains(
    kp_per_s=0.6,
    kv_per_s=2.0,
    ki_per_s=0.05,
    rate_max=0.12,
    accel_max=0.02,
    inertia=IZZ_KGM2,
    integral_limit=0.003,
)
ZEROS = (0.0,) * 12


def _pilot(ft: bool = False) -> Pilot:
    mixing = PairMixingModel.build(face_normals_rule(), K_F, K_Q, CM_OFFSET_M)
    model = FtModel.build(face_normals_rule(), K_F, K_Q, CM_OFFSET_M, CAP_RADPS) if ft else None
    return Pilot(
        PilotParams(
            mixing=mixing,
            mass_kg=MASS_KG,
            omega_max_radps=OMEGA_MAX_RADPS,
            cap=CAP,
            thrust_curve="quadratic",
            depth=DEPTH_GAINS,
            heading=HEADING_GAINS,
            ft=model,
        )
    )


def _estimate(depth_m: float = 1.0, heading_deg: float = 0.0) -> Estimate:
    return Estimate(
        depth_m=depth_m,
        vz_mps=0.0,
        heading_deg=heading_deg,
        yaw_rate_radps=0.0,
        roll_rad=0.0,
        pitch_rad=0.0,
    )


def _setpoints(
    mode: Mode = Mode.HOLD,
    depth_m: float = 1.0,
    heading_deg: float = 0.0,
    accel_xy: tuple[float, float] = (0.0, 0.0),
    mission_heading_deg: float = 0.0,
    direct: tuple[float, ...] = ZEROS,
) -> Setpoints:
    return Setpoints(
        mode=mode,
        depth_m=depth_m,
        heading_deg=heading_deg,
        accel_x_mps2=accel_xy[0],
        accel_y_mps2=accel_xy[1],
        mission_heading_deg=mission_heading_deg,
        direct_throttles=direct,
    )


def _plant_wrench(throttles: tuple[float, ...]) -> np.ndarray:
    """[tau_z, Fx, Fy, Fz] (body, about the CM) the quadratic flagella make (model.md 3 and 6).

    f = -k_f cap (w/cap)^2 n and tau = -k_q cap w|w|/cap^2 n, i.e. equal to the linear model at
    the cap speed; thrust acts through the GC, so about the CM it adds -r_G x f.
    """
    n = face_normals_rule()
    force, torque = np.zeros(3), np.zeros(3)
    for i, t in enumerate(throttles):
        w = t * OMEGA_MAX_RADPS
        f_i = -K_F * (w * w / CAP_RADPS) * n[i]
        force += f_i
        torque += -np.cross(CM_OFFSET_M, f_i) - K_Q * (w * abs(w) / CAP_RADPS) * n[i]
    return np.array([torque[2], *force])


def _assert_within_cap(throttles: tuple[float, ...]) -> None:
    worst = max(abs(t) for t in throttles)
    assert worst <= CAP + 1e-9, f"want |throttle| <= {CAP}, got {worst}"


# --- CascadeAxis ---------------------------------------------------------------------------


# Depth gains: linear kp e up to e = 2 a / kp^2 = 0.0375 m, braking sqrt(2 a e) up to
# e = v_max^2 / (2 a) = 0.204 m, then v_max.
@pytest.mark.parametrize(
    ("error_m", "want_mps"),
    [
        (0.01, 0.4 * 0.01),
        (-0.02, -0.4 * 0.02),
        (0.1, math.sqrt(2 * 0.003 * 0.1)),
        (-0.15, -math.sqrt(2 * 0.003 * 0.15)),
        (0.5, 0.035),
        (-3.0, -0.035),
        (0.0, 0.0),
    ],
)
def test_rate_setpoint_limits(error_m: float, want_mps: float) -> None:
    got = CascadeAxis(DEPTH_GAINS).rate_setpoint(error_m)
    assert got == pytest.approx(want_mps, rel=1e-12), f"error {error_m}: want {want_mps}, got {got}"


def test_update_output_and_first_integral_step() -> None:
    axis = CascadeAxis(DEPTH_GAINS)
    out = axis.update(0.01, 0.001, 0.05, granted=True)
    g = DEPTH_GAINS
    want_integral = g.ki_per_s * g.inertia * g.kv_per_s * g.kp_per_s * 0.01 * 0.05
    want_out = g.inertia * g.kv_per_s * (0.4 * 0.01 - 0.001) + want_integral
    assert axis.integral == pytest.approx(want_integral), (
        f"want {want_integral}, got {axis.integral}"
    )
    assert out == pytest.approx(want_out), f"want {want_out} N, got {out}"


def test_no_integration_when_not_granted() -> None:
    axis = CascadeAxis(DEPTH_GAINS)
    for _ in range(100):
        axis.update(0.01, 0.0, 0.05, granted=False)
    assert axis.integral == 0.0, f"want no integration when not granted, got {axis.integral}"


@pytest.mark.parametrize("error_m", [0.3, -0.3, 2.0])
def test_no_integration_at_the_speed_limit(error_m: float) -> None:
    axis = CascadeAxis(DEPTH_GAINS)
    for _ in range(100):
        axis.update(error_m, 0.0, 0.05, granted=True)
    assert axis.integral == 0.0, f"error {error_m}: want no integration, got {axis.integral}"


def test_no_integration_in_the_braking_region() -> None:
    axis = CascadeAxis(DEPTH_GAINS)
    error_m = 0.06  # rate setpoint sqrt(2 a e) = 0.019 < kp e = 0.024 < v_max = 0.035
    assert axis.rate_setpoint(error_m) < DEPTH_GAINS.kp_per_s * error_m
    for _ in range(100):
        axis.update(error_m, 0.0, 0.05, granted=True)
    assert axis.integral == 0.0, f"want no integration while braking-limited, got {axis.integral}"


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_integral_is_clamped(sign: float) -> None:
    axis = CascadeAxis(DEPTH_GAINS)
    for _ in range(20000):
        axis.update(sign * 0.02, 0.0, 0.05, granted=True)
    want = sign * DEPTH_GAINS.integral_limit
    assert axis.integral == pytest.approx(want), f"want clamp at {want}, got {axis.integral}"
    out = axis.update(0.0, 0.0, 0.05, granted=True)
    assert out == pytest.approx(want), f"want output = integral at zero error, got {out}"
    axis.reset()
    assert axis.integral == 0.0


# --- Pilot.step ----------------------------------------------------------------------------


def test_idle_gives_zero_throttles() -> None:
    pilot = _pilot()
    pilot.depth_axis.integral = 0.05
    sp = _setpoints(Mode.IDLE, depth_m=2.0, heading_deg=90.0)
    out = pilot.step(0.05, _estimate(0.2, 0.0), sp)
    assert out.throttles == ZEROS, f"want all zero in IDLE, got {out.throttles}"
    assert pilot.depth_axis.integral == 0.0, "want the integrators reset in IDLE"


def test_direct_passes_throttles_capped() -> None:
    direct = (0.9, -1.0, 0.3, -0.2, 0.0, 0.8, -0.8, 0.5, 0.0, 0.0, 0.0, 0.1)
    out = _pilot().step(0.05, _estimate(), _setpoints(Mode.DIRECT, direct=direct))
    want = (0.8, -0.8, 0.3, -0.2, 0.0, 0.8, -0.8, 0.5, 0.0, 0.0, 0.0, 0.1)
    assert out.throttles == want, f"want {want}, got {out.throttles}"


@pytest.mark.parametrize("depth_error_m", [0.01, 0.5])
def test_hold_below_setpoint_pushes_down(depth_error_m: float) -> None:
    out = _pilot().step(0.05, _estimate(1.0 - depth_error_m, 0.0), _setpoints(depth_m=1.0))
    assert out.depth_force_n > 0.0, f"want a downward (positive) demand, got {out.depth_force_n}"
    _assert_within_cap(out.throttles)
    tau_z, fx, fy, fz = _plant_wrench(out.throttles)
    assert fz < 0.0, f"want the flagella to push down (Fz < 0 in ENU), got {fz}"
    leak = max(abs(fx), abs(fy)) / abs(fz)
    assert leak < 1e-9 and abs(tau_z) < 1e-12, f"want pure heave, got {(tau_z, fx, fy, fz)}"
    assert out.scales[0] == pytest.approx(min(1.0, 0.0818 / out.depth_force_n), rel=2e-3)


def test_heading_error_through_north_turns_clockwise() -> None:
    out = _pilot().step(0.05, _estimate(1.0, 350.0), _setpoints(heading_deg=10.0))
    assert out.yaw_torque_nm < 0.0, f"want negative (clockwise) yaw torque, got {out.yaw_torque_nm}"
    # 20 deg = 0.349 rad: braking-limited rate sqrt(2 x 0.02 x 0.349) = 0.118 rad/s.
    want = IZZ_KGM2 * 2.0 * -math.sqrt(2 * 0.02 * math.radians(20.0))
    assert out.yaw_torque_nm == pytest.approx(want), f"want {want} N m, got {out.yaw_torque_nm}"
    _assert_within_cap(out.throttles)
    tau_z, fx, fy, fz = _plant_wrench(out.throttles)
    assert tau_z == pytest.approx(out.yaw_torque_nm * out.scales[1], rel=1e-9), (
        f"want achieved tau_z {out.yaw_torque_nm * out.scales[1]}, got {tau_z}"
    )
    assert max(abs(fx), abs(fy), abs(fz)) < 1e-12, f"want no force, got {(fx, fy, fz)}"


def test_planar_accel_is_rotated_into_the_body() -> None:
    # Robot faces east (heading 90); mission frame taken facing north; command mission +x.
    out = _pilot().step(
        0.05,
        _estimate(1.0, 90.0),
        _setpoints(heading_deg=90.0, accel_xy=(0.005, 0.0), mission_heading_deg=0.0),
    )
    _assert_within_cap(out.throttles)
    _, fx, fy, fz = _plant_wrench(out.throttles)
    # Facing east, world north is body +y.
    assert fy > 0.0, f"want body +y (world north), got F_B {(fx, fy, fz)}"
    assert max(abs(fx), abs(fz)) < 1e-9 * fy, f"want no x/z leak, got F_B {(fx, fy, fz)}"
    want_fy = MASS_KG * 0.005 * out.scales[2]
    assert fy == pytest.approx(want_fy, rel=1e-9), f"want {want_fy} N, got {fy}"


def test_planar_accel_in_the_mission_frame_at_a_tilt() -> None:
    """With roll, the world-horizontal force is seen tilted in the body: R^T F_W."""
    est = Estimate(1.0, 0.0, 0.0, 0.0, math.radians(10.0), 0.0)
    out = _pilot().step(0.05, est, _setpoints(heading_deg=0.0, accel_xy=(0.0, -0.004)))
    _, fx, fy, fz = _plant_wrench(out.throttles)
    # Facing north, mission -y is world east = body -y when level; roll 10 deg about x_B
    # (north) tips it: F_B = Rx(10)^T (0, -F, 0) = (0, -F cos 10, F sin 10).
    got = math.degrees(math.atan2(fz, -fy))
    assert abs(fx) < 1e-9 and fy < 0.0, f"want F_B in the body y-z plane, -y, got {(fx, fy, fz)}"
    assert got == pytest.approx(10.0, abs=1e-6), f"want 10 deg tilt of the force, got {got}"


@pytest.mark.parametrize("ft", [False, True], ids=["pairs", "ft"])
def test_failed_motors_are_never_driven_and_the_wrench_is_the_plants(ft: bool) -> None:
    pilot = _pilot(ft)
    pilot.set_failed([5, 2, 5])
    assert pilot.failed == (2, 5)
    for _ in range(40):  # a depth error, a heading error and a planar push, several ticks
        out = pilot.step(0.05, _estimate(1.2, 10.0), _setpoints(accel_xy=(0.004, 0.002)))
        assert out.throttles[1] == 0.0 and out.throttles[4] == 0.0, out.throttles
        assert max(abs(t) for t in out.throttles) <= CAP + 1e-12
    if ft:  # the fault-tolerant allocator's wrench is what the motors it drives make
        np.testing.assert_allclose(_plant_wrench(out.throttles), out.wrench, atol=1e-9)
    total = np.array(out.wrench) + np.array(out.unallocated)
    assert total[3] == pytest.approx(-out.depth_force_n, abs=0.02 * abs(out.depth_force_n))


@pytest.mark.parametrize("ft", [False, True])
def test_surface_rises_on_a_share_of_the_heave_and_holds_the_heading(ft: bool) -> None:
    """Far below the top SURFACE asks for at most SURFACE_RISE_SHARE (0.8) of the heave the
    failed set gives, so the heading (held, the next layer) keeps room: here a HAT's four are
    gone."""
    pilot = _pilot(ft)
    pilot.set_failed([5, 6, 7, 8])
    up_n, _, _ = pilot.axis_limits([5, 6, 7, 8])
    sp = _setpoints(Mode.SURFACE, depth_m=0.1)  # heading 0 held
    out = pilot.step(0.05, _estimate(1.5, 5.0), sp)
    assert out.depth_force_n == pytest.approx(-0.8 * up_n), "want the rise cut to 0.8 of it"
    assert out.yaw_torque_nm > 0.0, "want the heading turned back (yaw up: heading down)"
    if ft:  # (the pair law's shares are those of all 12 motors)
        assert out.scales[0] == 1.0 and out.scales[1] > 0.0, out.scales
    near_top = pilot.step(0.05, _estimate(0.2, 5.0), sp)
    assert near_top.depth_force_n == pytest.approx(-0.02), "want SURFACE_HOLD_FORCE_N at the top"


def test_reset_keeps_the_spins_so_motors_do_not_chatter() -> None:
    pilot = _pilot(ft=True)
    for _ in range(200):  # a big heading error: the allocator reverses motors for yaw
        pilot.step(0.05, _estimate(1.0, 60.0), _setpoints(heading_deg=0.0))
    spins = pilot._spins.spins.copy()
    assert not np.array_equal(spins, np.repeat([1.0, -1.0] * 3, 2)), "some motor reversed"
    pilot.reset()
    pilot.off()
    assert np.array_equal(pilot._spins.spins, spins)
