"""The camera role's pure parts and decisions (zodiaq_fw/camera.py) with a fake backend."""

from __future__ import annotations

import asyncio
import dataclasses
import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hw_sim.vtime import VirtualTimeLoop
from zodiaq_fw.camera import (
    CHECK_S,
    MB,
    Camera,
    disk_ok,
    media_name,
    nearest_rows,
    read_pts,
    segment_due,
)
from zodiaq_fw.config import CameraConfig
from zodiaq_fw.control.missions import SCAN_STILLS, stills_due
from zodiaq_fw.hal import InlineBusWorker
from zodiaq_fw.link.commands import CameraAction, NakReason


def test_media_names_sort_by_number_and_carry_utc_time() -> None:
    assert media_name("seg", 3, 1_780_308_312.0, ".h264") == "seg-0003-20260601T100512Z.h264"
    assert media_name("still", 12, 0.0, ".jpg") == "still-0012-19700101T000000Z.jpg"


def test_disk_floor() -> None:
    assert disk_ok(500 * MB, 500.0) and not disk_ok(500 * MB - 1, 500.0)
    assert not disk_ok(None, 0.0), "unknown free space is no space"


def test_segment_due() -> None:
    assert not segment_due(10.0, 69.9, 60.0) and segment_due(10.0, 70.0, 60.0)


def test_read_pts_skips_the_header_and_names_a_bad_line() -> None:
    assert read_pts("# timecode format v2\n0.000\n66.666\n\n133.333\n") == [0.0, 66.666, 133.333]
    with pytest.raises(ValueError, match="pts line 3: not a time in ms: 'x1'"):
        read_pts("# timecode format v2\n0.0\nx1\n")


def test_nearest_rows() -> None:
    rows = [0.0, 0.05, 0.1, 0.15]
    got = nearest_rows([0.0, 0.07, 0.124, 0.2], rows)
    assert [i for i, _ in got] == [0, 1, 2, 3]
    assert [round(g, 3) for _, g in got] == [0.0, 0.02, 0.024, 0.05]


