"""Dodecahedron face normals and the pair-mixing matrices against docs/model.md sections 2-4."""

import numpy as np
import pytest

from zodiaq_fw.control.allocation import allocate, pair_inputs_to_speeds
from zodiaq_fw.geometry import (
    N_MOTORS,
    PAIR_SPIN_SIGNS,
    PairMixingModel,
    face_normals_rule,
    pair_wrench_matrix,
)

# model.md section 2, table of n_i in the body frame (rows M1..M12).
NORMALS_TABLE = np.array(
    [
        (0.0, 0.0, 1.0),
        (0.0, 0.0, -1.0),
        (0.0, 0.89443, 0.44721),
        (0.0, -0.89443, -0.44721),
        (-0.85065, 0.27639, 0.44721),
        (0.85065, -0.27639, -0.44721),
        (-0.52573, -0.72361, 0.44721),
        (0.52573, 0.72361, -0.44721),
        (0.52573, -0.72361, 0.44721),
        (-0.52573, 0.72361, -0.44721),
        (0.85065, 0.27639, 0.44721),
        (-0.85065, -0.27639, -0.44721),
    ]
)
# model.md section 4: pinv(CK2) with the authors' coefficients, columns (tau_z, Fx, Fy, Fz).
GOLDEN_PINV_AUTHORS = np.array(
    [
        [-60.5607, -0.8581, -1.1811, -5.3041],
        [45.1392, 0.6396, -5.9766, -5.1892],
        [-20.1869, 6.2353, -2.5126, -2.6411],
        [85.5130, 5.2422, 7.2152, -6.7641],
        [-20.1869, -4.3165, 5.1537, -2.6411],
        [45.1392, -5.8818, -1.2386, -5.1892],
    ]
)
AUTHORS_KF, AUTHORS_KQ = 0.06522, 0.00636
PROJECT_KF, PROJECT_KQ = 3.313e-3, 3.231e-4
CM_OFFSET_M = np.array([0.0, 0.0, -0.035])
CAP_RADPS = 0.8 * 13.614


def _independent_pair_matrix(spin_signs: np.ndarray, k_f: float, k_q: float) -> np.ndarray:
    """B per model.md 4, written out: column k = [-k_f d (e_z x a_k) - k_q s_k a_k; -k_f a_k]."""
    d_m = 0.035
    e_z = np.array([0.0, 0.0, 1.0])
    b = np.zeros((6, 6))
    for k in range(6):
        a_k = NORMALS_TABLE[2 * k]
        b[:3, k] = -k_f * d_m * np.cross(e_z, a_k) - k_q * spin_signs[k] * a_k
        b[3:, k] = -k_f * a_k
    return b


def test_normals_equal_model_table() -> None:
    got = face_normals_rule()
    assert got.shape == (N_MOTORS, 3), f"want shape (12, 3), got {got.shape}"
    for i in range(N_MOTORS):
        assert np.allclose(got[i], NORMALS_TABLE[i], atol=5e-6), (
            f"M{i + 1}: want {NORMALS_TABLE[i]}, got {np.round(got[i], 5)}"
        )


def test_normals_are_unit_and_isotropic() -> None:
    n = face_normals_rule()
    norms = np.linalg.norm(n, axis=1)
    assert np.allclose(norms, 1.0, atol=1e-12), f"want unit normals, got norms {norms}"
    scatter = n.T @ n  # sum of n_i n_i^T
    assert np.allclose(scatter, 4.0 * np.eye(3), atol=1e-12), f"want 4 I, got\n{scatter}"


def test_opposite_pairs() -> None:
    n = face_normals_rule()
    for k in range(6):
        upper, lower = n[2 * k], n[2 * k + 1]
        assert np.allclose(lower, -upper, atol=1e-12), (
            f"M{2 * k + 2}: want -n_{2 * k + 1} = {-upper}, got {lower}"
        )
        assert upper[2] > 0.0, f"M{2 * k + 1} should be in the upper hemisphere, got n_z {upper[2]}"


def test_pair_matrix_matches_written_out_formula() -> None:
    got = pair_wrench_matrix(face_normals_rule(), AUTHORS_KF, AUTHORS_KQ, CM_OFFSET_M)
    want = _independent_pair_matrix(PAIR_SPIN_SIGNS, AUTHORS_KF, AUTHORS_KQ)
    assert np.allclose(got, want, atol=1e-6), f"want\n{want}\ngot\n{got}"
    assert np.linalg.matrix_rank(got) == 6, f"want rank 6, got {np.linalg.matrix_rank(got)}"


