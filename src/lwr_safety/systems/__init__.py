"""The LeafSystems of the closed loop, one module each."""

from lwr_safety.systems.actuator_model import ActuatorModel
from lwr_safety.systems.cartesian_trajectory import CartesianTrajectory
from lwr_safety.systems.collision_supervisor import CollisionSupervisor, Transition
from lwr_safety.systems.contact_estimator import ContactEstimator
from lwr_safety.systems.contact_monitor import ContactMonitor
from lwr_safety.systems.dynamic_threshold import DynamicThreshold
from lwr_safety.systems.joint_friction import JointFriction
from lwr_safety.systems.joint_sensing import JointSensing
from lwr_safety.systems.momentum_observer import MomentumObserver
from lwr_safety.systems.task_space_controller import TaskSpaceController

__all__ = [
    "ActuatorModel",
    "CartesianTrajectory",
    "CollisionSupervisor",
    "ContactEstimator",
    "ContactMonitor",
    "DynamicThreshold",
    "JointFriction",
    "JointSensing",
    "MomentumObserver",
    "TaskSpaceController",
    "Transition",
]
