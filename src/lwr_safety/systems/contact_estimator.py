r"""ContactEstimator: which link is hit, where on it and how hard, from r alone.

Isolation, localization and identification of a single point contact from
the momentum residual r (an estimate of the external joint torque tau_K)
and the joint positions q, on the arm's collision surfaces.

A point force F_W acting on the arm at the point C of link k gives

.. math::
    \tau_K = J_C(q)^T F = J_v^T F + J_\omega^T (p_{BoC} \times F),

with J_v, J_omega the translational and rotational Jacobians of link k's
frame B (about Bo, in W). Columns k+1..n of J are zero, so the components
k+1..n of tau_K are zero: the last joint whose |r_j| exceeds its threshold
is the lowest link the contact can be on (isolation by the residual's
structure). The contact can also be further out (a force through the axes
of the joints after it, e.g. on the wrist's sphere, whose normals all pass
through the wrist centre), so every link from that one to the last is a
hypothesis, and the fit decides.

For each hypothesis, the candidates C are points of the link's collision
shapes (a grid of spacing ``spacing`` on each capsule, sphere or cylinder),
each with its outward normal n. A contact only pushes: F = f (-n) with f > 0
for a frictionless contact (``friction`` = 0, the default; the simulated
sphere of the paper's scenes is frictionless), so F is linear in one
unknown and its weighted least-squares fit is closed-form; a candidate whose
fit pulls (f <= 0) explains nothing. With ``friction`` mu > 0 the force is
fitted in 3-D and kept if it lies inside the cone of half-angle atan(mu)
about -n (otherwise the normal fit is kept). Residual components are
weighted by 1/threshold. The best candidate is refined on the surface
(three nested local grids, down to ``spacing`` / 64).

The estimate is flagged ``ambiguous`` when another candidate, on another
link or more than ``ambiguity_distance`` away on the same link, explains r
within the tolerance ``fit_tolerance`` (weighted, absolute) +
``fit_tolerance_relative`` |W r|, or when moving the point by
``ambiguity_distance`` along the surface (the magnitude re-fitted, to first
order) changes the fit by less than that: a contact whose torques leave the
point undetermined (too few joints before it, a force through joint axes),
which the estimator reports rather than guessing silently. It is flagged as
well when even the best fit leaves more than ``misfit_tolerance`` times that
tolerance of r unexplained, above a joint's threshold (below them all, the
rest is within what the thresholds take for noise): r is not the torque of
one point contact (an object touching two links at once, a force outside the
cone), so the best single contact is a compromise, not a location.
``confidence`` is the margin, (e_2 - e_1) / (e_2 + tol) in [0, 1], between
the best fit's weighted error e_1 and the best competitor's e_2 (0 when
flagged).

The estimator runs as a periodic discrete update (``period``, 1 ms by
default): each update reads q and r, and does nothing beyond a threshold
test while every |r_j| is below its threshold. Between full searches (every
``search_every`` updates, or as soon as the lowest admissible link changes
or the tracked fit leaves the tolerance) an update refines the last contact
on its link; the local test above runs at every update, the search for
distant competitors only at full searches. The outputs hold the last
update's estimate (an estimate logged at t comes from the inputs at
t - period, as loggers publish before the update at t); each is a discrete
state group, declared as a state output port.

The fits are computed in the link's frame (the coarse grid: every
candidate's unit wrench [n, p x n] precomputed, one matrix product per link
with its Jacobian rotated into B) and in the shape's frame (the refinement),
so that each update computes the links' poses and Jacobians once, with no
per-candidate Python work.
"""

import dataclasses as dc
import math
import numbers

import numpy as np
from pydrake.geometry import Capsule, Cylinder, Sphere
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from lwr_safety import dynamics
from lwr_safety.config_fields import PER_JOINT, field


@dc.dataclass
class EstimatorConfig:
    """The contact estimator (:class:`ContactEstimator`)."""

    # Whether the diagram holds the estimator (its logs are absent without it).
    enabled: bool = True
    # Update period (s): one estimate per period while the residual is above
    # threshold. The default is the logging period.
    period: float = field(1.0e-3, positive=True)
    # Per-joint thresholds of |r_j| (Nm), 7 values: the estimator runs when
    # one is exceeded; the last joint above threshold bounds the contact link
    # from below. The default is the supervisor's r_low.
    threshold: list[float] = field(
        [2.0, 2.0, 1.0, 1.0, 1.0, 0.4, 0.4], length=PER_JOINT, positive=True
    )
    # Friction coefficient of the cone the estimated force must lie in
    # (dimensionless); 0 = a normal push only (the paper's sphere).
    friction: float = field(0.0, nonnegative=True)
    # Spacing of the candidate contact points on the links' surfaces (m).
    spacing: float = field(0.01, positive=True)
    # Whether to undo the observer's first-order lag (eq. (8), with
    # observer.K_I) before the fit: the fitted torque is the external torque
    # over the last lag_window periods rather than the lagging residual.
    lag_compensation: bool = True
    # The number of update periods the lag compensation spans: the fitted
    # torque is a weighted average of the external torque over them, which
    # amplifies white noise on r less (14x for 1 period at K_I = 100, 1 ms;
    # 1.7x for 10) at the cost of a lag of about half of them. No effect
    # without lag_compensation.
    lag_window: int = field(1, positive=True)
    # Whether to take, at every update, the supervisor's dynamic thresholds
    # (supervisor.threshold: dynamic) instead of ``threshold``: with model
    # error, the residual of a contact on link k leaks into joints k+1..n
    # (the inertias' error times the contact's accelerations), which the
    # dynamic threshold bounds and a fixed one does not.
    dynamic_threshold: bool = False


# The outputs, each the whole of one discrete state group (a state output
# port: no Python callback when a logger reads it), in this order.
_OUTPUTS = (
    ("contact_link", 1),
    ("contact_point", 3),
    ("contact_force", 3),
    ("residual_fit", 1),
    ("ambiguous", 1),
    ("confidence", 1),
)
# Layout of the memory group: the tracked contact, for the updates between
# full searches, and the residuals read at the last lag_window updates.
_HELD = 0  # 1 while the outputs hold an estimate
_TRACK_LINK = 1  # the tracked link, 0 for none (a full search next)
_LOWEST = 2  # the lowest admissible link at the last full search
_SINCE_SEARCH = 3  # updates since the last full search
_TRACK_SHAPE = 4  # index of the shape among the link's
_TRACK_POINT = slice(5, 8)  # p_GC on that shape (m)
_TRACK_NORMAL = slice(8, 11)  # its outward normal, in G
_COMPETITOR = 11  # the best competitor's weighted error at that search
_RESIDUALS = 12  # the last lag_window residuals, oldest first: n values each

