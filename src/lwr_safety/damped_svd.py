"""The damped task-space inverse of eq. (18), from a Jacobi-scaled thin SVD.

For a task Jacobian J (m x n, m <= n) and the mass matrix M = L L^T, the
task-space inertia Lambda = (J M^-1 J^T)^-1 and the dynamically consistent
inverse H_M = Lambda J M^-1 are computed without forming J M^-1 J^T, whose
condition number is large even far from singularities (the rows mix metres
and radians, and the wrist's inertia is tiny). With B = L^-1 J^T (n x m),
its columns are scaled to unit norm, B_s = B D (Jacobi scaling: it makes the
damping below independent of units), and B_s = U S V^T (thin SVD). Then::

    Lambda = D V S^-2 V^T D,  H_M = D V S^-1 U^T L^-1,
    I - J^T H_M = L (I - U U^T) L^-1.

Damping: each squared singular value s_i^2 of B_s (an eigenvalue of the
scaled J M^-1 J^T, whose largest is between 1 and m) is replaced by
max(s_i^2, delta s_1^2), delta the singularity damping (floored at
:data:`EIGEN_FLOOR`). Far from singularities (all s_i^2 >= delta s_1^2)
nothing changes and the projection is exactly dynamically consistent; near a
kinematic singularity Lambda stays bounded (by D^2 / (delta s_1^2)), the
task is tracked only approximately in the nearly lost direction, and the
null-space filter leaks a little into the task. Lambda is a continuous
function of the state and is never NaN.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

EIGEN_FLOOR = 1e-14
"""Relative floor of the damped squared singular values, used even when the
damping is 0."""

LOST_ROW = 1e-12
"""A task row whose column of B has a norm below this fraction of the
largest is exactly lost (e.g. the stretched arm's radial direction)."""


def jacobi_scaling(B: np.ndarray) -> np.ndarray:
    """The column scales d of B (n x m) that give its columns unit norm.

    A column that is exactly lost (norm below :data:`LOST_ROW` times the
    largest) keeps scale 1: its singular value is then 0 and is damped.

    Returns:
        d, m values: B * d has unit-norm columns (but the lost ones).
    """
    norms = [math.sqrt(x) for x in (B * B).sum(axis=0).tolist()]
    lost = LOST_ROW * max(norms)
    return np.array([1.0 / x if x > lost else 1.0 for x in norms])


def damped_squares(s, singularity_damping: float) -> tuple[np.ndarray, bool]:
    """The damped squared singular values max(s_i^2, delta s_1^2).

    Args:
        s: singular values, descending, m values.
        singularity_damping: delta >= 0 (dimensionless), floored at
            :data:`EIGEN_FLOOR`.

    Returns:
        (the m damped squares, whether the floor changed any of them).
    """
    s = list(s)
    floor = max(float(singularity_damping), EIGEN_FLOOR) * (s[0] * s[0])
    return np.array([max(x * x, floor) for x in s]), s[-1] * s[-1] < floor


class DampedSvd:
    """The damped, Jacobi-scaled thin SVD B_s = L^-1 J^T D = U S V^T.

    Args:
        J: the task Jacobian, m x n, m <= n.
        L: the lower Cholesky factor of M(q), n x n.
        L_inv: L^-1, n x n.
        singularity_damping: delta >= 0, dimensionless.

    Attributes:
        s: the singular values, m values, descending.
        s2_damped: max(s_i^2, floor), m values (see :func:`damped_squares`).
        damped: whether the floor changed any s_i^2.
        DV: D V, m x m.
        Linv_T_U: L^-T U, n x m.
        Lambda: D V diag(1 / s2_damped) V^T D, symmetrized, m x m.
        null_projector: I - J^T H_M = I - L U diag(s^2 / s2_damped) U^T L^-1.
    """

    def __init__(self, J, L, L_inv, singularity_damping: float):
        B = L_inv @ J.T
        d = jacobi_scaling(B)
        U, self.s, Vt = np.linalg.svd(B * d, full_matrices=False)
        self.s2_damped, self.damped = damped_squares(
            self.s.tolist(), singularity_damping
        )
        self.DV = d[:, None] * Vt.T
        Lambda = (self.DV / self.s2_damped) @ self.DV.T
        self.Lambda = 0.5 * (Lambda + Lambda.T)
        self.Linv_T_U = L_inv.T @ U  # (L^-T U)^T = U^T L^-1.
        L_U = L @ U
        if self.damped:  # Otherwise s^2 / s2_damped is exactly 1.
            L_U = L_U * (self.s * self.s / self.s2_damped)
        self.null_projector = np.eye(L.shape[0]) - L_U @ self.Linv_T_U.T

    @property
    def H_M(self) -> np.ndarray:
        """The damped dynamically consistent inverse of J^T, m x n."""
        return (self.DV * (self.s / self.s2_damped)) @ self.Linv_T_U.T


@dc.dataclass
class TaskDynamics:
    """The task-space terms of eq. (18) for one task Jacobian J (m x n).

    Attributes:
        Lambda: the task-space inertia (J M^-1 J^T)^-1, m x m (damped near
            singularities, see :func:`dynamically_consistent_terms`).
        H_M: the dynamically consistent inverse of J^T, Lambda J M^-1, m x n.
        null_projector: I - J^T H_M, n x n: the null-space filter of tau_0.
        damped: whether the damping changed any eigenvalue (J M^-1 J^T nearly
            singular): then dynamic consistency holds only approximately.
    """

    Lambda: np.ndarray
    H_M: np.ndarray
    null_projector: np.ndarray
    damped: bool


def dynamically_consistent_terms(
    J: np.ndarray,
    M_cholesky: np.ndarray,
    singularity_damping: float,
    M_cholesky_inverse: np.ndarray | None = None,
) -> TaskDynamics:
    """Lambda, H_M and I - J^T H_M (eq. 18), with the damped inverse.

    See the module's docstring for the method and the damping.

    Args:
        J: the task Jacobian, m x n, m <= n.
        M_cholesky: L, the lower Cholesky factor of M(q), n x n.
        singularity_damping: delta >= 0, dimensionless.
        M_cholesky_inverse: L^-1, if the caller has it; None to compute it
            here.

    Returns:
        The :class:`TaskDynamics`.
    """
    L = M_cholesky
    L_inv = np.linalg.inv(L) if M_cholesky_inverse is None else M_cholesky_inverse
    svd = DampedSvd(J, L, L_inv, singularity_damping)
    return TaskDynamics(
        Lambda=svd.Lambda,
        H_M=svd.H_M,
        null_projector=svd.null_projector,
        damped=svd.damped,
    )


__all__ = [
    "EIGEN_FLOOR",
    "DampedSvd",
    "TaskDynamics",
    "damped_squares",
    "dynamically_consistent_terms",
    "jacobi_scaling",
]
