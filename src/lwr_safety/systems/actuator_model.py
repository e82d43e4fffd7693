"""ActuatorModel: the torque the motors apply, against the commanded one."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from lwr_safety.systems.joint_sensing import seeded_normal


class ActuatorModel(LeafSystem):
    r"""The applied joint torque: the commanded one, late and noisy.

    A discrete system of period T between a sampled controller's
    zero-order hold (``commanded``) and the plant (``applied``):

    .. math::
        \tau_{applied}(t) = \tau_{cmd}(t - d\,T) + w_k,\quad
        t \in [t_k, t_{k+1}),

    d = 1 with ``delay`` (the torque commanded at t_k acts over
    [t_k+1, t_k+2)), else 0; w_k white Gaussian noise of standard deviation
    ``torque_noise`` per joint, drawn once per sample
    (:func:`lwr_safety.systems.joint_sensing.seeded_normal` (seed, 1, k)).
    With the delay the held torque is latched at t_k from the
    ``commanded`` input before the holds move on, i.e. the previous
    sample's. The observer should read the commanded torque, as on the real
    robot: the difference is a disturbance the residual sees.

    .. pydrake_system::

        name: ActuatorModel
        input_ports:
        - commanded
        output_ports:
        - applied

    Args:
        num_joints: n.
        period: the sampling period T (s), > 0, that of the controller.
        torque_noise: standard deviations (Nm), a scalar or n values >= 0.
        delay: whether the motors apply the torque one sample late.
        seed: the noise seed (integer >= 0).

    Raises:
        ValueError: a period or noise out of range.
    """

    def __init__(
        self,
        num_joints: int,
        period: float,
        torque_noise=0.0,
        delay: bool = False,
        seed: int = 0,
    ):
        super().__init__()
        n = int(num_joints)
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"ActuatorModel: period must be > 0, got {period}")
        noise = np.broadcast_to(np.asarray(torque_noise, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(noise)) or np.any(noise < 0):
            raise ValueError(
                f"ActuatorModel: torque_noise must be >= 0, got {noise.tolist()}"
            )
        self._n = n
        self._period = float(period)
        self._noise = noise
        self._delay = bool(delay)
        self._seed = int(seed)
        self._commanded = self.DeclareVectorInputPort("commanded", n)
        # [latched torque (n), noise (n), k (1)].
        self.DeclareDiscreteState(2 * n + 1)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=period, offset_sec=0.0, update=self._update
        )
        # The latched torque and the draw; the commanded torque too unless
        # delayed.
        sources = {self.xd_ticket()}
        if not self._delay:
            sources.add(self.input_port_ticket(self._commanded.get_index()))
        self._applied = self.DeclareVectorOutputPort(
            "applied", BasicVector(n), self._calc_applied, sources
        )

    def get_commanded_input_port(self):
        """The ``commanded`` input port (n; Nm)."""
        return self._commanded

    def get_applied_output_port(self):
        """The ``applied`` output port (n; Nm)."""
        return self._applied

    @property
    def delay(self) -> bool:
        """Whether the torque is applied one sample late."""
        return self._delay

    def _calc_applied(self, context, output) -> None:
        n = self._n
        z = context.get_discrete_state(0).get_value()
        tau = z[:n] if self._delay else self._commanded.Eval(context)
        output.SetFromVector(tau + z[n : 2 * n])

    def _update(self, context, discrete_state) -> None:
        k = int(round(context.get_discrete_state(0).get_value()[-1])) + 1
        discrete_state.get_mutable_vector(0).SetFromVector(
            np.concatenate(
                [
                    self._commanded.Eval(context),
                    seeded_normal(self._seed, 1, k, self._noise),
                    [k],
                ]
            )
        )

    def set_initial_state(self, context, tau0) -> None:
        """Starts with ``tau0`` latched (the hold's initial torque) and draw 0."""
        context.SetDiscreteState(
            0,
            np.concatenate(
                [
                    np.asarray(tau0, dtype=float),
                    seeded_normal(self._seed, 1, 0, self._noise),
                    [0.0],
                ]
            ),
        )
