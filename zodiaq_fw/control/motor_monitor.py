"""Online monitor for failed motors: a motor that does nothing while driven, found in flight.

Physics (docs/model.md sections 3, 5). Planar motion is open loop (no position sensor), so only
heave and yaw tell the motors' effect: the depth filter's vertical speed and the gyro's yaw rate.
Over a block of block_s the residual of each axis is what the allocation says the motors gave
less what the motion shows, in world up force and yaw torque:

    r_F = mean(F_up - drag(w)) - m_eff (w_end - w_start) / T,  w = -vz (up positive)
    r_T = mean(tau_z - drag(r)) - I_zz (r_end - r_start) / T

with F_up the allocator's achieved wrench turned into the world by the estimated tilt, m_eff the
mass with added mass and the drags and inertia the config's (as the pilot's cascades use). A
dead motor h makes r = c_h - e: its own share c_h of the predicted (F_up, tau_z) (zero thrust
and torque where the model expected them) less whatever else pushes (buoyancy, the as-built
robot's errors: e). Steady, the depth and heading integrators absorb both, so a steady residual
cannot tell a dead motor from a heavy robot, and motors with the same spin have parallel (F_z,
tau_z) columns: nor can it tell which motor.

So the monitor fits, per motor h, r_k = e + beta_h c_h,k over the valid blocks k of its history
(least squares with a free constant e): beta_h is 1 for a dead motor, 1 - g for one at gain g,
about 0 for a healthy one. What makes c_h vary is the mission's own change of effort (hold, then
drive) and the monitor's probes: a suspect motor is left out of the allocation for probe_s (the
ft allocator then gives the same wrench with the others, its null space). If the suspect is dead
the prediction loses c_h and the residual drops by as much; if it works, the residual stays
(other motors take its share, and a dead one among them shows by its own change). The
predicted wrench and shares go through the motors' first-order lag (motor_lag_s) first, or the
loops' ripple would show as residual; heave counts heave_weight against yaw in the fits (the
vertical speed is the noisier sensor). A motor is declared failed (a Decision; the daemon acts on
it as on a declared failure) only when all of these hold: its fit is the best of all motors' and
says dead (beta_dead <= beta <= beta_max, 'significance' standard errors above beta_suspect),
explains explained_min of the residual's variation; its probes' own evidence agrees (the
residual lost beta_dead of its share while it was left out, against the blocks next to them)
and it was driven there (drive_min); and every rival whose fit the data cannot tell from its
own (rival_chi2) has been probed and lost nothing. A steady residual with nothing changing to
fit it (level_min) has the motors whose share alone would explain it probed.

Judged only while the residual model holds: HOLD with no mission and no failsafe action, depth
and heading valid and held (heading_hold), setpoints unchanged, within depth_err_m and
heading_err_deg of them, slower than vz_max_mps and yaw_rate_max_radps, deeper than
min_depth_m (the surface's lost buoyancy), and settle_s after the last time any of these failed
(depth steps, turns, failsafes, the self-test, DIRECT, SURFACE, BLIND all end a block and restart
the settling). A probe that costs depth or heading any share of their demand is ended at once.

Pure: ticks in (time as an argument), a MonitorStep out (the motors to leave out next tick, the
residual for telemetry, notes and at most one Decision); the daemon logs, keeps and applies.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from zodiaq_fw.control.allocation import ThrustCurve
from zodiaq_fw.control.attitude import wrap_deg
from zodiaq_fw.control.estimation import Estimate
from zodiaq_fw.control.modes import Mode, Setpoints
from zodiaq_fw.geometry import N_MOTORS


@dataclass(frozen=True)
class MonitorModel:
    """What the monitor predicts the motion with (the config's model, as the pilot's)."""

    normals: tuple[tuple[float, float, float], ...]  # 12 outward unit normals, body frame
    k_f_nspr: float
    k_q_nmspr: float
    omega_max_radps: float
    cap: float
    thrust_curve: ThrustCurve
    heave_mass_kg: float  # mass + added mass
    heave_drag: tuple[float, float]  # N s/m, N s^2/m^2
    inertia_zz_kgm2: float
    yaw_drag: tuple[float, float]  # N m s/rad, N m s^2/rad^2
    gains: tuple[float, ...] = (1.0,) * N_MOTORS  # the self-test's (the ft allocator's columns)
    motor_lag_s: float = 0.3  # a motor's speed follows its command with this time constant

    @property
    def cap_radps(self) -> float:
        return self.cap * self.omega_max_radps


@dataclass(frozen=True)
class MonitorParams:
    """Thresholds (config motors.monitor; config/README.md)."""

    enabled: bool = True
    probe: bool = True  # leave suspects out to test them (the ft allocator only)
    block_s: float = 2.0
    history_s: float = 120.0
    settle_s: float = 5.0
    min_blocks: int = 6
    beta_suspect: float = 0.5  # a fit this dead makes a motor a suspect (probed)
    beta_dead: float = 0.7  # ... this dead (gain below 0.3) declares it, with the rest
    beta_max: float = 2.0  # a fit beyond this is not a motor (something else moved)
    # Weight of the heave residual against the yaw one in the fits (normalised units): the
    # vertical speed's noise over a block is several times the gyro's (m_eff dv/T against
    # I_zz dr/T), so heave counts less; it still tells an upper motor from a lower one.
    heave_weight: float = 0.1
    explained_min: float = 0.5  # share of the residual's variance the dead motor's fit explains
    drive_min: float = 0.15  # its share next to its probes (normalised, weighted): driven
    significance: float = 3.0  # standard errors a suspect's beta stands from 0, a dead one's
    # from beta_suspect
    excitation_min: float = 0.1  # rms change of a motor's share (normalised) to fit it at all
    level_min: float = 0.25  # |mean residual| (normalised) that makes a steady-state suspect
    rival_chi2: float = 9.0  # a rival's error within this many noise variances of the best's
    probe_s: float = 4.5  # two blocks
    probe_blocks: int = 2  # probe blocks that test a rival (probed again until it has them)
    probe_blocks_best: int = 6  # ... and the best suspect, while it is not decided
    rest_s: float = 2.0
    probe_loss_s: float = 1.0  # a probe ends once depth or heading lost a share this long
    retry_s: float = 30.0  # ... and its motor is not probed again for this long
    depth_err_m: float = 0.05
    heading_err_deg: float = 5.0
    vz_max_mps: float = 0.03
    yaw_rate_max_radps: float = 0.05
    min_depth_m: float = 0.3


@dataclass(frozen=True)
class Decision:
    """Motor `motor` (1..12) does nothing while driven; the evidence for the event log."""

    motor: int
    t_s: float
    beta: float  # its fitted missing share (1 = dead)
    explained: float  # share of the residual's variance its fit explains
    runner_up: int  # the next best motor's fit (0: none)
    runner_up_ratio: float  # its residual error over the best's
    blocks: int
    probes: int  # blocks with it left out
    probe_loss: float = 1.0  # share of its prediction the residual lost while it was left out

    def note(self) -> str:
        rival = (
            f"next best M{self.runner_up} at {self.runner_up_ratio:.1f}x the error"
            if self.runner_up
            else "no rival"
        )
        return (
            f"M{self.motor} does nothing while driven: missing share {self.beta:.2f} of its "
            f"predicted heave and yaw, fit explains {100 * self.explained:.0f} % of the residual "
            f"over {self.blocks} blocks; left out for {self.probes} blocks, the residual lost "
            f"{self.probe_loss:.2f} of its share; {rival}"
        )


@dataclass(frozen=True)
class MonitorStep:
    probe: tuple[int, ...]  # motors to leave out of the allocation next tick (not failed)
    residual: tuple[float, float]  # last block's (F_up N, tau_z N m); nan before one
    suspect: int  # the motor under test or best suspect (0: none)
    notes: tuple[str, ...] = ()
    decision: Decision | None = None


class _Fit(NamedTuple):
    beta: float  # missing share of the motor's predicted heave and yaw
    rss: float  # residual error of the fit (weighted, normalised units squared)
    se: float  # standard error of beta
    dof: int


@dataclass
class _Block:
    t_s: float
    r: np.ndarray  # (2,) normalised residual
    c: np.ndarray  # (12, 2) normalised predicted shares per motor
    probe: int  # the motor left out through it (0: none)


@dataclass
class _Open:
    t0_s: float
    w0: float
    r0: float
    probe: int
    t_s: float = 0.0
    force: float = 0.0
    torque: float = 0.0
    shares: np.ndarray = field(default_factory=lambda: np.zeros((N_MOTORS, 2)))


_NO_RESIDUAL = (math.nan, math.nan)


class MotorMonitor:
    """Keeps the blocks and the probe schedule between ticks; step() once per control tick."""

    def __init__(self, model: MonitorModel, params: MonitorParams) -> None:
        self.model = model
        self.params = params
        n = np.asarray(model.normals, dtype=float)
        self._normals = n
        self._unit = (model.k_f_nspr * model.cap_radps, model.k_q_nmspr * model.cap_radps)
        self._blocks: list[_Block] = []
        self._open: _Open | None = None
        self._quiet_since_s = math.inf  # when the judging conditions last started to hold
        self._last_sp: tuple[float, float] | None = None
        self._failed: tuple[int, ...] = ()
        self._probe = 0
        self._probe_until_s = -math.inf
        self._rest_until_s = -math.inf
        self._residual = _NO_RESIDUAL
        self._suspect = 0
        self._spoiled: dict[int, float] = {}  # motor -> when it may be probed again
        self._loss_s = 0.0  # how long the present probe has cost depth or heading a share
        self._told = 0  # the suspect last noted while probes are off
        self._consts_of: MonitorModel | None = None  # the model _shares' constants are of
        self._neg_gn = np.zeros((3, N_MOTORS))
        self._quadratic = False
        self._fitted: tuple[dict[int, _Fit], float, np.ndarray] | None = None  # this tick's
        self._lag_shares: np.ndarray | None = None  # (12, 2) through the motors' lag
        self._lag_wrench = (0.0, 0.0)  # predicted (F_up N, tau_z N m) through it

    def reset(self) -> None:
        """Forget the evidence (the failed set changed: every share changed meaning)."""
        self._blocks.clear()
        self._open = None
        self._probe = 0
        self._suspect = 0
        self._spoiled.clear()
        self._quiet_since_s = math.inf

    def interrupt(self) -> MonitorStep:
        """A tick with no estimate: the open block and any probe end, settling starts over."""
        self._quiet_since_s = math.inf
        self._open = None
        self._probe = 0
        return MonitorStep((), self._residual, self._suspect)

    def _judging(self, est: Estimate, sp: Setpoints, mission: bool, failsafe: bool) -> bool:
        p = self.params
        if sp.mode is not Mode.HOLD or mission or failsafe or not sp.heading_hold:
            return False
        if not (est.depth_ok and est.heading_ok) or est.depth_m < p.min_depth_m:
            return False
        if abs(sp.depth_m - est.depth_m) > p.depth_err_m:
            return False
        if abs(wrap_deg(sp.heading_deg - est.heading_deg)) > p.heading_err_deg:
            return False
        return abs(est.vz_mps) <= p.vz_max_mps and abs(est.yaw_rate_radps) <= p.yaw_rate_max_radps

    def _shares(self, throttles: Sequence[float], roll: float, pitch: float) -> np.ndarray:
        """(12, 2) each motor's predicted (F_up, tau_z), normalised by the cap's k_f, k_q."""
        m = self.model
        if self._consts_of is not m:  # the model is replaced when a calibration is loaded
            g = np.asarray(m.gains, dtype=float)
            self._consts_of = m
            self._neg_gn = -(g[:, None] * self._normals).T  # (3, 12): -g_i n_i
            self._quadratic = m.thrust_curve == "quadratic"
        thr = np.array(throttles, dtype=float) * (m.omega_max_radps / m.cap_radps)
        effort = thr * np.abs(thr) if self._quadratic else thr  # the linear model's, signed
        cp = math.cos(pitch)
        tilt = np.array([-math.sin(pitch), cp * math.sin(roll), cp * math.cos(roll)])
        out = np.empty((N_MOTORS, 2))
        out[:, 0] = np.abs(effort) * (tilt @ self._neg_gn)  # thrust -k_f |w| n_i, world up
        out[:, 1] = effort * self._neg_gn[2]  # reaction torque -k_q w n_i
        return out

    def step(
        self,
        t_s: float,
        dt_s: float,
        est: Estimate,
        sp: Setpoints,
        wrench: Sequence[float],
        throttles: Sequence[float],
        scales: Sequence[float],
        failed: Sequence[int],
        mission: bool = False,
        failsafe: bool = False,
    ) -> MonitorStep:
        """One tick: the estimate after it, its setpoints, the pilot's achieved wrench [tau_z,
        Fx, Fy, Fz] (body, N m, N), throttles and layer shares (depth, heading, planar), the
        motors left out as failed; mission: a mission runs; failsafe: a failsafe action is in
        force. Returns the motors to leave out next tick and anything decided."""
        p = self.params
        notes: list[str] = []
        failed_t = tuple(sorted(set(failed)))
        if failed_t != self._failed:
            self._failed = failed_t
            self.reset()
        if not p.enabled:
            return MonitorStep((), _NO_RESIDUAL, 0)
        self._follow_motors(dt_s, est, wrench, throttles)
        sp_key = (sp.depth_m, sp.heading_deg)
        judging = self._judging(est, sp, mission, failsafe) and sp_key == self._last_sp
        self._last_sp = sp_key
        if self._probe and min(scales[0], scales[1]) < 1.0 - 1e-9:
            self._loss_s += dt_s
            if self._loss_s >= p.probe_loss_s:
                notes.append(f"probe of M{self._probe} ended: depth or heading short of thrust")
                self._spoiled[self._probe] = t_s + p.retry_s
                self._end_probe(t_s)
                self._open = None
        if not judging:
            self._quiet_since_s = math.inf
            self._open = None
            if self._probe:
                self._end_probe(t_s)
            return MonitorStep((), self._residual, self._suspect, tuple(notes))
        if self._quiet_since_s == math.inf:
            self._quiet_since_s = t_s
        decision = None
        if self._probe and t_s >= self._probe_until_s:
            self._end_probe(t_s)
            self._open = None  # a block holds one probe state only
        self._fitted = None
        if t_s - self._quiet_since_s >= p.settle_s:
            decision = self._accumulate(t_s, dt_s, est, notes)
        # Probes start as a block closes (its fits just made), after the rest.
        fitted = self._fitted
        if decision is None and fitted is not None and not self._probe and p.probe:
            if t_s >= self._rest_until_s:
                self._maybe_probe(t_s, notes, fitted)
        probe = (self._probe,) if self._probe else ()
        return MonitorStep(probe, self._residual, self._suspect, tuple(notes), decision)

    def _follow_motors(
        self, dt_s: float, est: Estimate, wrench: Sequence[float], throttles: Sequence[float]
    ) -> None:
        """The predicted (F_up, tau_z) and shares through the motors' first-order lag: what
        the water gets lags the command (model.md 6), and the loops' ripple would show as
        residual."""
        tz, fx, fy, fz = wrench
        roll, pitch = est.roll_rad, est.pitch_rad
        up = -math.sin(pitch) * fx + math.cos(pitch) * (math.sin(roll) * fy + math.cos(roll) * fz)
        shares = self._shares(throttles, roll, pitch)
        lag = self.model.motor_lag_s
        k = 1.0 if lag <= 0.0 or self._lag_shares is None else 1.0 - math.exp(-dt_s / lag)
        if self._lag_shares is None:
            self._lag_shares = shares
            self._lag_wrench = (up, tz)
            return
        self._lag_shares = self._lag_shares + k * (shares - self._lag_shares)
        u0, t0 = self._lag_wrench
        self._lag_wrench = (u0 + k * (up - u0), t0 + k * (tz - t0))

    def _end_probe(self, t_s: float) -> None:
        self._probe = 0
        self._loss_s = 0.0
        self._rest_until_s = t_s + self.params.rest_s

    def _accumulate(
        self, t_s: float, dt_s: float, est: Estimate, notes: list[str]
    ) -> Decision | None:
        m = self.model
        w, r = -est.vz_mps, est.yaw_rate_radps
        blk = self._open
        if blk is None:
            self._open = _Open(t_s, w, r, self._probe, t_s)
            return None
        up, tz = self._lag_wrench
        hl, hq = m.heave_drag
        yl, yq = m.yaw_drag
        blk.force += (up - (hl + hq * abs(w)) * w) * dt_s
        blk.torque += (tz - (yl + yq * abs(r)) * r) * dt_s
        assert self._lag_shares is not None  # _follow_motors ran this tick
        blk.shares += self._lag_shares * dt_s
        blk.t_s = t_s
        span = t_s - blk.t0_s
        if span < self.params.block_s - 1e-9:
            return None
        res_f = blk.force / span - m.heave_mass_kg * (w - blk.w0) / span
        res_t = blk.torque / span - m.inertia_zz_kgm2 * (r - blk.r0) / span
        self._residual = (res_f, res_t)
        resid = np.array([res_f / self._unit[0], res_t / self._unit[1]])
        self._blocks.append(_Block(t_s, resid, blk.shares / span, blk.probe))
        self._open = _Open(t_s, w, r, self._probe, t_s)
        keep = self.params.history_s
        while self._blocks and self._blocks[0].t_s < t_s - keep:
            self._blocks.pop(0)
        return self._judge(t_s, notes)

    def _fits(self) -> tuple[dict[int, _Fit], float, np.ndarray] | None:
        """Per live motor the fit of r = e + beta c_h (weighted); the offset-only error; the
        mean residual (weighted). None: too few blocks."""
        p = self.params
        blocks = self._blocks
        if len(blocks) < p.min_blocks:
            return None
        weight = np.array([math.sqrt(p.heave_weight), 1.0])
        res = np.array([b.r for b in blocks]) * weight  # (K, 2)
        shares = np.array([b.c for b in blocks]) * weight  # (K, 12, 2)
        rd = res - res.mean(axis=0)
        rss0 = float((rd * rd).sum())
        xd = shares - shares.mean(axis=0)
        sxx = (xd * xd).sum(axis=(0, 2))  # (12,)
        sxr = np.einsum("kmj,kj->m", xd, rd)
        fits: dict[int, _Fit] = {}
        k = len(blocks)
        dof = max(2 * k - 3, 1)  # two numbers a block; e (2) and beta fitted
        for i in range(N_MOTORS):
            if i + 1 in self._failed or sxx[i] < k * p.excitation_min**2:
                continue
            beta = float(sxr[i] / sxx[i])
            rss = max(rss0 - beta * float(sxr[i]), 0.0)
            fits[i + 1] = _Fit(beta, rss, math.sqrt(rss / dof / float(sxx[i])), dof)
        return fits, rss0, res.mean(axis=0)

    def _ranked(self, fits: dict[int, _Fit]) -> list[int]:
        """The motors whose fit the data cannot tell from the best one's (least error), best
        first: the best, then those within rival_chi2 noise variances of its error, whatever
        their beta (a motor stronger than its model is an explanation too). Empty unless the
        best says dead, 'significance' standard errors from working."""
        p = self.params
        if not fits:
            return []
        best = min(fits, key=lambda h: fits[h].rss)
        f = fits[best]
        if not (p.beta_suspect <= f.beta <= p.beta_max and f.beta >= p.significance * f.se):
            return []
        noise = f.rss / f.dof
        rivals = sorted(
            (h for h, g in fits.items() if h != best and g.rss - f.rss <= p.rival_chi2 * noise),
            key=lambda h: fits[h].rss,
        )
        return [best, *rivals]

    def _probe_test(self, motor: int) -> tuple[float, float, int]:
        """The probes' own evidence: each block with `motor` left out against the blocks without
        a probe next to it (within 3 blocks each way). Returns (the share of the motor's
        predicted heave and yaw the residual lost when it was left out: 1 dead, 0 working;
        the share it had next to its probes, normalised and weighted: is it driven at all;
        the probe blocks)."""
        p = self.params
        weight = np.array([math.sqrt(p.heave_weight), 1.0])
        blocks = self._blocks
        num = den = drive = 0.0
        count = 0
        for k, b in enumerate(blocks):
            if b.probe != motor:
                continue
            near = [
                blocks[j]
                for j in range(max(0, k - 3), min(len(blocks), k + 4))
                if blocks[j].probe == 0
            ]
            if not near:
                continue
            r_near = np.mean([n.r for n in near], axis=0) * weight
            c_near = np.mean([n.c[motor - 1] for n in near], axis=0) * weight
            dr = r_near - b.r * weight
            dc = c_near - b.c[motor - 1] * weight
            num += float(dr @ dc)
            den += float(dc @ dc)
            drive += float(np.hypot(*c_near))
            count += 1
        if count == 0 or den <= 0.0:
            return 0.0, 0.0, 0
        return num / den, drive / count, count

    def _judge(self, t_s: float, notes: list[str]) -> Decision | None:
        p = self.params
        got = self._fitted = self._fits()
        if got is None:
            return None
        fits, rss0, _ = got
        ranked = self._ranked(fits)
        self._suspect = ranked[0] if ranked else (self._probe or 0)
        if not p.probe and ranked and ranked[0] != self._told:
            self._told = ranked[0]
            notes.append(
                f"M{ranked[0]} suspected (missing share {fits[ranked[0]].beta:.2f}); not "
                "probed or declared: the pair law cannot leave a motor out"
            )
        if not ranked:
            return None
        best, rivals = ranked[0], ranked[1:]
        fit = fits[best]
        explained = 1.0 - fit.rss / rss0 if rss0 > 0.0 else 0.0
        if fit.beta < p.beta_dead or fit.beta - p.significance * fit.se < p.beta_suspect:
            return None
        if explained < p.explained_min:
            return None
        lost, drive, probes = self._probe_test(best)
        if probes < p.probe_blocks or lost < p.beta_dead or drive < p.drive_min:
            return None
        for h in rivals:  # each cleared by its own probe: it lost nothing when left out
            h_lost, _, h_probes = self._probe_test(h)
            if h_probes < p.probe_blocks or h_lost >= p.beta_suspect:
                return None
        others = [(f.rss, h) for h, f in fits.items() if h != best]
        rss_next, runner = min(others) if others else (0.0, 0)
        decision = Decision(
            motor=best,
            t_s=t_s,
            beta=fit.beta,
            explained=explained,
            runner_up=runner,
            runner_up_ratio=rss_next / max(fit.rss, 1e-12),
            blocks=len(self._blocks),
            probes=probes,
            probe_loss=lost,
        )
        notes.append(decision.note())
        return decision

    def _maybe_probe(
        self, t_s: float, notes: list[str], got: tuple[dict[int, _Fit], float, np.ndarray]
    ) -> None:
        """Start the next probe: the regression's untested suspects and rivals first, else (a
        steady residual with no change to fit) the motors whose share alone would explain it."""
        p = self.params
        fits, _, mean = got
        probed = [b.probe for b in self._blocks if b.probe]
        order = self._ranked(fits)
        if not order and float(np.hypot(*mean)) >= p.level_min:
            # A steady residual with nothing changing to fit it: the motors whose share alone,
            # as it is now, would explain it (the probes then make the change to fit).
            last = self._blocks[-1].c * np.array([math.sqrt(p.heave_weight), 1.0])
            alone = []
            for i in range(N_MOTORS):
                c = last[i]
                cc = float(c @ c)
                if i + 1 in self._failed or cc < p.excitation_min**2:
                    continue
                if p.beta_dead <= float(c @ mean) / cc <= p.beta_max:
                    alone.append((float(np.hypot(*(mean - c))), i + 1))
            order = [h for _, h in sorted(alone)]
        for n, h in enumerate(order):
            enough = p.probe_blocks_best if n == 0 else p.probe_blocks
            if probed.count(h) < enough and self._spoiled.get(h, -math.inf) <= t_s:
                self._probe = h
                self._probe_until_s = t_s + p.probe_s
                self._suspect = h
                self._open = None
                notes.append(f"probing M{h}: left out for {p.probe_s:g} s (same wrench)")
                return
