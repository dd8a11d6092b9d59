"""The failed-motor monitor on synthetic flights: a heave and yaw plant, PI loops, the real ft
allocator (which leaves the monitor's probes out), motors with true gains the monitor never sees.

Each case is the straight line beyond the thrust limit of the redundancy experiment: hold for
10 s, then a planar demand the allocator can only partly give. A dead motor must be declared
(and nothing else), a weak one (gain 0.6) and a healthy robot never, and nothing is judged in
the excluded conditions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from zodiaq_fw.control.allocation_ft import FtModel, SpinState, allocate_ft, start_spins
from zodiaq_fw.control.estimation import Estimate
from zodiaq_fw.control.modes import Mode, Setpoints
from zodiaq_fw.control.motor_monitor import Decision, MonitorModel, MonitorParams, MotorMonitor
from zodiaq_fw.geometry import N_MOTORS, face_normals_rule

DT_S = 0.05
K_F, K_Q = 3.313e-3, 3.231e-4
OMEGA_MAX, CAP = 13.614, 0.8
M_EFF, I_ZZ = 15.1, 0.17
HEAVE_DRAG, YAW_DRAG = (0.2, 50.47), (0.002, 0.2496)
MOTOR_LAG_S = 0.3
DRIVE_AT_S = 10.0
NORMALS = face_normals_rule()
FT = FtModel.build(NORMALS, K_F, K_Q, np.array([0.0, 0.0, -0.035]), CAP * OMEGA_MAX)
MODEL = MonitorModel(
    normals=tuple((float(n[0]), float(n[1]), float(n[2])) for n in NORMALS),
    k_f_nspr=K_F,
    k_q_nmspr=K_Q,
    omega_max_radps=OMEGA_MAX,
    cap=CAP,
    thrust_curve="linear",
    heave_mass_kg=M_EFF,
    heave_drag=HEAVE_DRAG,
    inertia_zz_kgm2=I_ZZ,
    yaw_drag=YAW_DRAG,
    motor_lag_s=MOTOR_LAG_S,
)


@dataclass
class Flight:
    decisions: list[Decision]
    probes: list[tuple[float, int]]  # (t_s, motor) at each probe's start
    notes: list[str]


def fly(
    gains: np.ndarray,
    duration_s: float,
    seed: int = 1,
    params: MonitorParams | None = None,
    mode: Mode = Mode.HOLD,
    mission: bool = False,
    failsafe: bool = False,
    depth_sp_m: float = 1.0,
    buoyancy_n: float = 0.01,
) -> Flight:
    """A flight of duration_s: hold, then from DRIVE_AT_S a +x demand beyond the limit. The
    true robot: motor i gives gains[i] of the model's thrust and torque, after a lag; the
    sensors are noisy (vertical speed 1 mm/s, gyro 2 mrad/s)."""
    rng = np.random.default_rng(seed)
    monitor = MotorMonitor(MODEL, params or MonitorParams())
    state = SpinState.initial(start_spins(FT))
    true_speeds = np.zeros(N_MOTORS)
    w = r = 0.0  # up, m/s; CCW, rad/s
    depth = 1.0
    int_f = int_t = 0.0
    probe: tuple[int, ...] = ()
    out = Flight([], [], [])
    k_lag = 1.0 - math.exp(-DT_S / MOTOR_LAG_S)
    for n in range(int(duration_s / DT_S)):
        t = n * DT_S
        w_meas = w + rng.normal(0.0, 0.001)
        r_meas = r + rng.normal(0.0, 0.002)
        int_f += -w_meas * DT_S
        int_t += -r_meas * DT_S
        fz = M_EFF * (1.0 * -w_meas + 0.2 * int_f)
        tz = I_ZZ * (1.0 * -r_meas + 0.2 * int_t)
        fx = 0.3 if t >= DRIVE_AT_S else 0.0
        layers = [(0.0, 0.0, 0.0, fz), (tz, 0.0, 0.0, 0.0), (0.0, fx, 0.0, 0.0)]
        declared = tuple(sorted({d.motor for d in out.decisions}))  # the daemon's part
        alloc = allocate_ft(FT, layers, state, declared + probe)
        state = alloc.state
        throttles = tuple((alloc.speeds_radps / OMEGA_MAX).tolist())
        true_speeds += k_lag * (alloc.speeds_radps * gains - true_speeds)
        true_tz, _, _, true_fz = FT.wrench(true_speeds).tolist()
        w += DT_S * (true_fz + buoyancy_n - (HEAVE_DRAG[0] + HEAVE_DRAG[1] * abs(w)) * w) / M_EFF
        r += DT_S * (true_tz - (YAW_DRAG[0] + YAW_DRAG[1] * abs(r)) * r) / I_ZZ
        depth -= w * DT_S
        est = Estimate(depth, -w_meas, 0.0, r_meas, 0.0, 0.0)
        sp = Setpoints(mode, depth_sp_m, 0.0, fx / 10.0, 0.0, 0.0, (0.0,) * N_MOTORS)
        step = monitor.step(
            t + DT_S,
            DT_S,
            est,
            sp,
            alloc.wrench.tolist(),
            throttles,
            alloc.scales,
            declared,
            mission=mission,
            failsafe=failsafe,
        )
        if step.probe and step.probe != probe:
            out.probes.append((t, step.probe[0]))
        probe = step.probe
        out.notes.extend(step.notes)
        if step.decision is not None:
            out.decisions.append(step.decision)
    return out


def _gains(seed: int, spread: float) -> np.ndarray:
    return 1.0 + np.random.default_rng(seed).uniform(-spread, spread, N_MOTORS)


@pytest.mark.parametrize("motor", [5, 7, 12])  # three of the four a +x demand drives
def test_a_dead_motor_is_found_within_60_s_of_driving_it(motor: int) -> None:
    gains = _gains(motor, 0.1)
    gains[motor - 1] = 0.0
    flight = fly(gains, 90.0)
    assert [d.motor for d in flight.decisions] == [motor], (flight.decisions, flight.notes)
    (found,) = flight.decisions
    assert found.t_s - DRIVE_AT_S <= 60.0, f"want within 60 s of driving, got {found.t_s} s"
    assert found.probes >= 1, "declared only with its own probe in the evidence"
    assert 0.7 <= found.beta <= 1.3, found


@pytest.mark.parametrize("gain", [0.6, 0.4])
def test_a_weak_but_working_motor_is_not_declared(gain: float) -> None:
    gains = _gains(5, 0.05)
    gains[4] = gain  # weak (the self-test's business), not failed
    flight = fly(gains, 240.0)
    assert flight.decisions == [], flight.decisions


def test_a_motor_at_a_fifth_counts_as_doing_nothing() -> None:
    """The line between weak and failed is beta_dead (0.7: a gain below 0.3)."""
    gains = _gains(5, 0.05)
    gains[4] = 0.2
    flight = fly(gains, 120.0)
    assert [d.motor for d in flight.decisions] == [5], flight.notes


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_healthy_robot_is_not_flagged(seed: int) -> None:
    flight = fly(_gains(seed, 0.15), 300.0, seed=seed, buoyancy_n=0.03)
    assert flight.decisions == [], flight.decisions


@pytest.mark.parametrize(
    "case",
    [
        {"mode": Mode.DIRECT},
        {"mode": Mode.SURFACE},
        {"mode": Mode.BLIND},
        {"mission": True},
        {"failsafe": True},
        {"depth_sp_m": 1.5},  # a depth step under way: 0.5 m from the setpoint
    ],
)
def test_nothing_is_judged_in_excluded_conditions(case: dict[str, object]) -> None:
    gains = np.ones(N_MOTORS)
    gains[4] = 0.0
    flight = fly(gains, 90.0, **case)  # type: ignore[arg-type]
    assert flight.decisions == [] and flight.probes == [], (flight.decisions, flight.probes)


def test_without_probes_a_dead_motor_is_only_suspected() -> None:
    """The pair law cannot leave a motor out: the monitor names a suspect, declares nothing."""
    gains = np.ones(N_MOTORS)
    gains[4] = 0.0
    flight = fly(gains, 90.0, params=replace(MonitorParams(), probe=False))
    assert flight.decisions == [] and flight.probes == []
    assert any("suspected" in note for note in flight.notes), flight.notes


def test_disabled_does_nothing() -> None:
    gains = np.ones(N_MOTORS)
    gains[4] = 0.0
    flight = fly(gains, 60.0, params=replace(MonitorParams(), enabled=False))
    assert flight.decisions == [] and flight.probes == [] and flight.notes == []
