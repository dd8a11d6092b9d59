"""Fault-tolerant allocation: the 12 motors one by one, each with its own speed and spin direction.

docs/model.md sections 3-4. Pure code; the pilot calls allocate_ft with its layers when the
config says `control.allocation: ft` (the default is still allocation.py's pair law) and keeps
the returned SpinState.

Model (body frame B, moments about the CM, linear thrust model units as in allocation.py).
Motor i runs at the signed speed omega_i = sigma_i m_i: spin sigma_i = +-1, magnitude
m_i = |omega_i| in [0, w_cap] (w_cap = cap * omega_max), 0 for a motor marked failed. Its thrust
f_i = -k_f m_i n_i is the same whichever way it spins; its reaction torque -k_q omega_i n_i follows
the spin. The controlled wrench [tau_z, Fx, Fy, Fz] (roll and pitch are passive) is, for fixed
spins, linear in the magnitudes, W = sum_i m_i a_i(sigma_i), with the column (the moment about
the CM taken as -r_G x f, as geometry.pair_wrench_matrix does for the pair law)

    a_i(sigma) = [ (-r_G x (-k_f n_i))_z - sigma k_q n_iz ; -k_f n_i ].

With r_G on the z axis thrust makes no yaw: yaw comes from the reaction torques alone, and the
spins decide which way each motor's goes. Inside, x_i = m_i / w_cap in [0, b_i] (b_i = 1, or 0 if
failed) and the rows are divided by k_q w_cap (yaw) and k_f w_cap (forces), so all are O(1).

1. Shares (exact). For fixed spins the wrenches the motors can make are the zonotope
   Z = {A x : 0 <= x <= b}. Each facet of a zonotope in R^4 is parallel to three of its
   generators, so Z = {w : c.w <= h(c)} over the unit normals c = +-(generalised cross product of
   three live columns), with the support h(c) = sum_i b_i max(0, c.a_i). The normals of the 220
   triples are multilinear in the columns and only the yaw entries depend on the spins, so
   normal = N0 + sum over the triple of sigma_j N_j, with N0, N_j built once (FtModel); repeated
   normals (several triples on one facet) are dropped, leaving about 60 facets. Layers come in
   priority order (depth, heading, planar, as pilot.py makes them): layer d gets
   alpha = min(1, min over c.d > 0 of (h(c) - c.w) / c.d), the largest share of it that fits
   beside the wrench w granted to the layers before it. A layer is scaled, never bent (as in
   allocation.py), and a later layer can never take from an earlier one; unlike the pair law the
   earlier layers' wrench is kept, not their motor speeds, so a later layer may still move them.
   If the live columns span less than R^4 (e.g. all spins equal: yaw is then (k_q/k_f) Fz), the
   facets are those within the span plus the span itself, and a demand off it gets share 0.
2. Speeds (minimum effort, the tie-break among the 12 unknowns for 4 equations):
   min 1/2 |x|^2 subject to A x = t = sum alpha_L d_L, 0 <= x <= b. Its dual in lambda (4 numbers)
   is concave, piecewise quadratic and smooth, with x(lambda) = clip(A^T lambda, 0, b); semismooth
   Newton (Jacobian A_F A_F^T over the free motors), started from the last tick's lambda, with an
   Armijo line search on the dual, stops when |t - A x| < 1e-12 (normalised). With the same
   motors free as the tick before, one step is exact. x never leaves its box: no motor exceeds
   the cap, failed motors stay at zero.

Spins (state passed in and returned, SpinState; no hidden globals). The spins are kept unless a
reversal wins, judged on the zonotopes themselves along what is asked: first the shares (in
priority order), then the reach, the largest multiple of the granted wrench that would still fit
(how far the demand could grow in its own direction). A motor is a candidate when its last
commanded speed was below reverse_below (5 %) of the cap, it is not holding after a reversal, and
reversing it moves out every facet that limits (those that cut the first layer cut short, else
those that end the reach): facet c moves by b_i (max(0, c.a_i') - max(0, c.a_i)), a_i' the
reversed column, and since h is a support function nothing can improve otherwise. One candidate
a tick is tried, on the facets of the 55 triples that hold it plus the present facets with the
supports the reversed column gives them. It reverses once it has beaten the present spins
persist_ticks ticks in a row (by more than reach_gain of the reach when the shares are level), then
holds hold_ticks; a candidate that loses waits retry_ticks. So a reversal passes through low
speed, at most one motor reverses a tick, and a demand that wanders about a break-even point
cannot make a motor flicker. From the pair law's spins, slowly growing pure demands end at the
best spins of all 4096 (the largest tau_z, Fx, Fy, Fz of an LP over every spin choice, model.md 4).

Thrust curve: speeds are returned in linear-model units; motor_speeds maps them onto the
quadratic curve exactly as allocation.pair_inputs_to_speeds does (w = sigma sqrt(m w_cap)).
reverse_below counts in the linear units: 5 % of the cap's thrust is 22 % of its speed there.
The time per tick is measured by hw_sim/bench_allocation.py (a benchmark, not a test).
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, TypeVar

import numpy as np

from zodiaq_fw.control.allocation import ThrustCurve
from zodiaq_fw.geometry import N_MOTORS, PAIR_SPIN_SIGNS

_GRAD_TOL = 1e-12  # normalised wrench error at which a speed solve stops
_NEWTON_MAX = 40
_STALL_TOL = 1e-10  # ... or below this once it stops shrinking
_MU = 1e-12  # Levenberg-Marquardt guard of the Newton step (fewer than four motors free)
_STEP_MAX = 2.0  # longest Newton step in lambda (normalised: |A^T lambda| ~ speed / cap)
_SHARE_TOL = 1e-9  # shares closer than this count as equal
_SORT_KEY = np.array([1.0, math.sqrt(2.0), math.sqrt(3.0), math.sqrt(5.0)])
_SLACK = 1e-12  # normalised: granted wrenches stay this far inside the facets (rounding)


def _cross4(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Generalised cross product in R^4 (rows): n with n.a = n.b = n.c = 0 (zero if dependent)."""
    m = {}
    for i, j in itertools.combinations(range(4), 2):
        m[i, j] = a[..., i] * b[..., j] - a[..., j] * b[..., i]

    def det(p: int, q: int, r: int) -> np.ndarray:
        return c[..., p] * m[q, r] - c[..., q] * m[p, r] + c[..., r] * m[p, q]

    return np.stack([det(1, 2, 3), -det(0, 2, 3), det(0, 1, 3), -det(0, 1, 2)], axis=-1)


