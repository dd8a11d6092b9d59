"""Mode machine: operator commands -> setpoints; refused commands change nothing."""

import copy
import math

import pytest

from zodiaq_fw.control.attitude import wrap_deg
from zodiaq_fw.control.modes import (
    TURN_LEAD_DEG,
    Mode,
    ModeManager,
    MotionCommand,
)
from zodiaq_fw.link.commands import (
    AccelCommand,
    CommandLimits,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MotorsCommand,
    NakReason,
    RotateCommand,
    StopCommand,
    SurfaceCommand,
)

# config/zodiaq.yaml safety.max_depth_m and motors.cap; rotations up to +-720 deg by default.
LIMITS = CommandLimits(max_depth_m=2.5, cap=0.8, max_accel_mps2=0.1)
ZEROS = (0.0,) * 12


def _holding(depth_m: float = 1.2, heading_deg: float = 40.0) -> ModeManager:
    modes = ModeManager(LIMITS)
    assert modes.apply(HoldCommand(), 0.0, depth_m, heading_deg) is None
    return modes


def _follow(
    modes: ModeManager, heading_deg: float, step_deg: float, ticks: int, t0_s: float
) -> tuple[list[tuple[float, float]], float, float]:
    """Robot turning towards the setpoint by at most step_deg per 0.05 s tick.

    Returns ((heading seen, setpoint) per tick, final heading, total turned in degrees).
    """
    turned_deg = 0.0
    trace = []
    for i in range(ticks):
        sp = modes.setpoints(t0_s + 0.05 * i, heading_deg)
        trace.append((heading_deg, sp.heading_deg))
        error = wrap_deg(sp.heading_deg - heading_deg)
        move = math.copysign(min(abs(error), step_deg), error)
        heading_deg = (heading_deg + move) % 360.0
        turned_deg += move
    return trace, heading_deg, turned_deg


def test_starts_idle_with_motors_off() -> None:
    sp = ModeManager(LIMITS).setpoints(0.0, 123.0)
    assert sp.mode is Mode.IDLE, f"want IDLE, got {sp.mode}"
    assert sp.direct_throttles == ZEROS, f"want zero throttles, got {sp.direct_throttles}"


def test_hold_takes_current_depth_heading_and_sets_the_mission_frame() -> None:
    modes = ModeManager(LIMITS)
    assert modes.apply(HoldCommand(), 10.0, 1.37, 370.0) is None
    sp = modes.setpoints(10.0, 10.0)
    got = (sp.mode, sp.depth_m, sp.heading_deg, sp.mission_heading_deg)
    assert got == (Mode.HOLD, 1.37, 10.0, 10.0), f"want (HOLD, 1.37, 10, 10), got {got}"
    assert (sp.accel_x_mps2, sp.accel_y_mps2) == (0.0, 0.0)


def test_second_hold_keeps_the_mission_frame() -> None:
    modes = _holding(1.0, 40.0)
    modes.apply(HoldCommand(), 5.0, 1.5, 100.0)
    sp = modes.setpoints(5.0, 100.0)
    got = (sp.depth_m, sp.heading_deg, sp.mission_heading_deg)
    assert got == (1.5, 100.0, 40.0), (
        f"want new setpoints in the first frame (1.5, 100, 40), got {got}"
    )


def test_hold_from_direct_resets_the_mission_frame() -> None:
    modes = _holding(1.0, 40.0)
    modes.apply(MotorsCommand.of({6: 0.5}), 1.0, 1.0, 40.0)
    modes.apply(HoldCommand(), 2.0, 0.8, 200.0)
    sp = modes.setpoints(2.0, 200.0)
    assert sp.mission_heading_deg == 200.0, f"want frame at 200, got {sp.mission_heading_deg}"
    assert sp.direct_throttles == ZEROS, (
        f"want no direct throttles in HOLD, got {sp.direct_throttles}"
    )


def test_set_depth_and_heading() -> None:
    modes = _holding(1.0, 40.0)
    assert modes.apply(DepthCommand(2.5), 1.0, 1.0, 40.0) is None
    assert modes.apply(HeadingCommand(-90.0), 1.0, 1.0, 40.0) is None
    sp = modes.setpoints(1.0, 40.0)
    assert (sp.depth_m, sp.heading_deg) == (2.5, 270.0), f"want (2.5, 270), got {sp}"


