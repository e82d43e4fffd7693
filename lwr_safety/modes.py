"""The supervisor's modes, as the integer codes logged in ``result.logs["mode"]``."""

import enum


class Mode(enum.IntEnum):
    """What the controller does, chosen by the CollisionSupervisor.

    Attributes:
        NOMINAL: no collision detected; full task, tau_0 = -K_V0 qdot (20).
        REACTING: CD > 1; full task, tau_0 = K_R0 r - K_V0 qdot (24).
        RELAXED: r_CD > r_relax; position-only task with the same tau_0 (26).
        ABORTED: r_CD > r_abort, latched; tau = K_R r - K_V qdot + g (26).
        REFLEX: the baseline of eq. (9), latched; tau = g + K_R r.
    """

    NOMINAL = 0
    REACTING = 1
    RELAXED = 2
    ABORTED = 3
    REFLEX = 4
