"""Firmware configuration: one YAML file -> frozen dataclasses, validated against the dataclasses.

The dataclasses below ARE the schema. Validation is generic: a field's annotation gives its type
and ``field(metadata=_meta(...))`` its limits, so adding or renaming a setting means editing one
dataclass (and config/zodiaq.yaml). Supported annotations: bool, int, float (ints accepted; bool,
NaN and inf refused), str, Literal[...], tuple[X, Y, Z] (fixed length), tuple[X, ...], nested
dataclasses and unions such as ``X | None``. Metadata keys: doc, unit, min/max (inclusive), gt/lt
(exclusive), choices, exclude, min_len/max_len (str and tuple[X, ...]), hex (show ints as 0x..).
Numeric bounds on a tuple of numbers apply to each element. A field with a default may be left out
of the file; unknown keys are errors. Every problem raises ConfigError with one line:

    <file>: <key.path[3].sub>: <problem>: got <value!r>; allowed: <what>

load_yaml is the project's one YAML reader (config files and hw_sim scenarios alike).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import sys
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from zodiaq_fw.errors import ConfigError

CONFIG_VERSION = 1
N_MOTORS = 12
NORMAL_TOLERANCE = 1e-3
"""Allowed deviation of an explicit face normal's length from 1."""

T = TypeVar("T")


def _meta(
    *,
    doc: str,
    unit: str = "",
    min: float | None = None,  # noqa: A002 - the metadata key names read best as min/max
    max: float | None = None,  # noqa: A002
    gt: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
    exclude: tuple[Any, ...] | None = None,
    min_len: int | None = None,
    max_len: int | None = None,
    hex: bool = False,  # noqa: A002
) -> dict[str, Any]:
    """Field metadata for the validator; keyword-only so a misspelt key fails at import."""
    given = {
        "doc": doc,
        "unit": unit,
        "min": min,
        "max": max,
        "gt": gt,
        "lt": lt,
        "choices": choices,
        "exclude": exclude,
        "min_len": min_len,
        "max_len": max_len,
        "hex": hex or None,
    }
    return {key: value for key, value in given.items() if value is not None}


_VEC3 = tuple[float, float, float]


# ----------------------------------------------------------------------------------------- schema
@dataclass(frozen=True, kw_only=True)
class RobotConfig:
    """Rigid-body constants the controllers believe (model.md sections 1, 6)."""

    name: str = field(default="zodiaq", metadata=_meta(doc="robot name in logs", min_len=1))
    mass_kg: float = field(
        default=10.75, metadata=_meta(doc="mass in air", unit="kg", min=0.1, max=100.0)
    )
    added_mass_kg: float = field(
        default=4.35,
        metadata=_meta(doc="translational added mass (isotropic)", unit="kg", min=0.0, max=100.0),
    )
    inertia_zz_kgm2: float = field(
        default=0.17,
        metadata=_meta(doc="yaw inertia about the CM", unit="kg m^2", gt=0.0, max=10.0),
    )
    cm_offset_m: _VEC3 = field(
        default=(0.0, 0.0, -0.035),
        metadata=_meta(
            doc="centre of mass from the geometric centre, body frame", unit="m", gt=-0.2, lt=0.2
        ),
    )
    heave_drag_lin_nspm: float = field(
        default=0.2,
        metadata=_meta(doc="linear translational drag", unit="N s/m", min=0.0, max=100.0),
    )
    heave_drag_quad_nspm2: float = field(
        default=50.47,
        metadata=_meta(doc="quadratic translational drag", unit="N s^2/m^2", gt=0.0, max=1000.0),
    )
    yaw_drag_lin_nmspr: float = field(
        default=0.002,
        metadata=_meta(doc="linear rotational drag", unit="N m s/rad", min=0.0, max=10.0),
    )
    yaw_drag_quad_nms2pr2: float = field(
        default=0.2496,
        metadata=_meta(doc="quadratic rotational drag", unit="N m s^2/rad^2", gt=0.0, max=100.0),
    )


@dataclass(frozen=True, kw_only=True)
class FluidConfig:
    """Water and gravity (model.md section 6; hardware.md section 3: sea water is 1029 kg/m^3)."""

    density_kgm3: float = field(
        default=997.0, metadata=_meta(doc="water density", unit="kg/m^3", min=900.0, max=1100.0)
    )
    gravity_mps2: float = field(
        default=9.80665, metadata=_meta(doc="local gravity", unit="m/s^2", min=9.7, max=9.9)
    )


@dataclass(frozen=True, kw_only=True)
class MotorWiringConfig:
    """Where one motor is connected (hardware.md section 1)."""

    motor: int = field(metadata=_meta(doc="motor number M1..M12 (model.md 2)", min=1, max=12))
    hat_address: int = field(
        metadata=_meta(
            doc="I2C address of its DC Motor HAT (PCA9685); 0x70 is the chips' power-up all-call",
            min=0x60,
            max=0x7F,
            exclude=(0x70,),
            hex=True,
        )
    )
    channel: int = field(metadata=_meta(doc="MotorKit channel motor1..motor4", min=1, max=4))
    polarity: int = field(
        default=1,
        metadata=_meta(doc="-1 if the wiring reverses the motor's spin", choices=(-1, 1)),
    )


