"""Failsafes and pre-arm checks: pure rules from a snapshot of the robot's state to actions.

Each tick the daemon hands `Safety.update` a `Snapshot` (estimate validity and ages, the hull's
temperature and humidity, link contact age, part health, time since leaving IDLE). Each rule that
fires is latched with its cause and values; it stays latched until its cause is gone AND the
operator sends an authenticated CLEAR (`Safety.clear`). The strongest action of the latched
failsafes is what the helm enforces. State kept between ticks is only what a rule needs to
remember (the humidity baseline and slope window, how long the hull has been hot).

| kind                | trigger (config key, default)                                 | action     |
|---------------------|---------------------------------------------------------------|------------|
| leak                | RH >= baseline + leak_rh_rise_pct (10), or >= max_hull_rh_pct | SURFACE    |
|                     | (85), or rising >= leak_rh_rate_pct_per_min (1) over          |            |
|                     | leak_rh_rate_window_s (120)                                   |            |
| over_temperature    | hull >= max_hull_temp_c (60) for over_temp_s (10)             | SURFACE    |
| max_depth           | deeper than max_depth_m + max_depth_margin_m (2.5 + 0.2)      | ASCEND     |
| link_loss           | no NEW authenticated frame for link_loss_s (600)              | SURFACE    |
| endurance           | endurance_s (3000) s since leaving IDLE; at endurance_hard_s  | SURFACE;   |
|                     | (3600)                                                        | MOTORS_OFF |
| depth_sensor_lost   | no valid depth sample for sensor_lost_s (1)                   | SURFACE    |
| imu_lost            | no valid IMU sample for sensor_lost_s (1)                     | NO_HEADING |
| motor_hat_lost      | a motor HAT stops answering and re-initialising fails (for 1  | SURFACE    |
|                     | s, or half of the last 10 s: daemon.HAT_FLAP_WINDOW_S); with  |            |
|                     | hat_lost_action: continue and the other motors still holding  | (NONE)     |
|                     | depth and heading, reported only (its motors are left out)    |            |
| loop_stall          | no control tick for loop_stall_s (1): the watchdog thread     | SURFACE    |
|                     | stopped the motors; once the loop runs again it surfaces      |            |
| unclean_restart     | restarted under water (> 0.3 m) after an unclean exit, or     | SURFACE    |
|                     | with no estimate sensor_lost_s (1) after such a start (a part |            |
|                     | dead: the depth is unknown, the robot may be deep)            |            |
| hull_sensor_lost    | no valid hull reading for ENV_MAX_AGE_S (10) while out of     | SURFACE    |
|                     | IDLE or under water (> 0.3 m): leak and over_temperature are  |            |
|                     | blind without it (a frozen SHT31 counts: its readings are     |            |
|                     | refused)                                                      |            |
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import IntEnum

from zodiaq_fw.config import SafetyConfig
from zodiaq_fw.link.commands import NakReason


class FailsafeKind(IntEnum):
    """Bit numbers in the status reply's failsafe mask (link/frames.py Status.failsafes)."""

    LEAK = 0
    OVER_TEMPERATURE = 1
    MAX_DEPTH = 2
    LINK_LOSS = 3
    ENDURANCE = 4
    DEPTH_SENSOR_LOST = 5
    IMU_LOST = 6
    MOTOR_HAT_LOST = 7
    LOOP_STALL = 8
    UNCLEAN_RESTART = 9
    HULL_SENSOR_LOST = 10

    @property
    def label(self) -> str:
        """The name used in logs, the summary and the console (e.g. "depth_sensor_lost")."""
        return self.name.lower()


class Action(IntEnum):
    """What a failsafe makes the robot do; a larger value is a stronger action."""

    NONE = 0
    NO_HEADING = 1  # keep depth; heading control and planar motion stop
    ASCEND = 2  # depth setpoint no deeper than max_depth_m
    SURFACE = 3  # rise at <= the depth speed limit to surface_depth_m, hold it with depth only
    MOTORS_OFF = 4


