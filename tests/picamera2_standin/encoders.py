"""picamera2.encoders stand-in: H264Encoder(bitrate=None, repeat=True, iperiod=None,
framerate=None, enable_sps_framerate=False, qp=None, profile=None); it hands each frame to its
output with the timestamp in us since the first frame, as picamera2's Encoder does."""

from __future__ import annotations

from typing import Any


class H264Encoder:
    def __init__(
        self,
        bitrate: int | None = None,
        repeat: bool = True,
        iperiod: int | None = None,
        framerate: float | None = None,
        enable_sps_framerate: bool = False,
        qp: int | None = None,
        profile: str | None = None,
    ) -> None:
        self.output: Any = None
        self.running = False
        self.firsttimestamp: int | None = None
        self.frames = 0

    def start(self, quality: Any = None) -> None:
        self.running = True
        self.firsttimestamp = None
        self.output.start()

    def stop(self) -> None:
        self.running = False
        self.output.stop()

    def encode_frame(self, sensor_ns: int) -> None:
        ts_us = sensor_ns // 1000
        if self.firsttimestamp is None:
            self.firsttimestamp = ts_us
        # An H.264 access unit: a start code and a made-up NAL unit (keyframe every 30).
        nal = b"\x00\x00\x00\x01" + (b"\x65" if self.frames % 30 == 0 else b"\x41") + b"\x88" * 8
        self.output.outputframe(nal, self.frames % 30 == 0, ts_us - self.firsttimestamp)
        self.frames += 1
