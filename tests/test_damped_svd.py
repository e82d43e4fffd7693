"""The damped task-space inverse, against an analytic case.

The case: B_s = U S V^T with U (n x 3) orthonormal columns and
V S^2 V^T = C, a correlation matrix (unit diagonal) whose eigenvalues and
eigenvectors are known in closed form::

    C = [[1, c, 0], [c, 1, 0], [0, 0, 1]]:
        1 + c along (1, 1, 0) / sqrt(2), 1 along (0, 0, 1),
        1 - c along (1, -1, 0) / sqrt(2).

So B_s has unit-norm columns and singular values sqrt(1 + c), 1,
sqrt(1 - c). With M = L L^T and column scales d, J^T = L B_s diag(1 / d):
then L^-1 J^T = B_s diag(1 / d), its Jacobi scaling is d, and
J M^-1 J^T = diag(1 / d) C diag(1 / d).
"""

import numpy as np
import pytest

from lwr_safety.damped_svd import (
    EIGEN_FLOOR,
    DampedSvd,
    damped_squares,
    dynamically_consistent_terms,
    jacobi_scaling,
)

pytestmark = pytest.mark.unit

N = 7
SQRT_HALF = np.sqrt(0.5)
V = np.array([[SQRT_HALF, 0.0, SQRT_HALF], [SQRT_HALF, 0.0, -SQRT_HALF], [0, 1, 0]])
"""The eigenvectors of C, by column, for the eigenvalues 1 + c, 1, 1 - c."""


def _case(c, seed=3):
    """(J, L, d, U) of the analytic case."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(N, N))
    L = np.linalg.cholesky(A @ A.T + N * np.eye(N))
    U, _ = np.linalg.qr(rng.normal(size=(N, 3)))
    S = np.sqrt([1.0 + c, 1.0, 1.0 - c])
    B_s = U @ np.diag(S) @ V.T
    d = np.array([2.0, 0.05, 30.0])  # Units of very different sizes.
    J = (L @ B_s / d).T
    return J, L, d, U


def _close(actual, expected, rtol):
    """Equal to ``rtol`` relative to the largest entry (zeros have rounding)."""
    expected = np.asarray(expected)
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


def _lambda(d, squares):
    """D V diag(1 / squares) V^T D."""
    return (d[:, None] * V) @ np.diag(1.0 / np.asarray(squares)) @ (V.T * d)


def test_the_case_is_what_it_claims():
    J, L, d, _ = _case(0.3)
    M_inv = np.linalg.inv(L @ L.T)
    C = np.array([[1, 0.3, 0], [0.3, 1, 0], [0, 0, 1]])
    _close(J @ M_inv @ J.T, C / np.outer(d, d), 1e-12)


def test_jacobi_scaling_gives_unit_columns():
    J, L, d, _ = _case(0.3)
    np.testing.assert_allclose(jacobi_scaling(np.linalg.solve(L, J.T)), d, rtol=1e-12)


def test_singular_values_are_the_constructed_ones():
    c = 0.6
    J, L, _, _ = _case(c)
    svd = DampedSvd(J, L, np.linalg.inv(L), 0.0)
    np.testing.assert_allclose(svd.s, np.sqrt([1 + c, 1, 1 - c]), rtol=1e-12)
    assert not svd.damped


def test_undamped_terms_are_the_exact_inverse():
    J, L, d, _ = _case(0.6)
    M_inv = np.linalg.inv(L @ L.T)
    terms = dynamically_consistent_terms(J, L, 1e-6)
    C = np.array([[1, 0.6, 0], [0.6, 1, 0], [0, 0, 1]])
    _close(terms.Lambda, np.outer(d, d) * np.linalg.inv(C), 1e-10)
    _close(terms.Lambda, _lambda(d, [1.6, 1.0, 0.4]), 1e-10)
    _close(terms.H_M, terms.Lambda @ J @ M_inv, 1e-10)
    # Dynamic consistency: a null-space torque gives no task acceleration.
    residue = J @ M_inv @ terms.null_projector
    assert np.max(np.abs(residue)) < 1e-12 * np.max(np.abs(J @ M_inv))
    assert not terms.damped


def test_damping_floors_the_small_singular_value():
    c, delta = 0.999, 1e-2
    J, L, d, U = _case(c)
    terms = dynamically_consistent_terms(J, L, delta)
    floor = delta * (1 + c)
    assert 1 - c < floor  # The case is damped...
    assert terms.damped
    _close(terms.Lambda, _lambda(d, [1 + c, 1.0, floor]), 1e-9)
    # ... and I - J^T H_M = I - L U diag(s^2 / max(s^2, floor)) U^T L^-1.
    # U's columns are the left singular vectors, in descending order.
    ratios = np.array([1.0, 1.0, (1 - c) / floor])
    P = np.eye(N) - L @ U @ np.diag(ratios) @ U.T @ np.linalg.inv(L)
    _close(terms.null_projector, P, 1e-9)


def test_zero_damping_still_has_the_floor():
    # c = 1: the first two task rows are parallel, the third singular value 0.
    J, L, d, _ = _case(1.0)
    terms = dynamically_consistent_terms(J, L, 0.0)
    assert terms.damped and np.all(np.isfinite(terms.Lambda))
    expected = _lambda(d, [2.0, 1.0, EIGEN_FLOOR * 2.0])
    _close(terms.Lambda, expected, 1e-6)


def test_a_lost_row_keeps_scale_one_and_is_damped():
    J, L, _, _ = _case(0.3)
    J[1] = 0.0
    B = np.linalg.solve(L, J.T)
    assert jacobi_scaling(B)[1] == 1.0
    terms = dynamically_consistent_terms(J, L, 1e-4)
    assert terms.damped and np.all(np.isfinite(terms.Lambda))


@pytest.mark.parametrize(
    "s, delta, squares, damped",
    [
        ([2.0, 1.0, 0.5], 0.01, [4.0, 1.0, 0.25], False),
        ([2.0, 1.0, 0.2], 0.01, [4.0, 1.0, 0.04], False),
        ([2.0, 1.0, 0.1], 0.1, [4.0, 1.0, 0.4], True),
        ([1.0, 0.0], 0.0, [1.0, EIGEN_FLOOR], True),
    ],
)
def test_damped_squares(s, delta, squares, damped):
    result, was_damped = damped_squares(s, delta)
    np.testing.assert_allclose(result, squares, rtol=1e-15)
    assert was_damped == damped
