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
which the estimator reports rather than guessing silently. ``confidence``
is the margin, (e_2 - e_1) / (e_2 + tol) in [0, 1], between the best fit's
weighted error e_1 and the best competitor's e_2.

The estimator runs as a periodic discrete update (``period``, 1 ms by
default): each update reads q and r, and does nothing beyond a threshold
test while every |r_j| is below its threshold. Between full searches (every
``search_every`` updates, or as soon as the lowest admissible link changes
or the tracked fit leaves the tolerance) an update refines the last contact
on its link; the local test above runs at every update, the search for
distant competitors only at full searches. The outputs hold the last
update's estimate (an estimate logged at t comes from the inputs at
t - period, as loggers publish before the update at t).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.geometry import Capsule, Cylinder, Sphere
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from lwr_safety import dynamics
from lwr_safety.plant import LINK_NAMES

# Layout of the discrete state (and of the outputs' sources).
_LINK = 0
_POINT = slice(1, 4)
_FORCE = slice(4, 7)
_FIT = 7
_AMBIGUOUS = 8
_CONFIDENCE = 9
# The tracked contact, for the updates between full searches.
_TRACK_POINT = slice(10, 13)  # p_BC on the link (m)
_TRACK_SHAPE = 13  # index of the shape among the link's
_LOWEST = 14  # the lowest admissible link at the last full search
_SINCE_SEARCH = 15  # updates since the last full search
_COMPETITOR = 16  # the best competitor's weighted error at that search
_PREVIOUS = 17  # the residual read at the previous update: n values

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


def collision_shapes(scene_plant: MultibodyPlant, inspector) -> list[LinkShape]:
    """The arm links' collision shapes, from a plant registered with a SceneGraph.

    Args:
        scene_plant: a finalized plant holding the arm (links named as in
            :data:`lwr_safety.plant.LINK_NAMES`).
        inspector: its SceneGraph's model inspector.

    Raises:
        TypeError: a link has a shape other than a capsule, sphere or cylinder.
    """
    shapes = []
    for link, name in enumerate(LINK_NAMES, start=1):
        body = scene_plant.GetBodyByName(name)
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
    add_arm(plant, robot)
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


def _tangents(n: np.ndarray):
    """Two unit vectors orthogonal to the unit vector n and to each other."""
    x, y, z = n
    if abs(x) < 0.9:  # n x (1, 0, 0)
        t1 = np.array([0.0, z, -y])
    else:  # n x (0, 1, 0)
        t1 = np.array([-z, 0.0, x])
    t1 /= np.sqrt(t1 @ t1)
    t2 = np.array([y * t1[2] - z * t1[1], z * t1[0] - x * t1[2], x * t1[1] - y * t1[0]])
    return t1, t2


# The local grid of a refinement step: 7 x 7 offsets in [-1, 1]^2.
_OFFSETS = np.array(np.meshgrid(np.linspace(-1, 1, 7), np.linspace(-1, 1, 7)))
_OFFSETS = _OFFSETS.reshape(2, -1).T