DEFAULT_THRESHOLD = (2.0, 2.0, 1.0, 1.0, 1.0, 0.4, 0.4)
"""Default per-joint thresholds of |r_j| (Nm): the supervisor's r_low."""


@dc.dataclass
class LinkShape:
    """One collision shape of a link: a capsule, sphere or cylinder.

    Attributes:
        link: the link's number (1..n).
        kind: ``"capsule"`` (a sphere is a capsule of length 0) or
            ``"cylinder"``.
        radius: (m).
        length: of the capsule's segment or of the cylinder (m).
        X_BG: the shape's pose in the link frame B, 4 x 4 (its axis is G's z).
    """

    link: int
    kind: str
    radius: float
    length: float
    X_BG: np.ndarray


@dc.dataclass
class ContactEstimate:
    """One estimate (see :class:`ContactEstimator`).

    Attributes:
        link: the contact link (1..n), or -1 when no contact is detected.
        point: p_WC (m), world.
        force: the force on the arm F_W (N), world.
        residual_fit: |r - J_C^T F| (Nm).
        ambiguous: another, distinct, contact explains r as well.
        confidence: the margin of the best fit over its best competitor,
            in [0, 1].
    """

    link: int = -1
    point: np.ndarray = dc.field(default_factory=lambda: np.zeros(3))
    force: np.ndarray = dc.field(default_factory=lambda: np.zeros(3))
    residual_fit: float = 0.0
    ambiguous: bool = False
    confidence: float = 0.0


def moving_links(plant: MultibodyPlant) -> list:
    """The body each one-dof joint moves, in the order of the joints' velocities.

    For a serial arm, link k (1-based) is the body that joint k moves: the
    LWR's ``lwr_link_1`` to ``lwr_link_7``. Joints with no degree of freedom
    (welds, such as a payload's) are skipped.

    Raises:
        ValueError: a joint with degrees of freedom that is neither revolute
            nor prismatic.
    """
    return [
        joint.child_body()
        for joint in dynamics.one_dof_joints(plant, "ContactEstimator")
    ]


def collision_shapes(scene_plant: MultibodyPlant, inspector) -> list[LinkShape]:
    """The arm links' collision shapes, from a plant registered with a SceneGraph.

    Args:
        scene_plant: a finalized plant holding the arm (its links are the
            bodies its one-dof joints move, :func:`moving_links`) and any
            fixed obstacles.
        inspector: its SceneGraph's model inspector.

    Raises:
        TypeError: a link has a shape other than a capsule, sphere or cylinder.
    """
    shapes = []
    for link, body in enumerate(moving_links(scene_plant), start=1):
        name = body.name()
        for geometry in scene_plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(geometry)
            X_BG = inspector.GetPoseInFrame(geometry).GetAsMatrix4()
            if isinstance(shape, Capsule):
                kind, length = "capsule", shape.length()
            elif isinstance(shape, Sphere):
                kind, length = "capsule", 0.0
            elif isinstance(shape, Cylinder):
                kind, length = "cylinder", shape.length()
            else:
                raise TypeError(
                    f"ContactEstimator: link '{name}' has a "
                    f"{type(shape).__name__} collision shape; capsules, spheres "
                    "and cylinders are supported"
                )
            shapes.append(LinkShape(link, kind, shape.radius(), length, X_BG))
    return shapes


def arm_collision_shapes(robot=None) -> list[LinkShape]:
    """The collision shapes of the arm's model file (``models/lwr.urdf``)."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from lwr_safety.plant import add_arm

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    # Only the shapes are read: no hydroelastic meshes of the capsules.
    add_arm(plant, robot, hydroelastic=False)
    plant.Finalize()
    return collision_shapes(plant, scene_graph.model_inspector())


def _ring(radius: float, spacing: float, minimum: int = 8) -> np.ndarray:
    """Angles of ``ceil(2 pi radius / spacing)`` (at least ``minimum``) points."""
    count = max(minimum, int(np.ceil(2.0 * np.pi * radius / spacing)))
    return np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)


def _surface_samples(shape: LinkShape, spacing: float):
    """Points and outward normals on the shape's surface, in G, (m, 3) each."""
    R, L = shape.radius, shape.length
    points, normals = [], []
    theta = _ring(R, spacing)
    radial = np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], 1)
    if L > 0:
        for z in np.linspace(-L / 2, L / 2, max(2, int(np.ceil(L / spacing)) + 1)):
            points.append(R * radial + [0.0, 0.0, z])
            normals.append(radial)
    if shape.kind == "capsule":
        rings = max(2, int(np.ceil(0.5 * np.pi * R / spacing)))
        for sign in (1.0, -1.0):
            # phi from the pole to the equator, which is the cylinder's end
            # ring (for a sphere, drawn once, with the upper half).
            phis = np.linspace(0.0, 0.5 * np.pi, rings + 1)
            if L > 0 or sign < 0:
                phis = phis[:-1]
            for phi in phis:
                ring = _ring(R * np.sin(phi), spacing, 1) if phi > 0 else np.zeros(1)
                n = np.stack(
                    [
                        np.sin(phi) * np.cos(ring),
                        np.sin(phi) * np.sin(ring),
                        np.full_like(ring, sign * np.cos(phi)),
                    ],
                    1,
                )
                points.append(R * n + [0.0, 0.0, sign * L / 2])
                normals.append(n)
    else:
        for sign in (1.0, -1.0):
            # The edge: one point, many normals (the sphere's normal there
            # lies anywhere between the side's and the flat end's).
            eps = _edge_radius(shape)
            for beta in np.radians([15.0, 30.0, 45.0, 60.0, 75.0]):
                n = np.cos(beta) * radial + [0.0, 0.0, sign * np.sin(beta)]
                edge = (R - eps) * radial + [0.0, 0.0, sign * (L / 2 - eps)]
                points.append(edge + eps * n)
                normals.append(n)
            for rho in np.linspace(0.0, R, max(2, int(np.ceil(R / spacing)) + 1))[:-1]:
                ring = _ring(rho, spacing, 1) if rho > 0 else np.zeros(1)
                p = np.stack(
                    [rho * np.cos(ring), rho * np.sin(ring), np.full_like(ring, 0)], 1
                )
                p[:, 2] = sign * L / 2
                points.append(p)
                normals.append(np.tile([0.0, 0.0, sign], (len(ring), 1)))
    return np.concatenate(points), np.concatenate(normals)