BAD, RANGE = NakReason.BAD_VALUE, NakReason.OUT_OF_RANGE


@pytest.mark.parametrize(
    ("cmd", "want"),
    [
        (DepthCommand(2.6), RANGE),
        (DepthCommand(-0.1), RANGE),
        (DepthCommand(math.nan), BAD),
        (DepthCommand(math.inf), BAD),
        (HeadingCommand(math.nan), BAD),
        (RotateCommand(math.inf), BAD),
        (RotateCommand(720.1), RANGE),
        (AccelCommand(math.nan, 0.0), BAD),
        (AccelCommand(0.08, 0.08), RANGE),
        (AccelCommand(0.01, 0.0, duration_s=0.0), RANGE),
        (AccelCommand(0.01, 0.0, duration_s=math.nan), BAD),
        (MotorsCommand.of({1: 0.81}), RANGE),
        (MotorsCommand.of({2: -0.9}), RANGE),
        (MotorsCommand.of({3: math.nan}), BAD),
        (MotorsCommand((0.1,) * 13), BAD),  # a 13th motor
        (MotorsCommand((0.1,) * 11), BAD),
    ],
    ids=repr,
)
def test_refused_command_changes_nothing(cmd: MotionCommand, want: NakReason) -> None:
    modes = _holding(1.0, 40.0)
    modes.apply(AccelCommand(0.01, -0.02, duration_s=30.0), 1.0, 1.0, 40.0)
    modes.apply(RotateCommand(400.0), 1.0, 1.0, 40.0)
    before = copy.deepcopy(vars(modes))
    reason = modes.apply(cmd, 2.0, 2.0, 300.0)
    assert reason is want, f"{cmd}: want refusal {want!r}, got {reason!r}"
    assert vars(modes) == before, (
        f"{cmd}: want state unchanged\nbefore {before}\nafter  {vars(modes)}"
    )


@pytest.mark.parametrize(
    "cmd", [DepthCommand(9.0), MotorsCommand((0.1,) * 13), MotorsCommand.of({1: 0.95})], ids=repr
)
def test_refused_command_from_idle_stays_idle(cmd: MotionCommand) -> None:
    modes = ModeManager(LIMITS)
    before = copy.deepcopy(vars(modes))
    assert modes.apply(cmd, 0.0, 1.0, 10.0) is not None, f"{cmd}: want refused"
    assert vars(modes) == before, f"{cmd}: want state unchanged, got {vars(modes)}"


@pytest.mark.parametrize("motor", [0, 13])
def test_motor_number_outside_1_to_12_cannot_be_built(motor: int) -> None:
    with pytest.raises(ValueError, match=str(motor)):
        MotorsCommand.of({motor: 0.1})


def test_throttle_at_the_cap_is_accepted() -> None:
    modes = ModeManager(LIMITS)
    assert modes.apply(MotorsCommand.of({1: 0.8, 2: -0.8}), 0.0, 0.0, 0.0) is None


def test_accel_with_duration_expires() -> None:
    modes = _holding()
    assert modes.apply(AccelCommand(0.01, -0.02, duration_s=5.0), 100.0, 1.2, 40.0) is None
    sp = modes.setpoints(104.95, 40.0)
    assert (sp.accel_x_mps2, sp.accel_y_mps2) == (0.01, -0.02), f"want accel still on, got {sp}"
    sp = modes.setpoints(105.0, 40.0)
    assert (sp.accel_x_mps2, sp.accel_y_mps2) == (0.0, 0.0), f"want expired at 105 s, got {sp}"
    assert sp.mode is Mode.HOLD, f"want HOLD kept, got {sp.mode}"


