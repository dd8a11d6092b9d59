"""Physics of the ZodiAq robot in a pool: the truth that the simulated chips report.

A 6-DoF rigid body with 12 flagella, a pool floor and a water surface, built from
docs/model.md sections 1, 2 and 6 (geometry written out here again on purpose: hw_sim never
imports zodiaq_fw, so one bug is not mirrored on both sides).

Frames: world W is ENU with its origin on the water surface (depth_m = -z); body B has its origin
at the geometric centre (GC), z_B through M1's face, y_B through M3's azimuth. State: GC position
p and velocity v in W, attitude q (body -> world, R = R(q)), body rate w in B.

Equations (m mass, m_a added mass, M_t = m + m_a, r = r_G the CM in B, I_G inertia about the CM,
I_O = I_G + m (|r|^2 1 - r r^T) the inertia about the GC, g = 9.80665 m/s^2, e_z = up):
  forces in W at the GC:  F_W = (m g + net_buoyancy) s(depth) e_z - m g e_z
                                - (D_l + D_q |v_r|) v_r + F_floor e_z + F_ext,   v_r = v - current
      with the submerged fraction s = clip((depth + band) / (2 band), 0, 1); drag, thrust and
      added mass keep their full values at the surface (the robot only bobs inside the band)
  flagellum i (speed omega_i, axis a_i: the outward face normal n_i unless built otherwise,
  gain g_i: 1 unless built otherwise, PlantParams.as_built):
      f_i = -k_f s_T g_i omega_i^2 a_i (through the GC),  tau_i = -k_q s_T g_i omega_i |omega_i| a_i
  moments in B about the GC:
      T_B = r x (R^T (-m g e_z)) + sum tau_i - (R_l + R_q |w|) w + R^T T_ext
  Fossen's rigid-body equations about the GC, added mass isotropic on translation only (so it adds
  no Munk moment), with u = R^T dv/dt the GC acceleration in body axes:
      M_t u - m r x dw/dt = f_B - m w x (w x r) =: F_1,        f_B = R^T F_W + sum f_i
      I_O dw/dt + m r x u = T_B - w x (I_O w)     =: T_2
  solved in closed form with J = I_G + (m m_a / M_t)(|r|^2 1 - r r^T) (precomputed inverse):
      dw/dt = J^-1 (T_2 - (m / M_t) r x F_1),   u = (F_1 + m r x dw/dt) / M_t
  motors: d omega_i/dt = (target_i - omega_i) / motor_lag, integrated exactly per step;
      target_i = throttle_i polarity_i omega_max, 0 if |throttle_i| < dead_zone or i has failed
  floor (GC deeper than floor_depth_m by e): F_floor = max(0, k_c e - c_c v_z) up; Coulomb
      friction then takes at most mu F_floor dt / M_t off the horizontal speed per step, never
      reversing it (stable at any friction coefficient).
Integration: semi-implicit Euler at step_hz (velocities first, then positions with the new
velocities); attitude by the exact rotation of w dt, quaternion renormalised every step.
Sensor truth: pressure at the GC, accelerometer specific force R^T (dv/dt + g e_z) at the GC,
magnetic field R^T B_W. Water temperature is constant; hull temperature and humidity start at
their parameters and rise linearly from each add_heat / add_leak on (humidity capped at 100 %RH).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

G_MPS2 = 9.80665
MOTOR_COUNT = 12
T = TypeVar("T")


def _face_normals() -> tuple[tuple[float, float, float], ...]:
    """Outward face normals n_1..n_12 in B (model.md section 2), index 0 = M1."""
    eps_rad = math.atan(0.5)
    normals: list[tuple[float, float, float]] = [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]
    for k in range(2, 7):
        az_rad = math.radians(90.0 + (k - 2) * 72.0)
        upper = (
            math.cos(eps_rad) * math.cos(az_rad),
            math.cos(eps_rad) * math.sin(az_rad),
            math.sin(eps_rad),
        )
        normals.append(upper)
        normals.append((-upper[0], -upper[1], -upper[2]))
    return tuple(normals)


FACE_NORMALS_B: tuple[tuple[float, float, float], ...] = _face_normals()
"""Outward unit normal of each motor's face in the body frame; FACE_NORMALS_B[i - 1] is motor i."""


_FLOAT_MIN: dict[str, tuple[float, bool]] = {
    # field: (lower bound, bound allowed)
    "mass_kg": (0.0, False),
    "added_mass_kg": (0.0, True),
    "drag_lin_nspm": (0.0, True),
    "drag_quad_ns2pm2": (0.0, True),
    "rot_drag_lin": (0.0, True),
    "rot_drag_quad": (0.0, True),
    "thrust_coeff": (0.0, True),
    "torque_coeff": (0.0, True),
    "thrust_scale": (0.0, True),
    "omega_max_radps": (0.0, False),
    "motor_lag_s": (0.0, True),
    "dead_zone": (0.0, True),
    "water_density_kgm3": (0.0, False),
    "surface_pressure_pa": (0.0, False),
    "surface_band_m": (0.0, False),
    "hull_rh_pct": (0.0, True),
    "step_hz": (0.0, False),
    "floor_stiffness_npm": (0.0, False),
    "floor_damping_nspm": (0.0, True),
    "floor_friction_coeff": (0.0, True),
    "depth_noise_m": (0.0, True),
    "heading_noise_deg": (0.0, True),
}
_FLOAT_MAX: dict[str, float] = {"dead_zone": 1.0, "hull_rh_pct": 100.0}
_VEC3_FIELDS = (
    "inertia_kgm2",
    "cm_offset_m",
    "current_mps",
    "mag_field_world_ut",
    "mag_hard_iron_ut",
)


