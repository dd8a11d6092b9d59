"""The scenario summary: figures computed from the per-tick records of one simulated run.

Errors are measured from the TRUE state (the plant) against the firmware's active setpoint, in
ticks where a setpoint is active and no failsafe has the helm, from score_from_s on, skipping each
command's settle_s window.
Each figure is a small function of the records, so a new issue adds a figure without touching the
others.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hw_sim.scenario import Scenario, TimedCommand, TimedEvent
from zodiaq_fw.camera import read_pts
from zodiaq_fw.link.commands import AccelCommand, DepthCommand, HeadingCommand, RotateCommand

DEPTH_TOLERANCE_M = 0.02
HEADING_TOLERANCE_DEG = 3.0
SURFACED_DEPTH_M = 0.15  # true depth at or above this counts as surfaced


@dataclass
class Records:
    """Per-tick columns of a run; times are mission times (s after the daemon was ready)."""

    t_s: np.ndarray
    depth_sp_m: np.ndarray
    heading_sp_deg: np.ndarray
    true_x_m: np.ndarray
    true_y_m: np.ndarray
    true_depth_m: np.ndarray
    true_heading_deg: np.ndarray
    failsafes: np.ndarray  # bitmask of latched failsafes (telemetry column of the same name)
    max_decoded_throttle: np.ndarray  # max |throttle| over the 12 motors, read from SimPCA9685
    tick_late_ms: np.ndarray  # how long after it was due each tick started (telemetry column)
    i2c_busy_ms: np.ndarray  # the bus's wire time since the previous tick (truth column)


def _wrap(angle_deg: np.ndarray) -> np.ndarray:
    return (angle_deg + 180.0) % 360.0 - 180.0


def _scored(rec: Records, scn: Scenario) -> np.ndarray:
    mask = (
        (rec.t_s >= scn.score_from_s)
        & np.isfinite(rec.depth_sp_m)
        & np.isfinite(rec.heading_sp_deg)
        & (rec.failsafes == 0)
    )
    for c in scn.commands:
        mask &= ~((rec.t_s >= c.at_s) & (rec.t_s < c.at_s + c.settle_s))
    return mask


def _max_rms(errors: np.ndarray) -> tuple[float | None, float | None]:
    if errors.size == 0:
        return None, None
    return float(np.max(np.abs(errors))), float(np.sqrt(np.mean(errors**2)))


def _mission_axes(scn: Scenario) -> np.ndarray:
    """Rows: mission x and y in world ENU (the start heading's body x, and 90 deg left of it)."""
    yaw = math.radians(90.0 - scn.start_heading_deg)
    return np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])


def _window_end(scn: Scenario, index: int) -> float:
    later = [c.at_s for c in scn.commands[index + 1 :] if c.at_s > scn.commands[index].at_s]
    return min(later) if later else scn.duration_s


def _at(rec: Records, t_s: float) -> int:
    return min(int(np.searchsorted(rec.t_s, t_s)), len(rec.t_s) - 1)


def _mean_speed(rec: Records, scn: Scenario) -> float | None:
    """Mean speed (m/s) along the commanded planar direction over all accel windows."""
    axes = _mission_axes(scn)
    distance = duration = 0.0
    for i, c in enumerate(scn.commands):
        cmd = c.command
        if not isinstance(cmd, AccelCommand) or math.hypot(cmd.x_mps2, cmd.y_mps2) == 0.0:
            continue
        end = (
            _window_end(scn, i)
            if cmd.duration_s is None
            else min(_window_end(scn, i), c.at_s + cmd.duration_s)
        )
        i0, i1 = _at(rec, c.at_s), _at(rec, end)
        direction = np.array([cmd.x_mps2, cmd.y_mps2]) / math.hypot(cmd.x_mps2, cmd.y_mps2)
        moved_w = np.array(
            [rec.true_x_m[i1] - rec.true_x_m[i0], rec.true_y_m[i1] - rec.true_y_m[i0]]
        )
        distance += float(direction @ (axes @ moved_w))
        duration += rec.t_s[i1] - rec.t_s[i0]
    return distance / duration if duration > 0.0 else None