@dataclass(frozen=True)
class FtModel:
    """Per-motor columns in normalised units and the facet normals' pieces (see module doc)."""

    cap_radps: float  # w_cap
    row_scale: np.ndarray  # (4,): [k_q w_cap, k_f w_cap x3], N m and N per normalised unit
    thrust_cols: np.ndarray  # (4, 12): the spin-free part of a_i, normalised
    spin_yaw: np.ndarray  # (12,): yaw of a_i per unit spin sigma_i, normalised (-n_iz here)
    triples: np.ndarray  # (220, 3) motor indices i < j < k
    normals0: np.ndarray  # (220, 4)
    normals_spin: np.ndarray  # (220, 3, 4): normal = normals0 + sum_k sigma_(t_k) normals_spin[k]
    with_motor: np.ndarray  # (12, 55): the triples that hold each motor

    @classmethod
    def build(
        cls,
        normals: np.ndarray,
        k_f: float,
        k_q: float,
        cm_offset_m: np.ndarray,
        cap_radps: float,
        gains: Sequence[float] | None = None,
    ) -> FtModel:
        """gains: each motor's thrust and torque relative to the model (the self-test's
        estimate, motor_selftest.py); column i is scaled by gains[i], its bound is unchanged."""
        n = np.asarray(normals, dtype=float)
        r_g = np.asarray(cm_offset_m, dtype=float)
        row_scale = np.array([k_q, k_f, k_f, k_f]) * cap_radps
        thrust = np.zeros((4, N_MOTORS))
        for i in range(N_MOTORS):
            force = -k_f * n[i]
            thrust[0, i] = -np.cross(r_g, force)[2]
            thrust[1:, i] = force
        thrust = thrust * cap_radps / row_scale[:, None]
        spin_yaw = -k_q * n[:, 2] * cap_radps / row_scale[0]
        if gains is not None:
            g = np.asarray(gains, dtype=float)
            thrust, spin_yaw = thrust * g, spin_yaw * g
        triples = np.array(list(itertools.combinations(range(N_MOTORS), 3)))
        v = thrust.T  # (12, 4) spin-free columns
        e0 = np.zeros((len(triples), 4))
        e0[:, 0] = 1.0
        y = spin_yaw[triples]  # (220, 3)
        va, vb, vc = (v[triples[:, k]] for k in range(3))
        normals0 = _cross4(va, vb, vc)
        normals_spin = np.stack(
            [
                _cross4(y[:, :1] * e0, vb, vc),
                _cross4(va, y[:, 1:2] * e0, vc),
                _cross4(va, vb, y[:, 2:] * e0),
            ],
            axis=1,
        )
        with_motor = np.array([np.flatnonzero((triples == i).any(axis=1)) for i in range(N_MOTORS)])
        return cls(
            cap_radps, row_scale, thrust, spin_yaw, triples, normals0, normals_spin, with_motor
        )

    @functools.cached_property
    def scale_rows(self) -> dict[int, np.ndarray]:
        """row_scale repeated for L layers, (L, 4) per L (filled by _normalised)."""
        return {}

    def columns(self, spins: np.ndarray) -> np.ndarray:
        """A (4, 12), normalised, for the given spins."""
        a = self.thrust_cols.copy()
        a[0] += spins * self.spin_yaw
        return a

    def wrench(self, speeds_radps: np.ndarray) -> np.ndarray:
        """[tau_z, Fx, Fy, Fz] (N m, N) that signed motor speeds make (linear model units)."""
        speeds = np.asarray(speeds_radps, dtype=float)
        spins = np.where(speeds < 0.0, -1.0, 1.0)
        return self.row_scale * (self.columns(spins) @ (np.abs(speeds) / self.cap_radps))


@dataclass(frozen=True)
class SpinParams:
    """Hysteresis of the spin choice (fractions of the cap speed; ticks at the control rate)."""

    reverse_below: float = 0.05  # a motor may reverse only if its last speed was below this,
    margin: float = 0.01  # reversing it moves every limiting facet out by more than this
    # (normalised wrench units, where the cap's is about 1),
    reach_gain: float = 0.05  # and it raises the shares, or, shares level, the reach by this,
    persist_ticks: int = 3  # for this many ticks in a row.
    hold_ticks: int = 10  # After a reversal, ticks before the motor may be tried again;
    retry_ticks: int = 10  # after a trial that lost, likewise.
    # Reversals are tried only while the granted wrench reaches at least 1 / reach_below of the
    # way to the facets along itself (or a layer is cut): with a finite value a small demand,
    # e.g. holding against sensor noise, keeps the spins it has instead of chasing a direction
    # that noise sets (the pilot's choice); inf: always, so that slowly growing pure demands end
    # at the best spins (motors are still slow when the reversals win).
    reach_below: float = math.inf


_DEFAULT_PARAMS = SpinParams()
_ALL_LIVE = np.ones(N_MOTORS)
_ALL_LIVE.flags.writeable = False
# 0.0 for each motor: an array operand of the same shape costs numpy less than the scalar 0.0
# (which it converts and broadcasts each call), for the same result.
_ZERO = np.zeros(N_MOTORS)
_ZERO.flags.writeable = False