@pytest.mark.parametrize("turn_deg", [720.0, -720.0, 450.0])
def test_long_rotation_follows_the_heading_and_stops(turn_deg: float) -> None:
    start = 30.0
    modes = _holding(1.0, start)
    assert modes.apply(RotateCommand(turn_deg), 0.0, 1.0, start) is None
    trace, final_heading, turned = _follow(modes, start, step_deg=3.0, ticks=600, t0_s=0.0)
    for heading, sp_heading in trace:
        lead = wrap_deg(sp_heading - heading)
        assert lead * turn_deg >= 0.0, f"want the setpoint ahead in the turn direction, got {lead}"
        assert abs(lead) <= TURN_LEAD_DEG + 1e-9, f"want lead <= {TURN_LEAD_DEG}, got {lead}"
    assert turned == pytest.approx(turn_deg, abs=1e-6), f"want turned {turn_deg} deg, got {turned}"
    want_sp = (start + turn_deg) % 360.0
    final_sp = trace[-1][1]
    assert final_sp == pytest.approx(want_sp), f"want final setpoint {want_sp}, got {final_sp}"
    assert final_heading == pytest.approx(want_sp), f"want heading {want_sp}, got {final_heading}"
    assert modes.turn_remaining_deg == 0.0, f"want the turn done, got {modes.turn_remaining_deg}"


def test_rotation_progress_survives_a_slow_robot() -> None:
    """Progress counts only what the robot turned: a stalled robot keeps the turn pending."""
    modes = _holding(1.0, 0.0)
    modes.apply(RotateCommand(720.0), 0.0, 1.0, 0.0)
    for i in range(100):
        sp = modes.setpoints(0.05 * i, 0.0)  # stuck at 0
    assert sp.heading_deg == pytest.approx(TURN_LEAD_DEG), f"want lead 60, got {sp.heading_deg}"
    _, _, turned = _follow(modes, 0.0, step_deg=2.0, ticks=800, t0_s=5.0)
    assert turned == pytest.approx(720.0), f"want 720 deg turned, got {turned}"


def test_set_heading_cancels_a_rotation() -> None:
    modes = _holding(1.0, 0.0)
    modes.apply(RotateCommand(720.0), 0.0, 1.0, 0.0)
    modes.apply(HeadingCommand(90.0), 1.0, 1.0, 20.0)
    sp = modes.setpoints(2.0, 45.0)
    assert sp.heading_deg == 90.0, f"want 90 after SetHeading, got {sp.heading_deg}"


def test_hold_cancels_a_rotation() -> None:
    modes = _holding(1.0, 0.0)
    modes.apply(RotateCommand(720.0), 0.0, 1.0, 0.0)
    modes.setpoints(1.0, 20.0)
    modes.apply(HoldCommand(), 2.0, 1.0, 30.0)
    sp = modes.setpoints(3.0, 30.0)
    assert sp.heading_deg == 30.0, f"want the held heading 30, got {sp.heading_deg}"


def test_stop_goes_idle_and_clears_motion() -> None:
    modes = _holding()
    modes.apply(AccelCommand(0.02, 0.0), 0.0, 1.2, 40.0)
    modes.apply(RotateCommand(300.0), 0.0, 1.2, 40.0)
    assert modes.apply(StopCommand(), 1.0, 1.2, 40.0) is None
    sp = modes.setpoints(1.0, 40.0)
    assert sp.mode is Mode.IDLE, f"want IDLE, got {sp.mode}"
    assert (sp.accel_x_mps2, sp.accel_y_mps2) == (0.0, 0.0), f"want no accel, got {sp}"
    assert modes.turn_remaining_deg == 0.0, f"want no turn pending, got {modes.turn_remaining_deg}"


@pytest.mark.parametrize("from_hold", [False, True])
def test_surface(from_hold: bool) -> None:
    modes = ModeManager(LIMITS, surface_depth_m=0.1)
    if from_hold:
        modes = _holding(1.5, 123.0)
        modes.apply(AccelCommand(0.02, 0.0), 0.0, 1.5, 123.0)
    assert modes.apply(SurfaceCommand(), 1.0, 1.5, 123.0) is None
    sp = modes.setpoints(1.0, 123.0)
    assert sp.mode is Mode.SURFACE, f"want SURFACE, got {sp.mode}"
    # The cascade's speed limit makes the rise; the setpoint is the depth held at the top.
    assert sp.depth_m == 0.1, f"want the surface depth 0.1 m, got {sp.depth_m}"
    assert sp.heading_hold and sp.heading_deg == 123.0, f"want 123 deg held on the way up: {sp}"
    assert (sp.accel_x_mps2, sp.accel_y_mps2) == (0.0, 0.0), f"want no planar accel, got {sp}"
    # Already surfacing, a second SURFACE keeps the heading it began with.
    assert modes.apply(SurfaceCommand(), 2.0, 1.4, 100.0) is None
    assert modes.setpoints(2.0, 100.0).heading_deg == 123.0


