"""The simulated PiCamera: a pinhole camera on the plant's true pose, seeing a synthetic pool.

The firmware's Camera role (zodiaq_fw/camera.py) drives this object as it drives picamera2 on
the robot (the CameraBackend methods). The pool, rendered with numpy by casting one ray per pixel:
a floor with a grid, four walls, the water surface seen from below, and coral blocks (spheres,
each a flat colour of its own), all seen through water that fades every colour towards the
water's with distance. Video is a folder of PNG frames (one file per frame, playable with
`ffmpeg -framerate 2 -i %06d.png`) at SIM_FPS of simulated time, whatever the configured frame
rate, so simulated runs stay fast; its timestamps go to the `.pts` file in picamera2's format
(after a `# timecode format v2` line: ms since the first frame). Frames are rendered in loop
callbacks (the camera's own clock, as the sensor is on the robot), stills when asked.

The plant's floor contact is at the GC (hw_sim/plant.py); the hull reaches HULL_RADIUS_M below
it, so the visible floor is that much deeper than `plant.floor_depth_m`.

Camera frame: forward along the face normal, image up = body +z made perpendicular to it (body
+y for the top and bottom faces), then the camera turned right-handed by roll_deg about the
normal (clockwise as seen from behind it), right = forward x up. A world point at (r, u, f) in
that frame (f > 0) lands at pixel column W/2 + F r/f, row H/2 - F u/f, with
F = (W/2) / tan(hfov/2); pixel (i, j) covers [j, j+1) x [i, i+1).
"""

from __future__ import annotations

import asyncio
import math
import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np
import numpy.typing as npt

HULL_RADIUS_M = 0.15
SIM_FPS = 2.0
ATTENUATION_M = 6.0  # distance over which the water takes 63 % of a colour
GRID_M = 0.5
GRID_LINE_M = 0.02
WATER_RGB = (20.0, 75.0, 105.0)
FLOOR_RGB = (185.0, 172.0, 135.0)
GRID_RGB = (80.0, 78.0, 70.0)
WALL_RGB = (140.0, 160.0, 170.0)
SURFACE_RGB = (175.0, 215.0, 235.0)
CORAL_RGB = ((235.0, 40.0, 40.0), (240.0, 150.0, 20.0), (210.0, 40.0, 190.0))
PTS_HEADER = "# timecode format v2"

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Coral:
    """A coral block: a sphere of radius r_m at (x_m, y_m, z_m), world ENU."""

    x_m: float
    y_m: float
    z_m: float
    r_m: float


@dataclass(frozen=True)
class Pool:
    """What the camera can see: the floor (its visible depth), square walls, coral."""

    floor_depth_m: float
    half_size_m: float = 5.0
    coral: tuple[Coral, ...] = ()


@dataclass(frozen=True)
class Mounting:
    """Where the camera sits and what it sees: face normal (body frame), roll, lens, size."""

    normal_b: tuple[float, float, float]
    roll_deg: float
    offset_m: float
    hfov_deg: float
    width: int
    height: int


def camera_axes_b(normal_b: Sequence[float], roll_deg: float) -> FloatArray:
    """Rows right, up, forward of the camera, in the body frame (see the module docstring)."""
    forward = np.asarray(normal_b, dtype=float)
    forward = forward / np.linalg.norm(forward)
    ref = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    up = ref - forward * (ref @ forward)
    up /= np.linalg.norm(up)
    right = np.cross(forward, up)
    roll = math.radians(roll_deg)
    up, right = (
        math.cos(roll) * up + math.sin(roll) * right,
        math.cos(roll) * right - math.sin(roll) * up,
    )
    return np.array([right, up, forward])


class Renderer:
    """Images of the pool from a pose; the per-pixel rays are computed once."""

    def __init__(self, mount: Mounting, pool: Pool) -> None:
        self.mount, self.pool = mount, pool
        w, h = mount.width, mount.height
        focal = (w / 2.0) / math.tan(math.radians(mount.hfov_deg) / 2.0)
        cols = (np.arange(w) + 0.5 - w / 2.0) / focal
        rows = (h / 2.0 - (np.arange(h) + 0.5)) / focal
        r, u = np.meshgrid(cols, rows)
        rays_c = np.stack([r.ravel(), u.ravel(), np.ones(w * h)], axis=1)
        rays_c /= np.linalg.norm(rays_c, axis=1, keepdims=True)
        self._axes_b = camera_axes_b(mount.normal_b, mount.roll_deg)
        self._rays_b = rays_c @ self._axes_b  # (N, 3): each ray in the body frame
        self._water = np.array(WATER_RGB)

    def render(self, position_w: FloatArray, rot_bw: FloatArray) -> npt.NDArray[np.uint8]:
        """The image (H, W, 3) seen from GC position_w with body->world rotation rot_bw."""
        eye = position_w + rot_bw @ (self.mount.offset_m * self._axes_b[2])
        d = self._rays_b @ rot_bw.T  # world directions
        n = len(d)
        dist = np.full(n, np.inf)
        colour = np.tile(self._water, (n, 1))
        pool = self.pool
        floor_z = -pool.floor_depth_m
        dz = d[:, 2]
        # The floor (below) and the surface (above).
        with np.errstate(divide="ignore", invalid="ignore"):
            t_floor = np.where(dz < 0.0, (floor_z - eye[2]) / dz, np.inf)
            t_top = np.where(dz > 0.0, (0.0 - eye[2]) / dz, np.inf)
        hit = t_floor < dist
        dist[hit] = t_floor[hit]
        px = eye[0] + d[hit, 0] * t_floor[hit]
        py = eye[1] + d[hit, 1] * t_floor[hit]
        on_line = (np.abs((px + GRID_M / 2) % GRID_M - GRID_M / 2) < GRID_LINE_M) | (
            np.abs((py + GRID_M / 2) % GRID_M - GRID_M / 2) < GRID_LINE_M
        )
        colour[hit] = np.where(on_line[:, None], GRID_RGB, FLOOR_RGB)
        hit = t_top < dist
        dist[hit] = t_top[hit]
        colour[hit] = SURFACE_RGB
        # The walls: x = +-half and y = +-half.
        for axis in (0, 1):
            for side in (-1.0, 1.0):
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (side * pool.half_size_m - eye[axis]) / d[:, axis]
                t = np.where(t > 0.0, t, np.inf)
                hit = t < dist
                dist[hit] = t[hit]
                colour[hit] = WALL_RGB
        for k, c in enumerate(pool.coral):
            oc = eye - np.array([c.x_m, c.y_m, c.z_m])
            b = d @ oc
            disc = b * b - (oc @ oc - c.r_m * c.r_m)
            with np.errstate(invalid="ignore"):
                t = -b - np.sqrt(disc)
            t = np.where((disc >= 0.0) & (t > 0.0), t, np.inf)
            hit = t < dist
            dist[hit] = t[hit]
            colour[hit] = CORAL_RGB[k % len(CORAL_RGB)]
        fade = np.exp(-np.minimum(dist, 1e3) / ATTENUATION_M)[:, None]
        image = self._water + (colour - self._water) * fade
        return image.reshape(self.mount.height, self.mount.width, 3).astype(np.uint8)


