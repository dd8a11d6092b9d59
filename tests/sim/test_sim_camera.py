"""The simulated camera's renderer and PNG files (hw_sim/camera.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hw_sim.camera import (
    CORAL_RGB,
    FLOOR_RGB,
    GRID_RGB,
    WATER_RGB,
    Coral,
    Mounting,
    Pool,
    Renderer,
    SimCamera,
    png_bytes,
    read_png,
)

# A camera looking along body +x from the GC, image up = body +z.
FORWARD = Mounting(
    normal_b=(1.0, 0.0, 0.0), roll_deg=0.0, offset_m=0.0, hfov_deg=90.0, width=160, height=120
)
LEVEL = np.eye(3)


def coral_mask(image: np.ndarray) -> np.ndarray:
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return (r > g + 80) & (r > b + 80)


def centroid(mask: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero(mask)
    return float(cols.mean() + 0.5), float(rows.mean() + 0.5)


def test_png_round_trip_and_crc_check() -> None:
    image = np.random.default_rng(1).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    data = png_bytes(image)
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    assert np.array_equal(read_png(data), image)
    broken = bytearray(data)
    broken[40] ^= 0xFF
    with pytest.raises(ValueError, match="bad CRC"):
        read_png(bytes(broken))


def test_coral_straight_ahead_is_at_the_image_centre_with_its_pinhole_size() -> None:
    pool = Pool(floor_depth_m=10.0, coral=(Coral(2.0, 0.0, -3.0, 0.2),))
    image = Renderer(FORWARD, pool).render(np.array([0.0, 0.0, -3.0]), LEVEL)
    mask = coral_mask(image)
    x, y = centroid(mask)
    assert (x, y) == pytest.approx((80.0, 60.0), abs=0.3)
    focal = 80.0 / math.tan(math.radians(45.0))
    want_px = math.pi * (focal * 0.2 / math.sqrt(2.0**2 - 0.2**2)) ** 2
    assert mask.sum() == pytest.approx(want_px, rel=0.1)


def test_coral_left_of_and_above_the_axis_lands_left_and_up() -> None:
    # 1 m ahead, 0.3 m left (+y), 0.2 m up: column 80 - F 0.3, row 60 - F 0.2 (F = 80 px).
    pool = Pool(floor_depth_m=10.0, coral=(Coral(1.0, 0.3, -2.8, 0.05),))
    image = Renderer(FORWARD, pool).render(np.array([0.0, 0.0, -3.0]), LEVEL)
    x, y = centroid(coral_mask(image))
    assert (x, y) == pytest.approx((80.0 - 24.0, 60.0 - 16.0), abs=0.6)


def test_roll_turns_the_camera_about_its_axis() -> None:
    # Turned 90 deg right-handed about +x, the camera's up is what was its right (-y): a coral
    # on the right of the axis now shows above the centre.
    rolled = Mounting(**{**FORWARD.__dict__, "roll_deg": 90.0})
    pool = Pool(floor_depth_m=10.0, coral=(Coral(1.0, -0.3, -3.0, 0.05),))
    x, y = centroid(coral_mask(Renderer(rolled, pool).render(np.array([0.0, 0.0, -3.0]), LEVEL)))
    assert (x, y) == pytest.approx((80.0, 60.0 - 24.0), abs=0.6)


def test_the_body_pose_moves_the_view() -> None:
    # The robot turned 90 deg left (yaw +90: x_B to world +y): the coral at world +y is ahead.
    yaw = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    pool = Pool(floor_depth_m=10.0, coral=(Coral(0.0, 2.0, -3.0, 0.2),))
    image = Renderer(FORWARD, pool).render(np.array([0.0, 0.0, -3.0]), yaw)
    assert centroid(coral_mask(image)) == pytest.approx((80.0, 60.0), abs=0.3)
    assert not coral_mask(Renderer(FORWARD, pool).render(np.array([0.0, 0.0, -3.0]), LEVEL)).any()


def test_water_fades_far_things_towards_its_colour() -> None:
    near = Pool(floor_depth_m=10.0, coral=(Coral(1.0, 0.0, -3.0, 0.1),))
    far = Pool(floor_depth_m=10.0, coral=(Coral(8.0, 0.0, -3.0, 0.8),))
    eye = np.array([0.0, 0.0, -3.0])
    a = Renderer(FORWARD, near).render(eye, LEVEL)[60, 80].astype(float)
    b = Renderer(FORWARD, far).render(eye, LEVEL)[60, 80].astype(float)
    water, coral = np.array(WATER_RGB), np.array(CORAL_RGB[0])
    assert np.linalg.norm(a - coral) < np.linalg.norm(b - coral)
    assert np.linalg.norm(b - water) < np.linalg.norm(a - water)


def test_looking_down_sees_the_floor_and_its_grid() -> None:
    down = Mounting(**{**FORWARD.__dict__, "normal_b": (0.0, 0.0, -1.0)})
    image = Renderer(down, Pool(floor_depth_m=3.5)).render(np.array([0.1, 0.1, -3.0]), LEVEL)
    pixels = image.reshape(-1, 3).astype(float)
    fade = math.exp(-0.5 / 6.0)
    floor = np.array(WATER_RGB) + (np.array(FLOOR_RGB) - WATER_RGB) * fade
    grid = np.array(WATER_RGB) + (np.array(GRID_RGB) - WATER_RGB) * fade
    near_floor = np.linalg.norm(pixels - floor, axis=1) < 12.0
    near_grid = np.linalg.norm(pixels - grid, axis=1) < 12.0
    assert near_floor.mean() > 0.5 and near_grid.mean() > 0.02, (
        near_floor.mean(),
        near_grid.mean(),
    )


def test_sim_camera_frames_ride_on_the_tick_at_its_own_rate(tmp_path: Path) -> None:
    clock = {"t": 10.0}

    def pose() -> tuple[float, np.ndarray, np.ndarray]:
        return clock["t"] - 0.01, np.array([0.0, 0.0, -3.0]), LEVEL  # the plant, a step behind

    cam = SimCamera(FORWARD, Pool(floor_depth_m=10.0), pose, lambda: clock["t"], fps=2.0)
    cam.open()
    cam.start_segment(tmp_path / "seg.frames", tmp_path / "seg.pts")
    for k in range(61):  # 3 s of 20 Hz ticks
        clock["t"] = 10.0 + 0.05 * k
        cam.catch_up()
    frames, first_s = cam.stop_segment()
    assert frames == 7 and first_s == pytest.approx(9.99)  # at 10.0, 10.5, ..., 13.0
    lines = (tmp_path / "seg.pts").read_text().splitlines()
    assert lines[0] == "# timecode format v2"
    assert [float(x) for x in lines[1:]] == pytest.approx([500.0 * i for i in range(7)], abs=1e-3)
    pngs = sorted((tmp_path / "seg.frames").glob("*.png"))
    assert [p.name for p in pngs][:2] == ["000001.png", "000002.png"] and len(pngs) == 7
    assert read_png(pngs[0].read_bytes()).shape == (60, 80, 3), "video at half size"
    cam.catch_up()
    assert cam.frames() == 0, "nothing rendered once stopped"