def test_surface_without_a_heading_leaves_it_free() -> None:
    modes = _holding(1.5, 123.0)
    assert modes.apply(SurfaceCommand(), 1.0, 1.5, math.nan) is None
    sp = modes.setpoints(1.0, None)
    assert (sp.mode, sp.heading_hold) == (Mode.SURFACE, False), sp
    # Surfacing with a heading that is lost on the way: free from then on, even once it is back.
    modes = _holding(1.5, 123.0)
    modes.apply(SurfaceCommand(), 1.0, 1.5, 123.0)
    modes.drop_heading()
    assert not modes.setpoints(2.0, 150.0).heading_hold, "want the stale heading not held"


def test_hold_after_surface_holds_where_the_robot_is() -> None:
    modes = _holding(1.5, 123.0)
    modes.apply(SurfaceCommand(), 1.0, 1.5, 123.0)
    assert modes.apply(HeadingCommand(90.0), 5.0, 0.8, 120.0) is None
    sp = modes.setpoints(5.0, 120.0)
    assert (sp.mode, sp.depth_m, sp.heading_deg) == (Mode.HOLD, 0.8, 90.0), sp


def test_accel_without_duration_ends_after_max_accel_s() -> None:
    modes = ModeManager(LIMITS, max_accel_s=120.0)
    modes.apply(HoldCommand(), 0.0, 1.0, 0.0)
    modes.apply(AccelCommand(0.02, 0.0), 10.0, 1.0, 0.0)
    assert modes.setpoints(129.9, 0.0).accel_x_mps2 == 0.02
    sp = modes.setpoints(130.0, 0.0)
    assert (sp.accel_x_mps2, sp.mode) == (0.0, Mode.HOLD), sp
    assert "max_accel_s" in modes.note


def test_direct_ends_after_max_direct_s_unless_renewed() -> None:
    modes = ModeManager(LIMITS, max_direct_s=120.0)
    modes.apply(MotorsCommand.of({6: 0.5}), 0.0, math.nan, math.nan)
    modes.apply(MotorsCommand.of({6: 0.5}), 100.0, math.nan, math.nan)  # renewed
    assert modes.setpoints(219.9, None).mode is Mode.DIRECT
    sp = modes.setpoints(220.0, None)
    assert (sp.mode, sp.direct_throttles) == (Mode.IDLE, ZEROS), sp


def test_no_depth_setpoint_is_deeper_than_the_limit() -> None:
    modes = _holding(3.0, 10.0)  # started below max_depth_m (2.5 m)
    assert modes.setpoints(1.0, 10.0).depth_m == 2.5


def test_depth_needs_no_heading() -> None:
    modes = _holding(1.0, 10.0)
    assert modes.apply(DepthCommand(1.5), 1.0, 1.0, math.nan) is None
    assert modes.apply(HeadingCommand(20.0), 1.0, 1.0, math.nan) is NakReason.BUSY
    sp = modes.setpoints(1.0, None)
    assert (sp.depth_m, sp.heading_deg) == (1.5, 10.0), sp


def test_motors_direct() -> None:
    modes = _holding()
    gait = {6: 0.5, 8: 0.5, 10: -0.5, 12: -0.8}  # the paper's crawling gait
    assert modes.apply(MotorsCommand.of(gait), 0.0, 1.2, 40.0) is None
    sp = modes.setpoints(0.0, 40.0)
    want = tuple(gait.get(i, 0.0) for i in range(1, 13))
    assert sp.mode is Mode.DIRECT, f"want DIRECT, got {sp.mode}"
    assert sp.direct_throttles == want, f"want {want}, got {sp.direct_throttles}"
    modes.apply(MotorsCommand.of({1: 0.2}), 1.0, 1.2, 40.0)
    sp = modes.setpoints(1.0, 40.0)
    want = (0.2,) + (0.0,) * 11
    assert sp.direct_throttles == want, f"want only M1, got {sp.direct_throttles}"