# Fresh enough for a pre-arm check: a sample older than this is not "fresh" (s).
PREARM_SAMPLE_AGE_S = 1.0
# Deeper than this is under water (m): a restart with the dive marker present surfaces, and a
# lost hull sensor fires even in IDLE.
UNDER_WATER_M = 0.3
# A hull reading older than this is stale (s): the leak and over-temperature rules do not use it,
# and out of IDLE the hull sensor counts as lost. Five of the SHT31's 0.5 Hz readings: a short
# fault is ridden through, and a leak (at most a few %RH/min) is not missed for long.
ENV_MAX_AGE_S = 10.0
# Hull humidity samples averaged for the leak baseline.
BASELINE_SAMPLES = 5


@dataclass(frozen=True)
class Snapshot:
    """The robot's state as the safety rules see it, at now_s (loop time, s).

    Ages are seconds since the last VALID sample (inf: never). depth_m is the estimate (None when
    no valid depth has ever been seen). hull_* are None once older than ENV_MAX_AGE_S. link_age_s
    is None when no link is configured. armed_s is the time since leaving IDLE (None while IDLE).
    """

    now_s: float
    depth_m: float | None
    depth_age_s: float
    imu_age_s: float
    hull_temp_c: float | None
    hull_rh_pct: float | None
    link_age_s: float | None
    armed_s: float | None
    hats_lost: tuple[int, ...] = ()  # addresses of motor HATs lost for good
    hats_lost_holdable: bool = False  # the other motors still hold depth and heading
    loop_stalled: bool = False  # the watchdog thread stopped the motors
    mag_calibrated: bool = True  # the heading source is calibrated (pre-arm only)
    zero_age_s: float | None = 0.0  # age of the depth zero (s); None: no zero
    link_key_loaded: bool = True
    env_sample_new: bool = False  # hull_* come from a sample not seen before
    hull_age_s: float = 0.0  # since the last valid hull reading (s; inf: never)


@dataclass(frozen=True)
class Firing:
    """One failsafe firing (or escalating): for the event log and the summary."""

    kind: FailsafeKind
    action: Action
    cause: str  # one line with the values that made it fire


@dataclass
class _Latched:
    action: Action
    cause: str
    since_s: float