class ContactEstimator(LeafSystem):
    """Isolation, localization and identification of a contact from r and q.

    See the module's docstring for the method.

    Input ports:
        state: the arm's state (q, qdot), 2n.
        residual: the momentum residual r (n), Nm.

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
        observer_gain=None,
        search_every: int = 10,
        backend: str | None = None,
    ):
        """Builds the estimator.

        Args:
            arm_plant: the arm-only plant (finalized), links named as in
                :data:`lwr_safety.plant.LINK_NAMES`.
            shapes: the links' collision shapes; None reads those of the
                arm's model file (:func:`arm_collision_shapes`).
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
            observer_gain: the observer's K_I (1/s, n values) to undo its
                first-order lag: the torque fitted at an update is
                (r_k - a r_{k-1}) / (1 - a), a = exp(-K_I period), the
                external torque averaged over the last period (exact for
                eq. (8) when tau_K is constant over it; it amplifies the
                residual's noise by about 1 / (K_I period)); None fits r.
            search_every: between two full searches (every hypothesis link,
                every candidate), at most this many updates track the last
                contact (refined around its point on its link) while its fit
                stays within the tolerance and the lowest admissible link is
                unchanged; 1 searches at every update.
            backend: ``"compiled"`` (the kernel's link poses and Jacobians),
                ``"drake"`` (pydrake's queries) or None (compiled if built).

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
        self._threshold = threshold
        self._period = float(period)
        self._friction = float(friction)
        self._cos_cone = 1.0 / np.sqrt(1.0 + friction**2)
        self._spacing = float(spacing)
        self._ambiguity_distance = float(ambiguity_distance)
        self._tol = (float(fit_tolerance), float(fit_tolerance_relative))
        if isinstance(search_every, bool) or not (
            isinstance(search_every, int) and search_every >= 1
        ):
            raise ValueError(
                f"ContactEstimator: search_every must be a whole number >= 1, "
                f"got {search_every!r}"
            )
        self._search_every = search_every
        self._decay = None
        if observer_gain is not None:
            gain = np.asarray(observer_gain, dtype=float).reshape(-1)
            if gain.shape != (n,) or np.any(gain <= 0):
                raise ValueError(
                    f"ContactEstimator: observer_gain must be None or {n} values "
                    f"> 0 (1/s), got {gain.tolist()}"
                )
            self._decay = np.exp(-gain * self._period)
        if shapes is None:
            shapes = arm_collision_shapes()
        self._bodies = [arm_plant.GetBodyByName(name) for name in LINK_NAMES[:n]]
        # Per link: the shapes, and all their grid points and normals in B.
        self._shapes = {k: [] for k in range(1, n + 1)}
        for shape in shapes:
            if not 1 <= shape.link <= n:
                raise ValueError(f"ContactEstimator: no link {shape.link}")
            self._shapes[shape.link].append(shape)
        self._grid = {}
        for k, link_shapes in self._shapes.items():
            pts, nrm, owner = [], [], []
            for s, shape in enumerate(link_shapes):
                p_G, n_G = _surface_samples(shape, spacing)
                R, t = shape.X_BG[:3, :3], shape.X_BG[:3, 3]
                pts.append(p_G @ R.T + t)
                nrm.append(n_G @ R.T)
                owner.append(np.full(len(p_G), s))
            if pts:
                self._grid[k] = (
                    np.concatenate(pts),
                    np.concatenate(nrm),
                    np.concatenate(owner),
                )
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
        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        self._residual_port = self.DeclareVectorInputPort("residual", n)
        initial = np.zeros(_PREVIOUS + n)
        initial[_LINK] = -1.0
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        for name, rows in (
            ("contact_link", slice(_LINK, _LINK + 1)),
            ("contact_point", _POINT),
            ("contact_force", _FORCE),
            ("residual_fit", slice(_FIT, _FIT + 1)),
            ("ambiguous", slice(_AMBIGUOUS, _AMBIGUOUS + 1)),
            ("confidence", slice(_CONFIDENCE, _CONFIDENCE + 1)),
        ):
            self.DeclareVectorOutputPort(
                name,
                rows.stop - rows.start,
                lambda context, output, rows=rows: output.SetFromVector(
                    context.get_discrete_state(self._state_index).value()[rows]
                ),
                {self.xd_ticket()},
            )

    @property
    def backend(self) -> str:
        """``"compiled"`` or ``"drake"``: how link poses and Jacobians are computed."""
        return self._backend

    @property
    def period(self) -> float:
        """The update period (s)."""
        return self._period

    def _update(self, context, discrete_state) -> None:
        x = self._state_port.Eval(context)
        r = self._residual_port.Eval(context)
        last = context.get_discrete_state(self._state_index).value()
        value = np.zeros(_PREVIOUS + self._n)
        value[_LINK] = -1.0
        value[_PREVIOUS:] = r
        tau = r
        if self._decay is not None:
            a = self._decay
            tau = (r - a * last[_PREVIOUS:]) / (1.0 - a)
        q = x[: self._n]
        lowest = self._lowest(r)
        if lowest:
            estimate = None
            link = int(last[_LINK])
            since = int(last[_SINCE_SEARCH]) + 1
            if link > 0 and lowest == int(last[_LOWEST]) and since < self._search_every:
                # Track the last contact: refine around its point on its link.
                rw = tau / self._threshold
                kin = self.link_kinematics(q, link)
                fit = self._refine(
                    kin, link, int(last[_TRACK_SHAPE]), last[_TRACK_POINT], rw
                )
                tol = self._tol[0] + self._tol[1] * float(np.linalg.norm(rw))
                if fit[0] <= tol:
                    e2 = last[_COMPETITOR]
                    owner = int(last[_TRACK_SHAPE])
                    estimate = self._result(kin, link, owner, fit, e2, tau, rw)
                    track = (lowest, int(last[_TRACK_SHAPE]), fit[3], e2)
            if estimate is None:
                estimate, track = self._search(q, tau, r)
                since = 0
            value[_LINK] = estimate.link
            value[_POINT] = estimate.point
            value[_FORCE] = estimate.force
            value[_FIT] = estimate.residual_fit
            value[_AMBIGUOUS] = float(estimate.ambiguous)
            value[_CONFIDENCE] = estimate.confidence
            if track is not None:
                value[_LOWEST], value[_TRACK_SHAPE] = track[0], track[1]
                value[_TRACK_POINT], value[_COMPETITOR] = track[2], track[3]
                value[_SINCE_SEARCH] = since
            else:
                value[_LINK] = -1.0 if estimate.link < 0 else estimate.link
                value[_SINCE_SEARCH] = self._search_every  # search next time
        discrete_state.set_value(self._state_index, value)

    def link_kinematics(self, q, link: int) -> tuple[np.ndarray, np.ndarray]:
        """(X_WB as 3 x 4, J of B about Bo in W, 6 x n angular first) at q."""
        if self._backend == "compiled":
            out = self._models[link - 1].calc(q, np.zeros(self._n))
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

    def _unit_torques(self, kin, p_B, n_B):
        """The weighted torques of a unit push -n at (m, 3) points of B.

        Returns:
            (a (m, n), p_BoC in W, n in W).
        """
        X, J = kin
        R = X[:, :3]
        rel = p_B @ R.T  # p_BoC in W
        n_W = n_B @ R.T
        w = 1.0 / self._threshold
        a = -(n_W @ (J[3:] * w) + _cross(rel, n_W) @ (J[:3] * w))
        return a, rel, n_W

    def _fit(self, kin, p_B, n_B, rw):
        """Fits every candidate: (weighted error, F_W, p_W) for (m, 3) points in B."""
        X, J = kin
        o = X[:, 3]
        w = 1.0 / self._threshold
        Jv, Jw = J[3:] * w, J[:3] * w  # weighted columns
        a, rel, n_W = self._unit_torques(kin, p_B, n_B)
        num = a @ rw
        den = np.einsum("ij,ij->i", a, a)
        f = np.where(den > 1e-18, num / np.maximum(den, 1e-18), 0.0)
        f = np.maximum(f, 0.0)  # a pulling fit explains nothing
        force = -f[:, None] * n_W
        err2 = rw @ rw - 2 * f * num + f * f * den
        if self._friction > 0:
            # 3-D fit: columns for the unit forces along x, y, z of W.
            basis = np.eye(3)
            A = np.stack(
                [basis[c] @ Jv + np.cross(rel, basis[c]) @ Jw for c in range(3)], 2
            )  # (m, n, 3)
            AtA = np.einsum("mic,mid->mcd", A, A)
            AtA += 1e-9 * np.trace(AtA, axis1=1, axis2=2)[:, None, None] * np.eye(3)
            F3 = np.linalg.solve(AtA, np.einsum("mic,i->mc", A, rw)[:, :, None])[
                :, :, 0
            ]
            push = -np.einsum("mc,mc->m", F3, n_W)
            inside = push >= self._cos_cone * np.linalg.norm(F3, axis=1)
            e3 = rw - np.einsum("mic,mc->mi", A, F3)
            err3 = np.einsum("mi,mi->m", e3, e3)
            better = inside & (err3 < err2)
            force = np.where(better[:, None], F3, force)
            err2 = np.where(better, err3, err2)
        return np.sqrt(np.maximum(err2, 0.0)), force, rel + o

    def _refine(self, kin, link: int, owner: int, p_B, rw):
        """Refines a candidate on its shape: (error, F_W, p_W, p_B)."""
        shape = self._shapes[link][owner]
        X_BG = shape.X_BG
        R_BG, t_BG = X_BG[:3, :3], X_BG[:3, 3]
        p_G = (p_B - t_BG) @ R_BG
        step = self._spacing
        best = None
        _, n_G = _project(shape, p_G[None])
        for _ in range(3):
            t1, t2 = _tangents(n_G[0])
            x = p_G + step * (_OFFSETS @ np.array([t1, t2]))
            x_G, nx_G = _project(shape, x)
            err, force, p_W = self._fit(kin, x_G @ R_BG.T + t_BG, nx_G @ R_BG.T, rw)
            i = int(np.argmin(err))
            if best is None or err[i] <= best[0]:
                best = (float(err[i]), force[i], p_W[i])
                p_G, n_G = x_G[i], nx_G[i : i + 1]
            step /= 4.0
        return (*best, p_G @ R_BG.T + t_BG)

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
        return self._search(q, r, detect)[0]

    def _lowest(self, detect) -> int:
        """The lowest admissible link, 0 when no |r_j| exceeds its threshold."""
        above = np.flatnonzero(np.abs(detect) > self._threshold)
        return int(above[-1]) + 1 if above.size else 0

    def _spread(self, kin, link: int, owner: int, p_B, magnitude: float) -> float:
        """How much the weighted fit degrades when the point moves away.

        The linearized change of the fitted torque when the point moves by
        ``ambiguity_distance`` along the worst direction of the surface, the
        magnitude re-fitted: small when the torques leave the point
        undetermined (a valley of equally good points).
        """
        shape = self._shapes[link][owner]
        R_BG, t_BG = shape.X_BG[:3, :3], shape.X_BG[:3, 3]
        p_G = (p_B - t_BG) @ R_BG
        _, n_G = _project(shape, p_G[None])
        t1, t2 = _tangents(n_G[0])
        step = 1e-3
        x_G, nx_G = _project(shape, np.array([p_G, p_G + step * t1, p_G + step * t2]))
        a = self._unit_torques(kin, x_G @ R_BG.T + t_BG, nx_G @ R_BG.T)[0]
        norm = float(np.sqrt(a[0] @ a[0]))
        if norm == 0:
            return 0.0
        a0 = a[0] / norm
        P = (a[1:] - a[0]) * (magnitude * self._ambiguity_distance / step)  # (2, n)
        P = P - np.outer(P @ a0, a0)  # what a change of magnitude cannot absorb
        return float(np.sqrt(max(np.linalg.eigvalsh(P @ P.T)[0], 0.0)))

    def _result(self, kin, link, owner, fit, e2, r, rw) -> ContactEstimate:
        """The estimate of a fit (error, F_W, p_W, p_B) with competitor error e2.

        The competitor error is also bounded by the local spread
        (:meth:`_spread`): a valley of equally good points is ambiguous.
        """
        e1, force, point, p_B = fit
        X, J = kin
        e2 = min(e2, e1 + self._spread(kin, link, owner, p_B, np.linalg.norm(force)))
        tau = J[3:].T @ force + J[:3].T @ np.cross(point - X[:, 3], force)
        tol = self._tol[0] + self._tol[1] * float(np.linalg.norm(rw))
        pushes = float(force @ force) > 0
        ambiguous = (not pushes) or e2 <= e1 + tol
        if ambiguous:
            confidence = 0.0
        elif np.isinf(e2):
            confidence = 1.0  # no competitor at all
        else:
            confidence = float(min(1.0, (e2 - e1) / (e2 + tol)))
        return ContactEstimate(
            link=link,
            point=point,
            force=force,
            residual_fit=float(np.linalg.norm(r - tau)),
            ambiguous=bool(ambiguous),
            confidence=confidence,
        )

    def _search(self, q, r, detect=None):
        """The full search: (estimate, track) with track = (shape, p_B, e2)."""
        q = np.asarray(q, dtype=float)
        r = np.asarray(r, dtype=float)
        detect = r if detect is None else np.asarray(detect, dtype=float)
        lowest = self._lowest(detect)
        if lowest == 0:
            return ContactEstimate(), None
        rw = r / self._threshold
        # Coarse fit of every hypothesis: links lowest..n.
        coarse = {}
        for k in range(lowest, self._n + 1):
            if k not in self._grid:
                continue
            kin = self.link_kinematics(q, k)
            p_B, n_B, owner = self._grid[k]
            err, _, p_W = self._fit(kin, p_B, n_B, rw)
            coarse[k] = (kin, err, p_W)
        if not coarse:
            return ContactEstimate(link=lowest, ambiguous=True), None
        best_link = min(coarse, key=lambda k: float(np.min(coarse[k][1])))
        kin, err, p_W = coarse[best_link]
        i = int(np.argmin(err))
        p_B, _, owner = self._grid[best_link]
        best = self._refine(kin, best_link, owner[i], p_B[i], rw)
        e1, point = best[0], best[2]
        tol = self._tol[0] + self._tol[1] * float(np.linalg.norm(rw))
        # The best competitor: on another link, or far on the same one.
        e2 = np.inf
        slack = self._coarse_slack(rw)
        for k, (kin_k, err_k, p_W_k) in coarse.items():
            if k == best_link:
                mask = np.linalg.norm(p_W_k - point, axis=1) > self._ambiguity_distance
            else:
                mask = np.ones(len(err_k), dtype=bool)
            if not np.any(mask):
                continue
            j = int(np.flatnonzero(mask)[np.argmin(err_k[mask])])
            if err_k[j] > e1 + tol + slack:
                continue  # cannot come within the tolerance once refined
            p_B_k, _, owner_k = self._grid[k]
            ek, _, pk, _ = self._refine(kin_k, k, owner_k[j], p_B_k[j], rw)
            if (
                k == best_link
                and np.linalg.norm(pk - point) <= self._ambiguity_distance
            ):
                continue  # refined back onto the best candidate
            e2 = min(e2, ek)
            if e2 <= e1 + tol:
                break  # ambiguous: no need to look further
        estimate = self._result(kin, best_link, int(owner[i]), best, e2, r, rw)
        return estimate, (lowest, int(owner[i]), best[3], e2)

    def _coarse_slack(self, rw) -> float:
        """How much a grid candidate's error may drop when refined (weighted).

        A grid point lies within half a spacing of the best surface point;
        moving the point of application by d changes the torque by about
        |F| d times the Jacobian's gain: taken as |W r| d / (0.1 m).
        """
        return float(np.linalg.norm(rw)) * 0.5 * self._spacing / 0.1