@dataclass(frozen=True, kw_only=True)
class MotorMonitorConfig:
    """The online monitor for failed motors (control/motor_monitor.py): the heave and yaw the
    allocation predicts against what the depth filter and the gyro show, suspects probed by
    leaving them out (ft allocation only: the pair law can neither leave a motor out to probe it
    nor fly without it, so with pairs the monitor does not run)."""

    enabled: bool = field(default=True, metadata=_meta(doc="run the monitor"))
    block_s: float = field(
        default=2.0,
        metadata=_meta(doc="residual averaging block", unit="s", min=0.5, max=30.0),
    )
    history_s: float = field(
        default=120.0,
        metadata=_meta(
            doc="evidence kept (blocks older are dropped)", unit="s", min=10.0, max=3600.0
        ),
    )
    settle_s: float = field(
        default=5.0,
        metadata=_meta(
            doc="judge only this long after the judging conditions last failed (a step, a "
            "turn, a failsafe, DIRECT, a mission)",
            unit="s",
            min=0.0,
            max=120.0,
        ),
    )
    beta_suspect: float = field(
        default=0.5,
        metadata=_meta(
            doc="missing share of a motor's heave and yaw that makes it a suspect", gt=0.0, max=1.0
        ),
    )
    beta_dead: float = field(
        default=0.7,
        metadata=_meta(
            doc="missing share that declares it failed (with its probe and no rival): 0.7 = "
            "gain below 0.3, a weak motor stays",
            gt=0.0,
            max=1.0,
        ),
    )
    explained_min: float = field(
        default=0.5,
        metadata=_meta(
            doc="share of the residual's variation the dead motor's fit must explain",
            gt=0.0,
            lt=1.0,
        ),
    )
    significance: float = field(
        default=3.0,
        metadata=_meta(
            doc="standard errors a suspect's missing share must stand from 0 (and a failed "
            "one's from beta_suspect)",
            gt=0.0,
            max=20.0,
        ),
    )
    probe_s: float = field(
        default=4.5,
        metadata=_meta(
            doc="how long a suspect is left out to test it", unit="s", min=1.0, max=60.0
        ),
    )
    depth_err_m: float = field(
        default=0.05,
        metadata=_meta(
            doc="judge only within this of the depth setpoint", unit="m", gt=0.0, max=1.0
        ),
    )
    heading_err_deg: float = field(
        default=5.0,
        metadata=_meta(
            doc="judge only within this of the heading setpoint", unit="deg", gt=0.0, max=90.0
        ),
    )
    min_depth_m: float = field(
        default=0.3,
        metadata=_meta(
            doc="judge only deeper than this (the surface)", unit="m", min=0.0, max=10.0
        ),
    )


@dataclass(frozen=True, kw_only=True)
class MotorsConfig:
    """Flagellum actuation model and the motor map (model.md section 3, hardware.md section 1)."""

    omega_max_radps: float = field(
        default=13.614,
        metadata=_meta(doc="motor speed at throttle 1 (130 rpm)", unit="rad/s", gt=0.0, max=1000.0),
    )
    cap: float = field(
        default=0.8,
        metadata=_meta(doc="largest commanded |omega| / omega_max", unit="1", gt=0.0, max=1.0),
    )
    k_f_nspr: float = field(
        default=3.313e-3,
        metadata=_meta(doc="thrust per motor speed", unit="N s/rad", gt=0.0, max=1.0),
    )
    k_q_nmspr: float = field(
        default=3.231e-4,
        metadata=_meta(doc="reaction torque per motor speed", unit="N m s/rad", gt=0.0, max=1.0),
    )
    thrust_curve: Literal["linear", "quadratic"] = field(
        default="quadratic",
        metadata=_meta(
            doc="thrust versus speed below the cap: linear (k_f |omega|) or quadratic "
            "(omega^2, equal to the linear model at the cap)"
        ),
    )
    dead_zone: float = field(
        default=0.05,
        metadata=_meta(
            doc="|throttle| below which a motor does not turn", unit="1", min=0.0, max=0.5
        ),
    )
    normals: Literal["rule"] | tuple[_VEC3, ...] = field(
        default="rule",
        metadata=_meta(
            doc="'rule' (dodecahedron of model.md 2) or 12 outward unit normals, motor order",
            unit="1",
            min_len=N_MOTORS,
            max_len=N_MOTORS,
        ),
    )
    wiring: tuple[MotorWiringConfig, ...] = field(
        metadata=_meta(doc="one entry per motor", min_len=N_MOTORS, max_len=N_MOTORS)
    )
    writer: Literal["direct", "motorkit"] = field(
        default="direct",
        metadata=_meta(
            doc="how throttles reach the PCA9685s: direct (only the registers that change) or "
            "motorkit (adafruit_motorkit's DCMotor.throttle: both inputs of a changed motor)"
        ),
    )
    failed: tuple[int, ...] = field(
        default=(),
        metadata=_meta(
            doc="motors known to be failed at start-up, left out of the allocation "
            "(the motor_state command changes this in flight)",
            min=1,
            max=N_MOTORS,
            max_len=N_MOTORS,
        ),
    )
    monitor: MotorMonitorConfig = field(
        default_factory=MotorMonitorConfig,
        metadata=_meta(doc="online monitor for failed motors (optional section)"),
    )
    calibration_file: str = field(
        default="/var/lib/zodiaq/motors.json",
        metadata=_meta(
            doc="where `calibrate motors` (the self-test) keeps each motor's polarity correction "
            "(times its wiring polarity), thrust gain (used by the ft allocation) and stray "
            "magnetic field (taken out of the compass); loaded at start when present"
        ),
    )


@dataclass(frozen=True, kw_only=True)
class DepthSensorConfig:
    """MS5837 pressure sensor (hardware.md sections 1, 3)."""

    part: Literal["MS5837-30BA", "MS5837-02BA"] = field(
        default="MS5837-30BA", metadata=_meta(doc="model; selects the conversion formulas")
    )
    address: int = field(default=0x76, metadata=_meta(doc="I2C address", choices=(0x76,), hex=True))
    osr: int = field(
        default=4096,
        metadata=_meta(doc="oversampling ratio", choices=(256, 512, 1024, 2048, 4096, 8192)),
    )
    rate_hz: float = field(
        default=20.0, metadata=_meta(doc="read rate", unit="Hz", min=1.0, max=50.0)
    )
    temperature_every: int = field(
        default=10,
        metadata=_meta(
            doc="reads per temperature conversion (1: every read, as the datasheet's example; "
            "the water's temperature changes over minutes)",
            min=1,
            max=1000,
        ),
    )
    noise_m: float = field(
        default=0.002,
        metadata=_meta(doc="standard deviation of one depth sample", unit="m", gt=0.0, max=0.1),
    )
    zero_samples: int = field(
        default=20,
        metadata=_meta(doc="readings averaged at the surface for zero depth", min=1, max=200),
    )
    surface_pressure_pa: float | None = field(
        default=None,
        metadata=_meta(
            doc="fixed zero-depth pressure; null = measure it at start-up (hardware.md 3)",
            unit="Pa",
            min=80_000.0,
            max=110_000.0,
        ),
    )
    zero_file: str = field(
        default="/var/lib/zodiaq/surface_pressure",
        metadata=_meta(
            doc="where the last zero-depth pressure is kept, so that a restart under water keeps it"
        ),
    )