def _step(rec: Records, scn: Scenario, index: int, c: TimedCommand) -> dict[str, Any] | None:
    """Settling time and overshoot of a depth or heading command (true state)."""
    end = _window_end(scn, index)
    window = (rec.t_s >= c.at_s) & (rec.t_s < end)
    if not window.any():
        return None
    t = rec.t_s[window]
    if isinstance(c.command, DepthCommand):
        start = rec.true_depth_m[_at(rec, c.at_s)]
        target, tolerance = c.command.depth_m, DEPTH_TOLERANCE_M
        error = rec.true_depth_m[window] - target
        travelled = float(np.max(np.abs(rec.true_depth_m[window] - start)))
        kind = "depth"
    else:
        # Heading in turned degrees since the command (unwrapped), against the turn the command
        # asks for: the short way to a HEADING, the given (clockwise) angle for a ROTATE. Going
        # the long way round is then an error, not a success.
        progress = np.degrees(np.unwrap(np.radians(rec.true_heading_deg[window])))
        progress -= progress[0]
        start = float(rec.true_heading_deg[window][0])
        if isinstance(c.command, HeadingCommand):
            turn = float(_wrap(np.array(c.command.heading_deg - start)))
            target, kind = c.command.heading_deg % 360.0, "heading"
        else:
            assert isinstance(c.command, RotateCommand)
            turn = c.command.delta_deg
            target, kind = (start + turn) % 360.0, "rotate"
        tolerance = HEADING_TOLERANCE_DEG
        error = progress - turn
        travelled = float(np.max(np.abs(progress)))
    direction = math.copysign(1.0, -error[0]) if error[0] != 0.0 else 1.0
    outside = np.nonzero(np.abs(error) > tolerance)[0]
    settled = outside.size == 0 or outside[-1] + 1 < len(t)
    settle_s = 0.0 if outside.size == 0 else float(t[min(outside[-1] + 1, len(t) - 1)] - c.at_s)
    return {
        "kind": kind,
        "at_s": c.at_s,
        "target": round(float(target), 4),
        "settle_s": round(settle_s, 2) if settled else None,
        "overshoot": round(max(0.0, float(np.max(direction * error))), 4),
        "travelled": round(travelled, 4),
    }


def _event_times(scn: Scenario) -> list[float]:
    """When each entry of the scenario's events: starts (pushes, twists, attacks, faults, leaks,
    heats, signals, link silences)."""
    groups = (scn.events, scn.attacks, scn.faults, scn.leaks, scn.heats, scn.signals, scn.silences)
    return sorted(e.at_s for group in groups for e in group)


def _recovery(rec: Records, scn: Scenario, push: TimedEvent) -> dict[str, Any]:
    """One push's excursion and recovery, measured in its own window.

    The window runs from the push's start until the first of: the next entry of events: (of any
    kind, a twist or another push included), the first tick whose depth setpoint differs from the
    one the firmware held when the push began (e.g. a depth, hold, surface, stop or motors command
    executed, or a failsafe surfacing; read from the records, so a command the link delivered late
    ends it when it was executed, and one that leaves the depth setpoint alone does not), or the
    run's end.
    In it, the excursion is the largest |true depth - that setpoint|, and recovered_s the time from
    the END of the push to the first tick after which the true depth stays within
    DEPTH_TOLERANCE_M of it until the window ends (None: not back by then, or no setpoint).
    """
    out: dict[str, Any] = {
        "at_s": push.at_s,
        "push_n": list(push.force_n),
        "until_s": None,
        "max_excursion_m": None,
        "recovered_s": None,
    }
    start = int(np.searchsorted(rec.t_s, push.at_s))
    if start >= len(rec.t_s):
        return out  # the run ended before the push
    setpoint = rec.depth_sp_m[start]
    later = [t for t in _event_times(scn) if t > push.at_s]
    until = min(later) if later else math.inf
    changed = np.nonzero(~(rec.depth_sp_m[start:] == setpoint))[0]  # nan differs from all
    if changed.size:
        until = min(until, float(rec.t_s[start + changed[0]]))
    out["until_s"] = round(min(until, float(rec.t_s[-1])), 2)
    if not math.isfinite(setpoint):
        return out  # no depth held when the push began: nothing to come back to
    window = (rec.t_s >= push.at_s) & (rec.t_s < until)
    error = np.abs(rec.true_depth_m[window] - setpoint)
    if error.size:
        out["max_excursion_m"] = round(float(np.max(error)), 4)
    push_end = push.at_s + push.duration_s
    after = rec.t_s[window] >= push_end
    t, error = rec.t_s[window][after], error[after]
    if t.size == 0:
        return out  # the window ended before the push did
    bad = np.nonzero(~(error <= DEPTH_TOLERANCE_M))[0]
    if bad.size == 0:
        out["recovered_s"] = 0.0
    elif bad[-1] + 1 < len(t):
        out["recovered_s"] = round(float(t[bad[-1] + 1] - push_end), 2)
    return out


def _recoveries(rec: Records, scn: Scenario) -> list[dict[str, Any]]:
    """One entry per push (in time order; twists have none): see _recovery."""
    pushes = sorted((e for e in scn.events if e.force_n != (0.0, 0.0, 0.0)), key=lambda e: e.at_s)
    return [_recovery(rec, scn, e) for e in pushes]