def _edge_radius(shape: LinkShape) -> float:
    """The rounding radius of a cylinder's edges (m): 5 mm at most.

    A sphere touching the sharp edge pushes along any direction between the
    side's normal and the end's; on the rounded edge the normal turns
    continuously, at a position error of at most 0.3 times this radius.
    """
    return min(0.005, shape.radius / 4, shape.length / 4)


def _project(shape: LinkShape, x: np.ndarray):
    """Surface points near x (m, 3, in G) and their outward normals.

    For a capsule the closest points; for a cylinder those of the cylinder
    with its two edges rounded (:func:`_edge_radius`).
    """
    R, L = shape.radius, shape.length
    z = np.clip(x[:, 2], -L / 2, L / 2)
    d = x.copy()
    d[:, 2] -= z
    if shape.kind == "capsule":
        n = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        p = n * R
        p[:, 2] += z
        return p, n
    # Cylinder: its edges rounded with a small radius eps, so that the
    # normals turn continuously from the side to the flat ends.
    eps = _edge_radius(shape)
    inner_R, inner_h = R - eps, L / 2 - eps
    rho = np.linalg.norm(x[:, :2], axis=1)
    u = x[:, :2] / np.maximum(rho, 1e-12)[:, None]
    c = np.column_stack(
        [np.minimum(rho, inner_R)[:, None] * u, np.clip(x[:, 2], -inner_h, inner_h)]
    )
    d = x - c
    dist = np.linalg.norm(d, axis=1)
    outside = dist > 1e-9
    n = d / np.maximum(dist, 1e-12)[:, None]
    p = c + eps * n
    # Inside the inner cylinder: out through the nearer face.
    sign = np.where(x[:, 2] >= 0, 1.0, -1.0)
    use_side = (inner_R - rho) < (inner_h - np.abs(x[:, 2]))
    face_n = np.where(
        use_side[:, None],
        np.column_stack([u, np.zeros(len(x))]),
        np.column_stack([np.zeros((len(x), 2)), sign]),
    )
    face_p = np.where(
        use_side[:, None],
        np.column_stack([R * u, x[:, 2]]),
        np.column_stack([x[:, :2], sign * L / 2]),
    )
    return (
        np.where(outside[:, None], p, face_p),
        np.where(outside[:, None], n, face_n),
    )


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of (m, 3) arrays (np.cross is slow for small arrays)."""
    return np.column_stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ]
    )


def _tangents(n) -> np.ndarray:
    """Two unit vectors orthogonal to the unit vector n and to each other (2, 3)."""
    x, y, z = n.tolist()
    if abs(x) < 0.9:  # n x (1, 0, 0)
        s = 1.0 / math.sqrt(z * z + y * y)
        a, b, c = 0.0, z * s, -y * s
    else:  # n x (0, 1, 0)
        s = 1.0 / math.sqrt(z * z + x * x)
        a, b, c = -z * s, 0.0, x * s
    return np.array([[a, b, c], [y * c - z * b, z * a - x * c, x * b - y * a]])


def _wrenches(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The wrenches [n, p x n] of unit forces n at points p (m, 3): (m, 6).

    About the origin of the points' frame, force first: the torques of the
    forces are these rows times a Jacobian with the translational rows
    first (:meth:`ContactEstimator._frame_jacobian`).
    """
    return np.concatenate([n, _cross(p, n)], axis=1)


def _axis_wrenches(p: np.ndarray) -> np.ndarray:
    """The wrenches of unit forces along the frame's axes at points p: (m, 3, 6)."""
    eye = np.broadcast_to(np.eye(3), (len(p), 3, 3))
    return np.concatenate([eye, np.cross(p[:, None, :], eye)], axis=2)


def _project_wrenches(shape: LinkShape, x: np.ndarray):
    """:func:`_project` with the wrenches of the unit normals: (p, n, h) in G."""
    p, n = _project(shape, x)
    return p, n, _wrenches(p, n)


def _capsule_features(shape: LinkShape, x: np.ndarray, normalize: bool = True):
    """The closest points of a capsule to x (m, 3, in G; x is overwritten).

    Args:
        shape: the capsule.
        x: the points.
        normalize: False leaves each row of u scaled by the point's distance
            to the axis |d| (a positive factor that no normal fit's error
            depends on).

    Returns:
        (u, z, x): u = [n, z n] (m, 6) with n the outward normals and z the
        points' height on the axis (the points are R n + z e_z), so that
        u @ C gives the wrenches [n, p x n] of :func:`_project_wrenches`,
        C = :data:`_CAPSULE_FEATURES`; x holds d = |d| n.
    """
    half = 0.5 * shape.length
    z = np.minimum(np.maximum(x[:, 2], -half), half)
    x[:, 2] -= z
    u = np.concatenate([x, z[:, None] * x], axis=1)
    if normalize:
        u /= np.maximum(np.sqrt(np.square(x) @ _ONES3), 1e-12)[:, None]
    return u, z, x


_ONES3 = np.ones(3)
# [n, z n] -> [n, p x n] with p x n = z (-n_y, n_x, 0).
_CAPSULE_FEATURES = np.zeros((6, 6))
_CAPSULE_FEATURES[:3, :3] = np.eye(3)
_CAPSULE_FEATURES[3, 4] = 1.0
_CAPSULE_FEATURES[4, 3] = -1.0


def _min_eigenvalue_2x2(S) -> float:
    """The smaller eigenvalue of the symmetric 2 x 2 matrix S (nested lists)."""
    (a, b), (_, c) = S
    return 0.5 * (a + c) - math.sqrt(0.25 * (a - c) ** 2 + b * b)


# The local grid of a refinement step: 7 x 7 offsets in [-1, 1]^2.
_OFFSETS = np.array(np.meshgrid(np.linspace(-1, 1, 7), np.linspace(-1, 1, 7)))
_OFFSETS = _OFFSETS.reshape(2, -1).T
# The point and its neighbours along the two tangents, for the spread.
_SPREAD_OFFSETS = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