@dataclass(frozen=True, kw_only=True)
class ImuConfig:
    """BNO055 IMU (hardware.md sections 1, 4)."""

    address: int = field(
        default=0x28, metadata=_meta(doc="I2C address", choices=(0x28, 0x29), hex=True)
    )
    rate_hz: float = field(
        default=20.0, metadata=_meta(doc="read rate", unit="Hz", min=1.0, max=100.0)
    )
    heading_source: Literal["magnetometer", "fusion"] = field(
        default="magnetometer",
        metadata=_meta(doc="calibrated magnetometer (paper) or the chip's fusion heading"),
    )
    mag_hard_iron_ut: _VEC3 = field(
        default=(0.0, 0.0, 0.0),
        metadata=_meta(
            doc="hard-iron offset subtracted from the field until the robot has calibrated its "
            "compass (compass_file)",
            unit="uT",
            min=-500.0,
            max=500.0,
        ),
    )
    declination_deg: float = field(
        default=0.0,
        metadata=_meta(
            doc="magnetic declination, east positive", unit="deg", min=-180.0, max=180.0
        ),
    )
    compass_file: str = field(
        default="/var/lib/zodiaq/compass.json",
        metadata=_meta(
            doc="where `calibrate compass` keeps its result; when present it replaces "
            "mag_hard_iron_ut"
        ),
    )


@dataclass(frozen=True, kw_only=True)
class EnvSensorConfig:
    """SHT31 hull temperature and humidity (hardware.md sections 1, 6)."""

    address: int = field(
        default=0x44, metadata=_meta(doc="I2C address", choices=(0x44, 0x45), hex=True)
    )
    rate_hz: float = field(
        default=0.5,
        metadata=_meta(
            # hull_sensor_lost fires 10 s (safety.py ENV_MAX_AGE_S) after the last valid reading:
            # at 4 s a period, a fault of 5 s between two readings is still ridden through.
            doc="read rate",
            unit="Hz",
            min=0.25,
            max=10.0,
        ),
    )


@dataclass(frozen=True, kw_only=True)
class SensorsConfig:
    """The I2C sensors (hardware.md section 1)."""

    i2c_bus: int = field(default=1, metadata=_meta(doc="bus number n of /dev/i2c-n", min=0, max=20))
    i2c_clock_hz: float = field(
        default=50_000.0,
        metadata=_meta(
            doc="the bus clock install.sh sets (dtparam=i2c_arm_baudrate); the simulator's bus "
            "takes its time at this rate",
            unit="Hz",
            min=10_000.0,
            max=1_000_000.0,
        ),
    )
    depth: DepthSensorConfig = field(metadata=_meta(doc="MS5837"))
    imu: ImuConfig = field(metadata=_meta(doc="BNO055"))
    env: EnvSensorConfig = field(metadata=_meta(doc="SHT31"))


@dataclass(frozen=True, kw_only=True)
class DepthControlConfig:
    """Speed-limited depth cascade with integral action (model.md section 5)."""

    v_max_mps: float = field(
        default=0.06,
        metadata=_meta(
            doc="cap on the heave speed derived from the motors' limits",
            unit="m/s",
            gt=0.0,
            max=1.0,
        ),
    )
    a_max_mps2: float = field(
        default=0.01,
        metadata=_meta(
            doc="cap on the heave acceleration derived from the motors' limits",
            unit="m/s^2",
            gt=0.0,
            max=1.0,
        ),
    )
    kp_per_s: float = field(
        default=0.4, metadata=_meta(doc="depth error -> speed gain", unit="1/s", gt=0.0, max=100.0)
    )
    kv_per_s: float = field(
        default=1.5,
        metadata=_meta(doc="speed error -> acceleration gain", unit="1/s", gt=0.0, max=100.0),
    )
    ki_per_s: float = field(
        default=0.05, metadata=_meta(doc="integral gain", unit="1/s", min=0.0, max=100.0)
    )
    integral_limit_n: float = field(
        default=0.06,
        metadata=_meta(doc="largest integral force (buoyancy trim)", unit="N", min=0.0, max=1.0),
    )
    accel_noise_mps2: float = field(
        default=0.001,
        metadata=_meta(
            doc="depth estimator: heave acceleration its model does not explain",
            unit="m/s^2",
            gt=0.0,
            max=1.0,
        ),
    )
    bias_walk_mps2: float = field(
        default=0.001,
        metadata=_meta(
            doc="depth estimator: drift of the unexplained acceleration per sqrt(s)",
            unit="m/s^2",
            gt=0.0,
            max=1.0,
        ),
    )


@dataclass(frozen=True, kw_only=True)
class HeadingControlConfig:
    """Speed-limited heading cascade with integral action (model.md section 5)."""

    r_max_radps: float = field(
        default=0.4,
        metadata=_meta(
            doc="cap on the yaw rate derived from the motors' limits", unit="rad/s", gt=0.0, max=2.0
        ),
    )
    alpha_max_radps2: float = field(
        default=0.2,
        metadata=_meta(
            doc="cap on the yaw acceleration derived from the motors' limits",
            unit="rad/s^2",
            gt=0.0,
            max=2.0,
        ),
    )
    kp_per_s: float = field(
        default=0.6, metadata=_meta(doc="heading error -> rate gain", unit="1/s", gt=0.0, max=100.0)
    )
    kr_per_s: float = field(
        default=2.0,
        metadata=_meta(doc="rate error -> acceleration gain", unit="1/s", gt=0.0, max=100.0),
    )
    ki_per_s: float = field(
        default=0.05, metadata=_meta(doc="integral gain", unit="1/s", min=0.0, max=100.0)
    )
    integral_limit_nm: float = field(
        default=0.003,
        metadata=_meta(doc="largest integral yaw moment", unit="N m", min=0.0, max=0.1),
    )
    mag_gain: float = field(
        default=0.1,
        metadata=_meta(
            doc="heading estimator: share of the magnetometer innovation taken per reading",
            gt=0.0,
            max=1.0,
        ),
    )


@dataclass(frozen=True, kw_only=True)
class ControlConfig:
    """The control tick (model.md section 5)."""

    rate_hz: float = field(
        default=20.0, metadata=_meta(doc="control tick rate", unit="Hz", min=5.0, max=100.0)
    )
    depth: DepthControlConfig = field(metadata=_meta(doc="depth loop"))
    heading: HeadingControlConfig = field(metadata=_meta(doc="heading loop"))
    sensor_timeout_s: float = field(
        default=1.0,
        metadata=_meta(
            doc="a sample older than this is stale (> each sensor's and the tick's period)",
            unit="s",
            min=0.1,
            max=10.0,
        ),
    )
    authority_margin: float = field(
        default=0.85,
        metadata=_meta(
            doc="share of the allocator's heave and yaw limits a depth or heading move may use "
            "(the rest: disturbances, integral, other layers)",
            gt=0.0,
            max=1.0,
        ),
    )
    braking_margin: float = field(
        default=0.6,
        metadata=_meta(
            doc="share of the allocator's force against a depth move that its braking counts on "
            "(an as-built robot's motors may give a quarter less than the model)",
            gt=0.0,
            max=1.0,
        ),
    )
    allocation: Literal["ft", "pairs"] = field(
        default="pairs",
        metadata=_meta(
            doc="wrench allocation: ft (each motor's speed and spin, failed motors left out; "
            "control/allocation_ft.py) or pairs (the paper's pair law; control/allocation.py)"
        ),
    )


