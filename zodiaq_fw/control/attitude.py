"""Attitude from the IMU: tilt from the accelerometer, tilt-compensated magnetic heading, angles.

Body frame per docs/model.md section 1 (z_B up through M1, x_B the heading axis); R_bw =
Rz(yaw) Ry(pitch) Rx(roll); compass heading_deg = (90 - yaw_deg) mod 360, clockwise from north.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def wrap_deg(angle_deg: float) -> float:
    """Angle wrapped to [-180, 180) degrees."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def heading_to_yaw_deg(heading_deg: float) -> float:
    """Compass heading (clockwise from north) -> yaw about +z from east, in [-180, 180)."""
    return wrap_deg(90.0 - heading_deg)


def yaw_to_heading_deg(yaw_deg: float) -> float:
    """Yaw about +z from east -> compass heading in [0, 360)."""
    return (90.0 - yaw_deg) % 360.0


def tilt_from_accel(accel_mps2: Sequence[float]) -> tuple[float, float]:
    """(roll_rad, pitch_rad) from the specific force measured at rest-like motion.

    An accelerometer reads R^T (0, 0, g) = g (-sin p, sin r cos p, cos r cos p) in the body.
    """
    ax, ay, az = map(float, accel_mps2)
    return math.atan2(ay, az), math.atan2(-ax, math.hypot(ay, az))


def level_horizontal(
    mag_ut: Sequence[float], roll_rad: float, pitch_rad: float
) -> tuple[float, float]:
    """Horizontal part (north-ish x, y in the levelled body frame) of a body-frame field vector.

    Undoing roll then pitch levels the field: m_L = Ry(p) Rx(r) m_B = Rz(yaw)^T m_W, whose
    horizontal part is (B_N sin yaw, B_N cos yaw).
    """
    mx, my, mz = map(float, mag_ut)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    # Rx(r) m, then Ry(p) of that.
    y1 = cr * my - sr * mz
    z1 = sr * my + cr * mz
    return cp * mx + sp * z1, y1


def tilt_compensated_heading_deg(
    mag_ut: Sequence[float], roll_rad: float, pitch_rad: float, declination_deg: float = 0.0
) -> float:
    """Compass heading of x_B from a calibrated magnetometer vector (body frame, uT)."""
    x_level, y_level = level_horizontal(mag_ut, roll_rad, pitch_rad)
    return (math.degrees(math.atan2(y_level, x_level)) + declination_deg) % 360.0


def rotation_body_to_world(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R_bw = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


Rotation = tuple[tuple[float, float, float], ...]
"""A 3 x 3 rotation as three rows of plain floats."""


def world_to_body_rows(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Rotation:
    """R_bw^T as rows (row i: column i of rotation_body_to_world's matrix), on plain floats: the
    pilot's tick turns two world vectors into the body with one set of sines and cosines."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return (
        (cy * cp, sy * cp, -sp),
        (cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr),
        (cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr),
    )


def rotate(rows: Rotation, v: Sequence[float]) -> tuple[float, float, float]:
    """rows @ v on plain floats (numpy's per-call cost exceeds a 3 x 3 product)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows
    x, y, z = v
    return (
        r00 * x + r01 * y + r02 * z,
        r10 * x + r11 * y + r12 * z,
        r20 * x + r21 * y + r22 * z,
    )


def world_to_body(
    roll_rad: float, pitch_rad: float, yaw_rad: float, v_world: Sequence[float]
) -> tuple[float, float, float]:
    """R_bw^T v: a world-frame vector in the body frame, on plain floats."""
    return rotate(world_to_body_rows(roll_rad, pitch_rad, yaw_rad), v_world)
