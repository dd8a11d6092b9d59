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
from dataclasses import dataclass
from typing import Literal

import numpy as np

from zodiaq_fw.geometry import N_MOTORS, N_PAIRS, PAIR_SPIN_SIGNS, PairMixingModel

ThrustCurve = Literal["linear", "quadratic"]


@dataclass(frozen=True)
class Allocation:
    """Result of one allocation.

    pair_inputs_radps: Omega (6,), in linear-model units.
    scales: share alpha in [0, 1] granted to each demand layer, in the order given.
    wrench: achieved [tau_z, Fx, Fy, Fz] (N m, N; body frame, about the CM) per the model.
    """

    pair_inputs_radps: np.ndarray
    scales: tuple[float, ...]
    wrench: np.ndarray


def _feasible_share(base: np.ndarray, step: np.ndarray, limit: float) -> float:
    """Largest alpha in [0, 1] with |base + alpha step| <= limit for all (base already inside)."""
    alpha = 1.0
    for b, d in zip(base, step):
        if d > 0.0:
            alpha = min(alpha, (limit - b) / d)
        elif d < 0.0:
            alpha = min(alpha, (-limit - b) / d)
    return max(alpha, 0.0)


def allocate(
    model: PairMixingModel, layers: Sequence[np.ndarray], limit_radps: float
) -> Allocation:
    """Allocate wrench layers [tau_z, Fx, Fy, Fz] (priority order) to pair inputs within the box."""
    omega = np.zeros(N_PAIRS)
    scales = []
    for wrench in layers:
        step = model.ck2_pinv @ np.asarray(wrench, dtype=float)
        alpha = _feasible_share(omega, step, limit_radps)
        omega = omega + alpha * step
        scales.append(alpha)
    return Allocation(pair_inputs_radps=omega, scales=tuple(scales), wrench=model.ck2 @ omega)


def pair_inputs_to_speeds(
    pair_inputs_radps: np.ndarray, cap_radps: float, curve: ThrustCurve
) -> np.ndarray:
    """Signed speeds of the 12 motors (rad/s): one motor per pair, spin sign s_k (model.md 4).

    With a quadratic thrust curve matched to the linear model at the cap speed (f = k_f w_cap
    (w/w_cap)^2), the speed w = sqrt(|Omega| w_cap) gives exactly the linear model's thrust and
    reaction torque, so the allocation stays linear in Omega.
    """
    speeds = np.zeros(N_MOTORS)
    for k, value in enumerate(pair_inputs_radps):
        magnitude = abs(float(value))
        if curve == "quadratic":
            magnitude = math.sqrt(magnitude * cap_radps)
        motor = 2 * k if value >= 0.0 else 2 * k + 1
        speeds[motor] = PAIR_SPIN_SIGNS[k] * magnitude
    return speeds
