"""JointFriction: viscous and (smoothed) Coulomb friction at the joints."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


def friction_torque(v, viscous, coulomb, velocity: float) -> np.ndarray:
    """The generalized force of joint friction at joint velocities v (Nm).

    tau_f = -(F_V v + F_S tanh(v / v_eps)): the force the friction applies
    to the arm (it opposes the motion), with sign(v) smoothed over v_eps.

    Args:
        v: joint velocities (rad/s), n values.
        viscous: F_V (Nm s/rad), a scalar or n values.
        coulomb: F_S (Nm), a scalar or n values.
        velocity: the smoothing speed v_eps (rad/s), > 0.
    """
    v = np.asarray(v, dtype=float)
    return -(np.asarray(viscous) * v + np.asarray(coulomb) * np.tanh(v / velocity))


class JointFriction(LeafSystem):
    """Joint friction as a force on the plant: :func:`friction_torque`.

    Connect ``state`` to the arm's state and ``generalized_force`` to the
    plant's applied generalized force input (the arm's velocities being the
    plant's). The Coulomb term is tanh-smoothed, so that an error-controlled
    integrator steps across velocity reversals.

    .. pydrake_system::

        name: JointFriction
        input_ports:
        - state
        output_ports:
        - generalized_force

    Args:
        viscous: F_V (Nm s/rad), n values >= 0.
        coulomb: F_S (Nm), n values >= 0.
        velocity: the smoothing speed v_eps (rad/s), > 0.

    Raises:
        ValueError: negative or non-finite coefficients, mismatched lengths,
            or v_eps not > 0.
    """

    def __init__(self, viscous, coulomb, velocity: float = 0.01):
        super().__init__()
        viscous = np.asarray(viscous, dtype=float).reshape(-1)
        coulomb = np.asarray(coulomb, dtype=float).reshape(-1)
        if viscous.shape != coulomb.shape:
            raise ValueError(
                f"JointFriction: viscous has {viscous.size} values, coulomb "
                f"{coulomb.size}"
            )
        for name, value in (("viscous", viscous), ("coulomb", coulomb)):
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(
                    f"JointFriction: {name} must be >= 0 and finite, got "
                    f"{value.tolist()}"
                )
        if not (np.isfinite(velocity) and velocity > 0):
            raise ValueError(f"JointFriction: velocity must be > 0, got {velocity}")
        n = viscous.size
        self._n = n
        self.viscous = viscous
        self.coulomb = coulomb
        self.velocity = float(velocity)
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._generalized_force = self.DeclareVectorOutputPort(
            "generalized_force",
            BasicVector(n),
            self._calc_force,
            {self.input_port_ticket(self._state.get_index())},
        )

    def get_state_input_port(self):
        """The ``state`` input port (q, qd; 2n)."""
        return self._state

    def get_generalized_force_output_port(self):
        """The ``generalized_force`` output port (n; Nm)."""
        return self._generalized_force

    def torque(self, v) -> np.ndarray:
        """The friction's generalized force at joint velocities v (Nm)."""
        return friction_torque(v, self.viscous, self.coulomb, self.velocity)

    def _calc_force(self, context, output) -> None:
        v = self._state.Eval(context)[self._n :]
        output.SetFromVector(self.torque(v))