@dataclass
class Safety:
    """The latched failsafes and what the rules remember between ticks."""

    cfg: SafetyConfig
    latched: dict[FailsafeKind, _Latched] = field(default_factory=dict)
    _rh_baseline: list[float] = field(default_factory=list)
    _rh_window: deque[tuple[float, float]] = field(default_factory=deque)
    _rh_slope: float | None = None  # _rate_per_min of the window, kept as it changes
    _hot_since_s: float | None = None

    @property
    def action(self) -> Action:
        """The strongest latched action."""
        if not self.latched:  # the usual case, asked several times a tick: no generator then
            return Action.NONE
        return max(f.action for f in self.latched.values())

    @property
    def mask(self) -> int:
        """Latched kinds as a bitmask (bit = FailsafeKind value)."""
        mask = 0
        for kind in self.latched:
            mask |= 1 << kind
        return mask

    def update(self, snap: Snapshot) -> list[Firing]:
        """Run every rule on snap; latch what fires. Returns the new (or escalated) firings."""
        fired: list[Firing] = []
        for kind, action, cause in self._causes(snap, track=True):
            held = self.latched.get(kind)
            if held is None or action > held.action:
                self.latched[kind] = _Latched(action, cause, snap.now_s)
                fired.append(Firing(kind, action, cause))
        return fired

    def fire(self, kind: FailsafeKind, action: Action, cause: str, now_s: float) -> Firing | None:
        """Latch a failsafe decided outside the rules (an unclean restart)."""
        held = self.latched.get(kind)
        if held is not None and held.action >= action:
            return None
        self.latched[kind] = _Latched(action, cause, now_s)
        return Firing(kind, action, cause)

    def clear(self, snap: Snapshot) -> tuple[list[FailsafeKind], list[FailsafeKind]]:
        """The operator's CLEAR: unlatch kinds whose cause is gone. Returns (cleared, kept)."""
        active = {kind for kind, _, _ in self._causes(snap, track=False)}
        cleared = [k for k in self.latched if k not in active]
        for kind in cleared:
            del self.latched[kind]
        return cleared, [k for k in self.latched]

    # -- rules -------------------------------------------------------------------------------
    def _causes(self, s: Snapshot, track: bool) -> list[tuple[FailsafeKind, Action, str]]:
        """Every rule whose cause holds now. track: also advance the rules' memory."""
        c = self.cfg
        out: list[tuple[FailsafeKind, Action, str]] = []
        leak = self._leak(s, track)
        if leak:
            out.append((FailsafeKind.LEAK, Action.SURFACE, leak))
        hot = self._over_temperature(s, track)
        if hot:
            out.append((FailsafeKind.OVER_TEMPERATURE, Action.SURFACE, hot))
        limit_m = c.max_depth_m + c.max_depth_margin_m
        if s.depth_m is not None and s.depth_age_s < c.sensor_lost_s and s.depth_m > limit_m:
            out.append(
                (
                    FailsafeKind.MAX_DEPTH,
                    Action.ASCEND,
                    f"depth {s.depth_m:.2f} m > {limit_m:.2f} m (max_depth_m + margin)",
                )
            )
        if s.link_age_s is not None and s.link_age_s >= c.link_loss_s:
            out.append(
                (
                    FailsafeKind.LINK_LOSS,
                    Action.SURFACE,
                    f"no new authenticated frame for {s.link_age_s:.0f} s",
                )
            )
        if s.armed_s is not None and s.armed_s >= c.endurance_hard_s:
            out.append(
                (
                    FailsafeKind.ENDURANCE,
                    Action.MOTORS_OFF,
                    f"{s.armed_s:.0f} s since leaving IDLE >= the hard limit "
                    f"{c.endurance_hard_s:.0f} s",
                )
            )
        elif s.armed_s is not None and s.armed_s >= c.endurance_s:
            out.append(
                (
                    FailsafeKind.ENDURANCE,
                    Action.SURFACE,
                    f"{s.armed_s:.0f} s since leaving IDLE >= {c.endurance_s:.0f} s",
                )
            )
        if s.depth_age_s >= c.sensor_lost_s:
            out.append(
                (
                    FailsafeKind.DEPTH_SENSOR_LOST,
                    Action.SURFACE,
                    f"no valid depth sample for {_age(s.depth_age_s)}",
                )
            )
        if s.imu_age_s >= c.sensor_lost_s:
            out.append(
                (
                    FailsafeKind.IMU_LOST,
                    Action.NO_HEADING,
                    f"no valid IMU sample for {_age(s.imu_age_s)}",
                )
            )
        if s.hull_age_s > ENV_MAX_AGE_S and (
            s.armed_s is not None or (s.depth_m is not None and s.depth_m > UNDER_WATER_M)
        ):
            # The only leak detector: without it a leak would go unseen until the electronics
            # drown, so it surfaces as a leak does. In IDLE at the surface pre-arm refuses a dive.
            out.append(
                (
                    FailsafeKind.HULL_SENSOR_LOST,
                    Action.SURFACE,
                    f"no valid hull reading for {_age(s.hull_age_s)}: a leak or over-temperature "
                    "would not be seen",
                )
            )
        if s.hats_lost:
            hats = ", ".join(f"{a:#04x}" for a in s.hats_lost)
            cause = f"motor HAT {hats} failed its checks (no answer, or its writes do not take)"
            if c.hat_lost_action == "continue" and s.hats_lost_holdable:
                # Reported (latched, in the mask) but flown on: its motors are left out.
                out.append((FailsafeKind.MOTOR_HAT_LOST, Action.NONE, f"{cause}; continuing"))
            else:
                out.append((FailsafeKind.MOTOR_HAT_LOST, Action.SURFACE, cause))
        if s.loop_stalled:
            out.append(
                (
                    FailsafeKind.LOOP_STALL,
                    Action.SURFACE,
                    f"no control tick for >= {c.loop_stall_s:.1f} s: the watchdog thread "
                    "stopped the motors",
                )
            )
        return out

    def _leak(self, s: Snapshot, track: bool) -> str:
        c = self.cfg
        rh = s.hull_rh_pct
        if rh is None or not math.isfinite(rh):
            return ""
        if track and s.env_sample_new:
            if len(self._rh_baseline) < BASELINE_SAMPLES:
                self._rh_baseline.append(rh)
            self._rh_window.append((s.now_s, rh))
            while self._rh_window and s.now_s - self._rh_window[0][0] > c.leak_rh_rate_window_s:
                self._rh_window.popleft()
            # The fit changes only with the window (a new sample): not refitted every tick.
            self._rh_slope = _rate_per_min(self._rh_window, c.leak_rh_rate_window_s)
        if rh >= c.max_hull_rh_pct:
            return f"hull humidity {rh:.1f} %RH >= {c.max_hull_rh_pct:.1f} %RH"
        if len(self._rh_baseline) >= BASELINE_SAMPLES:
            baseline = sum(self._rh_baseline) / len(self._rh_baseline)
            if rh >= baseline + c.leak_rh_rise_pct:
                return (
                    f"hull humidity {rh:.1f} %RH is {rh - baseline:.1f} %RH above the start-up "
                    f"baseline {baseline:.1f} %RH"
                )
        slope = self._rh_slope
        if slope is not None and slope >= c.leak_rh_rate_pct_per_min:
            return (
                f"hull humidity rising {slope:.2f} %RH/min over {c.leak_rh_rate_window_s:.0f} s "
                f"(now {rh:.1f} %RH)"
            )
        return ""

    def _over_temperature(self, s: Snapshot, track: bool) -> str:
        c = self.cfg
        temp = s.hull_temp_c
        hot = temp is not None and math.isfinite(temp) and temp >= c.max_hull_temp_c
        if track:
            if not hot:
                self._hot_since_s = None
            elif self._hot_since_s is None:
                self._hot_since_s = s.now_s
        if not hot or self._hot_since_s is None:
            return ""
        hot_s = s.now_s - self._hot_since_s
        if hot_s < c.over_temp_s:
            return ""
        return f"hull {temp:.1f} C >= {c.max_hull_temp_c:.1f} C for {hot_s:.0f} s"


