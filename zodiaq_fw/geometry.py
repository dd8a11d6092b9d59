"""Geometry of the dodecahedral shell and the effectiveness matrices of the paper's pair mixing.

docs/model.md sections 2 and 4. Body frame: z_B through M1's face, y_B through M3's azimuth.
Pair k (0-based here) is motors (2k+1, 2k+2) with axis a_k = n_(2k+1) and spin sign s_k.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

N_MOTORS = 12
N_PAIRS = 6
PAIR_SPIN_SIGNS = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
_FACE_ELEVATION_RAD = math.atan(0.5)


def face_normals_rule() -> np.ndarray:
    """Outward unit normals n_1..n_12 (rows) by the rule of model.md section 2."""
    normals = np.zeros((N_MOTORS, 3))
    normals[0] = (0.0, 0.0, 1.0)
    normals[1] = (0.0, 0.0, -1.0)
    ce, se = math.cos(_FACE_ELEVATION_RAD), math.sin(_FACE_ELEVATION_RAD)
    for k in range(2, 7):
        az = math.radians(90.0 + (k - 2) * 72.0)
        upper = np.array([ce * math.cos(az), ce * math.sin(az), se])
        normals[2 * k - 2] = upper
        normals[2 * k - 1] = -upper
    return normals


def pair_wrench_matrix(
    normals: np.ndarray, k_f: float, k_q: float, cm_offset_m: np.ndarray
) -> np.ndarray:
    """B (6x6): wrench [tau; F] about the CM (body frame) per unit pair input Omega_k, rad/s.

    Thrust acts through the GC, so its moment about the CM is -r_G x f; the reaction torque
    -k_q omega n follows the spin (model.md sections 3-4).
    """
    r_g = np.asarray(cm_offset_m, dtype=float)
    b = np.zeros((6, N_PAIRS))
    for k in range(N_PAIRS):
        axis = normals[2 * k]
        force = -k_f * axis
        b[:3, k] = -np.cross(r_g, force) - k_q * PAIR_SPIN_SIGNS[k] * axis
        b[3:, k] = force
    return b


@dataclass(frozen=True)
class PairMixingModel:
    """What the allocator needs: CK2 = rows (tau_z, Fx, Fy, Fz) of B, and its pseudo-inverse."""

    ck2: np.ndarray  # 4x6, [N m; N] per rad/s
    ck2_pinv: np.ndarray  # 6x4, rad/s per [N m; N]

    @functools.cached_property
    def pinv_rows(self) -> tuple[tuple[float, float, float, float], ...]:
        """ck2_pinv's rows as floats, for the allocator's per-tick products."""
        return tuple((a, b, c, d) for a, b, c, d in self.ck2_pinv.tolist())

    @functools.cached_property
    def ck2_rows(self) -> tuple[tuple[float, ...], ...]:
        """ck2's rows as floats, for the achieved wrench each tick."""
        return tuple(map(tuple, self.ck2.tolist()))

    @classmethod
    def build(
        cls, normals: np.ndarray, k_f: float, k_q: float, cm_offset_m: np.ndarray
    ) -> PairMixingModel:
        b = pair_wrench_matrix(normals, k_f, k_q, cm_offset_m)
        ck2 = b[[2, 3, 4, 5], :]
        return cls(ck2=ck2, ck2_pinv=np.linalg.pinv(ck2))
