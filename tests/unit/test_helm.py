"""The helm: commands, missions, failsafes and their refusals, without hardware or time."""

from __future__ import annotations

import dataclasses
import math

import pytest

from zodiaq_fw.config import SafetyConfig
from zodiaq_fw.control.estimation import Estimate
from zodiaq_fw.control.helm import MISSION_MODE_CODE, Helm
from zodiaq_fw.control.modes import Mode
from zodiaq_fw.control.safety import Action, FailsafeKind, Snapshot
from zodiaq_fw.link.commands import (
    AccelCommand,
    CameraAction,
    CameraCommand,
    ClearCommand,
    CommandLimits,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MissionAbortCommand,
    MissionId,
    MissionStartCommand,
    MotorsCommand,
    MotorStateCommand,
    MotorStateKind,
    NakReason,
    StopCommand,
    SurfaceCommand,
    ZeroDepthCommand,
)

LIMITS = CommandLimits(max_depth_m=2.5, cap=0.8, max_accel_mps2=0.1)
CFG = SafetyConfig()


def est(depth_m: float = 1.0, heading_deg: float = 30.0, **flags: bool) -> Estimate:
    return Estimate(depth_m, 0.0, heading_deg, 0.0, 0.0, 0.0, **flags)


def snap(now_s: float = 0.0, **changes: object) -> Snapshot:
    base = Snapshot(
        now_s=now_s,
        depth_m=1.0,
        depth_age_s=0.05,
        imu_age_s=0.05,
        hull_temp_c=30.0,
        hull_rh_pct=40.0,
        link_age_s=1.0,
        armed_s=None,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def helm(zero_ok: bool = True) -> tuple[Helm, list[int]]:
    zeroed: list[int] = []

    def zero() -> bool:
        zeroed.append(1)
        return zero_ok

    return Helm(LIMITS, CFG, zero_depth=zero), zeroed


def holding(depth_m: float = 1.0) -> Helm:
    h, _ = helm()
    assert h.execute(HoldCommand(), 0.0, est(depth_m), snap()) is None
    h.step(0.05, est(depth_m), snap(0.05))
    return h


def test_a_mission_reports_itself_and_an_operator_command_overrides_it() -> None:
    h, _ = helm()
    assert h.execute(MissionStartCommand(MissionId.SQUARE), 0.0, est(), snap()) is None
    assert h.mode_code == MISSION_MODE_CODE and h.modes.mode is Mode.HOLD
    assert h.execute(DepthCommand(1.5), 1.0, est(), snap(1.0)) is None
    assert h.mission is None and h.modes.depth_sp_m == 1.5


def test_a_refused_command_leaves_the_mission_running() -> None:
    h, _ = helm()
    h.execute(MissionStartCommand(MissionId.SQUARE), 0.0, est(), snap())
    assert h.execute(DepthCommand(9.0), 1.0, est(), snap(1.0)) is NakReason.OUT_OF_RANGE
    assert h.mission is not None


def test_mission_needs_an_estimate_and_abort_without_one_stops_the_motors() -> None:
    h, _ = helm()
    assert h.execute(MissionStartCommand(MissionId.CRAWL), 0.0, None, snap()) is NakReason.BUSY
    h.execute(MissionStartCommand(MissionId.DESCEND_SCAN), 0.0, est(), snap())
    assert h.execute(MissionAbortCommand(), 1.0, None, snap(1.0)) is None
    assert h.mission is None and h.modes.mode is Mode.IDLE
    assert not math.isnan(h.modes.depth_sp_m)


def test_mission_complete_is_noted_once() -> None:
    h, _ = helm()
    h.execute(MissionStartCommand(MissionId.STRAIGHT), 0.0, est(), snap())
    notes = []
    for t in (1.0, 10.0, 80.0, 81.0):
        h.step(t, est(), snap(t))
        notes.append(h.take_notes())
    assert notes == [[], [], ["mission complete"], []], notes
    assert h.mode_code == 1  # HOLD once the straight run is over


def test_zero_depth_only_near_the_surface() -> None:
    h, zeroed = helm()
    assert h.execute(ZeroDepthCommand(), 0.0, est(1.0), snap()) is NakReason.NOT_AT_SURFACE
    assert h.execute(ZeroDepthCommand(), 0.0, None, snap()) is NakReason.NOT_AT_SURFACE
    assert zeroed == []
    stale = est(0.1, depth_ok=False)  # surfacing blind: the last pressures are old
    assert h.execute(ZeroDepthCommand(), 0.0, stale, snap()) is NakReason.NOT_AT_SURFACE
    assert zeroed == []
    assert h.execute(ZeroDepthCommand(), 0.0, est(0.1), snap()) is None and zeroed == [1]
    failing, _ = helm(zero_ok=False)
    assert failing.execute(ZeroDepthCommand(), 0.0, est(0.1), snap()) is NakReason.NOT_AT_SURFACE


def test_camera_is_unsupported_and_hold_needs_an_estimate() -> None:
    h, _ = helm()
    camera = CameraCommand(CameraAction.STILL)
    assert h.execute(camera, 0.0, est(), snap()) is NakReason.UNSUPPORTED
    assert h.execute(HoldCommand(), 0.0, None, snap()) is NakReason.BUSY
    assert h.modes.mode is Mode.IDLE


def test_leaving_idle_needs_the_prearm_checks() -> None:
    h, _ = helm()
    stale = snap(depth_age_s=3.0)
    assert h.execute(DepthCommand(1.5), 0.0, est(), stale) is NakReason.PREARM_DEPTH
    old_zero = snap(zero_age_s=7 * 3600.0)
    assert h.execute(HoldCommand(), 0.0, est(), old_zero) is NakReason.PREARM_DEPTH_ZERO
    wet = snap(hull_rh_pct=90.0)
    gait = MotorsCommand.of({6: 0.5})
    assert h.execute(gait, 0.0, est(), wet) is NakReason.PREARM_HULL
    assert h.modes.mode is Mode.IDLE
    assert h.execute(StopCommand(), 0.0, None, stale) is None, "want STOP always accepted"


def test_a_leak_surfaces_refuses_dives_and_stays_until_cleared() -> None:
    h = holding()
    sp = h.step(1.0, est(), snap(1.0, hull_rh_pct=90.0))
    assert [(f.kind, f.action) for f in h.firings] == [(FailsafeKind.LEAK, Action.SURFACE)]
    want = (Mode.SURFACE, CFG.surface_depth_m, True, 30.0)
    assert (sp.mode, sp.depth_m, sp.heading_hold, sp.heading_deg) == want, "heading held up"
    for cmd in (DepthCommand(2.0), AccelCommand(0.01, 0.0), HoldCommand(), HeadingCommand(5.0)):
        got = h.execute(cmd, 2.0, est(), snap(2.0, hull_rh_pct=90.0))
        assert got is NakReason.FAILSAFE_ACTIVE, f"{cmd}: want FAILSAFE_ACTIVE, got {got}"
    clear = ClearCommand()
    assert h.execute(clear, 3.0, est(), snap(3.0, hull_rh_pct=90.0)) is NakReason.FAILSAFE_ACTIVE
    h.step(4.0, est(0.1), snap(4.0))
    assert h.modes.mode is Mode.SURFACE, "want it latched while nobody cleared it"
    assert h.execute(clear, 5.0, est(0.1), snap(5.0)) is None
    assert h.execute(DepthCommand(1.0), 6.0, est(0.1), snap(6.0)) is None


def test_the_operator_may_still_stop_the_motors_under_surface() -> None:
    h = holding()
    h.step(1.0, est(), snap(1.0, link_age_s=700.0))
    assert h.execute(StopCommand(), 2.0, est(), snap(2.0, link_age_s=700.0)) is None
    assert h.step(3.0, est(), snap(3.0, link_age_s=700.0)).mode is Mode.IDLE


def test_a_failsafe_aborts_a_mission() -> None:
    h, _ = helm()
    h.execute(MissionStartCommand(MissionId.SQUARE), 0.0, est(), snap())
    h.step(1.0, est(), snap(1.0, hull_temp_c=70.0))
    sp = h.step(12.0, est(), snap(12.0, hull_temp_c=70.0))
    assert h.mission is None and sp.mode is Mode.SURFACE
    assert "mission aborted by a failsafe" in h.take_notes()


def test_without_depth_it_surfaces_blind_for_a_bounded_time() -> None:
    h = holding(2.0)
    blind = est(2.0, depth_ok=False)
    sp = h.step(1.0, blind, snap(1.0, depth_age_s=0.5))
    assert sp.mode is Mode.HOLD, "want a short gap ridden through on the prediction"
    sp = h.step(1.5, blind, snap(1.5, depth_age_s=1.0))
    assert sp.mode is Mode.BLIND, f"want BLIND once depth_sensor_lost fired, got {sp.mode}"
    end_s = 1.5 + CFG.blind_ascent_s
    assert h.step(end_s - 0.05, blind, snap(end_s - 0.05, depth_age_s=9.0)).mode is Mode.BLIND
    assert h.step(end_s, blind, snap(end_s, depth_age_s=9.0)).mode is Mode.IDLE


def test_the_blind_ascent_is_not_started_again_by_a_later_failsafe() -> None:
    h = holding(2.0)
    blind = est(2.0, depth_ok=False)
    h.step(1.5, blind, snap(1.5, depth_age_s=1.0))
    end_s = 1.5 + CFG.blind_ascent_s
    assert h.step(end_s, blind, snap(end_s, depth_age_s=9.0)).mode is Mode.IDLE
    hot = snap(end_s + 30.0, depth_age_s=9.0, hull_temp_c=70.0)
    for t in (end_s + 30.0, end_s + 50.0):  # over-temperature fires (SURFACE) 10 s on
        assert h.step(t, blind, dataclasses.replace(hot, now_s=t)).mode is Mode.IDLE
    assert h.safety.latched.keys() >= {FailsafeKind.OVER_TEMPERATURE}
    assert h.execute(SurfaceCommand(), end_s + 60.0, blind, snap(end_s + 60.0)) is None
    assert h.step(end_s + 60.0, blind, snap(end_s + 60.0, depth_age_s=9.0)).mode is Mode.IDLE
    # Depth back, then lost again: a new loss, a new ascent.
    h.step(end_s + 70.0, est(1.9), snap(end_s + 70.0))
    h.execute(SurfaceCommand(), end_s + 71.0, est(1.9), snap(end_s + 71.0))
    again = h.step(end_s + 72.0, blind, snap(end_s + 72.0, depth_age_s=1.5))
    assert again.mode is Mode.BLIND


def test_max_depth_ends_direct_throttles_and_refuses_them_until_cleared() -> None:
    h = holding(2.4)
    assert h.execute(MotorsCommand((0.7,) + (0.0,) * 11), 0.1, est(2.4), snap(0.1)) is None
    assert h.step(0.2, est(2.4), snap(0.2, depth_m=2.4)).mode is Mode.DIRECT
    deep = snap(1.0, depth_m=2.8)
    sp = h.step(1.0, est(2.8), deep)
    assert h.safety.action is Action.ASCEND
    assert (sp.mode, sp.depth_m, any(sp.direct_throttles)) == (Mode.HOLD, 2.5, False), sp
    again = h.execute(MotorsCommand((0.7,) + (0.0,) * 11), 1.1, est(2.8), deep)
    assert again is NakReason.FAILSAFE_ACTIVE
    assert h.execute(DepthCommand(2.0), 1.1, est(2.8), deep) is None


def test_every_latched_failsafe_limits_the_commands_not_the_strongest_alone() -> None:
    h = holding(2.6)
    no_imu = est(2.8, heading_ok=False)
    h.step(1.0, no_imu, snap(1.0, depth_m=2.8, imu_age_s=CFG.sensor_lost_s))
    assert h.safety.action is Action.ASCEND  # max_depth, beside imu_lost's NO_HEADING
    refused = h.execute(HeadingCommand(90.0), 1.1, no_imu, snap(1.1, depth_m=2.8, imu_age_s=2.0))
    assert refused is NakReason.FAILSAFE_ACTIVE


def test_depth_back_during_a_blind_ascent_surfaces_with_depth_control() -> None:
    h = holding(2.0)
    h.step(1.0, est(2.0, depth_ok=False), snap(1.0, depth_age_s=1.0))
    sp = h.step(30.0, est(1.2), snap(30.0))
    assert (sp.mode, sp.depth_m) == (Mode.SURFACE, CFG.surface_depth_m)


def test_surface_lets_the_heading_go_at_the_top_for_good() -> None:
    h = holding(1.5)
    assert h.step(1.0, est(1.5), snap(1.0, hull_rh_pct=90.0)).heading_hold
    assert not h.step(2.0, est(0.2), snap(2.0, hull_rh_pct=90.0)).heading_hold, "at the top"
    assert not h.step(3.0, est(0.3), snap(3.0, hull_rh_pct=90.0)).heading_hold, "bounced back"


def test_a_failsafe_surfacing_without_a_valid_heading_leaves_it_free() -> None:
    h = holding()
    no_imu = est(heading_deg=200.0, heading_ok=False)  # a stale heading is not held
    sp = h.step(1.0, no_imu, snap(1.0, hull_rh_pct=90.0))
    assert (sp.mode, sp.heading_hold) == (Mode.SURFACE, False), sp
    assert not h.step(2.0, est(), snap(2.0, hull_rh_pct=90.0)).heading_hold, "lost once: free"


def test_imu_lost_keeps_depth_but_no_heading_or_planar_motion() -> None:
    h = holding(1.5)
    h.execute(AccelCommand(0.01, 0.0), 0.1, est(1.5), snap(0.1))
    no_imu = est(1.5, heading_ok=False)
    sp = h.step(2.0, no_imu, snap(2.0, imu_age_s=1.5))
    assert (sp.mode, sp.depth_m, sp.heading_hold, sp.accel_x_mps2) == (Mode.HOLD, 1.5, False, 0.0)
    assert h.execute(DepthCommand(1.0), 3.0, no_imu, snap(3.0, imu_age_s=2.5)) is None
    refused = h.execute(AccelCommand(0.01, 0.0), 3.0, no_imu, snap(3.0, imu_age_s=2.5))
    assert refused is NakReason.FAILSAFE_ACTIVE


def test_endurance_hard_limit_stops_the_motors_for_good() -> None:
    h = holding()
    sp = h.step(3600.0, est(), snap(3600.0, armed_s=3600.0))
    assert sp.mode is Mode.IDLE
    assert h.execute(SurfaceCommand(), 3601.0, est(), snap(3601.0)) is NakReason.FAILSAFE_ACTIVE
    assert h.step(3602.0, est(), snap(3602.0)).mode is Mode.IDLE


def test_an_unclean_restart_fired_by_the_caller_surfaces() -> None:
    h, _ = helm()
    h.fire(FailsafeKind.UNCLEAN_RESTART, Action.SURFACE, "restarted at 1.80 m", 0.0)
    sp = h.step(0.05, est(1.8), snap(0.05))
    assert sp.mode is Mode.SURFACE and [f.kind for f in h.firings] == [FailsafeKind.UNCLEAN_RESTART]


def test_motor_state_declares_failed_motors_in_any_mode_and_under_a_failsafe() -> None:
    h, _ = helm()
    failed = MotorStateCommand(5, MotorStateKind.FAILED)
    assert h.execute(failed, 0.0, est(), snap()) is None, "IDLE at the surface: accepted"
    assert h.failed_motors == {5} and h.take_notes() == [
        "M5 declared failed: left out of the allocation"
    ]
    assert h.execute(failed, 0.1, est(), snap()) is None and h.take_notes() == [], "no change"
    h.step(1.0, est(), snap(1.0, hull_rh_pct=90.0))  # a leak: SURFACE has the helm
    assert h.safety.action is Action.SURFACE
    assert h.execute(MotorStateCommand(7, MotorStateKind.FAILED), 1.1, est(), snap(1.1)) is None
    assert h.execute(MotorStateCommand(5, MotorStateKind.OK), 1.2, est(), snap(1.2)) is None
    assert h.failed_motors == {7}
    bad = MotorStateCommand(13, MotorStateKind.FAILED)
    assert h.execute(bad, 1.3, est(), snap(1.3)) is NakReason.OUT_OF_RANGE
    assert h.execute(MotorStateCommand(2.5, MotorStateKind.OK), 1.4, est(), snap(1.4)) is (
        NakReason.BAD_VALUE
    )
    assert h.failed_motors == {7}


def camera_helm(refuse: NakReason | None = None) -> tuple[Helm, list[CameraAction]]:
    asked: list[CameraAction] = []

    def camera(action: CameraAction) -> NakReason | None:
        asked.append(action)
        return refuse

    return Helm(LIMITS, CFG, zero_depth=lambda: True, camera=camera), asked


def test_camera_commands_go_to_the_camera_with_its_answer() -> None:
    h, asked = camera_helm(NakReason.DISK_FULL)
    assert h.execute(CameraCommand(CameraAction.RECORD), 0.0, est(), snap()) is NakReason.DISK_FULL
    assert asked == [CameraAction.RECORD] and h.modes.mode is Mode.IDLE


def test_descend_scan_records_the_descent_and_the_turn_with_a_still_every_45_deg() -> None:
    h, asked = camera_helm()
    h.execute(MissionStartCommand(MissionId.DESCEND_SCAN), 0.0, est(), snap())
    assert asked == [CameraAction.RECORD]
    t, depth = 0.0, 1.0
    while h.modes.turn_remaining_deg == 0.0:  # descending: the depth stops changing at 2.0 m
        t += 0.05
        depth = min(2.0, depth + 0.002)
        h.step(t, est(depth), snap(t))
        assert t < 200.0, "want contact declared"
    assert asked == [CameraAction.RECORD, CameraAction.STILL]
    heading = 30.0
    while h.mission is not None:
        t += 0.05
        heading += 0.3  # 6 deg/s clockwise
        h.step(t, est(depth, heading % 360.0), snap(t))
        assert t < 400.0, "want the mission to end with the turn"
    assert asked == [CameraAction.RECORD] + [CameraAction.STILL] * 8 + [CameraAction.STOP]
    assert heading - 30.0 == pytest.approx(355.0, abs=0.5), "stopped at the end of the turn"


def test_descend_scan_ended_early_stops_its_recording() -> None:
    for ender in (MissionAbortCommand(), DepthCommand(1.5)):
        h, asked = camera_helm()
        h.execute(MissionStartCommand(MissionId.DESCEND_SCAN), 0.0, est(), snap())
        h.step(0.05, est(), snap(0.05))
        assert h.execute(ender, 1.0, est(), snap(1.0)) is None
        assert asked == [CameraAction.RECORD, CameraAction.STOP], (ender, asked)
    h, asked = camera_helm()
    h.execute(MissionStartCommand(MissionId.DESCEND_SCAN), 0.0, est(), snap())
    h.fire(FailsafeKind.LEAK, Action.SURFACE, "test", 1.0)
    h.step(1.0, est(), snap(1.0))
    assert asked == [CameraAction.RECORD, CameraAction.STOP] and h.mission is None


def test_a_refused_mission_camera_is_noted_and_the_mission_flies_on() -> None:
    h, _ = camera_helm(NakReason.UNSUPPORTED)
    assert h.execute(MissionStartCommand(MissionId.DESCEND_SCAN), 0.0, est(), snap()) is None
    assert h.take_notes() == ["mission: camera record refused (UNSUPPORTED)"]
    assert h.mission is not None
