"""The blocks on another arm: a 7-dof arm built here, not the LWR.

Its links have other lengths and masses than the LWR's, its joint axes
alternate z, x, y, x, z, y, x (the LWR's: z, -y, z, y, z, -y, z), and its
task frame is a tool frame 0.08 m past its last joint. The observer, the
controller and the supervisor run on it as they run on the LWR, wired here.

Ground truth: the simulated plant's own kinematics (the task frame's pose
at the logged joint positions) and the external joint torque J^T F of the
force applied to a link (the plant's translational Jacobian at the point),
passed through the observer's first-order filter K_I / (s + K_I) of eq. (8).
"""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JacobianWrtVariable,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
)
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from lwr_safety.kinematics import task_error, task_pose
from lwr_safety.modes import Mode
from lwr_safety.systems.cartesian_trajectory import (
    CartesianTrajectory,
    TrajectoryConfig,
)
from lwr_safety.systems.collision_supervisor import (
    CollisionSupervisor,
    SupervisorConfig,
)
from lwr_safety.systems.momentum_observer import MomentumObserver
from lwr_safety.systems.task_space_controller import (
    ControllerConfig,
    TaskSpaceController,
)

pytestmark = pytest.mark.integration

N = 7
AXES = [(0, 0, 1), (1, 0, 0), (0, 1, 0), (1, 0, 0), (0, 0, 1), (0, 1, 0), (1, 0, 0)]
LENGTHS = [0.12, 0.38, 0.08, 0.34, 0.06, 0.15, 0.04]
"""The offset (m) along z of each joint from the previous one (the first
from the world), and the length of the link before it."""
MASSES = [6.0, 5.0, 2.0, 3.5, 1.2, 1.5, 0.3]
TOOL_OFFSET = 0.08
Q0 = np.array([0.39, 1.28, -0.18, 1.36, 0.0, -0.22, 0.36])
K_I = 60.0
LINE = TrajectoryConfig(
    direction=[0.0, 1.0, 0.0],
    length=0.25,
    duration=0.8,
    rest_before=0.1,
    rest_after=0.1,
)
CONTACT_LINK = 4
P_BQ = np.array([0.0, 0.02, 0.2])
"""Where the force acts, in the frame of link CONTACT_LINK (m)."""
F_W = np.array([-20.0, -30.0, 10.0])
"""The force on the arm (N), world frame."""
CONTACT_START = 0.4
CONTACT_RAMP = 0.005


def _add_arm(plant: MultibodyPlant):
    """Adds the arm to ``plant`` (not finalized); returns its tool frame."""
    parent = plant.world_frame()
    for i, (axis, length, mass) in enumerate(
        zip(AXES, LENGTHS, MASSES, strict=True), start=1
    ):
        next_length = LENGTHS[i] if i < N else TOOL_OFFSET
        # A slender rod along z from the joint to the next, its centre of
        # mass a little off the axis.
        inertia = RotationalInertia(
            mass * (next_length**2 / 12 + 0.002),
            mass * (next_length**2 / 12 + 0.003),
            mass * 0.0015,
        )
        body = plant.AddRigidBody(
            f"link_{i}",
            SpatialInertia.MakeFromCentralInertia(
                mass, [0.004 * i, -0.003, 0.5 * next_length], inertia
            ),
        )
        joint_frame = plant.AddFrame(
            FixedOffsetFrame(
                f"joint_{i}_parent", parent, RigidTransform([0, 0, length])
            )
        )
        joint = plant.AddJoint(
            RevoluteJoint(f"joint_{i}", joint_frame, body.body_frame(), axis)
        )
        plant.AddJointActuator(f"motor_{i}", joint, effort_limit=400.0)
        parent = body.body_frame()
    return plant.AddFrame(
        FixedOffsetFrame("tool", parent, RigidTransform([0, 0, TOOL_OFFSET]))
    )


def _arm_model():
    plant = MultibodyPlant(time_step=0.0)
    tool = _add_arm(plant)
    plant.Finalize()
    return plant, tool


class _PushOnLink(LeafSystem):
    """The force F_W on a link from CONTACT_START on (ramped over 5 ms)."""

    def __init__(self, body_index):
        super().__init__()
        self._body_index = body_index
        self.DeclareAbstractOutputPort(
            "forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc,
            {self.time_ticket()},
        )

    def _calc(self, context, output):
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body_index
        force.p_BoBq_B = P_BQ
        force.F_Bq_W = SpatialForce(np.zeros(3), _force(context.get_time()))
        output.set_value([force])


def _force(t):
    return F_W * np.clip((t - CONTACT_START) / CONTACT_RAMP, 0.0, 1.0)


