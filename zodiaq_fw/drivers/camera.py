"""PiCamera through picamera2 (Raspberry Pi OS package python3-picamera2; the Picamera2 manual).

picamera2 is imported only when the camera is opened, so this module imports anywhere and a
robot without the package runs without a camera. Used API: Picamera2(), sensor_resolution,
create_video_configuration(main={"size"}, controls={"FrameDurationLimits", "ExposureTime"}),
configure, post_callback (each request's metadata: SensorTimestamp, ns of CLOCK_MONOTONIC,
the clock of asyncio's loop), start_recording(H264Encoder(), FileOutput(file, pts=...)),
stop_recording, capture_file (JPEG by the file's suffix, from the running camera), close. Every
method blocks: the Camera role (zodiaq_fw/camera.py) calls them from the camera's own thread.
"""

from __future__ import annotations

import importlib
import threading
from pathlib import Path
from typing import Any, TextIO

from zodiaq_fw.config import CameraConfig
from zodiaq_fw.errors import DeviceNotFoundError

PTS_HEADER = "# timecode format v2"


class Picamera2Camera:
    """A CameraBackend (zodiaq_fw/camera.py) on picamera2: H.264 segments and JPEG stills."""

    video_suffix = ".h264"
    still_suffix = ".jpg"

    def __init__(self, cfg: CameraConfig, module: str = "picamera2") -> None:
        self._cfg = cfg
        self._module = module  # tests name a stand-in
        self._cam: Any = None
        self._encoder_cls: Any = None
        self._output_cls: Any = None
        self._pts: TextIO | None = None
        self._lock = threading.Lock()  # post_callback runs in picamera2's own thread
        self._frames = 0
        self._first_ns: int | None = None
        self._counting = False

    def open(self) -> None:
        try:
            picamera2 = importlib.import_module(self._module)
            encoders = importlib.import_module(f"{self._module}.encoders")
            outputs = importlib.import_module(f"{self._module}.outputs")
        except ImportError as err:
            raise DeviceNotFoundError(
                f"PiCamera: {self._module} is not importable ({err}); on the robot: "
                "sudo apt install python3-picamera2 (the venv must see system packages)"
            ) from err
        self._encoder_cls, self._output_cls = encoders.H264Encoder, outputs.FileOutput
        try:
            cam = picamera2.Picamera2()
        except Exception as err:  # no camera on the CSI port, or libcamera refuses
            raise DeviceNotFoundError(f"PiCamera: no camera ({err})") from err
        controls: dict[str, Any] = {"FrameDurationLimits": (self._frame_us(),) * 2}
        if self._cfg.exposure_us is not None:
            controls["ExposureTime"] = self._cfg.exposure_us
        video = cam.create_video_configuration(
            main={"size": tuple(self._cfg.resolution)}, controls=controls
        )
        cam.configure(video)
        cam.post_callback = self._on_request
        self._cam = cam

    def _frame_us(self) -> int:
        return round(1e6 / self._cfg.fps)

    def _on_request(self, request: Any) -> None:
        """Each frame the camera delivers: counted, and the first one's time kept."""
        with self._lock:
            if not self._counting:
                return
            if self._first_ns is None:
                self._first_ns = int(request.get_metadata()["SensorTimestamp"])
            self._frames += 1

    def start_segment(self, video: Path, pts: Path) -> None:
        # picamera2 writes one "ms.us" line per frame, since the first; the header makes the
        # file mkvmerge's timestamp format v2 (README: Camera).
        pts_file = pts.open("w")
        pts_file.write(PTS_HEADER + "\n")
        try:
            self._cam.start_recording(
                self._encoder_cls(), self._output_cls(str(video), pts=pts_file)
            )
        except BaseException:
            pts_file.close()
            raise
        self._pts = pts_file
        with self._lock:
            self._frames, self._first_ns, self._counting = 0, None, True

    def stop_segment(self) -> tuple[int, float | None]:
        try:
            self._cam.stop_recording()  # stops the encoder and closes the video file
        finally:
            if self._pts is not None:
                self._pts.close()
                self._pts = None
            with self._lock:
                self._counting = False
        return self._frames, None if self._first_ns is None else self._first_ns / 1e9

    def frames(self) -> int:
        with self._lock:
            return self._frames

    def capture_still(self, path: Path) -> float:
        if self._pts is None:  # not recording: the camera is not running
            self._cam.start()
            try:
                metadata = self._cam.capture_file(str(path))
            finally:
                self._cam.stop()
        else:
            metadata = self._cam.capture_file(str(path))
        return float(metadata["SensorTimestamp"]) / 1e9

    def close(self) -> None:
        if self._cam is not None:
            self._cam.close()
            self._cam = None
