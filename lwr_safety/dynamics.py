"""Dynamic terms of the arm model, shared by the observer and the controller.

All functions take the arm-only plant and a context of it whose state has
already been set; the sign conventions are the paper's, eq. (1):
M(q) qdd + C(q, qd) qd + g(q) + f(q, qd) = tau.
"""

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context


def mass_matrix(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """M(q) (kg m^2), n x n, reflected rotor inertias included."""
    return plant.CalcMassMatrix(context)


def gravity(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """g(q) (Nm) in the paper's sign: the torque that holds the arm still."""
    return -plant.CalcGravityGeneralizedForces(context)


def coriolis_times_v(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """C(q, qd) qd (Nm): Coriolis, centrifugal and gyroscopic terms."""
    return plant.CalcBiasTerm(context)


def momentum(plant: MultibodyPlant, context: Context) -> np.ndarray:
    """The generalized momentum p = M(q) qd (Nm s), eq. (5)."""
    return mass_matrix(plant, context) @ plant.GetVelocities(context)