class ContactEstimator(LeafSystem):
    """Isolation, localization and identification of a contact from r and q.

    See the module's docstring for the method.

    .. pydrake_system::

        name: ContactEstimator
        input_ports:
        - state
        - residual
        - threshold (optional)
        output_ports:
        - contact_link
        - contact_point
        - contact_force
        - residual_fit
        - ambiguous
        - confidence

    Input ports:
        state: the arm's state (q, qdot), 2n.
        residual: the momentum residual r (n), Nm.
        threshold: (n) per-joint thresholds (Nm) read at every update in
            place of the ``threshold`` argument, only with
            ``threshold_input=True`` (e.g. a DynamicThreshold's output).

    Output ports:
        contact_link: (1) the contact link 1..n, -1 when no contact.
        contact_point: (3) p_WC (m), world.
        contact_force: (3) the force on the arm at C (N), world.
        residual_fit: (1) |r - J_C^T F| (Nm) of the estimate.
        ambiguous: (1) 1 when another, distinct, contact explains r as
            well, else 0.
        confidence: (1) the margin of the best fit over its best
            competitor, in [0, 1].
    """

    def __init__(
        self,
        arm_plant: MultibodyPlant,
        shapes: list[LinkShape] | None = None,
        *,
        threshold=DEFAULT_THRESHOLD,
        period: float = 1.0e-3,
        friction: float = 0.0,
        spacing: float = 0.01,
        ambiguity_distance: float = 0.03,
        fit_tolerance: float = 0.05,
        fit_tolerance_relative: float = 0.01,
        misfit_tolerance: float = 3.0,
        observer_gain=None,
        lag_window: int = 1,
        search_every: int = 10,
        backend: str | None = None,
        threshold_input: bool = False,
    ):
        """Builds the estimator.

        Args:
            arm_plant: the arm-only plant (finalized), any serial arm of
                one-dof joints; its links are the bodies the joints move
                (:func:`moving_links`).
            shapes: the links' collision shapes (:func:`collision_shapes` of
                a scene plant holding the arm); None reads those of the LWR's
                model file (:func:`arm_collision_shapes`).
            threshold: per-joint thresholds of |r_j| (Nm), n values: the
                estimator runs when one is exceeded; they also weight the fit.
            period: the update period (s), > 0.
            friction: the friction coefficient of the admissible force cone
                (>= 0); 0 fits a normal force only.
            spacing: the candidates' grid spacing on the surfaces (m).
            ambiguity_distance: how far (m) a competing candidate on the same
                link must be to make the estimate ambiguous.
            fit_tolerance: the absolute tolerance of the ambiguity test, in
                units of the thresholds.
            fit_tolerance_relative: its part relative to |W r|.
            misfit_tolerance: the best fit's weighted error above which the
                estimate is flagged (r is not one point contact's torque),
                in multiples of the ambiguity test's tolerance, when the
                unexplained torque also exceeds a joint's threshold; > 0,
                inf never flags a misfit.
            observer_gain: the observer's K_I (1/s, n values) to undo its
                first-order lag: the torque fitted at an update is
                (r_k - a r_{k-1}) / (1 - a), a = exp(-K_I period), the
                external torque averaged over the last period (exact for
                eq. (8) when tau_K is constant over it; it amplifies the
                residual's noise by about 1 / (K_I period)), or over the
                last ``lag_window`` periods; None fits r.
            lag_window: the number of periods W the lag compensation spans:
                (r_k - a^W r_{k-W}) / (1 - a^W), a weighted average of the
                external torque over the last W periods (exact for eq. (8) when
                tau_K is constant over them), which amplifies white noise
                on r by sqrt(1 + a^(2W)) / (1 - a^W): 14.2 for W = 1 and
                1.7 for W = 10 at K_I = 100, 1 ms (a whole number >= 1; no
                effect when ``observer_gain`` is None).
            search_every: between two full searches (every hypothesis link,
                every candidate), at most this many updates track the last
                contact (refined around its point on its link) while its fit
                stays within the tolerance and the lowest admissible link is
                unchanged; 1 searches at every update.
            backend: ``"compiled"`` (the kernel's link poses and Jacobians),
                ``"drake"`` (pydrake's queries) or None (compiled if built).
            threshold_input: whether to declare the ``threshold`` input
                port, whose values replace ``threshold`` at every update
                (the isolation test, the fit's weights and its residual);
                ``threshold`` then serves :meth:`estimate` only, and every
                update with a contact is a full search (no tracking between
                searches, whose errors would be weighted differently).

        Raises:
            ValueError: a parameter out of range (named).
        """
        super().__init__()
        n = arm_plant.num_velocities()
        threshold = np.asarray(threshold, dtype=float).reshape(-1)
        if threshold.shape != (n,) or np.any(threshold <= 0):
            raise ValueError(
                f"ContactEstimator: threshold must be {n} values > 0 (Nm), "
                f"got {threshold.tolist()}"
            )
        for name, value in (
            ("period", period),
            ("spacing", spacing),
            ("ambiguity_distance", ambiguity_distance),
            ("misfit_tolerance", misfit_tolerance),
        ):
            if not value > 0:
                raise ValueError(f"ContactEstimator: {name} must be > 0, got {value}")
        for name, value in (
            ("friction", friction),
            ("fit_tolerance", fit_tolerance),
            ("fit_tolerance_relative", fit_tolerance_relative),
        ):
            if not value >= 0:
                raise ValueError(f"ContactEstimator: {name} must be >= 0, got {value}")
        self._n = n
        self._plant = arm_plant
        self._use_thresholds(threshold)
        self._period = float(period)
        self._friction = float(friction)
        self._cos_cone = 1.0 / np.sqrt(1.0 + friction**2)
        self._spacing = float(spacing)
        self._ambiguity_distance = float(ambiguity_distance)
        self._tol = (float(fit_tolerance), float(fit_tolerance_relative))
        self._misfit = float(misfit_tolerance)
        for name, value in (("search_every", search_every), ("lag_window", lag_window)):
            if isinstance(value, bool) or not (
                isinstance(value, numbers.Integral) and value >= 1
            ):
                raise ValueError(
                    f"ContactEstimator: {name} must be a whole number >= 1, "
                    f"got {value!r}"
                )
        self._search_every = int(search_every)
        self._window = int(lag_window)
        self._decay = None
        if observer_gain is not None:
            gain = np.asarray(observer_gain, dtype=float).reshape(-1)
            if gain.shape != (n,) or np.any(gain <= 0):
                raise ValueError(
                    f"ContactEstimator: observer_gain must be None or {n} values "
                    f"> 0 (1/s), got {gain.tolist()}"
                )
            self._decay = np.exp(-gain * self._period * self._window)
        if shapes is None:
            shapes = arm_collision_shapes()
        self._bodies = moving_links(arm_plant)
        # Per link: the shapes; per shape: T_BG^T, which maps a Jacobian in B
        # (about Bo, force rows first) to one in G (about Go).
        self._shapes = {k: [] for k in range(1, n + 1)}
        for shape in shapes:
            if not 1 <= shape.link <= n:
                raise ValueError(f"ContactEstimator: no link {shape.link}")
            self._shapes[shape.link].append(shape)
        self._to_shape, self._to_features = {}, {}
        for k, link_shapes in self._shapes.items():
            for s, shape in enumerate(link_shapes):
                R, t = shape.X_BG[:3, :3], shape.X_BG[:3, 3]
                t_x = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
                T = np.zeros((6, 6))
                T[:3, :3] = T[3:, 3:] = R
                T[3:, :3] = t_x @ R
                self._to_shape[k, s] = T.T
                # The Jacobian of a candidate's features (:meth:`_features`).
                C = _CAPSULE_FEATURES if shape.kind == "capsule" else np.eye(6)
                self._to_features[k, s] = C @ T.T
        # Every link's candidates, one block of rows per link, in link order
        # (the hypotheses lowest..n are the rows from lowest's first on): in
        # G (the start of a refinement, with the normal _project gives
        # there) and in B (the coarse fit: unit normal wrenches about Bo).
        p_G, n_G, p_B, n_B, link_of, owner_of = [], [], [], [], [], []
        self._first_row = np.zeros(n + 2, dtype=int)
        for k, link_shapes in self._shapes.items():
            count = 0
            for s, shape in enumerate(link_shapes):
                p, normal = _surface_samples(shape, spacing)
                R, t = shape.X_BG[:3, :3], shape.X_BG[:3, 3]
                p_G.append(p)
                n_G.append(_project(shape, p)[1])
                p_B.append(p @ R.T + t)
                n_B.append(normal @ R.T)
                link_of.append(np.full(len(p), k))
                owner_of.append(np.full(len(p), s))
                count += len(p)
            self._first_row[k + 1] = self._first_row[k] + count
        self._grid_p_G = np.concatenate(p_G) if p_G else np.zeros((0, 3))
        self._grid_start_n_G = np.concatenate(n_G) if n_G else np.zeros((0, 3))
        self._grid_p_B = np.concatenate(p_B) if p_B else np.zeros((0, 3))
        self._grid_n_B = np.concatenate(n_B) if n_B else np.zeros((0, 3))
        self._grid_link = np.concatenate(link_of) if link_of else np.zeros(0, int)
        self._grid_owner = np.concatenate(owner_of) if owner_of else np.zeros(0, int)
        self._grid_wrench = _wrenches(self._grid_p_B, self._grid_n_B)
        if self._friction > 0:
            self._grid_axis_wrench = _axis_wrenches(self._grid_p_B)
        self._backend, _ = dynamics.make_system_backend(
            arm_plant, None, backend, "ContactEstimator"
        )
        if self._backend == "compiled":
            self._models = [
                dynamics.ArmDynamics(arm_plant, body.body_frame())
                for body in self._bodies
            ]
        else:
            self._context = arm_plant.CreateDefaultContext()
        self._zero_v = np.zeros(n)
        self._ones = np.ones(n)
        # The refinement's three nested grids: offsets in the tangent plane.
        self._refine_offsets = [
            np.ascontiguousarray(self._spacing / 4.0**level * _OFFSETS)
            for level in range(3)
        ]
        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        self._residual_port = self.DeclareVectorInputPort("residual", n)
        self._threshold_port = (
            self.DeclareVectorInputPort("threshold", n) if threshold_input else None
        )
        self._output_groups = []
        self._output_ports = {}
        for name, size in _OUTPUTS:
            initial = np.full(1, -1.0) if name == "contact_link" else np.zeros(size)
            group = self.DeclareDiscreteState(initial)
            self._output_groups.append(group)
            self._output_ports[name] = self.DeclareStateOutputPort(name, group)
        self._memory = self.DeclareDiscreteState(
            np.zeros(_RESIDUALS + self._window * n)
        )
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    def get_state_input_port(self):
        """The ``state`` input port (q, qd; 2n)."""
        return self._state_port

    def get_residual_input_port(self):
        """The ``residual`` input port (r, n; Nm)."""
        return self._residual_port

    def get_threshold_input_port(self):
        """The ``threshold`` input port (n, Nm), with ``threshold_input`` only.

        Raises:
            RuntimeError: the estimator has fixed thresholds (no such port).
        """
        if self._threshold_port is None:
            raise RuntimeError(
                "ContactEstimator has no threshold input port: it exists only "
                "with threshold_input=True"
            )
        return self._threshold_port

    def get_contact_link_output_port(self):
        """The ``contact_link`` output port (1)."""
        return self._output_ports["contact_link"]

    def get_contact_point_output_port(self):
        """The ``contact_point`` output port (3)."""
        return self._output_ports["contact_point"]

    def get_contact_force_output_port(self):
        """The ``contact_force`` output port (3)."""
        return self._output_ports["contact_force"]

    def get_residual_fit_output_port(self):
        """The ``residual_fit`` output port (1)."""
        return self._output_ports["residual_fit"]

    def get_ambiguous_output_port(self):
        """The ``ambiguous`` output port (1)."""
        return self._output_ports["ambiguous"]

    def get_confidence_output_port(self):
        """The ``confidence`` output port (1)."""
        return self._output_ports["confidence"]

    @property
    def backend(self) -> str:
        """``"compiled"`` or ``"drake"``: how link poses and Jacobians are computed."""
        return self._backend

    @property
    def period(self) -> float:
        """The update period (s)."""
        return self._period

    @property
    def lag_window(self) -> int:
        """The number of update periods the lag compensation spans."""
        return self._window

    def _update(self, context, discrete_state) -> None:
        if self._threshold_port is None:
            self._update_estimate(context, discrete_state)
            return
        # The input's thresholds for this update only, restored afterwards.
        fixed = self._threshold
        self._use_thresholds(self._threshold_port.Eval(context))
        try:
            self._update_estimate(context, discrete_state)
        finally:
            self._use_thresholds(fixed)

    def _use_thresholds(self, threshold: np.ndarray) -> None:
        """Sets the thresholds every method reads and what derives from them.

        The fit's weights, 1 / threshold, and the thresholds as Python floats.
        """
        self._threshold = threshold
        self._weight = 1.0 / threshold
        self._threshold_list = threshold.tolist()

    def _update_estimate(self, context, discrete_state) -> None:
        # discrete_state holds a copy of the current state: only what
        # changes is written.
        r = self._residual_port.Eval(context)
        memory = discrete_state.get_mutable_value(self._memory)
        lowest = self._lowest(r)
        if lowest == 0:
            if memory[_HELD]:  # back to "no contact"
                for group, (name, size) in zip(
                    self._output_groups, _OUTPUTS, strict=True
                ):
                    discrete_state.set_value(
                        group, [-1.0] if name == "contact_link" else np.zeros(size)
                    )
                memory[:_RESIDUALS] = 0.0
            self._remember(memory, r)
            return
        tau = r
        if self._decay is not None:
            a = self._decay
            tau = (r - a * memory[_RESIDUALS : _RESIDUALS + self._n]) / (1.0 - a)
        self._remember(memory, r)
        q = self._state_port.Eval(context)[: self._n]
        rw = tau * self._weight
        estimate = track = None
        link = int(memory[_TRACK_LINK])
        since = int(memory[_SINCE_SEARCH]) + 1
        # Tracking compares the tracked fit with the last search's competitor:
        # both must be weighted alike, so thresholds that change from one
        # update to the next (the input's) search every time.
        tracks = self._threshold_port is None and since < self._search_every
        if link > 0 and lowest == int(memory[_LOWEST]) and tracks:
            # Track the last contact: refine around its point on its shape.
            owner = int(memory[_TRACK_SHAPE])
            frames = self._shape_frames(self._link_frames(q, link), link, owner)
            fit = self._refine(
                frames,
                self._shapes[link][owner],
                memory[_TRACK_POINT].copy(),
                memory[_TRACK_NORMAL].copy(),
                rw,
            )
            if fit[0] <= self._tolerance(rw):
                e2 = float(memory[_COMPETITOR])
                estimate = self._result(frames, link, owner, fit, e2, tau, rw)
                track = (link, lowest, owner, fit, e2)
        if estimate is None:
            estimate, track = self._search(q, tau, lowest)
            since = 0
        for group, value in zip(
            self._output_groups,
            (
                [float(estimate.link)],
                estimate.point,
                estimate.force,
                [estimate.residual_fit],
                [float(estimate.ambiguous)],
                [estimate.confidence],
            ),
            strict=True,
        ):
            discrete_state.set_value(group, value)
        memory[_HELD] = 1.0
        if track is not None:
            memory[_TRACK_LINK], memory[_LOWEST] = track[0], track[1]
            memory[_TRACK_SHAPE] = track[2]
            memory[_TRACK_POINT], memory[_TRACK_NORMAL] = track[3][2], track[3][3]
            memory[_COMPETITOR] = track[4]
            memory[_SINCE_SEARCH] = since
        else:
            memory[_TRACK_LINK] = 0.0  # search next time

    def _remember(self, memory, r) -> None:
        """Appends r to the memory's last residuals, dropping the oldest."""
        n = self._n
        memory[_RESIDUALS : len(memory) - n] = memory[_RESIDUALS + n :]
        memory[len(memory) - n :] = r

    def link_kinematics(self, q, link: int) -> tuple[np.ndarray, np.ndarray]:
        """(X_WB as 3 x 4, J of B about Bo in W, 6 x n angular first) at q."""
        if self._backend == "compiled":
            out = self._models[link - 1].calc(q, self._zero_v)
            return out["X_WE"], out["J"]
        plant, context = self._plant, self._context
        plant.SetPositions(context, q)
        frame = self._bodies[link - 1].body_frame()
        X_WB = plant.EvalBodyPoseInWorld(context, self._bodies[link - 1])
        J = plant.CalcJacobianSpatialVelocity(
            context,
            JacobianWrtVariable.kV,
            frame,
            np.zeros(3),
            plant.world_frame(),
            plant.world_frame(),
        )
        return X_WB.GetAsMatrix34(), J

    def _frame_jacobian(self, kin) -> np.ndarray:
        """B's weighted Jacobian in B, translational rows first (6 x n).

        The weighted torques of a wrench h = [f, m] about Bo in B are h @ it.
        """
        X, J = kin
        R_T = X[:, :3].T
        Jb = np.empty((6, self._n))
        np.matmul(R_T, J[3:], out=Jb[:3])
        np.matmul(R_T, J[:3], out=Jb[3:])
        Jb *= self._weight
        return Jb

    def _link_frames(self, q, link: int):
        """(X_WB 3 x 4, B's weighted Jacobian in B) of a link at q."""
        kin = self.link_kinematics(q, link)
        return kin[0], self._frame_jacobian(kin)

    def _shape_frames(self, link_frames, link: int, owner: int):
        """(R_WG, p_WGo, Jg, Jc) of a shape.

        Jg is G's weighted Jacobian in G about Go, force rows first; Jc that
        of the candidates' features (:meth:`_features`): the weighted
        torques of unit pulls along the normals are u @ Jc.
        """
        X, Jb = link_frames
        X_BG = self._shapes[link][owner].X_BG
        R = X[:, :3]
        return (
            R @ X_BG[:3, :3],
            R @ X_BG[:3, 3] + X[:, 3],
            self._to_shape[link, owner] @ Jb,
            self._to_features[link, owner] @ Jb,
        )

    @staticmethod
    def _features(shape: LinkShape, x: np.ndarray, normalize: bool = True):
        """Surface points near x (m, 3, in G; overwritten) as features.

        Args:
            shape: the shape.
            x: the points.
            normalize: False allows each row of u to be scaled by a positive
                factor (a capsule's |d|, see :func:`_capsule_features`).

        Returns:
            (u, point): the features u (m, 6) (:func:`_capsule_features`
            for a capsule, else the wrenches [n, p x n]) and a function of
            a row i giving (p_G, n_G) of that candidate.
        """
        if shape.kind == "capsule":
            u, z, d = _capsule_features(shape, x, normalize)

            def point(i):
                dx, dy, dz = d[i].tolist()
                scale = 1.0 / max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
                n = np.array([dx * scale, dy * scale, dz * scale])
                p = n * shape.radius
                p[2] += z[i]
                return p, n

            return u, point
        p, n = _project(shape, x)
        return _wrenches(p, n), lambda i: (p[i], n[i])

    @staticmethod
    def _normal_fit(A, rw):
        """Normal fits of unit-pull torques A (m, n): (f, squared error).

        f >= 0 is the push's magnitude along -n (a pulling fit explains
        nothing).
        """
        num = -(A @ rw)
        den = np.einsum("ij,ij->i", A, A)
        f = np.where(den > 1e-18, num / np.maximum(den, 1e-18), 0.0)
        f = np.maximum(f, 0.0)
        return f, rw @ rw - 2 * f * num + f * f * den

    def _fit_wrenches(self, Jf, h, n, rw, axes=None):
        """Fits candidates given by their unit normal wrenches in a frame F.

        Args:
            Jf: the weighted Jacobian in F about its origin, force rows first.
            h: [n, p x n] of each candidate (m, 6), p and n in F.
            n: the candidates' outward normals (m, 3) in F.
            rw: the weighted torque to explain.
            axes: with friction, the wrenches of unit forces along F's axes
                at the candidates (m, 3, 6) (:func:`_axis_wrenches`).

        Returns:
            (weighted error (m), the forces on the arm in F (m, 3)).
        """
        f, err2 = self._normal_fit(h @ Jf, rw)
        force = -f[:, None] * n
        if self._friction > 0:
            # 3-D fit: columns for the unit forces along F's axes.
            A3 = axes @ Jf  # (m, 3, n)
            AtA = A3 @ A3.transpose(0, 2, 1)
            AtA += 1e-9 * np.trace(AtA, axis1=1, axis2=2)[:, None, None] * np.eye(3)
            F3 = np.linalg.solve(AtA, (A3 @ rw)[:, :, None])[:, :, 0]
            push = -np.einsum("mc,mc->m", F3, n)
            inside = push >= self._cos_cone * np.linalg.norm(F3, axis=1)
            e3 = rw - np.einsum("mc,mcn->mn", F3, A3)
            err3 = np.einsum("mi,mi->m", e3, e3)
            better = inside & (err3 < err2)
            force = np.where(better[:, None], F3, force)
            err2 = np.where(better, err3, err2)
        return np.sqrt(np.maximum(err2, 0.0)), force

    def _fit(self, kin, p_B, n_B, rw):
        """Fits candidates at (m, 3) points of B: (weighted error, F_W, p_W)."""
        X, _ = kin
        axes = _axis_wrenches(p_B) if self._friction > 0 else None
        err, force = self._fit_wrenches(
            self._frame_jacobian(kin), _wrenches(p_B, n_B), n_B, rw, axes
        )
        R = X[:, :3]
        return err, force @ R.T, p_B @ R.T + X[:, 3]

    def _refine(self, shape_frames, shape: LinkShape, p_G, n_G, rw):
        """Refines a candidate on its shape: (error, F_G, p_G, n_G).

        Three nested 7 x 7 grids on the tangent plane, projected onto the
        surface, each a quarter of the previous one's size.
        """
        Jg = shape_frames[2]
        step = self._spacing
        if self._friction > 0:
            best = None
            for _ in range(3):
                x = p_G + step * (_OFFSETS @ _tangents(n_G))
                x_G, nx_G, h = _project_wrenches(shape, x)
                err, force = self._fit_wrenches(Jg, h, nx_G, rw, _axis_wrenches(x_G))
                i = int(np.argmin(err))
                if best is None or err[i] <= best[0]:
                    best = (float(err[i]), force[i])
                    p_G, n_G = x_G[i], nx_G[i]
                step /= 4.0
            return (*best, p_G, n_G)
        # The normal fit of _normal_fit: the best candidate maximizes
        # score = max(num, 0)^2 / den (its squared error is |W r|^2 - score,
        # whatever the scale of its features); the last column of the
        # features' Jacobian gives num.
        Jc = shape_frames[3]
        n = self._n
        Je = np.concatenate([Jc, -(Jc @ rw)[:, None]], axis=1)
        ones = self._ones
        best = -np.inf
        for offsets in self._refine_offsets:
            u, point = self._features(shape, offsets @ _tangents(n_G) + p_G, False)
            Ae = u @ Je
            score = np.square(np.maximum(Ae[:, n], 0.0)) / np.maximum(
                np.square(Ae[:, :n]) @ ones, 1e-300
            )
            i = int(score.argmax())
            if score[i] >= best:
                best = float(score[i])
                p_G, n_G = point(i)
        # The best one's magnitude, from its unit wrench.
        (nx, ny, nz), (px, py, pz) = n_G.tolist(), p_G.tolist()
        a = (
            np.array(
                [nx, ny, nz, py * nz - pz * ny, pz * nx - px * nz, px * ny - py * nx]
            )
            @ shape_frames[2]
        )
        den = float(a @ a)
        f = max(-float(a @ rw) / den, 0.0) if den > 1e-18 else 0.0
        return math.sqrt(max(float(rw @ rw) - best, 0.0)), -f * n_G, p_G, n_G

    def estimate(self, q, r, detect=None) -> ContactEstimate:
        """The estimate from joint positions q (rad) and external torque r (Nm).

        A full search (every hypothesis link, every candidate), independent
        of any earlier estimate.

        Args:
            q: the joint positions (rad).
            r: the external joint torque to explain (Nm): the residual, or
                its lag-compensated value.
            detect: the torque the thresholds are applied to (the residual);
                None for r.
        """
        q = np.asarray(q, dtype=float)
        r = np.asarray(r, dtype=float)
        detect = r if detect is None else np.asarray(detect, dtype=float)
        lowest = self._lowest(detect)
        if lowest == 0:
            return ContactEstimate()
        return self._search(q, r, lowest)[0]

    def _lowest(self, detect) -> int:
        """The lowest admissible link, 0 when no |r_j| exceeds its threshold."""
        values = detect.tolist()
        for j in range(self._n - 1, -1, -1):
            if abs(values[j]) > self._threshold_list[j]:
                return j + 1
        return 0

    def _tolerance(self, rw) -> float:
        """The ambiguity test's tolerance on the weighted error."""
        return self._tol[0] + self._tol[1] * math.sqrt(float(rw @ rw))

    def _spread(self, shape_frames, shape: LinkShape, p_G, n_G, magnitude) -> float:
        """How much the weighted fit degrades when the point moves away.

        The linearized change of the fitted torque when the point moves by
        ``ambiguity_distance`` along the worst direction of the surface, the
        magnitude re-fitted: small when the torques leave the point
        undetermined (a valley of equally good points).
        """
        step = 1e-3
        x = p_G + step * (_SPREAD_OFFSETS @ _tangents(n_G))
        # The weighted torques of unit pulls (the sign does not change the
        # result).
        a = self._features(shape, x)[0] @ shape_frames[3]
        a0 = a[0]
        norm2 = float(a0 @ a0)
        if norm2 == 0:
            return 0.0
        D = a[1:] - a0  # (2, n)
        D -= (D @ a0)[:, None] * (
            a0 / norm2
        )  # what a change of magnitude cannot absorb
        scale = magnitude * self._ambiguity_distance / step
        return scale * math.sqrt(max(_min_eigenvalue_2x2((D @ D.T).tolist()), 0.0))

    def _result(self, shape_frames, link, owner, fit, e2, r, rw) -> ContactEstimate:
        """The estimate of a fit (error, F_G, p_G, n_G) with competitor error e2.

        The competitor error is also bounded by the local spread
        (:meth:`_spread`): a valley of equally good points is ambiguous, and
        so is a best fit that leaves ``misfit_tolerance`` times the
        tolerance of r unexplained, above a joint's threshold (no point
        contact gives r).
        """
        e1, F_G, p_G, n_G = fit
        R_WG, p_WGo, Jg, _ = shape_frames
        magnitude = math.sqrt(float(F_G @ F_G))
        shape = self._shapes[link][owner]
        e2 = min(e2, e1 + self._spread(shape_frames, shape, p_G, n_G, magnitude))
        # The torque of the fitted force, unweighted.
        (fx, fy, fz), (px, py, pz) = F_G.tolist(), p_G.tolist()
        wrench = np.array(
            [fx, fy, fz, py * fz - pz * fy, pz * fx - px * fz, px * fy - py * fx]
        )
        residual = r - (wrench @ Jg) * self._threshold
        tol = self._tolerance(rw)
        misfit = e1 > self._misfit * tol and bool(
            np.any(np.abs(residual) > self._threshold)
        )
        ambiguous = magnitude == 0 or e2 <= e1 + tol or misfit
        if ambiguous:
            confidence = 0.0
        elif np.isinf(e2):
            confidence = 1.0  # no competitor at all
        else:
            confidence = float(min(1.0, (e2 - e1) / (e2 + tol)))
        return ContactEstimate(
            link=link,
            point=R_WG @ p_G + p_WGo,
            force=R_WG @ F_G,
            residual_fit=math.sqrt(float(residual @ residual)),
            ambiguous=bool(ambiguous),
            confidence=confidence,
        )

    def _search(self, q, r, lowest: int):
        """The full search from the lowest admissible link: (estimate, track).

        track = (link, lowest, shape, fit, e2), None when no hypothesis link
        has candidates.
        """
        first = self._first_row
        links = [k for k in range(lowest, self._n + 1) if first[k + 1] > first[k]]
        if not links:
            return ContactEstimate(link=lowest, ambiguous=True), None
        rw = r * self._weight
        rr = float(rw @ rw)
        # Coarse fit of every hypothesis, links lowest..n, in one batch: the
        # score |W r|^2 - e^2 of each candidate (e its weighted error).
        start = first[lowest]
        h = self._grid_wrench
        frames = {}
        A = np.empty((len(h) - start, self._n))
        score = np.empty(len(h) - start)
        for k in links:
            frames[k] = self._link_frames(q, k)
            block = slice(first[k], first[k + 1])
            out = slice(first[k] - start, first[k + 1] - start)
            if self._friction > 0:
                err = self._fit_wrenches(
                    frames[k][1],
                    h[block],
                    self._grid_n_B[block],
                    rw,
                    self._grid_axis_wrench[block],
                )[0]
                score[out] = rr - np.square(err)
            else:
                np.matmul(h[block], frames[k][1], out=A[out])
        if self._friction == 0:
            # The normal fit of _normal_fit (unit pulls A, pushes -A).
            score = np.square(np.maximum(A @ -rw, 0.0)) / np.maximum(
                np.square(A) @ self._ones, 1e-18
            )
        i = int(score.argmax())
        best_link = int(self._grid_link[start + i])
        owner = int(self._grid_owner[start + i])
        shape = self._shapes[best_link][owner]
        best_frames = self._shape_frames(frames[best_link], best_link, owner)
        best = self._refine(
            best_frames,
            shape,
            self._grid_p_G[start + i],
            self._grid_start_n_G[start + i],
            rw,
        )
        e1 = best[0]
        p_B = shape.X_BG[:3, :3] @ best[2] + shape.X_BG[:3, 3]
        tol = self._tolerance(rw)
        # The best competitor: on another link, or far on the same one. A
        # grid candidate whose error exceeds e1 + tol + slack (whose score is
        # below rr - that^2) cannot come within the tolerance once refined.
        e2 = np.inf
        bound = rr - (e1 + tol + self._coarse_slack(rw)) ** 2
        highs = np.maximum.reduceat(score, [first[k] - start for k in links])
        for k, high in zip(links, highs, strict=True):
            block = slice(first[k] - start, first[k + 1] - start)
            if k == best_link:
                d = self._grid_p_B[first[k] : first[k + 1]] - p_B
                far = np.square(d) @ _ONES3 > self._ambiguity_distance**2
                j = int(np.where(far, score[block], -np.inf).argmax())
                if not far[j]:
                    continue  # no candidate far enough
            elif high < bound:
                continue
            else:
                j = int(score[block].argmax())
            if score[block][j] < bound:
                continue
            row = first[k] + j
            owner_k = int(self._grid_owner[row])
            shape_k = self._shapes[k][owner_k]
            ek, _, pk, _ = self._refine(
                self._shape_frames(frames[k], k, owner_k),
                shape_k,
                self._grid_p_G[row],
                self._grid_start_n_G[row],
                rw,
            )
            if k == best_link:
                d = shape_k.X_BG[:3, :3] @ pk + shape_k.X_BG[:3, 3] - p_B
                if float(d @ d) <= self._ambiguity_distance**2:
                    continue  # refined back onto the best candidate
            e2 = min(e2, ek)
            if e2 <= e1 + tol:
                break  # ambiguous: no need to look further
        estimate = self._result(best_frames, best_link, owner, best, e2, r, rw)
        return estimate, (best_link, lowest, owner, best, e2)

    def _coarse_slack(self, rw) -> float:
        """How much a grid candidate's error may drop when refined (weighted).

        A grid point lies within half a spacing of the best surface point;
        moving the point of application by d changes the torque by about
        |F| d times the Jacobian's gain: taken as |W r| d / (0.1 m).
        """
        return math.sqrt(float(rw @ rw)) * 0.5 * self._spacing / 0.1
