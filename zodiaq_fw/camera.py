"""The camera role: recording in segments, stills, the disk floor, and the camera's state.

A CameraBackend does the blocking work (picamera2 on the robot: drivers/camera.py; a renderer of
the simulated pool in hw_sim/camera.py); every call to it goes through a worker (a thread of its
own on the robot), so nothing here blocks the event loop or the control tick. Requests are
decided at once (`request` returns the NAK reason, or None) and carried out in order by `run`;
at each `poll` (every CHECK_S) it also cuts segments every `camera.segment_s` and stops a
recording when the free disk falls below `camera.min_free_mb`. Each segment is three files: the
video, its frame timestamps (`.pts`, picamera2's FileOutput format under a `# timecode format v2`
line: ms since the first frame) and a `.json` with the loop-clock time of that first frame, so
every frame maps to a telemetry row.
"""

from __future__ import annotations

import asyncio
import bisect
import json
import logging
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from zodiaq_fw.config import CameraConfig
from zodiaq_fw.errors import DeviceNotFoundError
from zodiaq_fw.link.commands import CameraAction, NakReason

log = logging.getLogger(__name__)

MB = 1 << 20
# The free disk is checked, and a recording's segment length looked at, this often (s): the
# daemon's health task calls Camera.poll (the camera keeps no timer of its own).
CHECK_S = 1.0
PTS_HEADER = "# timecode format v2"


class CameraBackend(Protocol):
    """The blocking side of a camera; called from one worker, one call at a time."""

    video_suffix: str  # ".h264" (a file) on the robot; ".frames" (a folder of PNGs) in hw_sim
    still_suffix: str

    def open(self) -> None:
        """Find and configure the camera; raises (any exception) when there is none."""

    def start_segment(self, video: Path, pts: Path) -> None: ...

    def stop_segment(self) -> tuple[int, float | None]:
        """Close the segment: (frames written, loop-clock time of its first frame or None)."""
        ...

    def frames(self) -> int:
        """Frames written to the current segment so far."""
        ...

    def capture_still(self, path: Path) -> float:
        """Write one still; returns the loop-clock time of its frame (s)."""
        ...

    def close(self) -> None: ...


# ------------------------------------------------------------------------------------ pure parts
def media_name(kind: str, index: int, wall_unix_s: float, suffix: str) -> str:
    """e.g. seg-0003-20260601T100512Z.h264: kind, run-wide number, UTC wall time, suffix."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(wall_unix_s))
    return f"{kind}-{index:04d}-{stamp}{suffix}"


def disk_ok(free_bytes: int | None, min_free_mb: float) -> bool:
    """Whether there is room to record (unknown free space counts as none)."""
    return free_bytes is not None and free_bytes >= min_free_mb * MB


def segment_due(started_s: float, now_s: float, segment_s: float) -> bool:
    """The segment started at started_s has run its length."""
    return now_s - started_s >= segment_s


def read_pts(text: str) -> list[float]:
    """The frame times of a .pts file, ms since the first frame ('#' lines skipped);
    ValueError naming the line that is not a number."""
    times = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if line and not line.startswith("#"):
            try:
                times.append(float(line))
            except ValueError:
                raise ValueError(f"pts line {number}: not a time in ms: {line!r}") from None
    return times


def nearest_rows(frame_s: Sequence[float], row_t_s: Sequence[float]) -> list[tuple[int, float]]:
    """For each frame time, the nearest telemetry row (index into the sorted row_t_s) and how
    far from it the frame is (s)."""
    out = []
    for t_s in frame_s:
        i = bisect.bisect_left(row_t_s, t_s)
        best = min(
            (j for j in (i - 1, i) if 0 <= j < len(row_t_s)), key=lambda j: abs(row_t_s[j] - t_s)
        )
        out.append((best, abs(row_t_s[best] - t_s)))
    return out


def free_disk_bytes(path: Path) -> int:
    """Free bytes on the file system that holds path (its nearest existing parent)."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