@dataclass(frozen=True)
class PlantParams:
    """The pool and the robot as they really are (the firmware's config is only its belief).

    Defaults are docs/model.md section 6. Inertia is the diagonal about the CM; cm_offset_m is
    r_G in B; current_mps is the water velocity in W; failed_motors lists 1-based motors that
    neither turn nor push; motor_polarity is the wiring sign (-1: the motor spins against its
    throttle). floor_* shape the stiff floor contact. depth_noise_m, heading_noise_deg,
    mag_hard_iron_ut, mag_soft_iron and mag_motor_ut are not used by the physics: the sensor
    models read them.
    """

    mass_kg: float = 10.75
    added_mass_kg: float = 4.35
    inertia_kgm2: tuple[float, float, float] = (0.17, 0.17, 0.17)
    cm_offset_m: tuple[float, float, float] = (0.0, 0.0, -0.035)
    net_buoyancy_n: float = 0.0
    drag_lin_nspm: float = 0.2
    drag_quad_ns2pm2: float = 50.47
    rot_drag_lin: float = 0.002
    rot_drag_quad: float = 0.2496
    thrust_coeff: float = 3.042e-4
    torque_coeff: float = 2.967e-5
    thrust_scale: float = 1.0
    omega_max_radps: float = 13.614
    motor_lag_s: float = 0.3
    dead_zone: float = 0.05
    failed_motors: tuple[int, ...] = ()
    motor_polarity: tuple[int, ...] = (1,) * MOTOR_COUNT
    current_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    water_density_kgm3: float = 997.0
    surface_pressure_pa: float = 101325.0  # the air's, at the start of the run
    pressure_drift_pa_per_h: float = 0.0  # the weather: the air pressure changes this fast
    water_temp_c: float = 25.0
    floor_depth_m: float = 3.0
    surface_band_m: float = 0.15
    mag_field_world_ut: tuple[float, float, float] = (0.0, 22.0, -42.0)
    hull_temp_c: float = 30.0
    hull_rh_pct: float = 40.0
    step_hz: float = 200.0
    floor_stiffness_npm: float = 1.5e4
    floor_damping_nspm: float = 1.0e3
    floor_friction_coeff: float = 0.5
    depth_noise_m: float = 0.002
    heading_noise_deg: float = 0.8
    mag_hard_iron_ut: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Soft iron: the magnetometer sees mag_soft_iron @ B_body (rows; identity: none).
    mag_soft_iron: tuple[tuple[float, float, float], ...] = (
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
    )
    # As built, not as designed: each motor's thrust (and reaction torque) gain, and the axis it
    # really pushes along (outward unit vectors in B; the design's face normals by default).
    motor_gains: tuple[float, ...] = (1.0,) * MOTOR_COUNT
    motor_axes_b: tuple[tuple[float, float, float], ...] = FACE_NORMALS_B
    # Each motor's stray field at the magnetometer (uT in B) per unit of its chip's signed
    # throttle: the armature current's field, a few centimetres away. Read by the sensor model.
    mag_motor_ut: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),) * MOTOR_COUNT

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            name = field.name
            value = getattr(self, name)
            if name in _VEC3_FIELDS:
                coerced: Any = _as_vec3(name, value)
            elif name == "failed_motors":
                coerced = _as_failed_motors(value)
            elif name == "motor_polarity":
                coerced = _as_polarity(value)
            elif name == "motor_gains":
                coerced = _as_gains(value)
            elif name == "motor_axes_b":
                coerced = _as_axes(value)
            elif name == "mag_motor_ut":
                coerced = _as_motor_vectors(value)
            elif name == "mag_soft_iron":
                coerced = _as_matrix3(name, value)
            else:
                coerced = _as_float(name, value)
            object.__setattr__(self, name, coerced)
        if min(self.inertia_kgm2) <= 0.0:
            raise ValueError(f"plant.inertia_kgm2: {self.inertia_kgm2!r} must be > 0")
        self._check_contact_stable()

    def _check_contact_stable(self) -> None:
        """Reject a step rate at which the explicit floor spring-damper would blow up."""
        total_mass_kg = self.mass_kg + self.added_mass_kg
        dt_s = 1.0 / self.step_hz
        damp = self.floor_damping_nspm * dt_s / total_mass_kg
        stiff = self.floor_stiffness_npm * dt_s * dt_s / total_mass_kg
        # Stability of semi-implicit Euler on m x'' = -k x - c x': h c/m < 2, h^2 k/m < 4 - 2 h c/m.
        # Keep a factor 2 of margin on both.
        if not (damp < 1.0 and stiff < 0.5 * (4.0 - 2.0 * damp)):
            raise ValueError(
                f"plant.step_hz: {self.step_hz!r} too low for the floor contact "
                f"(stiffness {self.floor_stiffness_npm} N/m, "
                f"damping {self.floor_damping_nspm} N s/m)"
            )

    @classmethod
    def with_overrides(
        cls, overrides: Mapping[str, Any], base: PlantParams | None = None
    ) -> PlantParams:
        """base (the defaults) with scenario overrides; unknown keys, bad values: ValueError."""
        allowed = [field.name for field in dataclasses.fields(cls)] + list(PER_MOTOR_KEYS)
        for key in overrides:
            if key not in allowed:
                raise ValueError(f"plant.{key}: unknown key; allowed: {', '.join(allowed)}")
        fields = {k: v for k, v in overrides.items() if k not in PER_MOTOR_KEYS}
        params = dataclasses.replace(base, **fields) if base is not None else cls(**fields)
        if "motor_gain" in overrides:
            gains = list(params.motor_gains)
            for motor, gain in _as_motor_gain(overrides["motor_gain"]).items():
                gains[motor - 1] = gain
            params = dataclasses.replace(params, motor_gains=tuple(gains))
        if "motor_reversed" in overrides:
            reversed_ = _as_motor_list("motor_reversed", overrides["motor_reversed"])
            polarity = tuple(
                -sign if i + 1 in reversed_ else sign
                for i, sign in enumerate(params.motor_polarity)
            )
            params = dataclasses.replace(params, motor_polarity=polarity)
        if "mag_motor_ut_per_throttle" in overrides:
            field_ut = list(params.mag_motor_ut)
            for motor, vector in _as_motor_field(overrides["mag_motor_ut_per_throttle"]).items():
                field_ut[motor - 1] = vector
            params = dataclasses.replace(params, mag_motor_ut=tuple(field_ut))
        return params

    @classmethod
    def as_built(cls, seed: int) -> PlantParams:
        """A robot as a workshop builds it, drawn from seed: not the firmware's model.

        Each motor's thrust gain in 0.75..1.15 (flagella cast and mounted by hand; the paper's
        square path drifted from such fabrication errors) and its axis tilted by up to 5 deg off
        the face normal; the CM offset and the added mass 20 % off the design's (the firmware's
        config holds the design values); a hard-iron offset of 1..2 uT that no calibration
        removed (the motors' magnets, centimetres away); depth noise 2 mm and heading noise 1 deg.
        """
        rng = np.random.default_rng([seed, 0xB0117])
        design = cls()
        gains = tuple(float(g) for g in rng.uniform(0.75, 1.15, MOTOR_COUNT))
        axes = tuple(
            _tilted(
                n, math.radians(float(rng.uniform(0.0, 5.0))), float(rng.uniform(0, 2 * math.pi))
            )
            for n in design.motor_axes_b
        )
        sign = rng.choice((-1.0, 1.0), size=2)
        hard_iron = rng.normal(size=3)
        hard_iron *= float(rng.uniform(1.0, 2.0)) / float(np.linalg.norm(hard_iron))
        return dataclasses.replace(
            design,
            motor_gains=gains,
            motor_axes_b=axes,
            cm_offset_m=_vec3(np.asarray(design.cm_offset_m) * (1.0 + 0.2 * float(sign[0]))),
            added_mass_kg=design.added_mass_kg * (1.0 + 0.2 * float(sign[1])),
            mag_hard_iron_ut=_vec3(hard_iron),
            depth_noise_m=0.002,
            heading_noise_deg=1.0,
        )


