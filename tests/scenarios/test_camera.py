"""Issue 11, the camera, in simulated runs: descend-scan's footage, the coral where the pinhole
puts it, frames tied to telemetry rows, the disk floor, a robot without a camera, and the
camera's cost to the square path."""

from __future__ import annotations

import dataclasses
import json
import math
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hw_sim.camera import read_png
from hw_sim.runner import run_scenario
from hw_sim.scenario import SHIPPED_CONFIG, Scenario, load_scenario
from tests.scenarios.runs import RUNS_DIR
from zodiaq_fw.camera import read_pts
from zodiaq_fw.config import load_config
from zodiaq_fw.geometry import face_normals_rule
from zodiaq_fw.logs import read_telemetry

TICK_S = 1.0 / load_config(SHIPPED_CONFIG).control.rate_hz
CSV_ROUNDING_S = 0.0005  # t_s is logged to the ms


@cache
def scan() -> dict[str, Any]:
    return run_scenario(load_scenario("descend-scan"), seed=1, log_dir=RUNS_DIR)


def run_dir(summary: dict[str, Any]) -> Path:
    return Path(summary["log"]).parent


def events(summary: dict[str, Any]) -> list[dict[str, Any]]:
    with (run_dir(summary) / "events.jsonl").open() as file:
        return [json.loads(line) for line in file]


def camera_msgs(summary: dict[str, Any]) -> list[dict[str, Any]]:
    return [e for e in events(summary) if e["kind"] == "camera"]


def segments(summary: dict[str, Any]) -> list[dict[str, Any]]:
    media = run_dir(summary) / "media"
    return [json.loads(p.read_text()) for p in sorted(media.glob("seg-*.json"))]


def replies(summary: dict[str, Any]) -> list[tuple[str, str | None]]:
    return [(e["command"], e["reply"]) for e in summary["link"]["exchanges"]]


# ---------------------------------------------------------------------- the pinhole, independently
def rotation(heading_deg: float, roll_deg: float, pitch_deg: float) -> np.ndarray:
    """Body -> world (ENU) of the logged attitude: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    yaw, pitch, roll = (
        math.radians(90.0 - heading_deg),
        math.radians(pitch_deg),
        math.radians(roll_deg),
    )
    cz, sz, cy, sy, cx, sx = (
        math.cos(yaw),
        math.sin(yaw),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(roll),
        math.sin(roll),
    )
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    return rz @ ry @ rx


def camera_basis(face: int, roll_deg: float) -> np.ndarray:
    """Rows right, up, forward in the body frame, as config/README.md describes the mounting:
    forward = the face's outward normal, up = body +z square to it, turned right-handed by
    roll_deg about forward (Rodrigues)."""
    forward = face_normals_rule()[face - 1]
    up = np.array([0.0, 0.0, 1.0]) - forward[2] * forward
    up /= np.linalg.norm(up)
    k, theta = forward, math.radians(roll_deg)
    up = up * math.cos(theta) + np.cross(k, up) * math.sin(theta)
    return np.array([np.cross(forward, up), up, forward])


def project(
    point_w: np.ndarray, gc_w: np.ndarray, rot: np.ndarray, cam: Any
) -> tuple[float, float, float]:
    """(column, row, radius factor) of a world point in the image; pixel j spans [j, j+1)."""
    basis = camera_basis(cam.face, cam.roll_deg)
    eye = gc_w + rot @ (cam.offset_m * basis[2])
    r, u, f = basis @ (rot.T @ (point_w - eye))
    width, height = cam.resolution
    focal = (width / 2.0) / math.tan(math.radians(cam.hfov_deg) / 2.0)
    return width / 2.0 + focal * r / f, height / 2.0 - focal * u / f, focal / f


def pose_at(log: dict[str, Any], t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The true GC position and attitude at t_s, linear between telemetry rows."""
    t = log["t_s"]
    heading = np.degrees(np.unwrap(np.radians(log["true_heading_deg"])))
    x, y, depth, h, roll, pitch = (
        float(np.interp(t_s, t, col))
        for col in (
            log["true_x_m"],
            log["true_y_m"],
            log["true_depth_m"],
            heading,
            log["true_roll_deg"],
            log["true_pitch_deg"],
        )
    )
    return np.array([x, y, -depth]), rotation(h, roll, pitch)