@dataclass(frozen=True, kw_only=True)
class LinkConfig:
    """Nanomodem acoustic link (hardware.md sections 1, 7)."""

    serial_port: str = field(
        default="/dev/ttyUSB0", metadata=_meta(doc="modem serial device", min_len=1)
    )
    baudrate: int = field(
        default=9600, metadata=_meta(doc="modem baud rate", unit="Bd", choices=(9600,))
    )
    address: int = field(
        default=7, metadata=_meta(doc="this robot's modem address", min=0, max=255)
    )
    surface_address: int = field(
        default=1, metadata=_meta(doc="surface station's modem address", min=0, max=255)
    )
    key_file: str = field(
        default="/etc/zodiaq/link.key", metadata=_meta(doc="shared authentication key", min_len=1)
    )
    sequence_file: str = field(
        default="/var/lib/zodiaq/link.seq",
        metadata=_meta(doc="persisted replay-protection counters", min_len=1),
    )


@dataclass(frozen=True, kw_only=True)
class LoggingConfig:
    """Telemetry and event logs."""

    dir: str = field(default="/var/log/zodiaq", metadata=_meta(doc="log directory", min_len=1))
    flush_s: float = field(
        default=1.0, metadata=_meta(doc="longest time between flushes", unit="s", min=0.1, max=60.0)
    )
    max_file_mb: float = field(
        default=50.0,
        metadata=_meta(doc="a log file is rotated at this size", unit="MB", min=1.0, max=4096.0),
    )
    min_free_mb: float = field(
        default=200.0,
        metadata=_meta(
            doc="the oldest run logs are deleted to keep this much disk free",
            unit="MB",
            min=0.0,
            max=100_000.0,
        ),
    )


@dataclass(frozen=True, kw_only=True)
class CameraConfig:
    """The PiCamera behind one hull face (picamera2 on the robot; hw_sim renders the pool)."""

    enabled: bool = field(default=True, metadata=_meta(doc="false: no camera (commands NAKed)"))
    face: int = field(
        default=3,
        metadata=_meta(
            doc="hull face the camera looks out of, M1..M12 (model.md 2)", min=1, max=12
        ),
    )
    roll_deg: float = field(
        default=0.0,
        metadata=_meta(
            doc="turn of the image about the face normal (0: image up towards body +z)",
            unit="deg",
            min=-180.0,
            max=180.0,
        ),
    )
    offset_m: float = field(
        default=0.09,
        metadata=_meta(
            doc="optical centre along the face normal from the GC", unit="m", min=0.0, max=0.2
        ),
    )
    hfov_deg: float = field(
        default=102.0,
        metadata=_meta(
            doc="horizontal field of view (Camera Module 3 Wide: 102)",
            unit="deg",
            min=10.0,
            max=170.0,
        ),
    )
    resolution: tuple[int, int] = field(
        default=(320, 180),
        metadata=_meta(doc="video and still size, width height", unit="px", min=16, max=4608),
    )
    fps: float = field(
        default=15.0, metadata=_meta(doc="video frame rate", unit="1/s", min=0.5, max=60.0)
    )
    exposure_us: int | None = field(
        default=None,
        metadata=_meta(
            doc="fixed exposure time; null = automatic", unit="us", min=100, max=1_000_000
        ),
    )
    segment_s: float = field(
        default=60.0,
        metadata=_meta(
            doc="a recording is cut into files this long", unit="s", min=5.0, max=3600.0
        ),
    )
    min_free_mb: float = field(
        default=500.0,
        metadata=_meta(
            doc="recording refuses to start, and stops, below this much free disk",
            unit="MB",
            min=0.0,
            max=100_000.0,
        ),
    )
    media_dir: str = field(
        default="/var/lib/zodiaq/media",
        metadata=_meta(doc="where segments and stills are written", min_len=1),
    )