PRESETS = ("as_built",)
# Scenario shorthands over the per-motor tuples: motor_gain {7: 0.6} sets motor_gains[6];
# motor_reversed [3] flips motor_polarity[2] (the wiring reversed); mag_motor_ut_per_throttle
# {2: [4, 0, 0]} sets mag_motor_ut[1].
PER_MOTOR_KEYS = ("motor_gain", "motor_reversed", "mag_motor_ut_per_throttle")
"""Scenario `plant: {preset: ...}` names (PlantParams.as_built)."""


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"plant.{name}: {value!r} is not a number")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"plant.{name}: {value!r} is not finite")
    if name in _FLOAT_MIN:
        lower, inclusive = _FLOAT_MIN[name]
        if number < lower or (number == lower and not inclusive):
            relation = ">=" if inclusive else ">"
            raise ValueError(f"plant.{name}: {value!r} must be {relation} {lower:g}")
    if name in _FLOAT_MAX and number > _FLOAT_MAX[name]:
        raise ValueError(f"plant.{name}: {value!r} must be <= {_FLOAT_MAX[name]:g}")
    return number


def _as_vec3(name: str, value: Any) -> tuple[float, float, float]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 3:
        raise ValueError(f"plant.{name}: {value!r} is not a list of 3 numbers")
    x, y, z = (_as_float(name, item) for item in value)
    return (x, y, z)


