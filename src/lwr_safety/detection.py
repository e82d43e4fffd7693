"""The scalar detection signals of eqs. (23) and (25), from the residual r.

:class:`~lwr_safety.systems.collision_supervisor.CollisionSupervisor`
chooses its mode from them; its ``collision_index`` and ``residual_max``
outputs are these signals.
"""

import numpy as np

__all__ = ["collision_detection_index", "collision_index", "residual_max"]


def collision_index(r, r_low) -> tuple[float, int]:
    """CD = max_i |r_i| / r_low,i of eq. (23), and the joint i (0-based) attaining it.

    A collision is detected when CD > 1, i.e. when any |r_i| exceeds its
    threshold r_low,i. Ties go to the lowest joint index.

    Args:
        r: the residual (Nm), n values.
        r_low: the detection thresholds (Nm), a positive scalar or n values.
    """
    r = np.asarray(r, dtype=float)
    r_low = np.broadcast_to(np.asarray(r_low, dtype=float), r.shape)
    if np.any(r_low <= 0):
        raise ValueError(f"r_low must be positive, got {r_low.tolist()}")
    ratios = np.abs(r) / r_low
    i = int(np.argmax(ratios))
    return float(ratios[i]), i


def collision_detection_index(r, r_low) -> float:
    """CD = max_i |r_i| / r_low,i of eq. (23) (dimensionless); see collision_index."""
    return collision_index(r, r_low)[0]


def residual_max(r) -> tuple[float, int]:
    """r_CD = max_i |r_i| of eq. (25) (Nm), and the joint i (0-based) attaining it.

    Ties go to the lowest joint index.
    """
    a = np.abs(np.asarray(r, dtype=float))
    i = int(np.argmax(a))
    return float(a[i]), i