def coral_centroid(image: np.ndarray) -> tuple[float, float, int] | None:
    """(column, row, pixels) of the red coral's pixels (the first coral colour), if any."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    rows, cols = np.nonzero((r > g + 80) & (r > b + 80))
    if len(rows) == 0:
        return None
    return float(cols.mean() + 0.5), float(rows.mean() + 0.5), len(rows)


def projection_errors(summary: dict[str, Any], scn: Scenario) -> list[dict[str, Any]]:
    """For each still that sees the whole block: where the pinhole puts it, where it is."""
    cam = load_config(SHIPPED_CONFIG, scn.config_overrides).camera
    coral = scn.world.coral[0]
    centre = np.array([coral.x_m, coral.y_m, coral.z_m])
    log = read_telemetry(summary["log"])
    width, height = cam.resolution
    out = []
    for e in camera_msgs(summary):
        if "still" not in e:
            continue
        gc, rot = pose_at(log, e["taken_s"])
        col, row, scale = project(centre, gc, rot, cam)
        radius_px = scale * coral.r_m
        inside = (
            scale > 0
            and radius_px + 2 <= col <= width - radius_px - 2
            and radius_px + 2 <= row <= height - radius_px - 2
        )
        if not inside:
            continue
        seen = coral_centroid(read_png(Path(e["still"]).read_bytes()))
        assert seen is not None, f"{e['still']}: want the block near ({col:.1f}, {row:.1f}), none"
        out.append(
            {
                "still": Path(e["still"]).name,
                "want_px": (round(col, 2), round(row, 2)),
                "got_px": (round(seen[0], 2), round(seen[1], 2)),
                "error_px": round(math.hypot(seen[0] - col, seen[1] - row), 2),
            }
        )
    return out


# --------------------------------------------------------------------------------- descend-scan
def test_descend_scan_footage_in_the_summary() -> None:
    s = scan()
    cam = s["camera"]
    assert cam["stills"] == 8, cam
    assert cam["segments"] == len(segments(s)) >= 1, cam
    assert cam["frames"] == sum(m["frames"] for m in segments(s)) > 0, cam
    for path in cam["files"]:
        assert (run_dir(s) / path).exists(), path
    assert s["loop_errors"] == [], s["loop_errors"]


def test_descend_scan_records_once_from_the_descent_to_the_end_of_the_turn() -> None:
    s = scan()
    log = read_telemetry(s["log"])
    t, recording = log["t_s"], log["camera_recording"]
    on = np.flatnonzero(recording == 1)
    assert len(on) and np.all(np.diff(on) == 1), "want one recording, without a gap"
    evs = events(s)
    started = next(e["t_s"] for e in evs if "MissionStartCommand" in e["msg"])
    done = next(e["t_s"] for e in evs if e["msg"] == "mission complete")
    assert t[on[0]] - started <= TICK_S + CSV_ROUNDING_S, (t[on[0]], started)
    assert abs(t[on[-1]] - done) <= TICK_S + CSV_ROUNDING_S, (t[on[-1]], done)
    descending = t[np.flatnonzero(log["true_depth_m"] > log["true_depth_m"][0] + 0.02)[0]]
    assert t[on[0]] <= descending, "want the recording running before the descent"
    heading = np.degrees(np.unwrap(np.radians(log["true_heading_deg"])))
    turned = heading[on[-1]] - heading[np.searchsorted(t, descending)]
    assert turned >= 350.0, f"want the recording to last the whole turn, got {turned:.1f} deg"
    metas = segments(s)
    assert metas[0]["started_s"] == pytest.approx(started, abs=TICK_S)
    for a, b in zip(metas, metas[1:]):
        assert a["stopped_s"] == b["started_s"], "want the segments back to back"


def test_the_status_reply_says_whether_the_camera_records() -> None:
    s = scan()
    said = [(e["command"], e["camera"]) for e in s["link"]["exchanges"]]
    # The mission's reply goes as the recording is asked for (it starts a moment later); the
    # status at 30 s is from the descent, the one at 140 s from after the turn.
    assert said == [("missionstart", "idle"), ("status", "recording"), ("status", "idle")], said


def test_descend_scan_stills_every_45_deg_of_the_turn() -> None:
    s = scan()
    log = read_telemetry(s["log"])
    heading = np.degrees(np.unwrap(np.radians(log["true_heading_deg"])))
    taken = [e["taken_s"] for e in camera_msgs(s) if "still" in e]
    at = np.interp(taken, log["t_s"], heading)
    steps = at - at[0]
    assert len(taken) == 8
    assert steps == pytest.approx([45.0 * k for k in range(8)], abs=4.0), steps


def test_the_coral_is_where_the_pinhole_puts_it() -> None:
    s = scan()
    found = projection_errors(s, load_scenario("descend-scan"))
    print("projection:", json.dumps(found))
    assert len(found) >= 2, f"want the block whole in at least two stills, got {found}"
    worst = max(f["error_px"] for f in found)
    assert worst <= 5.0, f"want every centroid within 5 px of the projection, got {found}"


def test_every_frame_maps_to_a_telemetry_row_within_one_tick() -> None:
    s = scan()
    rows = read_telemetry(s["log"])["t_s"]
    media = run_dir(s) / "media"
    gaps = []
    for meta in segments(s):
        pts_ms = read_pts((media / meta["pts"]).read_text())
        folder = media / meta["video"]
        assert len(pts_ms) == meta["frames"] == len(list(folder.glob("*.png"))), meta
        frame_s = meta["first_frame_s"] + np.array(pts_ms) / 1000.0
        i = np.clip(np.searchsorted(rows, frame_s), 1, len(rows) - 1)
        gaps.append(np.minimum(np.abs(rows[i] - frame_s), np.abs(rows[i - 1] - frame_s)))
    gap = float(np.max(np.concatenate(gaps)))
    print(f"frame-to-row max gap: {gap * 1000:.1f} ms")
    assert gap <= TICK_S + CSV_ROUNDING_S, f"want every frame within a tick of a row, got {gap}"


def test_recorded_frames_are_images_of_the_pool() -> None:
    s = scan()
    meta = segments(s)[-1]
    folder = run_dir(s) / "media" / meta["video"]
    frames = sorted(folder.glob("*.png"))
    image = read_png(frames[len(frames) // 2].read_bytes())
    cam = load_config(SHIPPED_CONFIG).camera
    assert image.shape == (cam.resolution[1] // 2, cam.resolution[0] // 2, 3)
    assert image.std() > 5.0, "want a picture, not a flat colour"


# --------------------------------------------------------------------------- disk and absence
def _write(tmp_path: Path, name: str, body: str) -> Scenario:
    path = tmp_path / f"{name}.yaml"
    path.write_text(body)
    return load_scenario(str(path))


def test_disk_floor_stops_a_recording_cleanly_and_refuses_new_ones(tmp_path: Path) -> None:
    scn = _write(
        tmp_path,
        "camera-disk",
        """
