"""The floor of the Python overhead: what Python LeafSystems cost doing nothing.

A closed loop of Python LeafSystems cannot cost less than its Python
systems do before any arithmetic. This script measures that floor,
on the same replay as bench_closed_loop's "plant alone" (the logged torque
of a closed-loop run through a TrajectorySource, same integrator, accuracy,
max step and a C++ logger at the logging period), so that every variant
takes the same steps:

1. plant alone: TrajectorySource -> plant;
2. empty Python systems, wired as the controller and the observer are: a
   Python pass-through between the source and the plant that reads the
   plant's state (direct feedthrough, as the controller), and a Python
   system with n continuous states and zero derivatives that reads the state
   and the actuation (as the observer);
3. the same two systems making the Drake queries that our controller and
   observer make, and nothing else, once per new state as they do (the
   same state evaluated again is not queried again): set the arm plant's
   state, end-effector pose, Jacobian, bias acceleration, M(q), C qd, g(q)
   in the task modes, only g(q) in ABORTED and REFLEX (the closed loop's
   logged mode, replayed) (controller); set the state, M(q), force
   elements, the bodies' poses (observer). Their outputs are still the
   replayed torque and zero.

The supervisor, the trajectory, the contact monitor and the controller's
logged kinematic outputs are left out, and each system keeps its own plant
context, so (3) is close to a lower bound of any Python implementation of
the controller and the observer that uses Drake for its dynamics (sharing
one context between the two saves about 0.3x of the plant alone).

    python benchmarks/bench_python_floor.py --repeats 5
"""

import argparse
import statistics

import numpy as np
from bench_closed_loop import run_from_start
from pydrake.math import RollPitchYaw
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from lwr_safety import load_scenario, simulate
from lwr_safety.kinematics import end_effector_frame
from lwr_safety.modes import Mode
from lwr_safety.plant import add_scene_plant, make_arm_plant


class _FloorSystem(LeafSystem):
    """A ``state`` input and, with ``queries``, an arm plant to query."""

    def __init__(self, n, queries):
        super().__init__()
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._queries = queries
        self._last = None
        if queries:
            self._plant = make_arm_plant()
            self._context = self._plant.CreateDefaultContext()

    def _new_state(self, context) -> bool:
        """Reads the state; sets it in the plant context if queried and new.

        Returns:
            Whether to make the queries (as our systems, which compute
            nothing again for the state they saw last).
        """
        x = self._state.Eval(context)
        state = x.tolist()
        if not self._queries or state == self._last:
            return False
        self._last = state
        self._plant.SetPositionsAndVelocities(self._context, x)
        return True


class PassThroughController(_FloorSystem):
    """tau = the replayed torque; optionally the controller's Drake queries.

    Per new state, the queries of the torque in the replayed mode: the task
    modes' kinematics and dynamics, or only g(q) in ABORTED and REFLEX.
    """

    def __init__(self, n, queries):
        super().__init__(n, queries)
        self._tau = self.DeclareVectorInputPort("tau", n)
        self._mode = self.DeclareVectorInputPort("mode", 1)
        self.DeclareVectorOutputPort("actuation", BasicVector(n), self._calc)
        if queries:
            self._frame_E = end_effector_frame(self._plant)

    def _calc(self, context, output):
        if self._new_state(context):
            plant, plant_context = self._plant, self._context
            if self._mode.Eval(context)[0] not in _JOINT_SPACE_MODES:
                frame_W = plant.world_frame()
                X_WE = self._frame_E.CalcPoseInWorld(plant_context)
                RollPitchYaw(X_WE.rotation()).vector()
                task = (JacobianWrtVariable.kV, self._frame_E, np.zeros(3), frame_W)
                plant.CalcJacobianSpatialVelocity(plant_context, *task, frame_W)
                plant.CalcBiasSpatialAcceleration(plant_context, *task, frame_W)
                plant.CalcMassMatrix(plant_context)
                plant.CalcBiasTerm(plant_context)
            plant.CalcGravityGeneralizedForces(plant_context)
        output.SetFromVector(self._tau.Eval(context))