def _surfaced_at(rec: Records, failsafes: Sequence[Mapping[str, Any]]) -> float | None:
    """First time the TRUE depth is <= SURFACED_DEPTH_M after a failsafe's SURFACE action."""
    starts = [f["at_s"] for f in failsafes if f["action"] == "SURFACE"]
    if not starts:
        return None
    up = np.nonzero((rec.t_s >= min(starts)) & (rec.true_depth_m <= SURFACED_DEPTH_M))[0]
    return round(float(rec.t_s[up[0]]), 2) if up.size else None


LATE_TICK_FRACTION = 0.1  # a tick that starts later than this share of its period is late


def _tick_late_pct(rec: Records, period_s: float) -> float:
    """Share of ticks (%) that started more than LATE_TICK_FRACTION of a period late."""
    late = rec.tick_late_ms > 1000.0 * LATE_TICK_FRACTION * period_s
    return round(100.0 * float(np.mean(late)), 2) if late.size else 0.0


def _i2c_busy_pct(rec: Records) -> float | None:
    """Wire time over run time (%), from the per-tick truth column."""
    if len(rec.t_s) < 2:
        return None
    run_s = float(rec.t_s[-1] - rec.t_s[0])
    return round(100.0 * float(np.sum(rec.i2c_busy_ms[1:])) / 1000.0 / run_s, 2)


def summarize(
    rec: Records,
    scn: Scenario,
    seed: int,
    wall_s: float,
    i2c_bytes: int,
    failsafes: Sequence[Mapping[str, Any]],
    log_path: str,
    tick_period_s: float,
) -> dict[str, Any]:
    """The summary object printed by zodiaq-sim (keys documented in the README)."""
    scored = _scored(rec, scn)
    depth_max, depth_rms = _max_rms(rec.true_depth_m[scored] - rec.depth_sp_m[scored])
    head_max, head_rms = _max_rms(_wrap(rec.true_heading_deg[scored] - rec.heading_sp_deg[scored]))
    ticks = len(rec.t_s)
    if ticks == 0:  # stopped (a signal) before the first tick
        moved = np.zeros(2)
    else:
        moved = _mission_axes(scn) @ np.array(
            [rec.true_x_m[-1] - rec.true_x_m[0], rec.true_y_m[-1] - rec.true_y_m[0]]
        )
    steps = [
        s
        for i, c in enumerate(scn.commands if ticks else ())
        if isinstance(c.command, (DepthCommand, HeadingCommand, RotateCommand))
        and (s := _step(rec, scn, i, c)) is not None
    ]
    speed = _mean_speed(rec, scn) if ticks else None
    return {
        "scenario": scn.name,
        "seed": seed,
        "sim_s": round(float(rec.t_s[-1]), 3) if ticks else 0.0,
        "wall_s": round(wall_s, 3),
        "realtime_factor": round(float(rec.t_s[-1]) / wall_s, 1) if ticks and wall_s > 0 else None,
        "ticks": ticks,
        "depth_err_max_m": depth_max,
        "depth_err_rms_m": depth_rms,
        "heading_err_max_deg": head_max,
        "heading_err_rms_deg": head_rms,
        "max_throttle": float(np.max(rec.max_decoded_throttle)) if ticks else 0.0,
        "displacement_m": [round(float(moved[0]), 4), round(float(moved[1]), 4)],
        "mean_speed_mps": None if speed is None else round(speed, 5),
        "steps": steps,
        "recoveries": _recoveries(rec, scn) if ticks else [],
        "i2c_bytes_per_tick": round(i2c_bytes / ticks, 1) if ticks else 0.0,
        "i2c_busy_pct": _i2c_busy_pct(rec),
        "tick_late_pct": _tick_late_pct(rec, tick_period_s),
        "failsafes": [dict(f) for f in failsafes],
        "surfaced_at_s": _surfaced_at(rec, failsafes) if ticks else None,
        "log": log_path,
    }


def camera_summary(media_dir: Path, run_dir: Path) -> dict[str, Any]:
    """The footage of a run: stills, frames (pts lines) and segments, and every file (a segment's
    folder of frames counts as one), relative to run_dir."""
    if not media_dir.is_dir():
        return {"stills": 0, "frames": 0, "segments": 0, "files": []}
    entries = sorted(media_dir.iterdir())
    pts = [p for p in entries if p.suffix == ".pts"]
    frames = 0
    for path in pts:
        try:
            frames += len(read_pts(path.read_text()))
        except (OSError, ValueError):
            pass  # a broken pts file counts no frames; the test that reads it says why
    return {
        "stills": sum(1 for p in entries if p.name.startswith("still-")),
        "frames": frames,
        "segments": len(pts),
        "files": [str(p.relative_to(run_dir)) for p in entries],
    }