def _as_matrix3(name: str, value: Any) -> tuple[tuple[float, float, float], ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 3:
        raise ValueError(f"plant.{name}: {value!r} is not 3 rows of 3 numbers")
    rows = tuple(_as_vec3(name, row) for row in value)
    if not np.linalg.det(np.array(rows)) > 0.0:
        raise ValueError(f"plant.{name}: {value!r} must have a positive determinant")
    return rows


def _as_failed_motors(value: Any) -> tuple[int, ...]:
    return _as_motor_list("failed_motors", value)


def _is_motor(motor: Any) -> bool:
    return not isinstance(motor, bool) and isinstance(motor, int) and 1 <= motor <= MOTOR_COUNT


def _as_motor_list(name: str, value: Any) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ValueError(f"plant.{name}: {value!r} is not a list of motor numbers 1..12")
    motors = tuple(value)
    for motor in motors:
        if not _is_motor(motor):
            raise ValueError(f"plant.{name}: {value!r}: {motor!r} is not a motor 1..12")
    if len(set(motors)) != len(motors):
        raise ValueError(f"plant.{name}: {value!r} names a motor twice")
    return motors


def _per_motor(name: str, value: Any, what: str, convert: Callable[[int, Any], T]) -> dict[int, T]:
    """plant.<name>: {motor 1..12: convert(motor, item)}; what names the items in messages."""
    if not isinstance(value, Mapping):
        raise ValueError(f"plant.{name}: {value!r} is not a mapping of motor 1..12 to {what}")
    converted = {}
    for motor, item in value.items():
        if not _is_motor(motor):
            raise ValueError(f"plant.{name}: {motor!r} is not a motor 1..12")
        converted[motor] = convert(motor, item)
    return converted


def _as_gain(motor: int, gain: Any) -> float:
    if isinstance(gain, bool) or not isinstance(gain, (int, float)) or not gain >= 0.0:
        raise ValueError(f"plant.motor_gain: M{motor}: {gain!r} is not a gain >= 0")
    if not math.isfinite(gain):
        raise ValueError(f"plant.motor_gain: M{motor}: {gain!r} is not finite")
    return float(gain)


def _as_motor_gain(value: Any) -> dict[int, float]:
    """plant.motor_gain: {motor: gain}, over motor_gains (the others keep theirs)."""
    return _per_motor("motor_gain", value, "gain", _as_gain)


def _as_motor_field(value: Any) -> dict[int, tuple[float, float, float]]:
    """plant.mag_motor_ut_per_throttle: {motor: [x, y, z] uT per unit throttle}."""
    name = "mag_motor_ut_per_throttle"
    return _per_motor(name, value, "[x, y, z]", lambda m, v: _as_vec3(f"{name}: M{m}", v))


def _as_motor_vectors(value: Any) -> tuple[tuple[float, float, float], ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 12:
        raise ValueError(f"plant.mag_motor_ut: {value!r} is not a list of 12 vectors")
    return tuple(_as_vec3(f"mag_motor_ut[{i}]", v) for i, v in enumerate(value))


def _as_polarity(value: Any) -> tuple[int, ...]:
    if (
        isinstance(value, (str, bytes))
        or not isinstance(value, Sequence)
        or len(value) != MOTOR_COUNT
        or any(isinstance(sign, bool) or sign not in (1, -1) for sign in value)
    ):
        raise ValueError(f"plant.motor_polarity: {value!r} is not a list of 12 signs (+1 or -1)")
    return tuple(int(sign) for sign in value)


def _as_gains(value: Any) -> tuple[float, ...]:
    if (
        isinstance(value, (str, bytes))
        or not isinstance(value, Sequence)
        or len(value) != MOTOR_COUNT
        or any(isinstance(g, bool) or not isinstance(g, (int, float)) for g in value)
        or not all(math.isfinite(g) and g >= 0.0 for g in value)
    ):
        raise ValueError(f"plant.motor_gains: {value!r} is not a list of 12 gains >= 0")
    return tuple(float(g) for g in value)


def _as_axes(value: Any) -> tuple[tuple[float, float, float], ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 12:
        raise ValueError(f"plant.motor_axes_b: {value!r} is not a list of 12 unit vectors")
    axes = tuple(_as_vec3(f"motor_axes_b[{i}]", v) for i, v in enumerate(value))
    for i, axis in enumerate(axes):
        if abs(math.sqrt(sum(c * c for c in axis)) - 1.0) > 1e-6:
            raise ValueError(f"plant.motor_axes_b[{i}]: {axis!r} is not a unit vector")
    return axes


def _vec3(values: npt.NDArray[np.float64]) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in values)
    return x, y, z


def _tilted(
    n: tuple[float, float, float], tilt_rad: float, azimuth_rad: float
) -> tuple[float, float, float]:
    """Unit vector n tilted by tilt_rad towards the direction azimuth_rad around it."""
    normal = np.asarray(n, dtype=float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    side = math.cos(azimuth_rad) * u + math.sin(azimuth_rad) * v
    tilted = math.cos(tilt_rad) * normal + math.sin(tilt_rad) * side
    tilted /= np.linalg.norm(tilted)
    x, y, z = (float(c) for c in tilted)
    return x, y, z


def _rotation(qw: float, qx: float, qy: float, qz: float) -> tuple[float, ...]:
    """Row-major R (body -> world) of a unit quaternion."""
    return (
        1.0 - 2.0 * (qy * qy + qz * qz),
        2.0 * (qx * qy - qw * qz),
        2.0 * (qx * qz + qw * qy),
        2.0 * (qx * qy + qw * qz),
        1.0 - 2.0 * (qx * qx + qz * qz),
        2.0 * (qy * qz - qw * qx),
        2.0 * (qx * qz - qw * qy),
        2.0 * (qy * qz + qw * qx),
        1.0 - 2.0 * (qx * qx + qy * qy),
    )


def _yaw_pitch_roll_rad(rot: tuple[float, ...]) -> tuple[float, float, float]:
    """Z-Y-X Euler angles of R = Rz(yaw) Ry(pitch) Rx(roll); yaw about +z from east."""
    yaw_rad = math.atan2(rot[3], rot[0])
    pitch_rad = math.asin(max(-1.0, min(1.0, -rot[6])))
    roll_rad = math.atan2(rot[7], rot[8])
    return yaw_rad, pitch_rad, roll_rad


def _heading_deg(yaw_rad: float) -> float:
    """Compass heading of x_B (clockwise from north) from the ENU yaw."""
    heading_deg = (90.0 - math.degrees(yaw_rad)) % 360.0
    # Float modulo of a tiny negative number gives exactly 360.0.
    return 0.0 if heading_deg >= 360.0 else heading_deg


@dataclass
class _Push:
    """An external force (or torque) in W, active on [start_s, end_s)."""

    start_s: float
    end_s: float
    x: float
    y: float
    z: float


def _push(name: str, vector_w: Sequence[float], start_s: float, duration_s: float) -> _Push:
    try:
        x, y, z = (float(item) for item in vector_w)
    except (TypeError, ValueError) as err:
        raise ValueError(f"plant: {name} {vector_w!r} is not 3 numbers") from err
    start = float(start_s)
    duration = float(duration_s)
    if not all(math.isfinite(item) for item in (x, y, z, start, duration)) or duration < 0.0:
        raise ValueError(
            f"plant: {name} {vector_w!r} from {start_s!r} s for {duration_s!r} s is not finite "
            "with a duration >= 0"
        )
    return _Push(start, start + duration, x, y, z)


@dataclass(frozen=True)
class _Ramp:
    """A linear rise from start_s on, per second."""

    start_s: float
    rate_per_s: float

    def rise(self, t_s: float) -> float:
        return self.rate_per_s * max(0.0, t_s - self.start_s)


def _ramp(name: str, rate_per_min: float, start_s: float) -> _Ramp:
    rate, start = float(rate_per_min), float(start_s)
    if not (math.isfinite(rate) and math.isfinite(start) and rate >= 0.0):
        raise ValueError(
            f"plant: {name} {rate_per_min!r}/min from {start_s!r} s must be finite and >= 0"
        )
    return _Ramp(start, rate / 60.0)


class Plant:
    """The robot in the pool, advanced in simulated time by whoever touches a simulated device."""

    def __init__(
        self,
        params: PlantParams,
        depth_m: float,
        heading_deg: float,
        t0_s: float = 0.0,
        position_xy_m: Sequence[float] = (0.0, 0.0),
    ) -> None:
        """Start at rest and level at depth_m (of the GC), x_B at compass heading_deg, time t0_s."""
        self._params = params
        self._t_s = self._t0_s = float(t0_s)
        x_m, y_m = (float(item) for item in position_xy_m)
        self._pos = [x_m, y_m, -float(depth_m)]
        self._vel = [0.0, 0.0, 0.0]
        half_yaw_rad = math.radians(90.0 - float(heading_deg)) / 2.0
        self._quat = [math.cos(half_yaw_rad), 0.0, 0.0, math.sin(half_yaw_rad)]
        self._omega = [0.0, 0.0, 0.0]
        self._accel_w = [0.0, 0.0, 0.0]
        self._floor_force_n = 0.0
        self._speed = [0.0] * MOTOR_COUNT
        self._target = [0.0] * MOTOR_COUNT
        self._active: list[int] = []
        self._forces: list[_Push] = []
        self._torques: list[_Push] = []
        self._leaks: list[_Ramp] = []
        self._heats: list[_Ramp] = []
        self._failed = frozenset(motor - 1 for motor in params.failed_motors)
        self._precompute(params)
        # A zero-length step changes no state; it evaluates the accelerations of the initial state
        # so the accelerometer reads truth from t0_s on.
        self._integrate(self._t_s, 1, 0.0)

    def _precompute(self, p: PlantParams) -> None:
        m = p.mass_kg
        total = p.mass_kg + p.added_mass_kg
        rx, ry, rz = p.cm_offset_m
        r2 = rx * rx + ry * ry + rz * rz
        outer = np.outer(p.cm_offset_m, p.cm_offset_m)
        shift = r2 * np.eye(3) - outer
        inertia_cm = np.diag(p.inertia_kgm2)
        self._inertia_o = tuple(float(v) for v in (inertia_cm + m * shift).ravel())
        j_matrix = inertia_cm + (m * p.added_mass_kg / total) * shift
        self._j_inv = tuple(float(v) for v in np.linalg.inv(j_matrix).ravel())
        self._total_mass_kg = total
        scale = p.thrust_scale
        self._k_thrust = scale * p.thrust_coeff
        self._k_torque = scale * p.torque_coeff

    # ----------------------------------------------------------------- inputs

    @property
    def params(self) -> PlantParams:
        """The truth parameters this plant was built with."""
        return self._params

    @property
    def t_s(self) -> float:
        """Simulated time the state refers to, s."""
        return self._t_s

    def set_throttle(self, motor: int, throttle: float | None) -> None:
        """Set what the driver chip outputs to motor 1..12 (None = coast) from t_s on."""
        if (
            isinstance(motor, bool)
            or not isinstance(motor, numbers.Integral)
            or not 1 <= motor <= MOTOR_COUNT
        ):
            raise ValueError(f"plant: motor {motor!r} is not a motor 1..12")
        index = int(motor) - 1
        if throttle is None:
            target = 0.0
        else:
            value = float(throttle)
            # The chip's duty cycle decodes to at most +-1 up to rounding.
            if not math.isfinite(value) or abs(value) > 1.0 + 1e-9:
                raise ValueError(f"plant: motor {motor} throttle {throttle!r} outside [-1, 1]")
            value = max(-1.0, min(1.0, value))
            if abs(value) < self._params.dead_zone or index in self._failed:
                target = 0.0
            else:
                target = value * self._params.motor_polarity[index] * self._params.omega_max_radps
        self._target[index] = target
        if target != 0.0 and index not in self._active:
            self._active = sorted([*self._active, index])

    def add_force(self, force_world_n: Sequence[float], start_s: float, duration_s: float) -> None:
        """Push at the GC with a world-frame force, N, on [start_s, start_s + duration_s)."""
        self._forces.append(_push("force", force_world_n, start_s, duration_s))

    def add_torque(
        self, torque_world_nm: Sequence[float], start_s: float, duration_s: float
    ) -> None:
        """Twist with a world-frame torque, N m, on [start_s, start_s + duration_s)."""
        self._torques.append(_push("torque", torque_world_nm, start_s, duration_s))

    def add_leak(self, rh_pct_per_min: float, start_s: float) -> None:
        """Water in the hull: humidity rises by rh_pct_per_min, %RH/min, from start_s on."""
        self._leaks.append(_ramp("leak", rh_pct_per_min, start_s))

    def add_heat(self, c_per_min: float, start_s: float) -> None:
        """A heat source in the hull: its air warms by c_per_min, C/min, from start_s on."""
        self._heats.append(_ramp("heat", c_per_min, start_s))

    def advance_to(self, t_s: float) -> None:
        """Integrate to t_s in equal substeps of at most 1/step_hz; a t_s not ahead is a no-op."""
        span_s = float(t_s) - self._t_s
        if not span_s > 0.0:
            return
        # The tolerance keeps an exact multiple of the step from rounding up to one more substep.
        steps = max(1, math.ceil(span_s * self._params.step_hz - 1e-6))
        self._forces = [push for push in self._forces if push.end_s > self._t_s]
        self._torques = [push for push in self._torques if push.end_s > self._t_s]
        self._integrate(self._t_s, steps, span_s / steps)
        self._t_s = float(t_s)

    # ------------------------------------------------------------ integration

    def _external(self, pushes: list[_Push], t_s: float, dt_s: float) -> tuple[float, float, float]:
        """Mean of the active pushes over [t_s, t_s + dt_s] (exact impulse for any window)."""
        x = y = z = 0.0
        end_s = t_s + dt_s
        for push in pushes:
            overlap_s = min(push.end_s, end_s) - max(push.start_s, t_s)
            if overlap_s > 0.0:
                share = overlap_s / dt_s
                x += push.x * share
                y += push.y * share
                z += push.z * share
        return x, y, z

    def _integrate(self, t0_s: float, steps: int, dt_s: float) -> None:
        """Semi-implicit Euler over `steps` substeps of dt_s (dt_s = 0: refresh accelerations).

        Plain floats in locals on purpose: numpy on 3-vectors costs microseconds per operation and
        the simulator runs 35,000 steps per mission.
        """
        p = self._params
        m = p.mass_kg
        mg = m * G_MPS2
        lift_n = mg + p.net_buoyancy_n
        band = p.surface_band_m
        floor_m = p.floor_depth_m
        k_floor = p.floor_stiffness_npm
        c_floor = p.floor_damping_nspm
        mu = p.floor_friction_coeff
        d_lin = p.drag_lin_nspm
        d_quad = p.drag_quad_ns2pm2
        r_lin = p.rot_drag_lin
        r_quad = p.rot_drag_quad
        cur_x, cur_y, cur_z = p.current_mps
        rx, ry, rz = p.cm_offset_m
        total = self._total_mass_kg
        inv_total = 1.0 / total
        m_ratio = m * inv_total
        i00, i01, i02, i10, i11, i12, i20, i21, i22 = self._inertia_o
        j00, j01, j02, j10, j11, j12, j20, j21, j22 = self._j_inv
        k_thrust = self._k_thrust
        k_torque = self._k_torque
        normals = p.motor_axes_b
        gains = p.motor_gains
        alpha = 1.0 - math.exp(-dt_s / p.motor_lag_s) if p.motor_lag_s > 0.0 else 1.0
        if dt_s == 0.0:
            alpha = 0.0
        speed = self._speed
        target = self._target
        active = self._active
        forces = self._forces
        torques = self._torques
        external = self._external

        px, py, pz = self._pos
        vx, vy, vz = self._vel
        qw, qx, qy, qz = self._quat
        wx, wy, wz = self._omega
        ax = ay = az = 0.0
        floor_n = 0.0

        for step in range(steps):
            t_s = t0_s + step * dt_s

            # Flagella: exact first-order lag, then thrust and reaction torque sums (B).
            sf_x = sf_y = sf_z = st_x = st_y = st_z = 0.0
            settled = False
            for i in active:
                w_i = speed[i]
                w_i += (target[i] - w_i) * alpha
                if target[i] == 0.0 and abs(w_i) < 1e-9:
                    w_i = 0.0
                    settled = True
                speed[i] = w_i
                nx, ny, nz = normals[i]
                sq = gains[i] * w_i * w_i
                ssq = gains[i] * w_i * abs(w_i)
                sf_x += sq * nx
                sf_y += sq * ny
                sf_z += sq * nz
                st_x += ssq * nx
                st_y += ssq * ny
                st_z += ssq * nz
            if settled:
                active = [i for i in active if target[i] != 0.0 or speed[i] != 0.0]

            r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(qw, qx, qy, qz)

            # World forces at the GC: gravity, buoyancy, drag, floor, pushes.
            depth_m = -pz
            submerged = (depth_m + band) / (2.0 * band)
            submerged = 0.0 if submerged < 0.0 else (1.0 if submerged > 1.0 else submerged)
            fw_z = lift_n * submerged - mg
            vr_x = vx - cur_x
            vr_y = vy - cur_y
            vr_z = vz - cur_z
            drag = d_lin + d_quad * math.sqrt(vr_x * vr_x + vr_y * vr_y + vr_z * vr_z)
            fw_x = -drag * vr_x
            fw_y = -drag * vr_y
            fw_z -= drag * vr_z
            floor_n = 0.0
            if depth_m > floor_m:
                floor_n = k_floor * (depth_m - floor_m) - c_floor * vz
                if floor_n < 0.0:
                    floor_n = 0.0
                fw_z += floor_n
            tw_x = tw_y = tw_z = 0.0
            if dt_s > 0.0:
                if forces:
                    ex, ey, ez = external(forces, t_s, dt_s)
                    fw_x += ex
                    fw_y += ey
                    fw_z += ez
                if torques:
                    tw_x, tw_y, tw_z = external(torques, t_s, dt_s)

            # Into B: f_B = R^T F_W + thrust; gravity in B is -m g times R's third row.
            f1x = r00 * fw_x + r10 * fw_y + r20 * fw_z - k_thrust * sf_x
            f1y = r01 * fw_x + r11 * fw_y + r21 * fw_z - k_thrust * sf_y
            f1z = r02 * fw_x + r12 * fw_y + r22 * fw_z - k_thrust * sf_z
            gx = -mg * r20
            gy = -mg * r21
            gz = -mg * r22
            rot_drag = r_lin + r_quad * math.sqrt(wx * wx + wy * wy + wz * wz)
            t2x = (ry * gz - rz * gy) - k_torque * st_x - rot_drag * wx
            t2y = (rz * gx - rx * gz) - k_torque * st_y - rot_drag * wy
            t2z = (rx * gy - ry * gx) - k_torque * st_z - rot_drag * wz
            t2x += r00 * tw_x + r10 * tw_y + r20 * tw_z
            t2y += r01 * tw_x + r11 * tw_y + r21 * tw_z
            t2z += r02 * tw_x + r12 * tw_y + r22 * tw_z
            # Gyroscopic term w x (I_O w) and the CM's centripetal term m w x (w x r).
            hx = i00 * wx + i01 * wy + i02 * wz
            hy = i10 * wx + i11 * wy + i12 * wz
            hz = i20 * wx + i21 * wy + i22 * wz
            t2x -= wy * hz - wz * hy
            t2y -= wz * hx - wx * hz
            t2z -= wx * hy - wy * hx
            cx = wy * rz - wz * ry
            cy = wz * rx - wx * rz
            cz = wx * ry - wy * rx
            f1x -= m * (wy * cz - wz * cy)
            f1y -= m * (wz * cx - wx * cz)
            f1z -= m * (wx * cy - wy * cx)

            # dw/dt = J^-1 (T_2 - (m/M_t) r x F_1); u = (F_1 + m r x dw/dt) / M_t.
            bx = t2x - m_ratio * (ry * f1z - rz * f1y)
            by = t2y - m_ratio * (rz * f1x - rx * f1z)
            bz = t2z - m_ratio * (rx * f1y - ry * f1x)
            dwx = j00 * bx + j01 * by + j02 * bz
            dwy = j10 * bx + j11 * by + j12 * bz
            dwz = j20 * bx + j21 * by + j22 * bz
            ux = (f1x + m * (ry * dwz - rz * dwy)) * inv_total
            uy = (f1y + m * (rz * dwx - rx * dwz)) * inv_total
            uz = (f1z + m * (rx * dwy - ry * dwx)) * inv_total
            ax = r00 * ux + r01 * uy + r02 * uz
            ay = r10 * ux + r11 * uy + r12 * uz
            az = r20 * ux + r21 * uy + r22 * uz

            vx += ax * dt_s
            vy += ay * dt_s
            vz += az * dt_s
            wx += dwx * dt_s
            wy += dwy * dt_s
            wz += dwz * dt_s
            if floor_n > 0.0 and mu > 0.0:
                # Coulomb friction as a bounded velocity change: stops a slide, never reverses it.
                slow_mps = mu * floor_n * dt_s * inv_total
                slide_mps = math.sqrt(vx * vx + vy * vy)
                if slide_mps <= slow_mps:
                    vx = vy = 0.0
                else:
                    keep = 1.0 - slow_mps / slide_mps
                    vx *= keep
                    vy *= keep
            px += vx * dt_s
            py += vy * dt_s
            pz += vz * dt_s

            rate = math.sqrt(wx * wx + wy * wy + wz * wz)
            if rate > 0.0 and dt_s > 0.0:
                half = 0.5 * rate * dt_s
                c = math.cos(half)
                s = math.sin(half) / rate
                ex, ey, ez = wx * s, wy * s, wz * s
                qw, qx, qy, qz = (
                    qw * c - qx * ex - qy * ey - qz * ez,
                    qw * ex + qx * c + qy * ez - qz * ey,
                    qw * ey - qx * ez + qy * c + qz * ex,
                    qw * ez + qx * ey - qy * ex + qz * c,
                )
                norm = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
                qw *= norm
                qx *= norm
                qy *= norm
                qz *= norm

        self._active = active
        self._pos = [px, py, pz]
        self._vel = [vx, vy, vz]
        self._quat = [qw, qx, qy, qz]
        self._omega = [wx, wy, wz]
        self._accel_w = [ax, ay, az]
        self._floor_force_n = floor_n

    # ------------------------------------------------------------------ truth

    @property
    def position_m(self) -> npt.NDArray[np.float64]:
        """GC position in W (ENU), m."""
        return np.array(self._pos)

    @property
    def velocity_mps(self) -> npt.NDArray[np.float64]:
        """GC velocity in W, m/s."""
        return np.array(self._vel)

    @property
    def quat_wxyz(self) -> npt.NDArray[np.float64]:
        """Attitude quaternion (w, x, y, z), body -> world."""
        return np.array(self._quat)

    @property
    def R_bw(self) -> npt.NDArray[np.float64]:  # noqa: N802 (the rotation's usual symbol)
        """Rotation matrix body -> world (columns are the body axes in W)."""
        return np.array(_rotation(*self._quat)).reshape(3, 3)

    @property
    def omega_body_radps(self) -> npt.NDArray[np.float64]:
        """Angular velocity in B, rad/s."""
        return np.array(self._omega)

    @property
    def depth_m(self) -> float:
        """Depth of the GC below the surface, m (negative above it)."""
        return -self._pos[2]

    @property
    def heading_deg(self) -> float:
        """Compass heading of x_B, degrees clockwise from north in [0, 360)."""
        return _heading_deg(_yaw_pitch_roll_rad(_rotation(*self._quat))[0])

    @property
    def roll_deg(self) -> float:
        """Z-Y-X roll about x_B, degrees."""
        return math.degrees(_yaw_pitch_roll_rad(_rotation(*self._quat))[2])

    @property
    def pitch_deg(self) -> float:
        """Z-Y-X pitch about y_B, degrees."""
        return math.degrees(_yaw_pitch_roll_rad(_rotation(*self._quat))[1])

    @property
    def motor_speed_radps(self) -> npt.NDArray[np.float64]:
        """Signed shaft speeds of motors 1..12 (positive right-handed about n_i), rad/s."""
        return np.array(self._speed)

    @property
    def air_pressure_pa(self) -> float:
        """The air's pressure now, Pa: surface_pressure_pa drifting with the weather."""
        p = self._params
        return p.surface_pressure_pa + p.pressure_drift_pa_per_h * (self._t_s - self._t0_s) / 3600.0

    @property
    def pressure_pa(self) -> float:
        """Absolute pressure at the GC, Pa (the air's when out of the water)."""
        depth_m = max(0.0, self.depth_m)
        return self.air_pressure_pa + self._params.water_density_kgm3 * G_MPS2 * depth_m

    @property
    def accel_body_mps2(self) -> npt.NDArray[np.float64]:
        """Specific force an accelerometer at the GC reads in B, m/s^2 (level at rest: +g on z)."""
        rot = np.array(_rotation(*self._quat)).reshape(3, 3)
        ax, ay, az = self._accel_w
        return rot.T @ np.array([ax, ay, az + G_MPS2])

    @property
    def mag_body_ut(self) -> npt.NDArray[np.float64]:
        """Earth's field in B, uT (no hard or soft iron; the sensor model adds those)."""
        rot = np.array(_rotation(*self._quat)).reshape(3, 3)
        return rot.T @ np.array(self._params.mag_field_world_ut)

    @property
    def water_temp_c(self) -> float:
        """Water temperature, C."""
        return self._params.water_temp_c

    @property
    def hull_temp_c(self) -> float:
        """Air temperature inside the hull at t_s, C."""
        return self._params.hull_temp_c + sum(heat.rise(self._t_s) for heat in self._heats)

    @property
    def hull_rh_pct(self) -> float:
        """Relative humidity inside the hull at t_s, % (at most 100)."""
        rh_pct = self._params.hull_rh_pct + sum(leak.rise(self._t_s) for leak in self._leaks)
        return min(100.0, rh_pct)

    @property
    def on_floor(self) -> bool:
        """True while the floor pushes on the robot."""
        return self._floor_force_n > 0.0