name: camera-disk
duration_s: 45
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 0, cmd: camera, action: record}
  - {at_s: 30, cmd: camera, action: record}
  - {at_s: 35, cmd: camera, action: still}
  - {at_s: 40, cmd: camera, action: stop}
events:
  - {at_s: 20, disk_free_mb: 100}
""",
    )
    s = run_scenario(scn, log_dir=RUNS_DIR)
    assert replies(s) == [
        ("hold", "ACK"),
        ("camera", "ACK"),
        ("camera", "NAK DISK_FULL"),
        ("camera", "NAK DISK_FULL"),
        ("camera", "ACK"),
    ], replies(s)
    stops = [e for e in camera_msgs(s) if "stopped: free disk below" in e["msg"]]
    assert len(stops) == 1, camera_msgs(s)
    log = read_telemetry(s["log"])
    t, recording = log["t_s"], log["camera_recording"]
    stopped_s = stops[0]["t_s"]
    assert np.all(recording[t > stopped_s + TICK_S] == 0)
    assert stopped_s - (t[0] + 20.0) <= 2.5, "want it stopped within the disk check's period"
    (meta,) = segments(s)
    media = run_dir(s) / "media"
    pts_ms = read_pts((media / meta["pts"]).read_text())
    frames = sorted((media / meta["video"]).glob("*.png"))
    assert len(pts_ms) == meta["frames"] == len(frames) > 30, meta
    for frame in frames:  # every frame decodes: the segment is playable to its end
        read_png(frame.read_bytes())
    assert s["camera"]["stills"] == 0


def test_disk_below_the_floor_from_the_start_refuses_recording(tmp_path: Path) -> None:
    scn = _write(
        tmp_path,
        "camera-full",
        """
name: camera-full
duration_s: 8
start: {depth_m: 1.0, heading_deg: 0}
world: {disk_free_mb: 400}
commands:
  - {at_s: 0, cmd: camera, action: record}