@dataclass(frozen=True, kw_only=True)
class SafetyConfig:
    """Failsafe limits and timers."""

    max_depth_m: float = field(
        default=2.5,
        metadata=_meta(
            doc="surface when deeper (prototype tested to 2.5 m)", unit="m", min=0.1, max=100.0
        ),
    )
    max_depth_margin_m: float = field(
        default=0.2,
        metadata=_meta(
            doc="the max_depth failsafe fires deeper than max_depth_m + this (sensor noise, waves)",
            unit="m",
            min=0.0,
            max=5.0,
        ),
    )
    max_hull_temp_c: float = field(
        default=60.0,
        metadata=_meta(doc="surface when the hull is hotter", unit="C", min=0.0, max=85.0),
    )
    over_temp_s: float = field(
        default=10.0,
        metadata=_meta(
            doc="hull at or above max_hull_temp_c this long -> over_temperature",
            unit="s",
            min=0.0,
            max=600.0,
        ),
    )
    max_hull_rh_pct: float = field(
        default=85.0,
        metadata=_meta(
            doc="surface when the hull is more humid (leak)", unit="%RH", min=0.0, max=100.0
        ),
    )
    leak_rh_rise_pct: float = field(
        default=10.0,
        metadata=_meta(
            doc="hull humidity this far above its start-up baseline -> leak",
            unit="%RH",
            gt=0.0,
            max=100.0,
        ),
    )
    leak_rh_rate_pct_per_min: float = field(
        default=1.0,
        metadata=_meta(
            doc="hull humidity rising at least this fast for leak_rh_rate_window_s -> leak",
            unit="%RH/min",
            gt=0.0,
            max=100.0,
        ),
    )
    leak_rh_rate_window_s: float = field(
        default=120.0,
        metadata=_meta(
            doc="how long the humidity must keep rising at leak_rh_rate_pct_per_min",
            unit="s",
            min=10.0,
            max=3600.0,
        ),
    )
    link_loss_s: float = field(
        default=600.0,
        metadata=_meta(
            doc="no new authenticated frame for this long -> link_loss",
            unit="s",
            min=10.0,
            max=86_400.0,
        ),
    )
    endurance_s: float = field(
        default=3000.0,
        metadata=_meta(
            doc="this long after leaving IDLE -> endurance: surface (battery and heat budget)",
            unit="s",
            min=10.0,
            max=86_400.0,
        ),
    )
    endurance_hard_s: float = field(
        default=3600.0,
        metadata=_meta(
            doc="this long after leaving IDLE -> motors off, surfaced or not (> endurance_s)",
            unit="s",
            min=10.0,
            max=86_400.0,
        ),
    )
    sensor_lost_s: float = field(
        default=1.0,
        metadata=_meta(
            doc="no valid depth (IMU) sample for this long -> depth_sensor_lost (imu_lost)",
            unit="s",
            min=0.1,
            max=10.0,
        ),
    )
    loop_stall_s: float = field(
        default=1.0,
        metadata=_meta(
            doc="no control tick for this long -> the watchdog thread stops the motors",
            unit="s",
            min=0.1,
            max=10.0,
        ),
    )
    surface_depth_m: float = field(
        default=0.1,
        metadata=_meta(
            doc="SURFACE rises to this depth and holds it (< max_depth_m)",
            unit="m",
            min=0.0,
            max=2.0,
        ),
    )
    blind_ascent_throttle: float = field(
        default=0.5,
        metadata=_meta(
            doc="throttle (of omega_max) of the upward-pushing motors when surfacing without "
            "depth (<= motors.cap)",
            unit="1",
            gt=0.0,
            max=1.0,
        ),
    )
    blind_ascent_s: float = field(
        default=120.0,
        metadata=_meta(
            doc="longest blind ascent before the motors stop", unit="s", min=1.0, max=1800.0
        ),
    )
    max_accel_s: float = field(
        default=120.0,
        metadata=_meta(
            doc="an accel command without a duration ends after this", unit="s", min=1.0, max=3600.0
        ),
    )
    max_direct_s: float = field(
        default=120.0,
        metadata=_meta(
            doc="DIRECT (motors command) throttles end after this unless renewed",
            unit="s",
            min=1.0,
            max=3600.0,
        ),
    )
    zero_max_age_s: float = field(
        default=21_600.0,
        metadata=_meta(
            doc="a depth zero older than this fails the pre-arm check (weather moves the air "
            "pressure)",
            unit="s",
            min=60.0,
            max=604_800.0,
        ),
    )
    hat_lost_action: Literal["surface", "continue"] = field(
        default="surface",
        metadata=_meta(
            doc="a lost motor HAT: surface (as the paper's robot would), or continue on the "
            "other motors when they can still hold depth and heading (its motors are left out)"
        ),
    )


@dataclass(frozen=True, kw_only=True)
class Config:
    """The whole firmware configuration (config/zodiaq.yaml)."""

    config_version: Literal[1] = field(metadata=_meta(doc="schema version of the file"))
    robot: RobotConfig = field(metadata=_meta(doc="rigid body"))
    fluid: FluidConfig = field(metadata=_meta(doc="water and gravity"))
    motors: MotorsConfig = field(metadata=_meta(doc="actuation and wiring"))
    sensors: SensorsConfig = field(metadata=_meta(doc="I2C sensors"))
    control: ControlConfig = field(metadata=_meta(doc="controllers"))
    link: LinkConfig = field(metadata=_meta(doc="acoustic link"))
    logging: LoggingConfig = field(metadata=_meta(doc="logs"))
    safety: SafetyConfig = field(metadata=_meta(doc="failsafe limits"))
    camera: CameraConfig = field(
        default_factory=CameraConfig, metadata=_meta(doc="PiCamera (optional section)")
    )


# ----------------------------------------------------------------------------------------- errors
_Path = tuple[str | int, ...]
_NOTHING = object()
"""Stands for the value of a missing key in messages."""


class _Invalid(Exception):
    """A problem found while walking the data; becomes a ConfigError once the file name is known."""

    def __init__(
        self,
        path: _Path,
        problem: str,
        got: object,
        allowed: str,
        meta: Mapping[str, Any] | None = None,
        other: _Path | None = None,
    ) -> None:
        super().__init__(problem)
        self.path = path
        self.problem = problem
        self.got = got
        self.allowed = allowed
        self.meta = meta or {}
        self.other = other  # the second key of a cross-field check: either may be the wrong one

    def line(self, source: str, prefix: str = "") -> str:
        text = (
            f"{source}: {prefix}{_format_path(self.path)}: {self.problem}: "
            f"got {_show(self.got, self.meta)}; allowed: {self.allowed}"
        )
        # Values and odd keys are shown with repr; this also guards the schema-made parts.
        return " ".join(text.splitlines())


def _format_path(path: _Path) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else f".{part}" if text else part
    return text or "top level"


def _key_text(key: object) -> str:
    if isinstance(key, str) and key and key.isprintable() and "." not in key:
        return key
    return repr(key)


def _show(value: object, meta: Mapping[str, Any]) -> str:
    if value is _NOTHING:
        return "nothing"
    text = repr(value)
    if len(text) > 80:
        text = text[:76] + " ..."
    if meta.get("hex") and isinstance(value, int) and not isinstance(value, bool):
        text += f" ({_fmt_number(value, meta)})"
    return text


def _fmt_number(value: object, meta: Mapping[str, Any]) -> str:
    if meta.get("hex") and isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return f"0x{value:02x}"
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value)


def _leaf_name(path: _Path) -> str:
    """'cap' for motors.cap, 'cm_offset_m[2]' for robot.cm_offset_m[2]."""
    tail = ""
    for part in reversed(path):
        if isinstance(part, int):
            tail = f"[{part}]" + tail
        else:
            return part + tail
    return "value" + tail


def _limits_text(meta: Mapping[str, Any], name: str) -> str:
    """The numeric constraints in meta as text ('0 < cap <= 1'), or '' if there are none."""
    if "choices" in meta:
        return "one of " + ", ".join(_fmt_number(c, meta) for c in meta["choices"])
    low = high = ""
    if "gt" in meta:
        low = f"{_fmt_number(meta['gt'], meta)} < "
    elif "min" in meta:
        low = f"{_fmt_number(meta['min'], meta)} <= "
    if "lt" in meta:
        high = f" < {_fmt_number(meta['lt'], meta)}"
    elif "max" in meta:
        high = f" <= {_fmt_number(meta['max'], meta)}"
    text = f"{low}{name}{high}" if low or high else ""
    if "exclude" in meta:
        text += ", except " + ", ".join(_fmt_number(e, meta) for e in meta["exclude"])
    return text