@dataclass(frozen=True)
class _Zonotope:
    """The wrenches one spin pattern makes, A x for 0 <= x <= b, as {w : c.w <= h(c)}."""

    spins: np.ndarray  # (12,)
    bound: np.ndarray  # (12,)
    a: np.ndarray  # (4, 12) normalised columns
    normals: np.ndarray  # (F, 4) unit outward normals (each facet pair with both signs)
    support: np.ndarray  # (F,) h(c)
    room: np.ndarray  # (F,) h(c) less the slack, above 0
    yaw_twice: np.ndarray  # (12,) 2 sigma_i y_i: what reversing motor i takes off its yaw entry
    # (F, 12): how far reversing motor i moves facet c out, max(0, c.a_i') - max(0, c.a_i)
    # (module doc); made once per spin pattern so a tick's reversal check is a row pick.
    turn_gain: np.ndarray
    per_room: np.ndarray  # (4, F): (normals / room).T, what _grant's common case multiplies by
    bounds: tuple[float, ...]  # (12,) b_i as plain floats, for the per-motor checks of a tick
    turn_best: list[float]  # (F,) the largest of each facet's turn_gain row (_candidates)
    spin_cap: np.ndarray  # (12,) sigma_i w_cap: speed = x * spin_cap


# L of a 4x4 Jacobian's Cholesky factorisation as _cholesky returns it.
_Factor = tuple[float, float, float, float, float, float, float, float, float, float]


class _Warm(NamedTuple):
    """The last tick's speed solution, what the next tick's one-step solve (_solve_warm) needs."""

    a: np.ndarray  # the columns it was solved with (compared by identity)
    free: tuple[bool, ...]  # (12,) the free motors, 0 <= s_i < b_i
    factor: _Factor  # the Cholesky factor of A_F A_F^T + mu I (_cholesky)
    ax: np.ndarray  # (4,) A x


@dataclass(frozen=True)
class SpinState:
    """What the allocator keeps between ticks (pass it back in unchanged).

    cache holds the facets of the present spins and failed motors, recomputed when they change.
    """

    spins: np.ndarray  # (12,) +-1
    speeds_radps: np.ndarray  # (12,) last commanded, signed, linear model units
    streak: tuple[int, ...]  # per motor, >= 0: ticks in a row its reversal won; < 0: holding
    prices: np.ndarray  # (4,) last dual prices lambda: where the next speed solve starts
    cache: _Zonotope | None = None
    warm: _Warm | None = None

    @classmethod
    def initial(cls, spins: np.ndarray | None = None) -> SpinState:
        """All stopped, in the given spins (+-1 each), by default the pair law's (motors 2k-1
        and 2k spin s_k)."""
        return cls(
            spins=np.repeat(PAIR_SPIN_SIGNS, 2) if spins is None else np.asarray(spins, float),
            speeds_radps=np.zeros(N_MOTORS),
            streak=(0,) * N_MOTORS,
            prices=np.zeros(4),
        )


@dataclass(frozen=True)
class FtAllocation:
    """Result of one fault-tolerant allocation.

    speeds_radps: signed motor speeds (12,), linear model units, |speed| <= cap speed; 0 for a
        failed motor. Send them through motor_speeds for the thrust curve.
    spins: (12,) +-1, the spin each motor runs (or would run) in.
    scales: share alpha in [0, 1] granted to each demand layer, in the order given.
    wrench: achieved [tau_z, Fx, Fy, Fz] (N m, N; body frame, about the CM) per the model.
    unallocated: the layers' total demand minus the achieved wrench.
    iterations: Newton iterations of the speed solve.
    state: the SpinState to pass to the next tick.
    """

    speeds_radps: np.ndarray
    spins: np.ndarray
    scales: tuple[float, ...]
    wrench: np.ndarray
    unallocated: np.ndarray
    iterations: int
    state: SpinState


