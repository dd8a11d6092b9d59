"""The simulated PiCamera: a pinhole camera on the plant's true pose, seeing a synthetic pool.

The firmware's Camera role (zodiaq_fw/camera.py) drives this object as it drives picamera2 on
the robot (the CameraBackend methods). The pool, rendered with numpy by casting one ray per pixel:
a floor with a grid, four walls, the water surface seen from below, and coral blocks (spheres,
each a flat colour of its own), all seen through water that fades every colour towards the
water's with distance. Video is a folder of PNG frames (one file per frame, playable with
`ffmpeg -framerate 2 -i %06d.png`) at SIM_FPS of simulated time and half the configured size,
whatever the configured frame rate, so simulated runs stay fast (stills are full size). Its
timestamps go to the `.pts` file in picamera2's format (after a `# timecode format v2` line: ms
since the first frame). Frames are rendered when the runner calls `catch_up` (each control
tick, as it logs the truth) once 1/fps has passed since the last; the camera sets no timer of
its own, since one more timer in the loop reorders simultaneous ones and changes the run
(simulator.md section 1). Stills are rendered when asked.

The plant's floor contact is at the GC (hw_sim/plant.py); the hull reaches HULL_RADIUS_M below
it, so the visible floor is that much deeper than `plant.floor_depth_m`.

Camera frame: forward along the face normal, image up = body +z made perpendicular to it (body
+y for the top and bottom faces), then the camera turned right-handed by roll_deg about the
normal (clockwise as seen from behind it), right = forward x up. A world point at (r, u, f) in
that frame (f > 0) lands at pixel column W/2 + F r/f, row H/2 - F u/f, with
F = (W/2) / tan(hfov/2); pixel (i, j) covers [j, j+1) x [i, i+1).
"""

from __future__ import annotations

import dataclasses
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
VIDEO_SCALE = 2  # video frames are rendered at 1/VIDEO_SCALE of the configured size (stills full)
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
    """Images of the pool from a pose; the per-pixel rays are computed once.

    Each ray leaves the pool's box (floor, surface, walls) somewhere; a coral sphere in front of
    that point hides it. Surfaces are numbered into a palette (0 water, 1 floor, 2 grid line,
    3 wall, 4 surface, 5.. coral), so the image is one lookup and one fade.
    """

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
        self._rays_b = (rays_c @ self._axes_b).astype(np.float32)  # (N, 3) in the body frame
        # The widest angle a ray makes with the axis (a sphere beyond it is not drawn).
        self._cos_edge = float(np.min(rays_c[:, 2]))
        self._palette = np.array(
            [WATER_RGB, FLOOR_RGB, GRID_RGB, WALL_RGB, SURFACE_RGB]
            + [CORAL_RGB[k % len(CORAL_RGB)] for k in range(len(pool.coral))],
            dtype=np.float32,
        )
        self._water = np.array(WATER_RGB, dtype=np.float32)

    def render(self, position_w: FloatArray, rot_bw: FloatArray) -> npt.NDArray[np.uint8]:
        """The image (H, W, 3) seen from GC position_w with body->world rotation rot_bw."""
        eye = position_w + rot_bw @ (self.mount.offset_m * self._axes_b[2])
        d = self._rays_b @ rot_bw.T.astype(np.float32)  # world directions
        pool = self.pool
        f32 = np.float32
        ex, ey, ez = (f32(v) for v in eye)
        half, floor_z = f32(pool.half_size_m), f32(-pool.floor_depth_m)
        dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
        # From inside the box every exit distance is positive; abs() turns the -inf of a ray
        # exactly parallel to a face (0 in the divisor) into the +inf it should be.
        with np.errstate(divide="ignore", invalid="ignore"):
            t_x = np.abs((np.copysign(half, dx) - ex) / dx)
            t_y = np.abs((np.copysign(half, dy) - ey) / dy)
            t_z = np.abs((np.where(dz > 0.0, f32(0.0), floor_z) - ez) / dz)
        dist = np.minimum(np.minimum(t_x, t_y), t_z)
        surface = np.where(t_z <= dist, np.where(dz > 0.0, 4, 1), 3).astype(np.uint8)
        floor = surface == 1
        fx = eye[0] + dx[floor] * dist[floor]
        fy = eye[1] + dy[floor] * dist[floor]
        on_line = (np.abs((fx + GRID_M / 2) % GRID_M - GRID_M / 2) < GRID_LINE_M) | (
            np.abs((fy + GRID_M / 2) % GRID_M - GRID_M / 2) < GRID_LINE_M
        )
        surface[np.flatnonzero(floor)[on_line]] = 2
        axis_w = rot_bw @ self._axes_b[2]
        for k, c in enumerate(pool.coral):
            oc = eye - np.array([c.x_m, c.y_m, c.z_m])
            centre_dist = float(np.linalg.norm(oc))
            if centre_dist <= c.r_m:
                continue  # inside a block: nothing sensible to draw
            cos_centre = float(-oc @ axis_w) / centre_dist
            angle_r = math.asin(c.r_m / centre_dist)
            if math.acos(max(-1.0, min(1.0, cos_centre))) > math.acos(self._cos_edge) + angle_r:
                continue  # outside the view
            b = d @ oc.astype(f32)
            disc = b * b - f32(oc @ oc - c.r_m * c.r_m)
            near = disc >= 0.0
            t = -b[near] - np.sqrt(disc[near])
            idx = np.flatnonzero(near)
            front = (t > 0.0) & (t < dist[idx])
            dist[idx[front]] = t[front]
            surface[idx[front]] = 5 + k
        fade = np.exp(np.minimum(dist, f32(1e3)) * f32(-1.0 / ATTENUATION_M))[:, None]
        image = self._water + (self._palette[surface] - self._water) * fade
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