def _length_text(meta: Mapping[str, Any]) -> str:
    low, high = meta.get("min_len"), meta.get("max_len")
    if low is not None and low == high:
        return f"exactly {low}"
    if low is not None and high is not None:
        return f"{low} to {high}"
    if low is not None:
        return f"at least {low}"
    return f"at most {high}" if high is not None else ""


def _describe(tp: Any, meta: Mapping[str, Any], name: str) -> str:
    """What a value of annotation tp with metadata meta may be, for the 'allowed:' part."""
    origin = get_origin(tp)
    if tp is type(None):
        return "null"
    if origin is Literal:
        choices = get_args(tp)
        return repr(choices[0]) if len(choices) == 1 else "one of " + ", ".join(map(repr, choices))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(arg, meta, name) for arg in get_args(tp))
    if origin is tuple:
        return _describe_tuple(tp, meta, name)
    if dataclasses.is_dataclass(tp):
        return "a mapping with keys " + ", ".join(f.name for f in dataclasses.fields(tp))
    if tp is bool:
        return "true or false"
    if tp is str:
        if meta.get("min_len") == 1 and "max_len" not in meta:
            return "a non-empty string"
        length = _length_text(meta)
        return f"a string of {length} characters" if length else "a string"
    kind = {int: "an integer", float: "a number"}[tp]
    limits = _limits_text(meta, name)
    return f"{kind}, {limits}" if limits else kind


def _describe_tuple(tp: Any, meta: Mapping[str, Any], name: str) -> str:
    args = get_args(tp)
    element_meta = {k: v for k, v in meta.items() if k not in ("min_len", "max_len")}
    if len(args) == 2 and args[1] is Ellipsis:
        length = _length_text(meta)
        count = f"{length} " if length else ""
        return f"a list of {count}items, each {_describe(args[0], element_meta, name + '[i]')}"
    if all(arg is float for arg in args):
        limits = _limits_text(element_meta, name + "[i]")
        text = f"a list of {len(args)} numbers"
        return f"{text}, {limits}" if limits else text
    return "a list [" + ", ".join(_describe(arg, element_meta, name) for arg in args) + "]"


# ---------------------------------------------------------------------------------------- parsing
def _parse(value: object, tp: Any, meta: Mapping[str, Any], path: _Path) -> Any:
    """value (plain YAML data) checked against annotation tp, converted to its Python form."""
    origin = get_origin(tp)
    if origin is Literal:
        return _parse_literal(value, tp, meta, path)
    if origin in (typing.Union, types.UnionType):
        return _parse_union(value, tp, meta, path)
    if origin is tuple:
        return _parse_tuple(value, tp, meta, path)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _parse_mapping(value, tp, path)
    if tp is type(None):
        if value is not None:
            raise _Invalid(path, "wrong type", value, "null", meta)
        return None
    if tp is bool:
        if not isinstance(value, bool):
            raise _Invalid(path, "wrong type", value, "true or false", meta)
        return value
    if tp is str:
        return _parse_str(value, meta, path)
    if tp is int:
        return _parse_int(value, meta, path)
    if tp is float:
        return _parse_float(value, meta, path)
    raise TypeError(f"config schema: unsupported annotation {tp!r} at {_format_path(path)}")


def _wrong_type(value: object, tp: Any, meta: Mapping[str, Any], path: _Path) -> _Invalid:
    return _Invalid(path, "wrong type", value, _describe(tp, meta, _leaf_name(path)), meta)


def _parse_literal(value: object, tp: Any, meta: Mapping[str, Any], path: _Path) -> Any:
    # Literal[1] must not accept True or 1.0, which compare equal to 1.
    for choice in get_args(tp):
        if type(value) is type(choice) and value == choice:
            return choice
    raise _Invalid(path, "not an allowed value", value, _describe(tp, meta, _leaf_name(path)), meta)


def _shape_matches(value: object, tp: Any) -> bool:
    """Whether value has the YAML shape tp expects; picks the alternative of a union."""
    origin = get_origin(tp)
    if origin is Literal:
        return any(type(value) is type(choice) for choice in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return any(_shape_matches(value, arg) for arg in get_args(tp))
    if origin is tuple:
        return isinstance(value, (list, tuple))
    if dataclasses.is_dataclass(tp):
        return isinstance(value, Mapping)
    if tp is type(None):
        return value is None
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, tp)


def _parse_union(value: object, tp: Any, meta: Mapping[str, Any], path: _Path) -> Any:
    candidates = [arg for arg in get_args(tp) if _shape_matches(value, arg)]
    if not candidates:
        raise _wrong_type(value, tp, meta, path)
    first_error: _Invalid | None = None
    for candidate in candidates:
        try:
            return _parse(value, candidate, meta, path)
        except _Invalid as err:
            first_error = first_error or err
    assert first_error is not None
    if first_error.path == path and first_error.problem in ("wrong type", "not an allowed value"):
        # The value fits no alternative: name them all, not just the one tried.
        first_error.allowed = _describe(tp, meta, _leaf_name(path))
    raise first_error


def _parse_str(value: object, meta: Mapping[str, Any], path: _Path) -> str:
    if not isinstance(value, str):
        raise _wrong_type(value, str, meta, path)
    if not meta.get("min_len", 0) <= len(value) <= meta.get("max_len", len(value)):
        raise _Invalid(path, "wrong length", value, _describe(str, meta, _leaf_name(path)))
    return value


def _check_limits(value: float, meta: Mapping[str, Any], path: _Path) -> None:
    name = _leaf_name(path)
    if "choices" in meta:
        if value not in meta["choices"]:
            raise _Invalid(path, "not an allowed value", value, _limits_text(meta, name), meta)
        return
    inside = (
        ("min" not in meta or value >= meta["min"])
        and ("max" not in meta or value <= meta["max"])
        and ("gt" not in meta or value > meta["gt"])
        and ("lt" not in meta or value < meta["lt"])
    )
    if not inside:
        raise _Invalid(path, "out of range", value, _limits_text(meta, name), meta)
    if value in meta.get("exclude", ()):
        raise _Invalid(path, "reserved value", value, _limits_text(meta, name), meta)


def _parse_int(value: object, meta: Mapping[str, Any], path: _Path) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise _wrong_type(value, int, meta, path)
    _check_limits(value, meta, path)
    return value


def _parse_float(value: object, meta: Mapping[str, Any], path: _Path) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise _wrong_type(value, float, meta, path)
    if not math.isfinite(value):
        raise _Invalid(path, "not a finite number", value, _describe(float, meta, _leaf_name(path)))
    _check_limits(value, meta, path)
    return float(value)


