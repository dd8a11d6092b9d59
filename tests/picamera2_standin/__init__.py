"""A stand-in for picamera2, written to its documented interface (the Picamera2 manual and
picamera2/picamera2.py): enough of Picamera2 for the robot's camera backend to run off a Pi.

Signatures follow picamera2's: Picamera2(camera_num=0), create_video_configuration(main={},
lores=None, raw={}, transform=..., colour_space=None, buffer_count=6, controls={}, ...),
create_still_configuration(...), configure(camera_config=None), start(config=None,
show_preview=False), stop(), start_recording(encoder, output, pts=None, config=None, quality=None,
name=None), stop_recording(), capture_file(file_output, name="main", format=None, wait=None,
signal_function=None, exif_data=None) returning the frame's metadata, close(), post_callback.
There is no sensor: the test delivers frames with `deliver(n)` (the camera thread's work), each
with a SensorTimestamp in ns, so nothing waits on a clock. `made` lists every Picamera2 built.
"""

from __future__ import annotations

from typing import Any

from tests.picamera2_standin.encoders import H264Encoder
from tests.picamera2_standin.outputs import FileOutput

__all__ = ["H264Encoder", "FileOutput", "Picamera2", "made"]

made: list[Picamera2] = []
FRAME_NS = 66_666_667  # the stand-in sensor's frame period (15 fps)


class _Request:
    def __init__(self, metadata: dict[str, Any]) -> None:
        self._metadata = metadata

    def get_metadata(self) -> dict[str, Any]:
        return dict(self._metadata)


class Picamera2:
    sensor_resolution = (4608, 2592)
    absent = False  # a test sets True: no camera on the CSI port

    def __init__(self, camera_num: int = 0) -> None:
        if Picamera2.absent:
            raise IndexError("list index out of range")  # what picamera2 raises with no camera
        self.camera_config: dict[str, Any] | None = None
        self.started = False
        self.encoder: Any = None
        self.output: Any = None
        self.post_callback: Any = None
        self.closed = False
        self.next_ns = 1_000_000_000_000  # CLOCK_MONOTONIC ns of the next frame
        self.captures: list[str] = []
        made.append(self)

    def create_video_configuration(
        self,
        main: dict[str, Any] | None = None,
        lores: dict[str, Any] | None = None,
        raw: dict[str, Any] | None = None,
        transform: Any = None,
        colour_space: Any = None,
        buffer_count: int = 6,
        controls: dict[str, Any] | None = None,
        display: str | None = "main",
        encode: str | None = "main",
        queue: bool = True,
        sensor: dict[str, Any] | None = None,
        use_case: str = "video",
    ) -> dict[str, Any]:
        size = (main or {}).get("size", (1280, 720))
        return {
            "use_case": use_case,
            "main": {"format": "XBGR8888", "size": tuple(size)},
            "controls": {"FrameDurationLimits": (33333, 33333), **(controls or {})},
            "buffer_count": buffer_count,
        }

    def create_still_configuration(
        self,
        main: dict[str, Any] | None = None,
        lores: dict[str, Any] | None = None,
        raw: dict[str, Any] | None = None,
        transform: Any = None,
        colour_space: Any = None,
        buffer_count: int = 1,
        controls: dict[str, Any] | None = None,
        display: str | None = None,
        encode: str | None = None,
        queue: bool = True,
        sensor: dict[str, Any] | None = None,
        use_case: str = "still",
    ) -> dict[str, Any]:
        size = (main or {}).get("size", self.sensor_resolution)
        return {"use_case": use_case, "main": {"format": "BGR888", "size": tuple(size)}}

    def configure(self, camera_config: Any = None) -> None:
        if self.started:
            raise RuntimeError("Camera must be stopped before configuring")
        self.camera_config = camera_config

    def start(self, config: Any = None, show_preview: bool = False) -> None:
        if self.camera_config is None and config is None:
            raise RuntimeError("Camera has not been configured")
        self.started = True

    def stop(self) -> None:
        self.started = False

    def start_recording(
        self,
        encoder: Any,
        output: Any,
        pts: Any = None,
        config: Any = None,
        quality: Any = None,
        name: str | None = None,
    ) -> None:
        if isinstance(output, str):
            output = FileOutput(output, pts=pts)
        if config is not None:
            self.configure(config)
        self.encoder, self.output = encoder, output
        encoder.output = output
        encoder.start(quality=quality)
        self.start()

    def stop_recording(self) -> None:
        self.stop()
        if self.encoder is not None:
            self.encoder.stop()
        self.encoder = self.output = None

    def deliver(self, n: int) -> None:
        """n frames from the sensor: each to post_callback, then to the encoder (if recording)."""
        if not self.started:
            raise RuntimeError("camera not started: no frames")
        for _ in range(n):
            request = _Request({"SensorTimestamp": self.next_ns, "ExposureTime": 10_000})
            if self.post_callback is not None:
                self.post_callback(request)
            if self.encoder is not None:
                self.encoder.encode_frame(self.next_ns)
            self.next_ns += FRAME_NS

    def capture_file(
        self,
        file_output: Any,
        name: str = "main",
        format: str | None = None,  # noqa: A002 - picamera2's name
        wait: bool | None = None,
        signal_function: Any = None,
        exif_data: Any = None,
    ) -> dict[str, Any]:
        if not self.started:
            raise RuntimeError("Camera must be started before capturing")
        # A JPEG's start and end markers around nothing: enough for the backend's bookkeeping.
        with open(file_output, "wb") as file:
            file.write(b"\xff\xd8\xff\xe0" + b"\x00" * 16 + b"\xff\xd9")
        self.captures.append(str(file_output))
        metadata = {"SensorTimestamp": self.next_ns}
        self.next_ns += FRAME_NS
        return metadata

    def close(self) -> None:
        self.closed = True