_JOINT_SPACE_MODES = (float(Mode.ABORTED), float(Mode.REFLEX))


class IdleObserver(_FloorSystem):
    """n continuous states, zero derivatives; optionally the observer's queries."""

    def __init__(self, n, queries):
        super().__init__(n, queries)
        self._actuation = self.DeclareVectorInputPort("actuation", n)
        self.DeclareContinuousState(n)
        self._zero = np.zeros(n)
        if queries:
            self._forces = MultibodyForces(self._plant)
            self._poses = self._plant.get_body_poses_output_port()

    def DoCalcTimeDerivatives(self, context, derivatives):
        self._actuation.Eval(context)
        if self._new_state(context):
            plant, plant_context = self._plant, self._context
            plant.CalcMassMatrix(plant_context)
            plant.CalcForceElementsContribution(plant_context, self._forces)
            plant.CalcGeneralizedForces(plant_context, self._forces)
            np.array([X.GetAsMatrix34() for X in self._poses.Eval(plant_context)])
        derivatives.get_mutable_vector().SetFromVector(self._zero)


def replay(scenario, result, variant):
    """Wall time (s) and integrator statistics of one replay."""
    sim_config = scenario.simulator
    builder = DiagramBuilder()
    plant, _, arm = add_scene_plant(builder, scenario)
    n = plant.num_velocities(arm)
    source = builder.AddSystem(
        TrajectorySource(
            PiecewisePolynomial.FirstOrderHold(
                result.logs["time"], result.logs["tau"].T
            )
        )
    )
    if variant == "plant alone":
        builder.Connect(source.get_output_port(), plant.get_actuation_input_port(arm))
    else:
        queries = variant == "Drake queries"
        controller = builder.AddSystem(PassThroughController(n, queries))
        observer = builder.AddSystem(IdleObserver(n, queries))
        state = plant.get_state_output_port(arm)
        mode = builder.AddSystem(
            TrajectorySource(
                PiecewisePolynomial.ZeroOrderHold(
                    result.logs["time"], result.logs["mode"][None, :].astype(float)
                )
            )
        )
        builder.Connect(mode.get_output_port(), controller.GetInputPort("mode"))
        builder.Connect(source.get_output_port(), controller.GetInputPort("tau"))
        builder.Connect(state, controller.GetInputPort("state"))
        builder.Connect(
            controller.get_output_port(), plant.get_actuation_input_port(arm)
        )
        builder.Connect(state, observer.GetInputPort("state"))
        builder.Connect(
            controller.get_output_port(), observer.GetInputPort("actuation")
        )
    LogVectorOutput(
        plant.get_state_output_port(arm), builder, sim_config.logging_period
    )
    wall, integrator = run_from_start(builder.Build(), plant, arm, scenario)
    return wall, (
        integrator.get_num_steps_taken(),
        integrator.get_num_derivative_evaluations(),
    )


VARIANTS = ("plant alone", "empty Python systems", "Drake queries")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenarios",
        nargs="+",
        default=["no_relaxation", "orientation_relaxation", "task_abort"],
    )
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    for name in args.scenarios:
        scenario = load_scenario(name)
        result = simulate(scenario)
        walls = {variant: [] for variant in VARIANTS}
        stats = {}
        # Alternate the variants so that all see the same machine load.
        for _ in range(args.repeats + 1):
            for variant in VARIANTS:
                wall, stats[variant] = replay(scenario, result, variant)
                walls[variant].append(wall)
        base = statistics.median(walls["plant alone"][1:])
        print(
            f"{name} ({scenario.simulator.integrator}, closed loop "
            f"{result.stats['wall_time']:.2f} s = "
            f"{result.stats['wall_time'] / base:.1f}x the plant alone):"
        )
        for variant in VARIANTS:
            median = statistics.median(walls[variant][1:])
            steps, evaluations = stats[variant]
            print(
                f"  {variant:22s} {median:7.3f} s  {median / base:5.1f}x  "
                f"({steps} steps, {evaluations} derivative evaluations)"
            )


if __name__ == "__main__":
    main()