def test_golden_pinv_with_authors_coefficients() -> None:
    model = PairMixingModel.build(face_normals_rule(), AUTHORS_KF, AUTHORS_KQ, CM_OFFSET_M)
    got = model.ck2_pinv
    assert got.shape == (6, 4), f"want (6, 4), got {got.shape}"
    worst = np.max(np.abs(got - GOLDEN_PINV_AUTHORS))
    assert worst < 1e-3, (
        f"want golden pinv to 1e-3, worst deviation {worst}\ngot\n{np.round(got, 4)}"
    )


def test_golden_pinv_scales_with_project_coefficients() -> None:
    model = PairMixingModel.build(face_normals_rule(), PROJECT_KF, PROJECT_KQ, CM_OFFSET_M)
    want = GOLDEN_PINV_AUTHORS / 0.0508
    rel = np.max(np.abs(model.ck2_pinv - want) / np.abs(want))
    assert rel < 1e-3, f"want golden/0.0508 to 0.1%, worst relative deviation {rel:.2e}"


def test_ck2_rows_are_tau_z_and_force() -> None:
    b = pair_wrench_matrix(face_normals_rule(), PROJECT_KF, PROJECT_KQ, CM_OFFSET_M)
    model = PairMixingModel.build(face_normals_rule(), PROJECT_KF, PROJECT_KQ, CM_OFFSET_M)
    assert np.array_equal(model.ck2, b[[2, 3, 4, 5]]), f"want rows 2..5 of B, got\n{model.ck2}"


def test_singular_values_of_ck2() -> None:
    model = PairMixingModel.build(face_normals_rule(), AUTHORS_KF, AUTHORS_KQ, CM_OFFSET_M)
    got = np.linalg.svd(model.ck2, compute_uv=False)
    want = np.array([0.0923, 0.0922, 0.0922, 0.0079])
    assert np.allclose(got, want, atol=5e-5), f"want {want}, got {np.round(got, 5)}"


def test_equal_spin_signs_lose_yaw() -> None:
    b_equal = _independent_pair_matrix(np.ones(6), AUTHORS_KF, AUTHORS_KQ)
    ck2_equal = b_equal[[2, 3, 4, 5]]
    rank = np.linalg.matrix_rank(ck2_equal, tol=1e-9)
    assert rank == 3, f"want rank 3 with equal spin signs, got {rank}"
    ratio = ck2_equal[0] / ck2_equal[3]
    assert np.allclose(ratio, AUTHORS_KQ / AUTHORS_KF), (
        f"want the yaw row = k_q/k_f x heave row, got ratios {ratio}"
    )
    b_alt = _independent_pair_matrix(PAIR_SPIN_SIGNS, AUTHORS_KF, AUTHORS_KQ)
    rank_alt = np.linalg.matrix_rank(b_alt[[2, 3, 4, 5]], tol=1e-9)
    assert rank_alt == 4, f"want rank 4 with alternating signs, got {rank_alt}"


def test_pure_x_demand_runs_the_papers_most_active_motors() -> None:
    model = PairMixingModel.build(face_normals_rule(), PROJECT_KF, PROJECT_KQ, CM_OFFSET_M)
    result = allocate(model, [np.array([0.0, 0.05, 0.0, 0.0])], CAP_RADPS)
    speeds = pair_inputs_to_speeds(result.pair_inputs_radps, CAP_RADPS, "linear")
    running = {i + 1 for i in range(N_MOTORS) if speeds[i] != 0.0}
    # One motor per pair: six run. The paper's five "most active" are the five fastest; the
    # minimum-norm solution also turns M3 at about 10% of the cap.
    assert running == {2, 3, 5, 7, 10, 12}, f"want M2, M3, M5, M7, M10, M12 running, got {running}"
    fastest = {int(i) + 1 for i in np.argsort(-np.abs(speeds))[:5]}
    assert fastest == {2, 5, 7, 10, 12}, f"want M2, M5, M7, M10, M12 most active, got {fastest}"


@pytest.mark.parametrize("motor", [6, 8, 9, 11])
def test_paper_minus_x_motors(motor: int) -> None:
    # f_i = -k_f |omega_i| n_i: the flagellum pushes the robot away from its face.
    thrust_dir = -face_normals_rule()[motor - 1]
    assert thrust_dir[0] < -0.5, f"M{motor}: want thrust towards -x, got direction {thrust_dir}"


def test_only_paper_minus_x_motors_push_hard_to_minus_x() -> None:
    thrust_x = -face_normals_rule()[:, 0]
    got = {i + 1 for i in range(N_MOTORS) if thrust_x[i] < -0.5}
    assert got == {6, 8, 9, 11}, f"want M6, M8, M9, M11, got {got}"
