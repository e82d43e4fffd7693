"""The supervisor's modes and the record of one change of mode.

The modes are the integer codes logged in ``result.logs["mode"]``.
"""

import dataclasses as dc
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


@dc.dataclass(frozen=True)
class Transition:
    """One change of mode.

    Attributes:
        time: the supervisor's update time (s).
        from_mode: the mode before.
        to_mode: the mode after.
        joint: index (0-based) of the joint whose residual decided it.
        value: that joint's residual at the time (Nm, signed).
        cause: a short text, e.g. "CD > 1" or "r_CD > r_abort".
    """

    time: float
    from_mode: Mode
    to_mode: Mode
    joint: int
    value: float
    cause: str

    def as_dict(self) -> dict:
        """A JSON-ready dict (mode names, 1-based joint number)."""
        return {
            "time": self.time,
            "from": self.from_mode.name,
            "to": self.to_mode.name,
            "joint": self.joint + 1,
            "value": self.value,
            "cause": self.cause,
        }
