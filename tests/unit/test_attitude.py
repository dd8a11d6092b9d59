"""Angles, tilt from the accelerometer and tilt-compensated heading (docs/model.md section 1)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zodiaq_fw.control.attitude import (
    heading_to_yaw_deg,
    rotation_body_to_world,
    tilt_compensated_heading_deg,
    tilt_from_accel,
    wrap_deg,
    yaw_to_heading_deg,
)

G_MPS2 = 9.80665
FIELD_WORLD_UT = np.array([0.0, 22.0, -42.0])  # ENU: 22 uT north, 42 uT down (mid-latitude)
tilt_deg = st.floats(min_value=-30.0, max_value=30.0)
angle_deg = st.floats(min_value=-720.0, max_value=720.0)


def _angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize(
    ("angle", "want"),
    [
        (-180.0, -180.0),
        (180.0, -180.0),
        (540.0, -180.0),
        (-540.0, -180.0),
        (0.0, 0.0),
        (179.5, 179.5),
        (181.0, -179.0),
        (-181.0, 179.0),
        (359.0, -1.0),
        (720.25, 0.25),
    ],
)
def test_wrap_deg_edges(angle: float, want: float) -> None:
    got = wrap_deg(angle)
    assert got == pytest.approx(want, abs=1e-12), f"wrap_deg({angle}): want {want}, got {got}"


@pytest.mark.parametrize(
    ("heading", "yaw"), [(0.0, 90.0), (90.0, 0.0), (180.0, -90.0), (270.0, -180.0), (45.0, 45.0)]
)
def test_heading_yaw_known_pairs(heading: float, yaw: float) -> None:
    assert heading_to_yaw_deg(heading) == pytest.approx(yaw), f"heading {heading}: want yaw {yaw}"
    want_heading = heading % 360.0
    got = yaw_to_heading_deg(yaw)
    assert got == pytest.approx(want_heading), f"yaw {yaw}: want heading {want_heading}, got {got}"


@settings(max_examples=200)
@given(angle_deg)
def test_heading_yaw_round_trips(angle: float) -> None:
    heading = yaw_to_heading_deg(heading_to_yaw_deg(angle))
    assert 0.0 <= heading < 360.0, f"want heading in [0, 360), got {heading}"
    assert _angle_diff_deg(heading, angle) < 1e-9, (
        f"heading round trip: want {angle}, got {heading}"
    )
    yaw = heading_to_yaw_deg(yaw_to_heading_deg(angle))
    assert -180.0 <= yaw < 180.0, f"want yaw in [-180, 180), got {yaw}"
    assert _angle_diff_deg(yaw, angle) < 1e-9, f"yaw round trip: want {angle}, got {yaw}"


def test_rotation_is_proper_and_turns_x_to_the_yaw() -> None:
    r = rotation_body_to_world(0.0, 0.0, math.radians(90.0))
    assert np.allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]), (
        f"yaw 90: want x_B north, got {r[:, 0]}"
    )
    r = rotation_body_to_world(0.3, -0.2, 1.1)
    assert np.allclose(r.T @ r, np.eye(3)), "want orthonormal R"
    assert np.linalg.det(r) == pytest.approx(1.0), f"want det 1, got {np.linalg.det(r)}"


@settings(max_examples=200)
@given(tilt_deg, tilt_deg, st.floats(min_value=-180.0, max_value=180.0))
def test_tilt_from_synthetic_specific_force(roll: float, pitch: float, yaw: float) -> None:
    r_bw = rotation_body_to_world(math.radians(roll), math.radians(pitch), math.radians(yaw))
    specific_force_b = r_bw.T @ np.array([0.0, 0.0, G_MPS2])  # at rest: +g up, seen in the body
    got_roll, got_pitch = tilt_from_accel(specific_force_b)
    assert math.degrees(got_roll) == pytest.approx(roll, abs=1e-9), f"roll: want {roll}"
    assert math.degrees(got_pitch) == pytest.approx(pitch, abs=1e-9), f"pitch: want {pitch}"


def test_tilt_level_and_known_roll() -> None:
    assert tilt_from_accel(np.array([0.0, 0.0, G_MPS2])) == (0.0, 0.0)
    roll, pitch = tilt_from_accel(np.array([0.0, G_MPS2 * 0.5, G_MPS2 * math.sqrt(0.75)]))
    assert math.degrees(roll) == pytest.approx(30.0), f"want roll 30 deg, got {math.degrees(roll)}"
    assert pitch == pytest.approx(0.0, abs=1e-12), f"want pitch 0, got {pitch}"


@settings(max_examples=300)
@given(tilt_deg, tilt_deg, st.floats(min_value=0.0, max_value=359.99))
def test_tilt_compensated_heading_recovers_true_heading(
    roll: float, pitch: float, heading: float
) -> None:
    yaw = math.radians(heading_to_yaw_deg(heading))
    r_bw = rotation_body_to_world(math.radians(roll), math.radians(pitch), yaw)
    mag_b = r_bw.T @ FIELD_WORLD_UT
    got = tilt_compensated_heading_deg(mag_b, math.radians(roll), math.radians(pitch))
    assert _angle_diff_deg(got, heading) < 1e-7, (
        f"roll {roll} pitch {pitch}: want heading {heading}, got {got}"
    )


def test_untilted_heading_is_wrong_under_tilt() -> None:
    """The compensation matters: ignoring a 30 deg roll mis-reads the heading by many degrees."""
    roll, heading = math.radians(30.0), 90.0
    r_bw = rotation_body_to_world(roll, 0.0, math.radians(heading_to_yaw_deg(heading)))
    mag_b = r_bw.T @ FIELD_WORLD_UT
    naive = tilt_compensated_heading_deg(mag_b, 0.0, 0.0)
    assert _angle_diff_deg(naive, heading) > 20.0, f"want a large naive error, got {naive}"
    assert _angle_diff_deg(tilt_compensated_heading_deg(mag_b, roll, 0.0), heading) < 1e-9


@pytest.mark.parametrize(("declination", "want"), [(5.0, 95.0), (-12.5, 77.5), (300.0, 30.0)])
def test_declination_is_added(declination: float, want: float) -> None:
    r_bw = rotation_body_to_world(0.2, -0.1, math.radians(heading_to_yaw_deg(90.0)))
    mag_b = r_bw.T @ FIELD_WORLD_UT
    got = tilt_compensated_heading_deg(mag_b, 0.2, -0.1, declination_deg=declination)
    assert 0.0 <= got < 360.0, f"want [0, 360), got {got}"
    assert got == pytest.approx(want, abs=1e-9), (
        f"declination {declination}: want {want}, got {got}"
    )