# --------------------------------------------------------------------------------------- the role
@dataclass(frozen=True)
class CameraState:
    """What the status reply, the telemetry and the event log say about the camera."""

    present: bool  # a camera answered (or is being set up)
    recording: bool
    fault: str  # why there is no working camera ("" when there is one)
    segment: str  # the file being recorded ("" when not recording)
    frames: int  # frames recorded in this run
    free_mb: float | None


Notify = Callable[..., None]  # (kind, message, level=..., **extra): the daemon's event log


class Camera:
    """One camera: decisions on the loop, blocking work through `worker`."""

    def __init__(
        self,
        cfg: CameraConfig,
        backend: CameraBackend | None,
        worker: Any,  # hal.BusWorker: a thread of its own on the robot
        wall_time: Callable[[], float],
        notify: Notify,
        absent: str = "no camera on this platform",
        free_bytes: Callable[[Path], int] = free_disk_bytes,
    ) -> None:
        self.cfg = cfg
        self._backend = backend if cfg.enabled else None
        self._worker = worker
        self._wall_time = wall_time
        self._notify = notify
        self._free_bytes = free_bytes
        self.media_dir = Path(cfg.media_dir)
        if not cfg.enabled:
            absent = "camera.enabled is false"
        self._fault = "" if self._backend is not None else absent
        self._opened = False
        self._queue: asyncio.Queue[CameraAction | None] = asyncio.Queue()  # None: a poll
        self._segment: Path | None = None
        self._segment_started_s = 0.0
        self._segments = 0
        self._stills = 0
        self._frames_done = 0  # frames of closed segments
        self._free: int | None = None

    # -- decisions (on the loop, never blocking) -------------------------------------------
    @property
    def state(self) -> CameraState:
        backend = self._backend
        live = 0 if backend is None or self._segment is None else backend.frames()
        return CameraState(
            present=backend is not None and not self._fault,
            recording=self._segment is not None,
            fault=self._fault,
            segment=self._segment.name if self._segment is not None else "",
            frames=self._frames_done + live,
            free_mb=None if self._free is None else self._free / MB,
        )

    @property
    def recording(self) -> bool:
        return self._segment is not None

    @property
    def fault(self) -> str:
        """Why there is no working camera; "" when there is one."""
        return self._fault

    def request(self, action: CameraAction) -> NakReason | None:
        """Accept an action (carried out by run) or say why not: UNSUPPORTED without a camera,
        CAMERA_FAULT once it failed, DISK_FULL below the disk floor (a stop is always taken)."""
        if self._backend is None:
            return NakReason.UNSUPPORTED
        if self._fault:
            return NakReason.CAMERA_FAULT
        if action is not CameraAction.STOP and self._opened and not self._room():
            return NakReason.DISK_FULL
        self._queue.put_nowait(action)
        return None

    def poll(self) -> None:
        """Time for the periodic checks (the daemon calls this every CHECK_S)."""
        if self._queue.empty():
            self._queue.put_nowait(None)

    def _room(self) -> bool:
        return disk_ok(self._free, self.cfg.min_free_mb)

    # -- work (through the worker) ---------------------------------------------------------
    async def run(self) -> None:
        """Set the camera up, then carry out requests, cut segments and watch the disk."""
        backend = self._backend
        if backend is None:
            self._notify("camera", f"camera absent: {self._fault}", level="warning")
            return
        loop = asyncio.get_running_loop()
        try:
            await self._worker.call(backend.open)
            await self._check_disk()
        except DeviceNotFoundError as err:  # no picamera2, no camera on the port: absent
            self._backend, self._fault = None, str(err)
            self._notify("camera", f"camera absent: {err}", level="warning")
            return
        except Exception as err:  # the camera, the disk: a camera fault, never the daemon's
            self._failed(f"camera set-up failed: {err}")
            return
        self._opened = True
        self._notify("camera", f"camera ready, media in {self.media_dir}")
        while not self._fault:
            action = await self._queue.get()
            try:
                await self._carry_out(action, loop.time())
            except Exception as err:
                await self._abandon(f"camera failed: {err}")

    async def _carry_out(self, action: CameraAction | None, now_s: float) -> None:
        """One request (None: a poll), then the recording's checks."""
        if action is None or self.recording:
            await self._check_disk()
        if action is CameraAction.STILL:
            if self._room():
                await self._still()
            else:
                self._refused("still")
        elif action is CameraAction.RECORD and not self.recording:
            if self._room():
                await self._start()
            else:
                self._refused("recording")
        elif action is CameraAction.STOP and self.recording:
            await self._stop("stopped")
        if not self.recording:
            return
        if not self._room():
            await self._stop(
                f"stopped: free disk below camera.min_free_mb {self.cfg.min_free_mb:g}"
            )
        elif segment_due(self._segment_started_s, now_s, self.cfg.segment_s):
            await self._stop("segment done")
            await self._start()

    async def close(self) -> None:
        """Stop any recording (its segment closed and playable) and let the camera go."""
        if self._backend is None or not self._opened:
            return
        try:
            if self.recording:
                await self._stop("stopped: daemon stopping")
            await self._worker.call(self._backend.close)
        except Exception as err:
            self._failed(f"camera close failed: {err}")

    async def _check_disk(self) -> None:
        self._free = await self._worker.call(self._free_bytes, self.media_dir)

    def _refused(self, what: str) -> None:
        free = "unknown" if self._free is None else f"{self._free / MB:.0f} MB"
        self._notify(
            "camera",
            f"{what} refused: free disk {free}, below camera.min_free_mb {self.cfg.min_free_mb:g}",
            level="warning",
        )

    async def _start(self) -> None:
        assert self._backend is not None
        self._segments += 1
        video = self.media_dir / media_name(
            "seg", self._segments, self._wall_time(), self._backend.video_suffix
        )
        # Set first: a shutdown that interrupts the start still closes this segment.
        self._segment = video
        self._segment_started_s = asyncio.get_running_loop().time()
        try:
            await self._worker.call(_start_segment, self._backend, video)
        except BaseException:
            self._segment = None
            raise
        self._notify("camera", f"recording {video.name}", segment=str(video))

    async def _stop(self, why: str) -> None:
        assert self._backend is not None and self._segment is not None
        video, self._segment = self._segment, None
        started_s = self._segment_started_s
        stopped_s = asyncio.get_running_loop().time()
        frames, first_s = await self._worker.call(self._backend.stop_segment)
        self._frames_done += frames
        meta = {
            "video": video.name,
            "pts": video.with_suffix(".pts").name,
            "frames": frames,
            "first_frame_s": first_s,
            "started_s": started_s,
            "stopped_s": stopped_s,
        }
        await self._worker.call(_write_text, video.with_suffix(".json"), json.dumps(meta) + "\n")
        self._notify(
            "camera", f"{video.name} {why} ({frames} frames)", segment=str(video), frames=frames
        )

    async def _still(self) -> None:
        assert self._backend is not None
        self._stills += 1
        path = self.media_dir / media_name(
            "still", self._stills, self._wall_time(), self._backend.still_suffix
        )
        taken_s = await self._worker.call(_capture, self._backend, path)
        self._notify("camera", f"still {path.name}", still=str(path), taken_s=taken_s)

    async def _abandon(self, why: str) -> None:
        """A failed camera: the segment closed if it can be, then no more requests."""
        self._failed(why)
        if self._segment is not None and self._backend is not None:
            self._segment = None
            try:
                await self._worker.call(self._backend.stop_segment)
            except Exception as err:
                log.warning("closing the segment of a failed camera: %s", err)

    def _failed(self, why: str) -> None:
        self._fault = why
        self._notify("fault", why, level="error", part="camera")


def _start_segment(backend: CameraBackend, video: Path) -> None:
    video.parent.mkdir(parents=True, exist_ok=True)
    backend.start_segment(video, video.with_suffix(".pts"))


def _capture(backend: CameraBackend, path: Path) -> float:
    path.parent.mkdir(parents=True, exist_ok=True)
    return backend.capture_still(path)


def _write_text(path: Path, text: str) -> None:
    path.write_text(text)