# The plant's latest state: (its time, GC position, R body->world). The camera never steps the
# physics itself (an extra step would change the run); every control tick steps it (the truth
# column), so the state is at most one tick old, and the frame is stamped with the state's own
# time, the way a sensor stamps its exposure.
Pose = Callable[[], tuple[float, FloatArray, FloatArray]]


class SimCamera:
    """A CameraBackend: frames at fps of simulated time while recording (see catch_up), stills
    on demand."""

    video_suffix = ".frames"
    still_suffix = ".png"

    def __init__(
        self,
        mount: Mounting,
        pool: Pool,
        pose: Pose,
        now_s: Callable[[], float],
        fps: float = SIM_FPS,
    ) -> None:
        self._still = Renderer(mount, pool)
        video = dataclasses.replace(
            mount,
            width=max(1, mount.width // VIDEO_SCALE),
            height=max(1, mount.height // VIDEO_SCALE),
        )
        self._video = Renderer(video, pool)
        self._pose = pose
        self._now_s = now_s
        self._period_s = 1.0 / fps
        self._folder: Path | None = None
        self._pts: TextIO | None = None
        self._next_frame_s = 0.0
        self._frames = 0
        self._first_s: float | None = None

    def open(self) -> None:
        """A daemon starting finds the camera idle: a killed one's recording died with it."""
        self.stop_segment()

    def _image(self, renderer: Renderer) -> tuple[float, npt.NDArray[np.uint8]]:
        """The frame time (the plant's) and the image."""
        t_s, position_w, rot_bw = self._pose()
        return t_s, renderer.render(position_w, rot_bw)

    def start_segment(self, video: Path, pts: Path) -> None:
        video.mkdir(parents=True, exist_ok=True)
        self._pts = pts.open("w")
        self._pts.write(PTS_HEADER + "\n")
        self._folder, self._frames, self._first_s = video, 0, None
        self._next_frame_s = self._now_s()

    def catch_up(self) -> None:
        """Render the next frame if recording and it is due (the runner calls this each tick)."""
        if self._folder is None or self._pts is None or self._now_s() < self._next_frame_s:
            return
        t_s, image = self._image(self._video)
        if self._first_s is None:
            self._first_s = t_s
        (self._folder / f"{self._frames + 1:06d}.png").write_bytes(png_bytes(image))
        us = round((t_s - self._first_s) * 1e6)
        self._pts.write(f"{us // 1000}.{us % 1000:03}\n")
        self._pts.flush()
        self._frames += 1
        # Keep the cadence; a frame that came late (a slow tick) does not bunch the next ones.
        self._next_frame_s = max(self._next_frame_s + self._period_s, self._now_s())

    def stop_segment(self) -> tuple[int, float | None]:
        if self._pts is not None:
            self._pts.close()
        self._folder, self._pts = None, None
        return self._frames, self._first_s

    def frames(self) -> int:
        return self._frames if self._folder is not None else 0

    def capture_still(self, path: Path) -> float:
        t_s, image = self._image(self._still)
        path.write_bytes(png_bytes(image))
        return t_s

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
