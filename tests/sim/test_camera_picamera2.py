"""The robot's camera backend (drivers/camera.py) on the stand-in picamera2 (under tests/), and
the Camera role over it: segments with their timestamps, stills, a camera that is not there."""

from __future__ import annotations

import asyncio
import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path

import pytest

import tests.picamera2_standin as standin
from hw_sim.vtime import VirtualTimeLoop
from zodiaq_fw.camera import PTS_HEADER, Camera, read_pts
from zodiaq_fw.config import CameraConfig
from zodiaq_fw.drivers.camera import Picamera2Camera
from zodiaq_fw.errors import DeviceNotFoundError
from zodiaq_fw.hal import InlineBusWorker
from zodiaq_fw.link.commands import CameraAction, NakReason

STANDIN = "tests.picamera2_standin"
CFG = CameraConfig(resolution=(320, 180), fps=15.0, exposure_us=8000)


@pytest.fixture(autouse=True)
def fresh_standin() -> Iterator[None]:
    standin.made.clear()
    standin.Picamera2.absent = False
    yield
    standin.Picamera2.absent = False


def opened(cfg: CameraConfig = CFG) -> tuple[Picamera2Camera, standin.Picamera2]:
    backend = Picamera2Camera(cfg, module=STANDIN)
    backend.open()
    return backend, standin.made[-1]


def test_open_configures_video_from_the_config() -> None:
    _, cam = opened()
    config = cam.camera_config
    assert config is not None and config["use_case"] == "video"
    assert config["main"]["size"] == (320, 180), config
    assert config["controls"]["FrameDurationLimits"] == (66667, 66667), config
    assert config["controls"]["ExposureTime"] == 8000, config
    automatic = opened(dataclasses.replace(CFG, exposure_us=None))[1].camera_config
    assert automatic is not None and "ExposureTime" not in automatic["controls"], automatic


def test_a_segment_is_h264_with_one_timestamp_per_frame_and_its_first_frame_time(
    tmp_path: Path,
) -> None:
    backend, cam = opened()
    video, pts = tmp_path / "seg.h264", tmp_path / "seg.pts"
    backend.start_segment(video, pts)
    first_ns = cam.next_ns
    cam.deliver(7)
    assert backend.frames() == 7
    frames, first_s = backend.stop_segment()
    assert (frames, first_s) == (7, first_ns / 1e9)
    assert cam.encoder is None and not cam.started, "want the recording stopped"
    data = video.read_bytes()
    assert data.startswith(b"\x00\x00\x00\x01\x65") and data.count(b"\x00\x00\x00\x01") == 7
    text = pts.read_text()
    assert text.splitlines()[0] == PTS_HEADER
    assert read_pts(text) == pytest.approx([i * 66.666667 for i in range(7)], abs=0.001)


def test_frames_after_stop_are_not_counted(tmp_path: Path) -> None:
    backend, cam = opened()
    backend.start_segment(tmp_path / "a.h264", tmp_path / "a.pts")
    cam.deliver(3)
    backend.stop_segment()
    cam.start()  # the camera runs on (a still), the segment is closed
    cam.deliver(4)
    assert backend.frames() == 3
    assert len(read_pts((tmp_path / "a.pts").read_text())) == 3


def test_still_from_a_stopped_camera_starts_and_stops_it(tmp_path: Path) -> None:
    backend, cam = opened()
    at_ns = cam.next_ns
    taken_s = backend.capture_still(tmp_path / "s.jpg")
    assert taken_s == at_ns / 1e9
    assert (tmp_path / "s.jpg").read_bytes().startswith(b"\xff\xd8")
    assert not cam.started, "want the camera stopped again after the still"
    backend.start_segment(tmp_path / "v.h264", tmp_path / "v.pts")
    backend.capture_still(tmp_path / "t.jpg")
    assert cam.started and cam.encoder is not None, "a still while recording leaves it recording"


def test_no_picamera2_module_is_a_device_not_found_with_the_reason() -> None:
    backend = Picamera2Camera(CFG, module="picamera2_that_is_not_installed")
    with pytest.raises(DeviceNotFoundError, match="not importable.*python3-picamera2"):
        backend.open()


def test_no_camera_on_the_port_is_a_device_not_found() -> None:
    standin.Picamera2.absent = True
    with pytest.raises(DeviceNotFoundError, match="PiCamera: no camera"):
        Picamera2Camera(CFG, module=STANDIN).open()


class _Notes:
    def __init__(self) -> None:
        self.events: list[tuple[str, str, str]] = []

    def __call__(self, kind: str, msg: str, level: str = "info", **_: object) -> None:
        self.events.append((kind, msg, level))


def _role(cfg: CameraConfig, backend: Picamera2Camera, notes: _Notes) -> Camera:
    return Camera(
        cfg, backend, InlineBusWorker(), lambda: 1.78e9, notes, free_bytes=lambda _: 1 << 40
    )


def test_without_picamera2_camera_requests_are_refused_unsupported_with_the_reason(
    tmp_path: Path,
) -> None:
    notes = _Notes()
    cfg = dataclasses.replace(CFG, media_dir=str(tmp_path))
    camera = _role(cfg, Picamera2Camera(cfg, module="picamera2_that_is_not_installed"), notes)
    loop = VirtualTimeLoop()
    try:
        assert loop.run_until_complete(_request_after_run(camera, CameraAction.RECORD)) is (
            NakReason.UNSUPPORTED
        )
    finally:
        loop.close()
    assert camera.fault.startswith("PiCamera: picamera2_that_is_not_installed is not importable")
    assert any("camera absent" in msg and level == "warning" for _, msg, level in notes.events)
    assert not camera.state.present and not camera.recording


async def _request_after_run(camera: Camera, action: CameraAction) -> NakReason | None:
    await camera.run()  # returns at once: no camera
    return camera.request(action)


def test_the_role_records_segments_on_the_standin(tmp_path: Path) -> None:
    notes = _Notes()
    cfg = dataclasses.replace(CFG, media_dir=str(tmp_path), segment_s=10.0)
    camera = _role(cfg, Picamera2Camera(cfg, module=STANDIN), notes)

    async def poll() -> None:  # the daemon's health task
        while True:
            camera.poll()
            await asyncio.sleep(1.0)

    async def scenario() -> None:
        runner = asyncio.create_task(camera.run())
        poller = asyncio.create_task(poll())
        await asyncio.sleep(0.1)
        assert camera.request(CameraAction.RECORD) is None
        await asyncio.sleep(0.1)
        standin.made[-1].deliver(5)
        await asyncio.sleep(11.0)  # one segment cut
        standin.made[-1].deliver(2)
        assert camera.request(CameraAction.STOP) is None
        await asyncio.sleep(0.1)
        await camera.close()
        for task in (runner, poller):
            task.cancel()
        await asyncio.gather(runner, poller, return_exceptions=True)

    loop = VirtualTimeLoop()
    try:
        loop.run_until_complete(scenario())
    finally:
        loop.close()
    metas = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("seg-*.json"))]
    assert [m["frames"] for m in metas] == [5, 2], metas
    assert metas[0]["stopped_s"] == metas[1]["started_s"], "want the segments back to back"
    assert all(m["video"].endswith(".h264") for m in metas)
    assert standin.made[-1].closed