def unclean_restart(depth_m: float | None, waited_s: float, wait_s: float) -> str | None:
    """A start after an unclean exit (the dive marker present): why it surfaces, "" if it need
    not, None while it cannot tell yet.

    depth_m: the estimate, None until there is one; waited_s: since the first control tick. With
    no estimate after wait_s (a part dead, or set up again and again) the depth is unknown, and
    the robot was diving when the last process died: it surfaces, blind if need be.
    """
    if depth_m is not None:
        if depth_m <= UNDER_WATER_M:
            return ""
        return f"restarted at {depth_m:.2f} m after an unclean exit (dive marker present)"
    if waited_s < wait_s:
        return None
    return (
        f"restarted after an unclean exit (dive marker present), no depth and heading "
        f"{waited_s:.1f} s later: the depth is unknown"
    )


def _age(age_s: float) -> str:
    return "ever" if math.isinf(age_s) else f"{age_s:.1f} s"


def _rate_per_min(window: deque[tuple[float, float]], span_s: float) -> float | None:
    """Least-squares slope of (t_s, value) in units per minute, once the window spans span_s."""
    if len(window) < 3 or window[-1][0] - window[0][0] < 0.95 * span_s:
        return None
    n = len(window)
    mean_t = sum(t for t, _ in window) / n
    mean_v = sum(v for _, v in window) / n
    var_t = sum((t - mean_t) ** 2 for t, _ in window)
    if var_t <= 0.0:
        return None
    cov = sum((t - mean_t) * (v - mean_v) for t, v in window)
    return 60.0 * cov / var_t


def prearm(s: Snapshot, cfg: SafetyConfig) -> NakReason | None:
    """Why the robot may not leave IDLE now (the first failed check), or None.

    Checks, in order: depth zero known and young enough, fresh valid depth, fresh valid IMU with
    a calibrated heading source, no leak or hull temperature out of range (the latched failsafes
    say that), every motor HAT answering, the link key loaded.
    """
    if s.zero_age_s is None or s.zero_age_s > cfg.zero_max_age_s:
        return NakReason.PREARM_DEPTH_ZERO
    if s.depth_age_s > PREARM_SAMPLE_AGE_S or s.depth_m is None:
        return NakReason.PREARM_DEPTH
    if s.imu_age_s > PREARM_SAMPLE_AGE_S or not s.mag_calibrated:
        return NakReason.PREARM_IMU
    temp, rh = s.hull_temp_c, s.hull_rh_pct
    if temp is None or rh is None or temp >= cfg.max_hull_temp_c or rh >= cfg.max_hull_rh_pct:
        return NakReason.PREARM_HULL
    if s.hats_lost:
        return NakReason.PREARM_MOTORS
    if not s.link_key_loaded:
        return NakReason.PREARM_LINK
    return None