def _facet_rows(
    model: FtModel, spins: np.ndarray, bound: np.ndarray, which: np.ndarray | slice
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Unit normals (both signs) and supports of the triples `which` of live motors, the columns
    A, and whether the live columns are flat (span less than R^4: these are then no facets)."""
    live = bound > 0.0
    tri, n0, ns = model.triples[which], model.normals0[which], model.normals_spin[which]
    if not live.all():
        keep = live[tri].all(axis=1)
        tri, n0, ns = tri[keep], n0[keep], ns[keep]
    raw = n0 + np.einsum("tm,tmj->tj", spins[tri], ns)
    norms = np.sqrt(np.einsum("tj,tj->t", raw, raw))
    unit = raw / np.where(norms > 1e-9, norms, np.inf)[:, None]
    a = model.columns(spins)
    p = unit @ a  # c.a_i
    flat = not bool((np.abs(p[:, live]) > 1e-9).any())
    normals = np.concatenate([unit, -unit])
    support = np.concatenate([np.maximum(p, 0.0) @ bound, np.maximum(-p, 0.0) @ bound])
    return normals, support, a, flat


def _zonotope(model: FtModel, spins: np.ndarray, bound: np.ndarray) -> _Zonotope:
    normals, support, a, flat = _facet_rows(model, spins, bound, slice(None))
    if flat:
        normals, support = _flat_facets(a, bound)
    # Each facet once (the triples on one facet give one normal), no empty rows: sorted along a
    # fixed direction, a normal equal to the one before it is dropped.
    order = np.argsort(normals @ _SORT_KEY, kind="stable")
    ranked = normals[order]
    repeat = np.zeros(order.size, dtype=bool)
    repeat[1:] = np.all(np.abs(ranked[1:] - ranked[:-1]) < 1e-12, axis=1)
    keep = np.sort(order[~repeat & np.any(ranked != 0.0, axis=1)])
    normals = normals[keep]
    yaw_twice = 2.0 * spins * model.spin_yaw
    now = normals @ a
    turned = now - normals[:, :1] * yaw_twice
    turn_gain = np.maximum(turned, 0.0) - np.maximum(now, 0.0)
    room = _room(support[keep])
    per_room = np.ascontiguousarray((normals / room[:, None]).T)
    return _Zonotope(
        spins,
        bound,
        a,
        normals,
        support[keep],
        room,
        yaw_twice,
        turn_gain,
        per_room,
        tuple(bound.tolist()),
        turn_gain.max(axis=1).tolist(),
        spins * model.cap_radps,
    )


def _room(support: np.ndarray) -> np.ndarray:
    return np.maximum(support - _SLACK, 1e-30)


def _reversed(
    model: FtModel, z: _Zonotope, motor: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """The zonotope with one motor reversed, as inequalities c.w <= h(c): the facets of the
    triples holding the motor (their normals change) and the present facets with the supports
    the reversed column gives them (valid for any c; redundant ones do no harm). Returns spins,
    normals, supports, columns, and whether it is flat."""
    spins = z.spins.copy()
    spins[motor] = -spins[motor]
    normals, support, a, flat = _facet_rows(model, spins, z.bound, model.with_motor[motor])
    before = z.normals @ z.a[:, motor]
    after = before - z.normals[:, 0] * z.yaw_twice[motor]
    moved = z.support + z.bound[motor] * (np.maximum(after, 0.0) - np.maximum(before, 0.0))
    return (
        spins,
        np.concatenate([z.normals, normals]),
        np.concatenate([moved, support]),
        a,
        flat,
    )


def _flat_facets(a: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Facets (normals, supports) when the live columns g (4, L) have rank r < 4.

    Facets within the span are orthogonal to r - 1 live columns and to the span's complement
    (three vectors in all); the complement's directions, with support 0, hold the zonotope to
    its span.
    """
    g = a[:, bound > 0.0]
    unit = np.eye(4)
    if g.shape[1]:
        u, sv, _ = np.linalg.svd(g)
        r = int(np.sum(sv > 1e-9 * sv[0]))
        comp = u[:, r:].T
        rows = [comp]
        if r >= 1:
            combos = itertools.combinations(range(g.shape[1]), r - 1)
            stack = np.array([np.vstack([g[:, list(c)].T, comp]) for c in combos])
            raw = _cross4(stack[:, 0], stack[:, 1], stack[:, 2])
            norms = np.linalg.norm(raw, axis=1)
            rows.append(raw[norms > 1e-9] / norms[norms > 1e-9, None])
        unit = np.vstack(rows)
    p = unit @ a
    support = np.concatenate([np.maximum(p, 0.0) @ bound, np.maximum(-p, 0.0) @ bound])
    return np.vstack([unit, -unit]), support


def _grant(
    normals: np.ndarray,
    support: np.ndarray,
    room: np.ndarray,
    steps: np.ndarray,
    per_room: np.ndarray | None = None,
) -> tuple[np.ndarray, float, np.ndarray, float]:
    """Shares of the layers (L, 4) in priority order in one zonotope (normals (F, 4), supports
    (F,), room = supports less the slack; per_room = (normals / room).T if already made): shares
    (L,), the reach of the wrench granted, the ratios q (F,) of the first layer cut short (else
    of the reach) and their largest: the facets where q is largest are those that stop it.

    Layer d gets alpha = min(1, min over c.d > 0 of (h(c) - c.w) / c.d), w the wrench granted to
    the layers before it; with q = c.d / (h(c) - c.w) that is 1 / max q. The common case, no layer
    cut, is checked on the partial sums at once; from the first cut layer on, layer by layer,
    facets with c.d below a rounding tolerance left out (the layer slides along them). Maxima by
    argmax: a numpy max reduction costs several times more at this size.
    """
    if not steps.shape[0]:
        return np.zeros(0), math.inf, np.zeros(support.shape), 0.0
    if per_room is None:
        per_room = (normals / room[:, None]).T
    # (L, F): c.(d_1 + ... + d_L) / room. ndarray.dot and add.accumulate do what @ and cumsum do
    # (the same BLAS call, the same adds), for less call overhead at this size.
    ratio = np.add.accumulate(steps).dot(per_room)
    # over: each row's largest. One argmax over all L x F ratios first: if that is at most 1 (it
    # would find a NaN), no row is over and the rows need not be looked at one by one.
    # (.item: the element as a float in one call.)
    flat = int(ratio.argmax())
    peak = ratio.item(flat)
    over = [peak] if peak <= 1.0 else [float(row[row.argmax()]) for row in ratio]
    if max(over) <= 1.0:
        last = ratio[-1]  # q of the reach, but for facets the wrench does not reach (used ~ 0)
        # If the first largest of all is in the last row (as usual: the whole demand reaches
        # furthest), it is the last row's first largest too: no second argmax.
        start = (ratio.shape[0] - 1) * ratio.shape[1]
        k = flat - start if flat >= start else int(last.argmax())
        top = last.item(k)
        if top * room.item(k) > 1e-12:
            return _ones(len(steps)), 1.0 / top, last, top
        used = normals @ steps.sum(0)
        scales = np.array([1.0] * len(steps))
        limiting, limiting_top = None, 0.0
    else:
        scales = np.array([1.0] * len(over))  # np.ones costs more at this size
        limiting, limiting_top = None, 0.0
        first = next(col for col, value in enumerate(over) if value > 1.0)
        used = normals @ steps[:first].sum(0)
        rises = normals @ steps[first:].T  # (F, L - first)
        tol = (1e-12 * (1.0 + np.abs(steps[first:]).max(1))).tolist()
        for col in range(len(over) - first):
            rise = rises[:, col]
            q = np.where(rise > tol[col], rise, 0.0) / np.maximum(support - used - _SLACK, 1e-30)
            top = float(q[q.argmax()])
            if top > 1.0:
                scales[first + col] = 1.0 / top
                used = used + rise / top
                if limiting is None:
                    limiting, limiting_top = q, top
            else:
                used = used + rise
    q = np.where(used > 1e-12, used, 0.0) / room
    top = float(q[q.argmax()])
    reach = 1.0 / top if top > 0.0 else math.inf
    return (scales, reach, q, top) if limiting is None else (scales, reach, limiting, limiting_top)


_NO_STREAK = (0,) * N_MOTORS
_ONES: dict[int, np.ndarray] = {}


def _ones(n: int) -> np.ndarray:
    """Shares all 1 for n layers: one read-only array per n (making one costs more than the
    lookup at this size), so a caller must not change _grant's shares in place."""
    ones = _ONES.get(n)
    if ones is None:
        ones = np.ones(n)
        ones.flags.writeable = False
        if n < 64:
            _ONES[n] = ones
    return ones


def _wins(
    scales: np.ndarray, reach: float, now_scales: np.ndarray, now_reach: float, reach_gain: float
) -> bool:
    """A pattern beats the present one: higher shares in priority order, or equal shares and a
    reach longer by more than the fraction reach_gain."""
    for new, old in zip(scales.tolist(), now_scales.tolist()):
        if new > old + _SHARE_TOL:
            return True
        if new < old - _SHARE_TOL:
            return False
    return math.isfinite(now_reach) and reach > now_reach * (1.0 + reach_gain)


def _cholesky(jac: np.ndarray) -> _Factor:
    """L of (jac + mu I) = L L^T for the symmetric positive semi-definite 4x4 jac, mu = _MU (a
    Levenberg-Marquardt guard for fewer than four free motors), written out on plain floats
    (numpy's factorisation costs more at this size): (l00, l10, l20, l30, l11, l21, l31, l22,
    l32, l33)."""
    (a00, a01, a02, a03), (_, a11, a12, a13), (_, _, a22, a23), (_, _, _, a33) = jac.tolist()
    l00 = math.sqrt(a00 + _MU)
    l10, l20, l30 = a01 / l00, a02 / l00, a03 / l00
    l11 = math.sqrt(max(a11 + _MU - l10 * l10, _MU))
    l21, l31 = (a12 - l20 * l10) / l11, (a13 - l30 * l10) / l11
    l22 = math.sqrt(max(a22 + _MU - l20 * l20 - l21 * l21, _MU))
    l32 = (a23 - l30 * l20 - l31 * l21) / l22
    l33 = math.sqrt(max(a33 + _MU - l30 * l30 - l31 * l31 - l32 * l32, _MU))
    return l00, l10, l20, l30, l11, l21, l31, l22, l32, l33


def _chol_solve(factor: _Factor, b: list[float]) -> list[float]:
    """(L L^T)^-1 b for the factor _cholesky made (forward, then back substitution)."""
    l00, l10, l20, l30, l11, l21, l31, l22, l32, l33 = factor
    b0, b1, b2, b3 = b
    y0 = b0 / l00
    y1 = (b1 - l10 * y0) / l11
    y2 = (b2 - l20 * y0 - l21 * y1) / l22
    y3 = (b3 - l30 * y0 - l31 * y1 - l32 * y2) / l33
    z3 = y3 / l33
    z2 = (y2 - l32 * z3) / l22
    z1 = (y1 - l21 * z2 - l31 * z3) / l11
    z0 = (y0 - l10 * z1 - l20 * z2 - l30 * z3) / l00
    return [z0, z1, z2, z3]


def _newton_step(jac: np.ndarray, grad: np.ndarray) -> tuple[list[float], float, float]:
    """(jac + mu I)^-1 grad (see _cholesky), with its squared length and its slope grad.step."""
    b = grad.tolist()
    z0, z1, z2, z3 = z = _chol_solve(_cholesky(jac), b)
    return (
        z,
        z0 * z0 + z1 * z1 + z2 * z2 + z3 * z3,
        b[0] * z0 + b[1] * z1 + b[2] * z2 + b[3] * z3,
    )


def _solve(
    a: np.ndarray, bound: np.ndarray, target: np.ndarray, lam: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Minimum-effort speeds: min 1/2 |x|^2, A x = t, 0 <= x <= b (t inside the zonotope).

    Maximises the dual D(lam) = lam.t - sum_i psi_i(a_i.lam), psi_i(s) = s x - x^2/2 at
    x = clip(s, 0, b_i) (concave, piecewise quadratic, C1); x(lam) = clip(A^T lam, 0, b), its
    gradient t - A x. Semismooth Newton from the given lam (the last tick's): Jacobian A_F A_F^T
    over the free motors F (plus _MU I), the step no longer than _STEP_MAX, Armijo backtracking
    on D (or, once D's change is lost in rounding, on the gradient). With the same motors free as
    the tick before, one step is exact. Returns lam, x, iterations.
    """
    s = lam @ a
    x = np.minimum(np.maximum(s, 0.0), bound)
    value = float(lam @ target - x @ (s - 0.5 * x))
    grad = target - a @ x
    gg = float(grad @ grad)
    n = 0
    while n < _NEWTON_MAX and gg > _GRAD_TOL * _GRAD_TOL:
        n += 1
        step_list, length2, slope = _newton_step((a * ((s >= 0.0) & (s < bound))) @ a.T, grad)
        if length2 > _STEP_MAX * _STEP_MAX:
            shrink = _STEP_MAX / math.sqrt(length2)
            step_list = [v * shrink for v in step_list]
            slope *= shrink
        step = np.array(step_list)
        t = 1.0
        while True:
            trial = lam + step if t == 1.0 else lam + t * step
            s_t = trial @ a
            x_t = np.minimum(np.maximum(s_t, 0.0), bound)
            v_t = float(trial @ target - x_t @ (s_t - 0.5 * x_t))
            if t * slope > 1e-14 * (1.0 + abs(value)):
                if v_t >= value + 1e-4 * t * slope:
                    break
            else:
                g_t = target - a @ x_t
                if float(g_t @ g_t) < gg:
                    break
            t *= 0.5
            if t < 1e-6:
                return lam, x, n
        lam, s, x, value = trial, s_t, x_t, v_t
        grad = target - a @ x
        before, gg = gg, float(grad @ grad)
        if gg < _STALL_TOL * _STALL_TOL and gg > 0.25 * before:
            break  # at rounding level and no longer shrinking: t is on the boundary
    return lam, x, n


def allocate_ft(
    model: FtModel,
    layers: Sequence[Sequence[float] | np.ndarray],
    state: SpinState,
    failed_motors: Sequence[int] = (),
    params: SpinParams | None = None,
) -> FtAllocation:
    """Allocate wrench layers [tau_z, Fx, Fy, Fz] (N m, N; priority order) to the 12 motors.

    failed_motors: 1-based motor numbers held at zero speed. A layer that is not finite gets
    share 0. Returns the speeds, the shares, the achieved and unallocated wrench and the next state.

    Cost per tick (hw_sim/bench_allocation.py): a numpy call on arrays this small costs about a
    microsecond whatever it does, so the steady tick (same spins and failed set as the last, no
    layer cut, the same motors free) keeps to about 30 of them. The same products are made as
    always, in numpy (whose BLAS decides how they round), so the results are the same to the
    bit; the tests per motor (reversal candidates, the free set) are on plain floats.
    """
    p = params or _DEFAULT_PARAMS
    bound = _bound(tuple(failed_motors)) if len(failed_motors) else _ALL_LIVE
    demands = np.array(layers, dtype=float).reshape(-1, 4)
    steps = _normalised(model, demands)
    finite = None
    total = sum(steps.ravel().tolist())  # plain floats: a numpy reduction costs more here
    if total - total != 0.0:  # an inf or a NaN somewhere
        finite = np.isfinite(steps).all(axis=1)
        steps[~finite] = 0.0

    spins = state.spins
    z = state.cache
    rebuilt = z is None or not (
        (z.spins is spins or z.spins.tobytes() == spins.tobytes())
        and (z.bound is bound or z.bound.tobytes() == bound.tobytes())
    )
    if z is None or rebuilt:
        z = _zonotope(model, spins, bound)
    a = z.a
    scales, reach, q, top = _grant(z.normals, z.support, z.room, steps, z.per_room)

    # Reversals, one motor a tick at most (module doc). A candidate: slow, live, not holding, and
    # reversing it moves out every facet that limits (those with the largest q) by more than the
    # margin (z.turn_gain). One is tried, the one already scoring, else the one that moves them
    # most. A tick that had to build its facets afresh tries none (so no tick pays for both).
    cache: _Zonotope | None = z
    old_streak = state.streak
    streak = (
        [0] * N_MOTORS if old_streak == _NO_STREAK else [n + 1 if n < 0 else 0 for n in old_streak]
    )
    if not rebuilt and top * p.reach_below >= 1.0:
        candidates, gain = _candidates(z, q, top, old_streak, state.speeds_radps, model, p)
        if candidates:
            scoring = [i for i in candidates if old_streak[i] > 0]
            i = scoring[0] if scoring else max(candidates, key=lambda j: (gain[j], -j))
            trial, normals, support, cols, flat = _reversed(model, z, i)
            t_scales, t_reach, _, _ = _grant(normals, support, _room(support), steps)
            if not flat and _wins(t_scales, t_reach, scales, reach, p.reach_gain):
                streak[i] = old_streak[i] + 1
                if streak[i] >= p.persist_ticks:
                    # Reversed; the new spins' facets (without repeats) are built next tick.
                    spins, scales, a, cache = trial, t_scales, cols, None
                    streak[i] = -p.hold_ticks
            else:
                streak[i] = -p.retry_ticks
    if finite is not None:
        scales = np.where(finite, scales, 0.0)  # (not in place: _grant's may be shared)

    target = scales.dot(steps)  # ndarray.dot: what @ does, for less call overhead (see _grant)
    prev = state.warm
    warm = None
    if prev is not None and prev.a is a and a is z.a:  # same columns, so z.bounds is b
        warm = _solve_warm(a, bound, z.bounds, target, state.prices, prev)
    if warm is not None:
        lam, x, ax = warm
        iterations = 1
        assert prev is not None
        next_warm = _Warm(a, prev.free, prev.factor, ax)
    else:
        lam, x, iterations = _solve(a, bound, target, state.prices)
        s = lam @ a
        free = (s >= 0.0) & (s < bound)
        ax = a @ x
        next_warm = _Warm(a, tuple(free.tolist()), _cholesky((a * free) @ a.T), ax)
    # sigma x w_cap; + 0.0: no -0.0 for a motor at rest. x * (sigma w_cap) is (sigma x) w_cap to
    # the bit (sigma = +-1), one product fewer in the steady tick. (_ZERO: see its comment.)
    speeds = x * (z.spin_cap if spins is z.spins else spins * model.cap_radps) + _ZERO
    achieved = model.row_scale * ax
    return _fields(
        FtAllocation,
        speeds_radps=speeds,
        spins=spins,
        scales=tuple(scales.tolist()),
        wrench=achieved,
        unallocated=_total(demands) - achieved,
        iterations=iterations,
        state=_fields(
            SpinState,
            spins=spins,
            speeds_radps=speeds,
            streak=tuple(streak),
            prices=lam,
            cache=cache,
            warm=next_warm,
        ),
    )


def _normalised(model: FtModel, demands: np.ndarray) -> np.ndarray:
    """demands / row_scale, (L, 4): divided by row_scale repeated L times, kept per L, as numpy
    broadcasting (L, 4) / (4,) costs three times the division itself at this size."""
    n = demands.shape[0]
    rows = model.scale_rows.get(n)
    if rows is None:
        rows = np.tile(model.row_scale, (n, 1))
        if n < 64:
            model.scale_rows[n] = rows
    return demands / rows


def _total(rows: np.ndarray) -> np.ndarray:
    """The layers' total (L, 4) -> (4,), row after row as sum(rows[1:], rows[0]) adds them, on
    plain floats (a numpy reduction, or those row adds, costs more here at L = 3)."""
    if not rows.shape[0]:
        return np.zeros(4)
    first, *rest = rows.tolist()
    t0, t1, t2, t3 = first
    for d0, d1, d2, d3 in rest:
        t0, t1, t2, t3 = t0 + d0, t1 + d1, t2 + d2, t3 + d3
    return np.array([t0, t1, t2, t3])


def _candidates(
    z: _Zonotope,
    q: np.ndarray,
    top: float,
    streak: tuple[int, ...],
    speeds_radps: np.ndarray,
    model: FtModel,
    p: SpinParams,
) -> tuple[list[int], list[float]]:
    """The motors a reversal may be tried on, in order, and each motor's gain: how far reversing
    it moves out the facets that limit (those where q is within rounding of its largest, top):
    slow (last speed at most reverse_below of the cap), live, not holding, and gain > margin.
    Cheapest tests first, each necessary for the next, on plain floats: on one limiting facet
    (where q is top) some motor's gain (which the gain on all of them cannot exceed) beats the
    margin; some motor passes its own conditions; one such motor's gain on that facet beats it.
    Only then are all the limiting facets found. gain is empty when none passes."""
    k = q.argmax()  # a facet where q is top (_grant)
    if z.turn_best[k] <= p.margin:  # no motor moves this limiting facet out enough
        return [], []
    slow = p.reverse_below * model.cap_radps
    ready = [
        i
        for i, (n, v, b) in enumerate(zip(streak, speeds_radps.tolist(), z.bounds))
        if n >= 0 and abs(v) <= slow and b > 0.0
    ]
    if not ready:
        return [], []
    one = z.turn_gain[k].tolist()
    if not any(one[i] > p.margin for i in ready):
        return [], []
    limits = z.turn_gain[q >= top * (1.0 - 1e-9)]  # mostly one facet: no reduction then
    gain = (limits[0] if limits.shape[0] == 1 else limits.min(0)).tolist()
    return [i for i in ready if gain[i] > p.margin], gain


_D = TypeVar("_D")


def _fields(cls: type[_D], **fields: object) -> _D:
    """cls(**fields) for the frozen dataclasses made every tick (FtAllocation, SpinState): their
    own __init__ sets each field through object.__setattr__ (some 0.3 us a field here), so the
    fields go into the new instance's __dict__ at once instead, which makes the same object
    (test_results_are_their_dataclasses)."""
    instance = object.__new__(cls)
    instance.__dict__.update(fields)
    return instance


_BOUNDS: dict[tuple[int, ...], np.ndarray] = {}


def _bound(failed_motors: tuple[int, ...]) -> np.ndarray:
    """b (12,): 1 for a live motor, 0 for a failed one; one read-only array per failed set, so
    the facets' cache is checked by identity."""
    bound = _BOUNDS.get(failed_motors)
    if bound is None:
        bound = np.ones(N_MOTORS)
        for motor in failed_motors:
            bound[int(motor) - 1] = 0.0
        bound.flags.writeable = False
        if len(_BOUNDS) < 4096:  # every failed set of 12 motors fits
            _BOUNDS[failed_motors] = bound
    return bound


def _solve_warm(
    a: np.ndarray,
    bound: np.ndarray,
    bounds: tuple[float, ...],
    target: np.ndarray,
    lam: np.ndarray,
    warm: _Warm,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The steady tick's speed solve: one Newton step with the last tick's Jacobian factor.

    warm holds the last tick's solution, solved with these columns a (bound: b). If the step
    ends with the same motors free, the whole step stayed in one piece of the piecewise quadratic
    dual (each s_i is linear along it, each piece an interval), where one Newton step is exact:
    it is what _solve would do from lam, without building and factoring the Jacobian again.
    The products and the clip x = clip(s, 0, b) in numpy, the 12 motors' free test on plain
    floats (bounds: b as floats).
    Returns (lam, x, A x), or None when that does not hold (then _solve)."""
    step = _chol_solve(warm.factor, (target - warm.ax).tolist())
    lam = lam + np.array(step)
    s = lam.dot(a)  # .dot: what @ does, cheaper (see _grant)
    if tuple([0.0 <= si < bi for si, bi in zip(s.tolist(), bounds)]) != warm.free:
        return None
    x = np.minimum(np.maximum(s, _ZERO), bound)
    ax = a.dot(x)
    grad = target - ax
    if float(grad.dot(grad)) > _GRAD_TOL * _GRAD_TOL:
        return None
    return lam, x, ax


def motor_speeds(speeds_radps: np.ndarray, cap_radps: float, curve: ThrustCurve) -> np.ndarray:
    """Signed speeds to send to the motors for the thrust curve (model.md 3-4).

    linear: as allocated. quadratic (thrust k_f w_cap (w / w_cap)^2): w = sigma sqrt(|omega| w_cap),
    which gives exactly the linear model's thrust and reaction torque, and never exceeds the cap.
    """
    speeds = np.asarray(speeds_radps, dtype=float)
    if curve == "linear":
        return speeds.copy()
    # copysign: sign(omega) sqrt(|omega| w_cap) to the bit in one operation fewer than sign() *
    # (but for a -0.0 speed, which stays -0.0; the allocator never returns one).
    return np.copysign(np.sqrt(np.abs(speeds) * cap_radps), speeds)


def can_hold(
    model: FtModel, failed_motors: Sequence[int], force_n: float, torque_nm: float
) -> bool:
    """Whether the motors not failed still give +-force_n of heave and, beside it, +-torque_nm of
    yaw (N, N m): each of the four sign pairs gets its whole share as layers [heave, yaw] in the
    zonotope of start_spins for the failed set, the spins with the most heave both ways that
    single reversals from the pair law's reach (the allocator reverses one motor at a time, when
    that wins, and depth is its first layer). Not the pair law's spins themselves: with M5..M8
    gone they give no yaw at all beside 0.02 N of heave, where start_spins give 0.0043 N m
    (some 10 ms: when the failed set changes, not for every tick)."""
    bound = np.ones(N_MOTORS)
    for motor in failed_motors:
        bound[int(motor) - 1] = 0.0
    z = _zonotope(model, start_spins(model, failed_motors), bound)
    for heave in (force_n, -force_n):
        for yaw in (torque_nm, -torque_nm):
            steps = np.array([[0.0, 0.0, 0.0, heave], [yaw, 0.0, 0.0, 0.0]]) / model.row_scale
            scales, _, _, _ = _grant(z.normals, z.support, z.room, steps)
            if not bool(np.all(scales >= 1.0 - _SHARE_TOL)):
                return False
    return True


# [tau_z, Fx, Fy, Fz] axes axis_limits reaches along: heave up, heave down, yaw +, yaw -.
_AXES = np.array(
    [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0], [1.0, 0.0, 0.0, 0.0], [-1.0, 0, 0, 0]]
)


def _reaches(model: FtModel, patterns: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """(P, 4): how far each spin pattern's zonotope reaches along _AXES (normalised units).

    min over the triples' normals c (both signs) with c.e > 0 of h(c) / c.e; a triple holding a
    failed motor gives a plane that is no facet, but h(c) still bounds c.w, so it does no harm."""
    tri = model.triples
    raw = model.normals0[None] + np.einsum("ptk,tkj->ptj", patterns[:, tri], model.normals_spin)
    yaw = np.zeros((patterns.shape[0], 4, N_MOTORS))
    yaw[:, 0, :] = patterns * model.spin_yaw
    p = np.einsum("ptj,pji->pti", raw, model.thrust_cols[None] + yaw)
    out = np.empty((patterns.shape[0], len(_AXES)))
    for sign in (1.0, -1.0):
        support = np.maximum(sign * p, 0.0) @ bound  # (P, T)
        rise = sign * (raw @ _AXES.T)  # (P, T, 4)
        ratio = np.where(
            rise > 1e-12, support[..., None] / np.where(rise > 1e-12, rise, 1.0), np.inf
        )
        out = ratio.min(1) if sign > 0 else np.minimum(out, ratio.min(1))
    return out


_AXIS_LIMITS: dict[tuple[int, ...], tuple[float, float, float]] = {}


def axis_limits(model: FtModel, failed_motors: Sequence[int] = ()) -> tuple[float, float, float]:
    """The largest heave force up and down (N, body +z and -z) and yaw torque (N m, either sense)
    the motors not failed give, the other three of [tau_z, Fx, Fy, Fz] held at zero, over the spin
    choices (model.md 6: 0.1044 N and 0.0228 N m with all 12).

    Per axis, from the pair law's spins (where the allocator starts), the best of the 12 single
    reversals is taken while it reaches further: the allocator too reverses one motor at a time
    when that wins, and with all 12 motors, M5 or a HAT gone this ends at the best of all 4096
    patterns (tests/unit/test_authority.py). Reversing every motor mirrors the yaw, so either
    sense of yaw is the larger found. Cached per failed set (some 10 ms to build; not per tick).
    If the live columns span less than R^4 (no facets from triples), the answer is 0 on every axis.
    """
    key = tuple(sorted({int(m) for m in failed_motors}))
    cached = _AXIS_LIMITS.get(key)
    if cached is not None:
        return cached
    bound = _bound(key)
    live = bound > 0.0
    cols = np.hstack([model.columns(np.ones(N_MOTORS)), model.columns(-np.ones(N_MOTORS))])
    reach = np.zeros(len(_AXES))
    if np.linalg.matrix_rank(cols[:, np.tile(live, 2)]) == 4:
        flips = 1.0 - 2.0 * np.eye(N_MOTORS)
        for k in range(len(_AXES)):
            spins = SpinState.initial().spins.astype(float)
            reach[k] = _reaches(model, spins[None], bound)[0, k]
            while True:
                trial = _reaches(model, spins[None] * flips, bound)[:, k]
                best = int(trial.argmax())
                if trial[best] <= reach[k] * (1.0 + 1e-9):
                    break
                spins, reach[k] = spins * flips[best], float(trial[best])
    fz = model.row_scale[3]
    limits = (
        float(reach[0] * fz),
        float(reach[1] * fz),
        float(reach[2:].max() * model.row_scale[0]),
    )
    if len(_AXIS_LIMITS) < 4096:
        _AXIS_LIMITS[key] = limits
    return limits


def present_limits(model: FtModel, state: SpinState) -> tuple[float, float, float] | None:
    """What the present spins give, as axis_limits counts (heave up, heave down, N; yaw, N m, the
    smaller sense), from the facets the state keeps; None before the first allocation or on the
    tick after a reversal (no facets kept yet). A reversal needs a slow motor, so while a move
    holds the motors fast these are what the allocator can give, e.g. to brake with."""
    z = state.cache
    if z is None:
        return None
    # per_room rows are c_j / room: the reach along +axis j is 1 / their largest, along -axis
    # -1 / their smallest (0 if no facet bounds it, which for a zonotope means a flat one).
    top, bottom = z.per_room.max(axis=1), -z.per_room.min(axis=1)
    up, down, yaw_plus, yaw_minus = (
        1.0 / q if q > 0.0 else 0.0 for q in (top[3], bottom[3], top[0], bottom[0])
    )
    fz, tz = model.row_scale[3], model.row_scale[0]
    return float(fz * up), float(fz * down), float(tz * min(yaw_plus, yaw_minus))


def start_spins(model: FtModel, failed_motors: Sequence[int] = ()) -> np.ndarray:
    """Spins to start from with the motors at rest: from the pair law's, single reversals taken
    one by one while they raise (in this order) the weaker heave sense, the two senses' sum, the
    weaker yaw sense. Depth moves then get the most heave both ways at once (with all 12 motors:
    M5 and M10 reversed give 0.1044 N up and down against the pair law spins' 0.0968 N, and
    0.0078 N m of yaw either way against 0.0070), where the allocator would reverse a motor
    only while it is slow. Some 10 ms: at start-up, not per tick."""
    bound = _bound(tuple(sorted({int(m) for m in failed_motors})))
    spins = SpinState.initial().spins.astype(float)
    flips = 1.0 - 2.0 * np.eye(N_MOTORS)

    def scores(patterns: np.ndarray) -> list[tuple[float, ...]]:
        reach = np.round(_reaches(model, patterns, bound), 9)  # ties within rounding are ties
        return [(min(r[:2]), round(r[0] + r[1], 9), min(r[2:])) for r in reach.tolist()]

    best = scores(spins[None])[0]
    while True:
        trial = scores(spins[None] * flips)
        i = max(range(N_MOTORS), key=lambda j: trial[j])
        if trial[i] <= best:
            return spins
        spins, best = spins * flips[i], trial[i]