""",
    )
    s = run_scenario(scn, log_dir=RUNS_DIR)
    assert replies(s) == [("camera", "NAK DISK_FULL")], replies(s)
    assert s["camera"] == {"stills": 0, "frames": 0, "segments": 0, "files": []}


def test_without_a_camera_the_daemon_runs_and_camera_commands_are_refused(tmp_path: Path) -> None:
    scn = load_scenario("descend-scan")
    scn = dataclasses.replace(scn, world=dataclasses.replace(scn.world, camera=False))
    s = run_scenario(scn, log_dir=tmp_path)
    assert replies(s)[0] == ("missionstart", "ACK"), replies(s)
    assert {e["camera"] for e in s["link"]["exchanges"]} == {"fault"}, "want the status to say so"
    absent = [e for e in camera_msgs(s) if "camera absent" in e["msg"]]
    assert absent and absent[0]["level"] == "warning", camera_msgs(s)
    notes = [e["msg"] for e in events(s) if e["kind"] == "helm"]
    assert "mission: camera record refused (UNSUPPORTED)" in notes, notes
    log = read_telemetry(s["log"])
    assert np.max(log["true_depth_m"]) == pytest.approx(2.0, abs=0.02), "the mission still flies"
    assert s["camera"]["frames"] == 0


def test_a_stop_signal_closes_the_segment_after_the_motors(tmp_path: Path) -> None:
    scn = _write(
        tmp_path,
        "camera-term",
        """
name: camera-term
duration_s: 30
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 0, cmd: camera, action: record}
events:
  - {at_s: 15, signal: TERM}
""",
    )
    s = run_scenario(scn, log_dir=RUNS_DIR)
    evs = events(s)
    began = next(i for i, e in enumerate(evs) if e["msg"].startswith("recording "))
    order = [e["msg"] for e in evs[began:] if e["kind"] in ("motors", "camera", "stop")]
    closed = next(m for m in order if "stopped: daemon stopping" in m)
    assert order.index("all motors stopped") < order.index(closed), order
    assert order[-1].startswith("daemon stopped"), order
    (meta,) = segments(s)
    pts_ms = read_pts((run_dir(s) / "media" / meta["pts"]).read_text())
    assert len(pts_ms) == meta["frames"] >= 25, meta


def test_with_no_picamera2_at_all_the_daemon_runs_and_camera_commands_say_why(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The robot's own camera backend on a machine without picamera2 (this one)."""
    import importlib.util

    import hw_sim.runner
    from zodiaq_fw.drivers.camera import Picamera2Camera

    if importlib.util.find_spec("picamera2") is not None:
        pytest.skip("picamera2 is installed here")

    class RobotCamera(Picamera2Camera):
        def catch_up(self) -> None:  # the runner's frame hook: a real camera keeps its own time
            pass

    monkeypatch.setattr(hw_sim.runner, "sim_camera", lambda cam, *_: RobotCamera(cam))
    scn = _write(
        tmp_path,
        "no-picamera2",
        """
name: no-picamera2
duration_s: 12
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 0, cmd: camera, action: record}
  - {at_s: 5, cmd: camera, action: still}
""",
    )
    s = run_scenario(scn, log_dir=tmp_path)
    assert replies(s) == [
        ("hold", "ACK"),
        ("camera", "NAK UNSUPPORTED"),
        ("camera", "NAK UNSUPPORTED"),
    ], replies(s)
    (absent,) = [e for e in camera_msgs(s) if "camera absent" in e["msg"]]
    assert "picamera2 is not importable" in absent["msg"], absent
    assert "python3-picamera2" in absent["msg"], "want the fix named"
    assert s["depth_err_max_m"] is not None and s["depth_err_max_m"] <= 0.02, "still flies"


# ---------------------------------------------------------------------------------- the cost
def test_recording_does_not_change_the_square_path() -> None:
    scn = load_scenario("square-camera")
    on = run_scenario(scn, log_dir=RUNS_DIR)
    off_scn = dataclasses.replace(
        scn, name="square-camera-off", world=dataclasses.replace(scn.world, camera=False)
    )
    off = run_scenario(off_scn, log_dir=RUNS_DIR)
    assert on["camera"]["frames"] > 300 and off["camera"]["frames"] == 0
    control = (
        "depth_err_max_m",
        "depth_err_rms_m",
        "heading_err_max_deg",
        "heading_err_rms_deg",
        "max_throttle",
        "displacement_m",
        "mean_speed_mps",
        "tick_late_pct",
        "i2c_bytes_per_tick",
    )
    assert {k: on[k] for k in control} == {k: off[k] for k in control}
    print("realtime factor: camera", on["realtime_factor"], "no camera", off["realtime_factor"])