def png_bytes(rgb: npt.NDArray[np.uint8]) -> bytes:
    """An 8-bit RGB PNG of the (H, W, 3) image (no filters; zlib level 1: speed over size)."""
    h, w, _ = rgb.shape
    raw = np.zeros((h, 1 + 3 * w), dtype=np.uint8)
    raw[:, 1:] = rgb.reshape(h, 3 * w)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 1))
        + chunk(b"IEND", b"")
    )


def read_png(data: bytes) -> npt.NDArray[np.uint8]:
    """The image of a PNG written by png_bytes (8-bit RGB, filter 0); ValueError otherwise."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    pos, idat, size = 8, b"", (0, 0)
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        if (
            zlib.crc32(kind + body)
            != struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])[0]
        ):
            raise ValueError(f"PNG chunk {kind!r}: bad CRC")
        if kind == b"IHDR":
            w, h, depth, colour_type = struct.unpack(">IIBB", body[:10])
            if (depth, colour_type) != (8, 2):
                raise ValueError("PNG: want 8-bit RGB")
            size = (h, w)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    h, w = size
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, 1 + 3 * w)
    if np.any(raw[:, 0] != 0):
        raise ValueError("PNG: only filter 0 is read")
    return raw[:, 1:].reshape(h, w, 3).copy()


Pose = Callable[[], tuple[FloatArray, FloatArray]]  # (GC position, R body->world) now


class SimCamera:
    """A CameraBackend: frames rendered at fps of loop time while recording, stills on demand."""

    video_suffix = ".frames"
    still_suffix = ".png"

    def __init__(
        self,
        renderer: Renderer,
        pose: Pose,
        loop: asyncio.AbstractEventLoop,
        fps: float = SIM_FPS,
    ) -> None:
        self._renderer = renderer
        self._pose = pose
        self._loop = loop
        self._period_s = 1.0 / fps
        self._folder: Path | None = None
        self._pts: TextIO | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._frames = 0
        self._first_s: float | None = None
        self.render_count = 0

    def open(self) -> None:
        pass

    def _image(self) -> npt.NDArray[np.uint8]:
        self.render_count += 1
        return self._renderer.render(*self._pose())

    def start_segment(self, video: Path, pts: Path) -> None:
        video.mkdir(parents=True, exist_ok=True)
        self._pts = pts.open("w")
        self._pts.write(PTS_HEADER + "\n")
        self._folder, self._frames, self._first_s = video, 0, None
        self._timer = self._loop.call_at(self._loop.time(), self._frame)

    def _frame(self) -> None:
        if self._folder is None or self._pts is None:
            return
        now_s = self._loop.time()
        if self._first_s is None:
            self._first_s = now_s
        (self._folder / f"{self._frames + 1:06d}.png").write_bytes(png_bytes(self._image()))
        us = round((now_s - self._first_s) * 1e6)
        self._pts.write(f"{us // 1000}.{us % 1000:03}\n")
        self._pts.flush()
        self._frames += 1
        self._timer = self._loop.call_at(now_s + self._period_s, self._frame)

    def stop_segment(self) -> tuple[int, float | None]:
        if self._timer is not None:
            self._timer.cancel()
        if self._pts is not None:
            self._pts.close()
        self._folder, self._pts, self._timer = None, None, None
        return self._frames, self._first_s

    def frames(self) -> int:
        return self._frames if self._folder is not None else 0

    def capture_still(self, path: Path) -> float:
        path.write_bytes(png_bytes(self._image()))
        return self._loop.time()

    def close(self) -> None:
        self.stop_segment()


class SimDisk:
    """The robot's free disk as the scenario sets it (MB), for the camera's disk floor."""

    def __init__(self, free_mb: float) -> None:
        self.free_mb = free_mb

    def set_free_mb(self, free_mb: float) -> None:
        self.free_mb = free_mb

    def free_bytes(self, _path: Path) -> int:
        return int(self.free_mb * (1 << 20))
