"""Wrench allocation: the paper's pair mixing with prioritised, direction-preserving saturation.

docs/model.md section 4. The allocator works on the six fictitious pair inputs Omega_k (rad/s,
in the linear thrust model's units) with the box |Omega_k| <= cap speed, then maps each pair onto
one real motor. Demands come as layers in priority order (depth, heading, planar): each layer gets
the largest share alpha in [0, 1] of its own wrench that still fits beside the layers before it, so
a layer is scaled, never bent (clipping motor by motor would leak a pure-x demand into Fy and Fz),
and planar motion yields to depth and heading when the motors saturate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from zodiaq_fw.geometry import N_MOTORS, N_PAIRS, PAIR_SPIN_SIGNS, PairMixingModel

ThrustCurve = Literal["linear", "quadratic"]
_SPIN_SIGNS = tuple(PAIR_SPIN_SIGNS.tolist())  # as floats: indexing the numpy array costs more


@dataclass(frozen=True)
class Allocation:
    """Result of one allocation.

    pair_inputs_radps: Omega (6,), in linear-model units.
    scales: share alpha in [0, 1] granted to each demand layer, in the order given.
    """

    pair_inputs_radps: tuple[float, ...]
    scales: tuple[float, ...]
    model: PairMixingModel = field(repr=False, compare=False)

    @property
    def wrench(self) -> tuple[float, float, float, float]:
        """Achieved [tau_z, Fx, Fy, Fz] (N m, N; body frame, about the CM) per the model: CK2 Omega,
        on plain floats (numpy's per-call cost exceeds a 4x6 product)."""
        o0, o1, o2, o3, o4, o5 = self.pair_inputs_radps
        # Each row's sum written out rather than sum() over a zip (four calls of each a tick):
        # the same additions in the same order, from sum()'s start of 0 (which also makes a row
        # of -0.0 products 0.0).
        tz, fx, fy, fz = [
            0.0 + c0 * o0 + c1 * o1 + c2 * o2 + c3 * o3 + c4 * o4 + c5 * o5
            for c0, c1, c2, c3, c4, c5 in self.model.ck2_rows
        ]
        return tz, fx, fy, fz


def _feasible_share(base: Sequence[float], step: Sequence[float], limit: float) -> float:
    """Largest alpha in [0, 1] with |base + alpha step| <= limit for all (base already inside)."""
    alpha = 1.0
    for b, d in zip(base, step):
        if d > 0.0:
            share = (limit - b) / d
        elif d < 0.0:
            share = (-limit - b) / d
        else:
            continue
        if share < alpha:  # min() and max() as comparisons: the builtins' calls cost more
            alpha = share
    return 0.0 if 0.0 > alpha else alpha


def allocate(
    model: PairMixingModel, layers: Sequence[Sequence[float]], limit_radps: float
) -> Allocation:
    """Allocate wrench layers [tau_z, Fx, Fy, Fz] (priority order) to pair inputs within the box.

    Each layer's step is CK2^+ w, on plain floats: numpy's per-call cost exceeds a 6x4 product.
    """
    omega = [0.0] * N_PAIRS
    scales = []
    for wrench in layers:
        w0, w1, w2, w3 = wrench
        if not (w0 or w1 or w2 or w3):
            scales.append(1.0)  # nothing asked: it fits whole and moves nothing
            continue
        step = [r0 * w0 + r1 * w1 + r2 * w2 + r3 * w3 for r0, r1, r2, r3 in model.pinv_rows]
        alpha = _feasible_share(omega, step, limit_radps)
        omega = [o + alpha * d for o, d in zip(omega, step)]
        scales.append(alpha)
    return Allocation(pair_inputs_radps=tuple(omega), scales=tuple(scales), model=model)


def pair_inputs_to_speeds(
    pair_inputs_radps: Sequence[float], cap_radps: float, curve: ThrustCurve
) -> np.ndarray:
    """pair_speeds as an array."""
    return np.array(pair_speeds(pair_inputs_radps, cap_radps, curve))


def pair_speeds(
    pair_inputs_radps: Sequence[float], cap_radps: float, curve: ThrustCurve
) -> list[float]:
    """Signed speeds of the 12 motors (rad/s): one motor per pair, spin sign s_k (model.md 4).

    With a quadratic thrust curve matched to the linear model at the cap speed (f = k_f w_cap
    (w/w_cap)^2), the speed w = sqrt(|Omega| w_cap) gives exactly the linear model's thrust and
    reaction torque, so the allocation stays linear in Omega.
    """
    speeds = [0.0] * N_MOTORS
    quadratic = curve == "quadratic"
    for k, value in enumerate(map(float, pair_inputs_radps)):
        magnitude = abs(value)
        if quadratic:
            magnitude = math.sqrt(magnitude * cap_radps)
        motor = 2 * k if value >= 0.0 else 2 * k + 1
        speeds[motor] = _SPIN_SIGNS[k] * magnitude
    return speeds


def pair_axis_limits(model: PairMixingModel, limit_radps: float) -> tuple[float, float, float]:
    """The largest heave force up and down (N, body z) and yaw torque (N m) the pair law gives
    alone on its axis: the demand is scaled until the first pair input reaches the cap (model.md
    4: 0.0818 N, 0.00647 N m). The law is symmetric, so up and down are equal."""
    pinv = model.ck2_pinv
    fz = limit_radps / float(np.abs(pinv[:, 3]).max())
    return fz, fz, limit_radps / float(np.abs(pinv[:, 0]).max())