def _run(*, push: bool, duration: float, supervisor_config: SupervisorConfig):
    """Simulates the arm, the line, the controller, observer and supervisor."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(time_step=0.0))
    _add_arm(plant)
    plant.Finalize()
    model, tool = _arm_model()
    context = model.CreateDefaultContext()
    model.SetPositions(context, Q0)
    x_start = task_pose(model, context, tool)
    trajectory = builder.AddSystem(CartesianTrajectory(LINE, x_start))
    config = ControllerConfig(K_R=[2.0] * N)
    controller = builder.AddSystem(
        TaskSpaceController(model, config, end_effector_frame=tool)
    )
    observer = builder.AddSystem(MomentumObserver(model, K_I))
    supervisor = builder.AddSystem(CollisionSupervisor(supervisor_config, N))
    state = plant.get_state_output_port()
    builder.Connect(state, controller.get_state_input_port())
    builder.Connect(state, observer.get_state_input_port())
    for name in ("x_desired", "xdot_desired", "xddot_desired"):
        builder.Connect(trajectory.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(
        controller.get_actuation_output_port(), plant.get_actuation_input_port()
    )
    builder.Connect(
        plant.get_net_actuation_output_port(), observer.get_actuation_input_port()
    )
    residual = observer.get_residual_output_port()
    builder.Connect(residual, controller.get_residual_input_port())
    builder.Connect(residual, supervisor.GetInputPort("residual"))
    builder.Connect(supervisor.GetOutputPort("mode"), controller.get_mode_input_port())
    if push:
        body = plant.GetBodyByName(f"link_{CONTACT_LINK}")
        pusher = builder.AddSystem(_PushOnLink(body.index()))
        builder.Connect(
            pusher.get_output_port(), plant.get_applied_spatial_force_input_port()
        )
    period = 5e-4
    logs = {
        "state": LogVectorOutput(state, builder, period),
        "residual": LogVectorOutput(residual, builder, period),
        "mode": LogVectorOutput(supervisor.GetOutputPort("mode"), builder, period),
    }
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(root), Q0)
    ResetIntegratorFromFlags(simulator, "runge_kutta3", 1e-3)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    simulator.AdvanceTo(duration)
    out = {name: log.FindLog(root).data().T for name, log in logs.items()}
    out["time"] = logs["state"].FindLog(root).sample_times()
    return plant, trajectory, out


@pytest.fixture(scope="module")
def free_run():
    end = LINE.rest_before + LINE.duration + LINE.rest_after
    return _run(push=False, duration=end, supervisor_config=SupervisorConfig())


@pytest.fixture(scope="module")
def pushed_run():
    config = SupervisorConfig(r_abort=8.0)
    return _run(push=True, duration=0.7, supervisor_config=config)


def test_the_arm_is_not_the_lwr():
    plant, tool = _arm_model()
    assert plant.num_velocities() == N
    assert not plant.HasBodyNamed("lwr_link_7")
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, Q0)
    # A regular start: away from the roll-pitch-yaw singularity and from the
    # arm's own singularities.
    assert abs(task_pose(plant, context, tool)[4]) < 1.0
    J = plant.CalcJacobianSpatialVelocity(
        context,
        JacobianWrtVariable.kV,
        tool,
        np.zeros(3),
        plant.world_frame(),
        plant.world_frame(),
    )
    assert np.linalg.svd(J, compute_uv=False)[-1] > 0.05


def test_tracks_the_line(free_run):
    plant, trajectory, out = free_run
    context = plant.CreateDefaultContext()
    tool = plant.GetFrameByName("tool")
    errors = []
    for t, x in zip(out["time"], out["state"], strict=True):
        plant.SetPositions(context, x[:N])
        x_d = trajectory.desired(t)[0]
        errors.append(task_error(x_d, task_pose(plant, context, tool)))
    errors = np.array(errors)
    # With the exact model the error stays at its initial value, 0 (eq. 22).
    assert np.max(np.abs(errors[:, :3])) < 1e-6  # m
    assert np.max(np.abs(errors[:, 3:])) < 1e-6  # rad
    # It went the whole line, 0.25 m along y.
    p_start, p_end = (
        task_pose(plant, _with_positions(plant, context, x[:N]), tool)[:3]
        for x in (out["state"][0], out["state"][-1])
    )
    np.testing.assert_allclose(p_end - p_start, [0.0, LINE.length, 0.0], atol=1e-6)
    # No false detection in free motion.
    assert np.all(out["mode"] == float(Mode.NOMINAL))
    assert np.max(np.abs(out["residual"])) < 1e-5


def _with_positions(plant, context, q):
    plant.SetPositions(context, q)
    return context


def _external_torque(plant, context, q):
    """J^T F of the applied force at q (Nm), n values."""
    plant.SetPositions(context, q)
    body = plant.GetBodyByName(f"link_{CONTACT_LINK}")
    J = plant.CalcJacobianTranslationalVelocity(
        context,
        JacobianWrtVariable.kV,
        body.body_frame(),
        P_BQ,
        plant.world_frame(),
        plant.world_frame(),
    )
    return J.T


def test_residual_follows_the_filtered_external_torque(pushed_run):
    plant, _, out = pushed_run
    context = plant.CreateDefaultContext()
    t = out["time"]
    tau_ext = np.array(
        [
            _external_torque(plant, context, x[:N]) @ _force(time)
            for time, x in zip(t, out["state"], strict=True)
        ]
    )
    # r' = K_I (tau_ext - r), tau_ext linear between the samples, exactly.
    r_ref = np.zeros_like(tau_ext)
    for k in range(1, len(t)):
        h = t[k] - t[k - 1]
        a = np.exp(-K_I * h)
        slope = (tau_ext[k] - tau_ext[k - 1]) / h
        r_ref[k] = (
            a * r_ref[k - 1] + (1 - a) * tau_ext[k - 1] + slope * (h - (1 - a) / K_I)
        )
    scale = np.max(np.abs(tau_ext))
    assert scale > 10.0  # A contact well above the thresholds.
    np.testing.assert_allclose(out["residual"], r_ref, atol=1e-3 * scale)


def test_detects_and_reacts(pushed_run):
    plant, _, out = pushed_run
    t, mode = out["time"], out["mode"][:, 0]
    assert np.all(mode[t < CONTACT_START] == float(Mode.NOMINAL))
    assert float(Mode.REACTING) in mode
    aborted = np.flatnonzero(mode == float(Mode.ABORTED))
    assert aborted.size > 0
    first = aborted[0]
    # Detected within a few milliseconds of the contact's start.
    assert t[np.flatnonzero(mode != float(Mode.NOMINAL))[0]] < CONTACT_START + 0.02
    # The abort law yields to the force: the point pushed moves along it.
    context = plant.CreateDefaultContext()
    body = plant.GetBodyByName(f"link_{CONTACT_LINK}")

    def p_WQ(x):
        plant.SetPositions(context, x[:N])
        return body.body_frame().CalcPoseInWorld(context) @ P_BQ

    moved = p_WQ(out["state"][-1]) - p_WQ(out["state"][first])
    assert moved @ F_W / np.linalg.norm(F_W) > 0.01  # m


@pytest.mark.parametrize("mode", list(Mode))
def test_both_backends_give_the_same_torque_and_residual(mode):
    # The compiled model of the arm's tree against Drake's own queries.
    plant, tool = _arm_model()
    rng = np.random.default_rng(int(mode))
    q, v = Q0 + rng.uniform(-0.2, 0.2, N), rng.uniform(-1, 1, N)
    context = _with_positions(plant, plant.CreateDefaultContext(), q)
    x_d = task_pose(plant, context, tool) + rng.uniform(-0.02, 0.02, 6)
    inputs = {
        "state": np.r_[q, v],
        "x_desired": x_d,
        "xdot_desired": rng.uniform(-0.1, 0.1, 6),
        "xddot_desired": rng.uniform(-0.1, 0.1, 6),
        "residual": rng.uniform(-1, 1, N),
        "mode": [float(mode)],
    }
    z = rng.uniform(-1, 1, N)
    results = []
    for backend in ("compiled", "drake"):
        controller = TaskSpaceController(
            plant, ControllerConfig(), backend=backend, end_effector_frame=tool
        )
        observer = MomentumObserver(plant, K_I, backend=backend)
        c, o = controller.CreateDefaultContext(), observer.CreateDefaultContext()
        for name, value in inputs.items():
            controller.GetInputPort(name).FixValue(c, value)
        observer.get_state_input_port().FixValue(o, inputs["state"])
        observer.get_actuation_input_port().FixValue(o, inputs["residual"])
        o.SetContinuousState(z)
        results.append(
            np.concatenate(
                [
                    controller.get_actuation_unsaturated_output_port().Eval(c),
                    controller.get_x_output_port().Eval(c),
                    observer.get_residual_output_port().Eval(o),
                    observer.EvalTimeDerivatives(o).CopyToVector(),
                ]
            )
        )
    np.testing.assert_allclose(results[0], results[1], rtol=1e-9, atol=1e-9)