def _parse_tuple(value: object, tp: Any, meta: Mapping[str, Any], path: _Path) -> tuple[Any, ...]:
    if not isinstance(value, (list, tuple)):
        raise _wrong_type(value, tp, meta, path)
    args = get_args(tp)
    element_meta = {k: v for k, v in meta.items() if k not in ("min_len", "max_len")}
    if len(args) == 2 and args[1] is Ellipsis:
        low, high = meta.get("min_len", 0), meta.get("max_len", len(value))
        if not low <= len(value) <= high:
            raise _Invalid(
                path, f"wrong length {len(value)}", value, _describe(tp, meta, _leaf_name(path))
            )
        args = (args[0],) * len(value)
    elif len(value) != len(args):
        raise _Invalid(
            path, f"wrong length {len(value)}", value, _describe(tp, meta, _leaf_name(path))
        )
    return tuple(
        _parse(item, arg, element_meta, (*path, index))
        for index, (item, arg) in enumerate(zip(value, args))
    )


def _has_default(f: dataclasses.Field[Any]) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _parse_mapping(value: object, cls: type[T], path: _Path) -> T:
    fields = [f for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    if not isinstance(value, Mapping):
        raise _wrong_type(value, cls, {}, path)
    names = [f.name for f in fields]
    for key in value:
        if key not in names:
            allowed = "one of " + ", ".join(names)
            close = difflib.get_close_matches(str(key), names, n=1)
            if close:
                allowed += f" (did you mean {close[0]!r}?)"
            raise _Invalid((*path, _key_text(key)), "unknown key", value[key], allowed)
    hints = get_type_hints(cls)
    given: dict[str, Any] = {}
    for f in fields:
        field_path = (*path, f.name)
        if f.name in value:
            given[f.name] = _parse(value[f.name], hints[f.name], f.metadata, field_path)
        elif not _has_default(f):
            raise _Invalid(
                field_path,
                "missing required key",
                _NOTHING,
                _describe(hints[f.name], f.metadata, f.name),
            )
    return cls(**given)


# ---------------------------------------------------------------------------- cross-field checks
def _check_motors(motors: MotorsConfig) -> None:
    where_motor: dict[int, int] = {}
    where_channel: dict[tuple[int, int], int] = {}
    for index, wire in enumerate(motors.wiring):
        if wire.motor in where_motor:
            raise _Invalid(
                ("motors", "wiring", index, "motor"),
                "duplicate motor",
                wire.motor,
                f"each of motors 1..{N_MOTORS} exactly once "
                f"(motor {wire.motor} is also at motors.wiring[{where_motor[wire.motor]}])",
            )
        where_motor[wire.motor] = index
        slot = (wire.hat_address, wire.channel)
        if slot in where_channel:
            raise _Invalid(
                ("motors", "wiring", index),
                "duplicate HAT channel",
                f"hat_address 0x{slot[0]:02x} channel {slot[1]}",
                "each (hat_address, channel) once "
                f"(also used by motors.wiring[{where_channel[slot]}])",
            )
        where_channel[slot] = index
    missing = sorted(set(range(1, N_MOTORS + 1)) - set(where_motor))
    if missing:
        raise _Invalid(
            ("motors", "wiring"),
            "missing motors",
            missing,
            f"each of motors 1..{N_MOTORS} exactly once",
        )
    if len(set(motors.failed)) != len(motors.failed):
        raise _Invalid(
            ("motors", "failed"), "duplicate motor", list(motors.failed), "each motor once"
        )
    mon = motors.monitor
    if mon.beta_suspect > mon.beta_dead:
        raise _Invalid(
            ("motors", "monitor", "beta_suspect"),
            "above beta_dead",
            mon.beta_suspect,
            f"at most motors.monitor.beta_dead ({mon.beta_dead:g})",
        )
    if isinstance(motors.normals, tuple):
        for index, normal in enumerate(motors.normals):
            norm = math.sqrt(sum(c * c for c in normal))
            if abs(norm - 1.0) > NORMAL_TOLERANCE:
                raise _Invalid(
                    ("motors", "normals", index),
                    "not a unit vector",
                    normal,
                    f"length 1 +- {NORMAL_TOLERANCE:g} (this one is {norm:.6g})",
                )


def _check_link(link: LinkConfig) -> None:
    if link.surface_address == link.address:
        raise _Invalid(
            ("link", "surface_address"),
            "same as link.address",
            link.surface_address,
            f"an address other than {link.address}",
        )


def _check_longer_than_period(
    path: _Path, value_s: float, rate_path: _Path, rate_hz: float, why: str
) -> None:
    period_s = 1.0 / rate_hz
    if not value_s > period_s:
        raise _Invalid(
            path,
            f"not longer than the period of {_format_path(rate_path)}",
            value_s,
            f"more than 1 / {_format_path(rate_path)} = {period_s:g} s ({why})",
            other=rate_path,
        )


def _check_timing(cfg: Config) -> None:
    """Timeouts shorter than the thing they time out would fire on every sample or tick."""
    sensors = (
        (("sensors", "depth", "rate_hz"), cfg.sensors.depth.rate_hz),
        (("sensors", "imu", "rate_hz"), cfg.sensors.imu.rate_hz),
    )
    tick = (("control", "rate_hz"), cfg.control.rate_hz)
    timeout = ("control", "sensor_timeout_s")
    for rate_path, rate_hz in (*sensors, tick):
        _check_longer_than_period(
            timeout,
            cfg.control.sensor_timeout_s,
            rate_path,
            rate_hz,
            "else every sample is stale and every command is NAKed BUSY",
        )
    for rate_path, rate_hz in sensors:
        _check_longer_than_period(
            ("safety", "sensor_lost_s"),
            cfg.safety.sensor_lost_s,
            rate_path,
            rate_hz,
            "else the sensor-lost failsafes fire between two good samples",
        )
    _check_longer_than_period(
        ("safety", "loop_stall_s"),
        cfg.safety.loop_stall_s,
        *tick,
        "else the watchdog stops the motors between two ticks",
    )


def _check_safety(cfg: Config) -> None:
    safety = cfg.safety
    if not safety.endurance_hard_s > safety.endurance_s:
        raise _Invalid(
            ("safety", "endurance_hard_s"),
            "not longer than safety.endurance_s",
            safety.endurance_hard_s,
            f"more than safety.endurance_s = {safety.endurance_s:g} s "
            "(the robot surfaces first, then stops)",
            other=("safety", "endurance_s"),
        )
    if safety.blind_ascent_throttle > cfg.motors.cap:
        raise _Invalid(
            ("safety", "blind_ascent_throttle"),
            "above motors.cap",
            safety.blind_ascent_throttle,
            f"at most motors.cap = {cfg.motors.cap:g}",
            other=("motors", "cap"),
        )
    if not safety.surface_depth_m < safety.max_depth_m:
        raise _Invalid(
            ("safety", "surface_depth_m"),
            "not shallower than safety.max_depth_m",
            safety.surface_depth_m,
            f"less than safety.max_depth_m = {safety.max_depth_m:g} m",
            other=("safety", "max_depth_m"),
        )


def _check_config(cfg: Config) -> None:
    _check_motors(cfg.motors)
    _check_link(cfg.link)
    _check_timing(cfg)
    _check_safety(cfg)


# ------------------------------------------------------------------------------------------ YAML
class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys (PyYAML keeps the last one silently).

    Shared by every YAML file the project reads (config, scenarios): see load_yaml.
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # keys merged in with << may be overridden on purpose
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:
                continue  # unhashable: the base class reports it
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping",
                    node.start_mark,
                    f"found duplicate key {key!r}",
                    key_node.start_mark,
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


# YAML 1.1 reads 1e-3 and 3.3e3 as strings (it wants a dot and a signed exponent): make them floats.
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _yaml_error_line(err: yaml.YAMLError, source: str) -> str:
    if isinstance(err, yaml.MarkedYAMLError) and err.problem_mark is not None:
        mark = err.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}"
        text = f"{source}: {where}: invalid YAML: {err.problem}"
        if err.context:
            text += f" ({err.context}"
            if err.context_mark is not None:
                text += f" at line {err.context_mark.line + 1}"
            text += ")"
    else:
        text = f"{source}: invalid YAML: {err}"
    return " ".join(text.split())