@given(st.lists(st.floats(0.0, 720.0), min_size=1, max_size=50))
def test_scan_stills_one_per_45_deg_never_more_than_8(turns: list[float]) -> None:
    taken, turned = 0, 0.0
    for step in sorted(turns):
        turned = step
        taken += stills_due(turned, taken)
    assert taken == min(SCAN_STILLS, int(turned // 45.0) + 1)


def test_scan_stills_first_at_the_start() -> None:
    assert stills_due(0.0, 0) == 1 and stills_due(44.9, 1) == 0 and stills_due(90.0, 1) == 2
    assert stills_due(400.0, 8) == 0 and stills_due(-3.0, 0) == 1


class FakeCameraBackend:
    """Counts frames when told; can be made to fail."""

    video_suffix = ".vid"
    still_suffix = ".img"

    def __init__(self) -> None:
        self.log: list[str] = []
        self.recording = False
        self.n = 0
        self.fail_start = False

    def open(self) -> None:
        self.log.append("open")

    def start_segment(self, video: Path, pts: Path) -> None:
        if self.fail_start:
            raise OSError("encoder stuck")
        self.log.append(f"start {video.name}")
        video.write_bytes(b"")
        self.recording, self.n = True, 0

    def stop_segment(self) -> tuple[int, float | None]:
        self.log.append("stop")
        self.recording = False
        return self.n, 1.0

    def frames(self) -> int:
        return self.n

    def capture_still(self, path: Path) -> float:
        path.write_bytes(b"still")
        self.log.append(f"still {path.name}")
        return 2.0

    def close(self) -> None:
        self.log.append("close")


class Disk:
    def __init__(self, free_mb: float) -> None:
        self.free_mb = free_mb

    def __call__(self, _path: Path) -> int:
        return int(self.free_mb * MB)


def _camera(tmp_path: Path, disk: Disk, **cfg: object) -> tuple[Camera, FakeCameraBackend, list]:
    backend, notes = FakeCameraBackend(), []
    config = dataclasses.replace(CameraConfig(media_dir=str(tmp_path)), **cfg)
    camera = Camera(
        config,
        backend,
        InlineBusWorker(),
        lambda: 1_780_308_000.0,
        lambda kind, msg, level="info", **_: notes.append((kind, msg, level)),
        free_bytes=disk,
    )
    return camera, backend, notes


def _run(camera: Camera, script) -> None:  # type: ignore[no-untyped-def]
    async def poll() -> None:  # the daemon's health task, once a second
        while True:
            camera.poll()
            await asyncio.sleep(CHECK_S)

    async def main() -> None:
        runner = asyncio.create_task(camera.run())
        poller = asyncio.create_task(poll())
        await asyncio.sleep(0.01)
        await script()
        await camera.close()
        for task in (runner, poller):
            task.cancel()
        await asyncio.gather(runner, poller, return_exceptions=True)

    loop = VirtualTimeLoop()
    try:
        loop.run_until_complete(main())
    finally:
        loop.close()


def test_recording_is_refused_below_the_floor_and_stops_when_the_disk_fills(
    tmp_path: Path,
) -> None:
    disk = Disk(400.0)
    camera, backend, notes = _camera(tmp_path, disk, min_free_mb=500.0)

    async def script() -> None:
        assert camera.request(CameraAction.RECORD) is NakReason.DISK_FULL
        assert camera.request(CameraAction.STILL) is NakReason.DISK_FULL
        assert camera.request(CameraAction.STOP) is None, "a stop is always taken"
        disk.free_mb = 600.0
        await asyncio.sleep(1.5)  # the next check sees the room
        assert camera.request(CameraAction.RECORD) is None
        await asyncio.sleep(0.01)
        assert camera.recording
        backend.n = 9
        disk.free_mb = 499.0
        await asyncio.sleep(1.5)
        assert not camera.recording, "want the recording stopped below the floor"
        assert camera.request(CameraAction.RECORD) is NakReason.DISK_FULL

    _run(camera, script)
    assert backend.log.count("stop") == 1 and backend.log[-1] == "close", backend.log
    meta = json.loads(next(tmp_path.glob("seg-*.json")).read_text())
    assert meta["frames"] == 9 and meta["first_frame_s"] == 1.0, meta
    assert any("below camera.min_free_mb" in msg for _, msg, _ in notes), notes
    assert camera.state.frames == 9


def test_segments_are_cut_every_segment_s_back_to_back(tmp_path: Path) -> None:
    camera, backend, _ = _camera(tmp_path, Disk(10_000.0), segment_s=5.0)

    async def script() -> None:
        camera.request(CameraAction.RECORD)
        await asyncio.sleep(12.5)

    _run(camera, script)
    starts = [e for e in backend.log if e.startswith("start")]
    assert len(starts) == 3, backend.log
    assert [e.split()[1][:8] for e in starts] == ["seg-0001", "seg-0002", "seg-0003"]
    metas = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("seg-*.json"))]
    for a, b in zip(metas, metas[1:]):
        assert a["stopped_s"] == b["started_s"], metas
        assert b["started_s"] - a["started_s"] == pytest.approx(5.0, abs=1.0)


def test_a_failing_camera_is_a_fault_not_a_crash(tmp_path: Path) -> None:
    camera, backend, notes = _camera(tmp_path, Disk(10_000.0))
    backend.fail_start = True

    async def script() -> None:
        assert camera.request(CameraAction.RECORD) is None
        await asyncio.sleep(0.1)
        assert camera.request(CameraAction.STILL) is NakReason.CAMERA_FAULT

    _run(camera, script)
    assert "encoder stuck" in camera.fault and not camera.recording
    assert ("fault", "camera failed: encoder stuck", "error") in notes, notes


def test_a_disabled_camera_is_unsupported(tmp_path: Path) -> None:
    camera, backend, notes = _camera(tmp_path, Disk(10_000.0), enabled=False)
    _run(camera, lambda: asyncio.sleep(0.1))
    assert camera.request(CameraAction.RECORD) is NakReason.UNSUPPORTED
    assert camera.fault == "camera.enabled is false" and backend.log == []


def test_still_names_and_event(tmp_path: Path) -> None:
    camera, backend, notes = _camera(tmp_path, Disk(10_000.0))

    async def script() -> None:
        camera.request(CameraAction.STILL)
        camera.request(CameraAction.STILL)
        await asyncio.sleep(0.1)

    _run(camera, script)
    assert sorted(p.name for p in tmp_path.glob("still-*")) == [
        "still-0001-20260601T100000Z.img",
        "still-0002-20260601T100000Z.img",
    ]
    assert [m for k, m, _ in notes if m.startswith("still")] == [
        "still still-0001-20260601T100000Z.img",
        "still still-0002-20260601T100000Z.img",
    ]
