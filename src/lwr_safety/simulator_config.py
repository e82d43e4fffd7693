"""The scenario's simulator section: integration, logging, backend, watchdog.

:meth:`SimulatorConfig.drake_config` gives Drake's own
``pydrake.systems.analysis.SimulatorConfig``, which ``ApplySimulatorConfig``
applies to a Simulator.
"""

import dataclasses as dc

from pydrake.systems import analysis

from lwr_safety.config_fields import field, field_error

INTEGRATORS = (
    "runge_kutta3",
    "runge_kutta5",
    "bogacki_shampine3",
    "radau1",
    "radau3",
    "implicit_euler",
    "velocity_implicit_euler",
)
"""Drake's error-controlled integration schemes (:attr:`SimulatorConfig.integrator`)."""

BACKENDS = ("auto", "compiled", "drake")
"""How the observer and the controller compute their dynamics."""


@dc.dataclass
class SimulatorConfig:
    """Integration and logging."""

    # Simulated time (s). The paper: 0.1 + 0.9 + 0.1 s.
    duration: float = field(1.1, positive=True)
    # Drake integrator scheme, error-controlled: "runge_kutta3",
    # "runge_kutta5", "bogacki_shampine3", "radau1", "radau3",
    # "implicit_euler" or "velocity_implicit_euler" (Drake's
    # integration_scheme).
    integrator: str = field("runge_kutta3", choices=INTEGRATORS)
    # Target accuracy of the error-controlled integrator (dimensionless).
    accuracy: float = field(1.0e-4, positive=True)
    # Largest step the integrator may take (s; Drake's max_step_size). It
    # also stops exactly at every sample time (supervisor, loggers, a sampled
    # controller or observer), where the held torque may jump.
    max_step: float = field(1.0e-3, positive=True)
    # Period of the evenly sampled logs (s).
    logging_period: float = field(1.0e-3, positive=True)
    # How the observer and the controller compute their dynamics: "compiled"
    # (one compiled call per state), "drake" (Drake's queries through
    # pydrake), or "auto" (compiled when the kernel was built). Same values.
    backend: str = field("auto", choices=BACKENDS)
    # No-progress watchdog (s of wall time): a run whose simulated time has
    # not advanced by 1 ms (or one logging_period, if shorter) for this long
    # stops with an error that gives the time reached and the step size,
    # keeping the partial result. 0 = off.
    watchdog: float = field(60.0, nonnegative=True)

    def check(self, name: str = "") -> None:
        """Refuses a logging period longer than the run."""
        if self.logging_period > self.duration:
            duration = f"{name}.duration" if name else "duration"
            raise field_error(
                name,
                "logging_period",
                f"must not exceed {duration} ({self.duration} s), "
                f"got {self.logging_period}",
            )

    def drake_config(self) -> analysis.SimulatorConfig:
        """Drake's SimulatorConfig for ``ApplySimulatorConfig``: error control on."""
        return analysis.SimulatorConfig(
            integration_scheme=self.integrator,
            max_step_size=self.max_step,
            accuracy=self.accuracy,
            use_error_control=True,
        )