def load_yaml(raw: bytes, source: str) -> Any:
    """Plain data from the UTF-8 YAML text raw, read by the strict loader; one-line ConfigError.

    The rules every YAML file of the project is read by: duplicate keys refused, 1e-3 a float,
    and nesting too deep for the parser (it recurses) refused rather than a RecursionError.
    """
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{source}: not UTF-8 text: byte {err.start}") from err
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as err:
        raise ConfigError(_yaml_error_line(err, source)) from err
    except RecursionError:
        # Not chained: its traceback is the parser's recursion, thousands of frames deep.
        raise ConfigError(
            f"{source}: invalid YAML: lists or mappings nested too deeply to read"
        ) from None


def deep_merge(base: Mapping[Any, Any], over: Mapping[Any, Any]) -> dict[Any, Any]:
    """base with over laid on it: mappings merge key by key, any other value of over replaces.

    Lists are replaced whole (motors.wiring is all 12 motors or none). Neither input changes.
    """
    merged = dict(base)
    for key, value in over.items():
        old = merged.get(key)
        if isinstance(old, Mapping) and isinstance(value, Mapping):
            merged[key] = deep_merge(old, value)
        else:
            merged[key] = value
    return merged


def _set_by(path: _Path, overrides: Mapping[Any, Any]) -> bool:
    """Whether the value at path came from overrides (it or a mapping above it is in there)."""
    node: object = overrides
    for part in path:
        if not isinstance(node, Mapping):
            return True  # a list or scalar the overrides put in whole
        # Unknown keys appear in paths as _key_text(key).
        hits = [value for key, value in node.items() if key == part or _key_text(key) == part]
        if not hits:
            return False
        node = hits[0]
    return bool(path)


# ------------------------------------------------------------------------------------ public API
def parse_dataclass(cls: type[T], data: object, source: str = "<config>") -> T:
    """Any schema dataclass from plain data (no cross-field checks); ConfigError on a problem."""
    try:
        return _parse_mapping(data, cls, ())
    except _Invalid as err:
        raise ConfigError(err.line(source)) from None


def _parse_checked(data: object) -> Config:
    if not isinstance(data, Mapping):
        raise _Invalid((), "not a mapping", data, _describe(Config, {}, "config"))
    # The version says how to read the rest, so it is checked before any other key.
    version = data.get("config_version", _NOTHING)
    if version is _NOTHING or type(version) is not int or version != CONFIG_VERSION:
        problem = "missing required key" if version is _NOTHING else "unsupported version"
        raise _Invalid(("config_version",), problem, version, str(CONFIG_VERSION))
    cfg = _parse_mapping(data, Config, ())
    _check_config(cfg)
    return cfg


def parse_config(data: object, source: str = "<config>") -> Config:
    """Config from plain data (e.g. YAML already loaded); source names the file in messages."""
    try:
        return _parse_checked(data)
    except _Invalid as err:
        raise ConfigError(err.line(source)) from None


def load_config(
    path: str | os.PathLike[str],
    overrides: Mapping[str, Any] | None = None,
    *,
    overrides_source: str = "scenario",
) -> Config:
    """Read, parse and check a YAML configuration file; every problem is a one-line ConfigError.

    overrides (e.g. a scenario's ``config:``) are deep-merged over the file before validation.
    A problem with a key they set is reported as ``<overrides_source>: config.<key.path>: ...``,
    any other as ``<path>: <key.path>: ...``.
    """
    source = os.fspath(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as err:
        raise ConfigError(f"{source}: cannot read file: {err.strerror or err}") from err
    data = load_yaml(raw, source)
    if not overrides or not isinstance(data, Mapping):
        return parse_config(data, source)
    try:
        return _parse_checked(deep_merge(data, overrides))
    except _Invalid as err:
        if any(p is not None and _set_by(p, overrides) for p in (err.path, err.other)):
            raise ConfigError(err.line(overrides_source, prefix="config.")) from None
        raise ConfigError(err.line(source)) from None


def check_config_main(path: str | os.PathLike[str]) -> int:
    """`zodiaq-fw check-config FILE`: print "OK: FILE" and return 0, or the error to stderr and 2.

    The one function here that prints: it is the body of a CLI subcommand.
    """
    try:
        load_config(path)
    except ConfigError as err:
        print(err, file=sys.stderr)
        return 2
    print(f"OK: {os.fspath(path)}")
    return 0


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The effective configuration as plain dicts, lists and scalars (for the start-up log)."""
    plain = _plain(cfg)
    assert isinstance(plain, dict)
    return plain


def _plain(value: object) -> object:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [_plain(item) for item in value]
    return value
