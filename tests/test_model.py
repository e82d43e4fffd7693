"""Tests of the LWR model file, models/lwr.urdf, against its sources.

Ground truth comes from outside the program:

- Pinocchio (an independent rigid-body library) on the same URDF for M(q),
  g(q) and the bias term C(q, qd) qd;
- the source tables of ``models/README.md`` (Gaz, Flacco and De Luca, ICRA
  2016; the AUTh CAD model; the KUKA manual and the paper), copied below by
  hand, for masses, centres of mass, inertias and limits;
- the standard Denavit-Hartenberg parameters of Gaz et al. for the
  kinematics, and a gravity model written here from those tables in numpy.
"""

import logging
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from lwr_safety.plant import (
    BASE_LINK,
    LINK_NAMES,
    arm_model_path,
    effort_limits,
    make_arm_plant,
)
from lwr_safety.scenario import PAPER_EFFORT_LIMITS, REFLECTED_INERTIA, RobotConfig

pytestmark = pytest.mark.unit

JOINT_NAMES = [f"lwr_joint_{i}" for i in range(1, 8)]
GRAVITY = 9.81  # m/s^2, Drake's and Pinocchio's default.
NUM_STATES = 50

# The source table (models/README.md, "Dynamics"): link -> (mass (kg),
# centre of mass in the link frame (m), (ixx, iyy, izz, ixy, ixz, iyz) about
# the centre of mass in the link frame (kg m^2)).
SOURCE_INERTIA = {
    "lwr_base_link": (
        1.45916,
        (0, 0, 0.0563907),
        (0.00295708, 0.00295708, 0.00388174, 0, 0, 0),
    ),
    "lwr_link_1": (
        2.59818,
        (0, 0.0386931, 0.151891),
        (0.0140598, 0.0132166, 0.00593429, 0, 0, -0.00304055),
    ),
    "lwr_link_2": (
        4.29968,
        (0.000328475, -0.00411322, 0.0823648),
        (0.0161827, 0.0149762, 0.00626288, 0, 0, -0.00431396),
    ),
    "lwr_link_3": (
        3.65853,
        (0.000259333, -0.000100257, 0.0862568),
        (0.0140598, 0.0132166, 0.00593429, 0, 0, 0.00304055),
    ),
    "lwr_link_4": (
        2.38467,
        (-0.00146488, -0.0000461, 0.148581),
        (0.0161827, 0.0149762, 0.00626288, 0, 0, 0.00431396),
    ),
    "lwr_link_5": (
        1.70356,
        (-0.000379148, 0.0101255, 0.134647),
        (0.00893394, 0.0086489, 0.00430939, -3.38e-5, -3.81e-5, -0.00270664),
    ),
    "lwr_link_6": (
        0.400071,
        (0.0020739, 0.0586185, -0.0448),
        (0.00232355, 0.00285878, 0.00246875, 0, 0, 3.21e-5),
    ),
    "lwr_link_7": (
        0.650144,
        (-0.00046013, 0.00147892, -0.00643917),
        (2.5223e-5, 2.5223e-5, 4.69429e-5, 0, 0, 0),
    ),
}
# The source's kinematics table: joint origin in the parent frame (m) and
# axis, all link frames aligned with the base at q = 0.
SOURCE_JOINTS = [
    ((0, 0, 0.11), (0, 0, 1)),
    ((0, 0, 0.2005), (0, -1, 0)),
    ((0, 0, 0.20), (0, 0, 1)),
    ((0, 0, 0.20), (0, 1, 0)),
    ((0, 0, 0.20), (0, 0, 1)),
    ((0, 0, 0.19), (0, -1, 0)),
    ((0, 0, 0.078), (0, 0, 1)),
]
# Gaz et al.'s standard DH parameters (a_i = 0 for every joint).
DH_ALPHA = [np.pi / 2, -np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, 0.0]
DH_D = [0.3105, 0.0, 0.400, 0.0, 0.390, 0.0, 0.078]
# Limits: KUKA LWR4 manual (position, velocity, deg and deg/s) and the
# paper's maximum torques (Nm), Sect. VI.
SOURCE_POSITION_LIMIT_DEG = [170, 120, 170, 120, 170, 120, 170]
SOURCE_VELOCITY_LIMIT_DEG = [110, 110, 128, 128, 204, 184, 184]
SOURCE_EFFORT_LIMIT = [200, 200, 100, 100, 100, 40, 40]


def _inertia_matrix(ixx, iyy, izz, ixy, ixz, iyz):
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)


def _kinematic_urdf_text():
    """The URDF without visual and collision elements, for Pinocchio.

    Pinocchio's URDF reader does not know <capsule>; it needs only the
    kinematics and the inertias, which are left untouched.
    """
    root = ET.fromstring(arm_model_path().read_text())
    for link in root.iter("link"):
        for child in list(link):
            if child.tag in ("visual", "collision"):
                link.remove(child)
    return ET.tostring(root, encoding="unicode")


def _random_states(plant, seed=20080922, count=NUM_STATES):
    """Seeded states: q within the joint limits, v within twice the limits."""
    rng = np.random.default_rng(seed)
    q_low = plant.GetPositionLowerLimits()
    q_high = plant.GetPositionUpperLimits()
    v_max = 2.0 * plant.GetVelocityUpperLimits()
    return [
        (rng.uniform(q_low, q_high), rng.uniform(-v_max, v_max)) for _ in range(count)
    ]


class _Pair:
    """Drake's arm plant and the Pinocchio model of the same file."""

    def __init__(self, reflected_inertia):
        robot = RobotConfig(reflected_inertia=list(map(float, reflected_inertia)))
        self.plant = make_arm_plant(robot)
        self.context = self.plant.CreateDefaultContext()
        self.model = pin.buildModelFromXML(_kinematic_urdf_text())
        self.data = self.model.createData()
        assert self.model.nq == self.model.nv == 7
        # Pinocchio's gravity must be Drake's: -9.81 m/s^2 along world z.
        np.testing.assert_array_equal(self.model.gravity.linear, [0, 0, -GRAVITY])
        # Index maps by joint name: Drake's q[drake_q[k]] is Pinocchio's
        # q[pin_q[k]] for joint k.
        self.drake_q = [
            self.plant.GetJointByName(n).position_start() for n in JOINT_NAMES
        ]
        self.drake_v = [
            self.plant.GetJointByName(n).velocity_start() for n in JOINT_NAMES
        ]
        self.pin_q = [
            self.model.joints[self.model.getJointId(n)].idx_q for n in JOINT_NAMES
        ]
        self.pin_v = [
            self.model.joints[self.model.getJointId(n)].idx_v for n in JOINT_NAMES
        ]
        # Pinocchio's armature is the reflected inertia on each joint's
        # diagonal element of M(q), as Drake's rotor inertia x gear ratio^2.
        armature = np.zeros(7)
        armature[self.pin_v] = reflected_inertia
        self.model.armature = armature

    def drake_terms(self, q, v):
        """(M, g, C v) from Drake in joint-name order, paper signs."""
        q_d = np.zeros(7)
        v_d = np.zeros(7)
        q_d[self.drake_q] = q
        v_d[self.drake_v] = v
        self.plant.SetPositions(self.context, q_d)
        self.plant.SetVelocities(self.context, v_d)
        idx = self.drake_v
        M = self.plant.CalcMassMatrix(self.context)[np.ix_(idx, idx)]
        g = -self.plant.CalcGravityGeneralizedForces(self.context)[idx]
        Cv = self.plant.CalcBiasTerm(self.context)[idx]
        return M, g, Cv

    def pinocchio_terms(self, q, v):
        """(M, g, C v) from Pinocchio in joint-name order."""
        q_p = np.zeros(self.model.nq)
        v_p = np.zeros(self.model.nv)
        q_p[self.pin_q] = q
        v_p[self.pin_v] = v
        idx = self.pin_v
        M = pin.crba(self.model, self.data, q_p)
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle.
        g = pin.computeGeneralizedGravity(self.model, self.data, q_p)
        C = pin.computeCoriolisMatrix(self.model, self.data, q_p, v_p)
        Cv_rnea = pin.nonLinearEffects(self.model, self.data, q_p, v_p) - g
        Cv = C @ v_p
        # Two Pinocchio routes to C v must agree with each other first.
        np.testing.assert_allclose(
            Cv, Cv_rnea, rtol=1e-10, atol=1e-10 * np.linalg.norm(Cv)
        )
        return M[np.ix_(idx, idx)], g[idx], Cv[idx]


_TERMS = {"M": 0, "g": 1, "Cv": 2}
_REFLECTED = {
    "no_reflected_inertia": np.zeros(7),
    # Distinct nonzero values of the size Jubien et al. identified.
    "reflected_inertia": np.array([3.1, 2.9, 2.01, 1.92, 0.776, 0.391, 0.399]),
}


@pytest.fixture(scope="module", params=list(_REFLECTED), ids=list(_REFLECTED))
def pair(request):
    return _Pair(_REFLECTED[request.param])


@pytest.mark.parametrize("term", list(_TERMS))
def test_dynamics_match_pinocchio(pair, term):
    """M(q), g(q), C(q, qd) qd agree with Pinocchio to 1e-9 relative."""
    k = _TERMS[term]
    worst = 0.0
    for q, v in _random_states(pair.plant):
        ours = pair.drake_terms(q, v)[k]
        ref = pair.pinocchio_terms(q, v)[k]
        scale = np.linalg.norm(ref)
        assert scale > 1e-3, f"{term} is degenerate at this state"
        worst = max(worst, np.linalg.norm(ours - ref) / scale)
    assert worst < 1e-9, f"{term}: worst relative difference {worst:.3e}"


def test_reflected_inertia_reaches_the_mass_matrix():
    """The reflected inertia adds exactly to M(q)'s diagonal, nothing else."""
    q = np.array([0.3, -0.5, 0.7, 1.1, -0.2, 0.6, 0.4])
    bare = _Pair(np.zeros(7))
    loaded = _Pair(_REFLECTED["reflected_inertia"])
    delta = loaded.drake_terms(q, np.zeros(7))[0] - bare.drake_terms(q, np.zeros(7))[0]
    np.testing.assert_allclose(
        delta, np.diag(_REFLECTED["reflected_inertia"]), atol=1e-12
    )


def test_parses_offline_strictly_without_warnings(monkeypatch, caplog):
    """The model parses with networking off, strict parsing, no warnings."""
    text = arm_model_path().read_text()
    assert "package://" not in text and "http" not in text.replace(
        "http://drake.mit.edu", ""
    )
    plant = MultibodyPlant(time_step=0.0)
    parser = Parser(plant)
    parser.SetStrictParsing()  # Every parser warning becomes an error.
    # No remote package left to resolve, and Drake refuses any download.
    parser.package_map().Remove("drake_models")
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "none")
    (instance,) = parser.AddModels(str(arm_model_path()))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(BASE_LINK, instance))
    plant.Finalize()
    assert plant.num_positions() == 7
    assert plant.num_actuators() == 7
    # The project's own builder, as users call it: no warning logged.
    monkeypatch.delenv("DRAKE_ALLOW_NETWORK")
    with caplog.at_level(logging.WARNING):
        make_arm_plant()
        make_arm_plant(RobotConfig(reflected_inertia=[1.0] * 7))
    drake_warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert not drake_warnings, [r.getMessage() for r in drake_warnings]


@pytest.fixture(scope="module")
def arm():
    plant = make_arm_plant()
    return plant, plant.CreateDefaultContext()


@pytest.mark.parametrize("link", list(SOURCE_INERTIA))
def test_link_inertia_is_physically_valid(link):
    """The file's inertia about the CoM: positive definite, triangle rule."""
    root = ET.fromstring(arm_model_path().read_text())
    (element,) = [e for e in root.iter("link") if e.get("name") == link]
    inertia = element.find("inertial/inertia")
    I_Bcm = _inertia_matrix(
        *(float(inertia.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
    )
    assert float(element.find("inertial/mass").get("value")) > 0
    moments = np.linalg.eigvalsh(I_Bcm)
    assert moments.min() > 0, f"principal moments {moments}"
    a, b, c = moments
    # Principal moments of a real body: each at most the sum of the others.
    assert a + b >= c and b + c >= a and a + c >= b, f"principal moments {moments}"
    # The file's tensor equals the source's (nothing substituted).
    np.testing.assert_allclose(
        I_Bcm, _inertia_matrix(*SOURCE_INERTIA[link][2]), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("link", list(SOURCE_INERTIA))
def test_drake_uses_the_source_inertia(arm, link):
    """Drake's body has the source's mass, CoM and inertia (no substitution)."""
    plant, _ = arm
    mass, p_BoBcm_B, moments = SOURCE_INERTIA[link]
    M_BBo_B = plant.GetBodyByName(link).default_spatial_inertia()
    assert M_BBo_B.get_mass() == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(M_BBo_B.get_com(), p_BoBcm_B, atol=1e-12)
    I_BBcm_B = (
        M_BBo_B.Shift(M_BBo_B.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
    )
    np.testing.assert_allclose(I_BBcm_B, _inertia_matrix(*moments), atol=1e-12)


def test_total_mass_matches_source(arm):
    """Moving links 1-7: 15.694835 kg in the source; base 1.45916 kg more."""
    plant, _ = arm
    source_moving = sum(SOURCE_INERTIA[n][0] for n in LINK_NAMES)
    assert source_moving == pytest.approx(15.694835, abs=1e-9)  # hand sum of the table
    moving = sum(plant.GetBodyByName(n).default_mass() for n in LINK_NAMES)
    assert moving == pytest.approx(source_moving, rel=1e-12)
    with_base = moving + plant.GetBodyByName(BASE_LINK).default_mass()
    assert with_base == pytest.approx(17.153995, rel=1e-12)


def test_joint_limits_match_source(arm):
    plant, _ = arm
    for k, name in enumerate(JOINT_NAMES):
        joint = plant.GetJointByName(name)
        limit = np.deg2rad(SOURCE_POSITION_LIMIT_DEG[k])
        assert joint.position_lower_limits()[0] == pytest.approx(-limit, abs=1e-6), name
        assert joint.position_upper_limits()[0] == pytest.approx(limit, abs=1e-6), name
        velocity = np.deg2rad(SOURCE_VELOCITY_LIMIT_DEG[k])
        assert joint.velocity_lower_limits()[0] == pytest.approx(-velocity, abs=1e-6), (
            name
        )
        assert joint.velocity_upper_limits()[0] == pytest.approx(velocity, abs=1e-6), (
            name
        )
    np.testing.assert_array_equal(effort_limits(plant), SOURCE_EFFORT_LIMIT)
    np.testing.assert_array_equal(PAPER_EFFORT_LIMITS, SOURCE_EFFORT_LIMIT)


@pytest.mark.parametrize(
    "parent, child, length",
    [
        ("lwr_base_link", "lwr_link_2", 0.3105),  # base -> shoulder (J2)
        ("lwr_link_2", "lwr_link_4", 0.400),  # shoulder -> elbow (J4)
        ("lwr_link_4", "lwr_link_6", 0.390),  # elbow -> wrist (J6)
        ("lwr_link_6", "lwr_link_7", 0.078),  # wrist -> flange
    ],
)
def test_link_lengths_at_zero(arm, parent, child, length):
    """At q = 0 the arm stands straight up along world z."""
    plant, context = arm
    plant.SetPositions(context, np.zeros(7))
    p_WP = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(parent)).translation()
    p_WC = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(child)).translation()
    np.testing.assert_allclose(p_WC - p_WP, [0, 0, length], atol=1e-12)


@pytest.mark.parametrize("k", range(7))
def test_joint_axes_alternate(arm, k):
    """Axes z, -y, z, +y, z, -y, z in the world at q = 0 (KUKA's signs)."""
    plant, context = arm
    plant.SetPositions(context, np.zeros(7))
    joint = plant.GetJointByName(JOINT_NAMES[k])
    R_WF = joint.frame_on_child().CalcPoseInWorld(context).rotation()
    np.testing.assert_allclose(
        R_WF @ joint.revolute_axis(), SOURCE_JOINTS[k][1], atol=1e-12
    )


def _dh_pose(q):
    X = np.eye(4)
    for qi, d, alpha in zip(q, DH_D, DH_ALPHA, strict=True):
        c, s, ca, sa = np.cos(qi), np.sin(qi), np.cos(alpha), np.sin(alpha)
        X = X @ np.array(
            [
                [c, -s * ca, s * sa, 0],
                [s, c * ca, -c * sa, 0],
                [0, sa, ca, d],
                [0, 0, 0, 1],
            ]
        )
    return X


def test_forward_kinematics_matches_gaz_dh(arm):
    """The flange pose equals Gaz et al.'s standard DH chain at 50 states."""
    plant, context = arm
    flange = plant.GetBodyByName("lwr_link_7")
    for q, _ in _random_states(plant):
        plant.SetPositions(context, q)
        X_WF = plant.EvalBodyPoseInWorld(context, flange).GetAsMatrix4()
        np.testing.assert_allclose(X_WF, _dh_pose(q), atol=1e-12)


def _axis_rotation(axis, angle):
    """Rodrigues' rotation about a unit axis."""
    a = np.asarray(axis, dtype=float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _source_gravity(q):
    """g(q) from the source tables: g_i = -a_i . sum_j (p_j - o_i) x m_j g_W."""
    g_W = np.array([0, 0, -GRAVITY])
    R = np.eye(3)
    p = np.zeros(3)
    origins, axes, coms, masses = [], [], [], []
    for k, (offset, axis) in enumerate(SOURCE_JOINTS):
        p = p + R @ np.asarray(offset, dtype=float)
        origins.append(p.copy())
        axes.append(R @ np.asarray(axis, dtype=float))
        R = R @ _axis_rotation(axis, q[k])
        mass, com, _ = SOURCE_INERTIA[LINK_NAMES[k]]
        coms.append(p + R @ np.asarray(com, dtype=float))
        masses.append(mass)
    return np.array(
        [
            -axes[i]
            @ sum(np.cross(coms[j] - origins[i], masses[j] * g_W) for j in range(i, 7))
            for i in range(7)
        ]
    )


def test_gravity_matches_model_from_source_tables(arm):
    """Drake's g(q) equals the hand-written gravity model at 50 states."""
    plant, context = arm
    for q, _ in _random_states(plant):
        plant.SetPositions(context, q)
        g = -plant.CalcGravityGeneralizedForces(context)
        np.testing.assert_allclose(
            g, _source_gravity(q), atol=1e-10 * np.linalg.norm(g)
        )


@pytest.mark.parametrize("q2", [0.3, 0.8, -0.8])
def test_gravity_sign_when_leaning(arm, q2):
    """Arm straight, shoulder tilted by q2 about -y: the CoM swings to -x for
    q2 > 0, gravity pulls it further, so the holding torque g_2 < 0 and is
    about -m_up * 9.81 * l_c * sin(q2) (links 2-7 lumped at their CoM)."""
    plant, context = arm
    q = np.zeros(7)
    q[1] = q2
    plant.SetPositions(context, q)
    g = -plant.CalcGravityGeneralizedForces(context)
    assert np.sign(g[1]) == -np.sign(q2)
    assert g[0] == pytest.approx(0.0, abs=1e-9)  # z axis parallel to gravity
    # Lumped estimate from the source table: links 2-7 at q = 0 lie along z.
    heights = np.cumsum(
        [0.0, 0.20, 0.20, 0.20, 0.19, 0.078]
    )  # link 2..7 origins above J2
    masses = [SOURCE_INERTIA[n][0] for n in LINK_NAMES[1:]]
    com_z = [
        h + SOURCE_INERTIA[n][1][2]
        for h, n in zip(heights, LINK_NAMES[1:], strict=True)
    ]
    m_up = sum(masses)
    l_c = np.dot(masses, com_z) / m_up
    # The small x/y CoM offsets change g_2 by well under 2 %.
    assert g[1] == pytest.approx(-m_up * GRAVITY * l_c * np.sin(q2), rel=0.02)


# Jubien, Gautier and Janot (IFAC 2014), identified base parameters of the
# LWR in Khalil-Kleinfinger modified DH (alpha = 0, pi/2, -pi/2, -pi/2, pi/2,
# pi/2, -pi/2; r3 = 0.4 m, r5 = 0.39 m; all d = 0).
_JUBIEN_ZZ1R = 3.20  # kg m^2
_JUBIEN_ZZ2R = 4.46  # kg m^2
_JUBIEN_IA3_7 = [2.01, 1.92, 0.776, 0.391, 0.399]  # kg m^2
_R3 = 0.4  # m, shoulder to elbow


def _about(link: dict, origin, axis) -> float:
    """Moment of inertia of a link about the line through origin along axis.

    From the URDF's numbers (mass, centre of mass, inertia about it, link
    frame aligned with the world at q = 0), by the parallel-axis theorem.
    """
    axis = np.asarray(axis, dtype=float)
    r = np.asarray(link["com"]) + np.asarray(link["origin"]) - np.asarray(origin)
    r_perp = r - axis * (r @ axis)
    return float(axis @ link["inertia"] @ axis + link["mass"] * (r_perp @ r_perp))


def _urdf_links() -> dict:
    """Each link's mass, CoM, inertia at the CoM and frame origin at q = 0."""
    root = ET.parse(arm_model_path()).getroot()
    origins = {"lwr_base_link": np.zeros(3)}
    for joint in root.findall("joint"):
        parent = joint.find("parent").get("link")
        child = joint.find("child").get("link")
        origin = joint.find("origin")
        # Every frame is aligned with its parent's at q = 0 (no rpy).
        assert [float(v) for v in origin.get("rpy", "0 0 0").split()] == [0, 0, 0]
        xyz = np.array([float(v) for v in origin.get("xyz").split()])
        origins[child] = origins[parent] + xyz  # all frames aligned at q = 0
    links = {}
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        i = inertial.find("inertia").attrib
        inertia = np.array(
            [
                [float(i["ixx"]), float(i["ixy"]), float(i["ixz"])],
                [float(i["ixy"]), float(i["iyy"]), float(i["iyz"])],
                [float(i["ixz"]), float(i["iyz"]), float(i["izz"])],
            ]
        )
        frame = inertial.find("origin")
        assert [float(v) for v in frame.get("rpy", "0 0 0").split()] == [0, 0, 0]
        com = [float(v) for v in frame.get("xyz").split()]
        links[link.get("name")] = {
            "mass": float(inertial.find("mass").get("value")),
            "com": np.array(com),
            "inertia": inertia,
            "origin": origins[link.get("name")],
        }
    return links


def test_default_reflected_inertias_follow_from_jubiens_grouped_parameters():
    """IA1, IA2 = Jubien's ZZ1R, ZZ2R less this model's grouped link terms.

    With every alpha = +-pi/2 and d = 0 the grouping rules give
    ZZ1R = ZZ1 + YY2 + IA1 and ZZ2R = ZZ2 + YY3 + 2 r3 MZ3 + r3^2 (M3 + ... +
    M7) + IA2, each inertia about the origin of its modified-DH frame: the
    shoulder for links 1 and 2, the elbow for link 3 (z3 from the shoulder
    to the elbow). At q = 0 (arm straight up) z1, y2 and z3 are vertical, z2
    and y3 horizontal, across the arm.
    """
    links = _urdf_links()
    shoulder = links["lwr_link_2"]["origin"]  # joint 2's axis crosses joint 1's
    assert shoulder == pytest.approx([0.0, 0.0, 0.3105])
    elbow = shoulder + [0.0, 0.0, _R3]
    up, across = [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]
    zz1 = _about(links["lwr_link_1"], shoulder, up)
    yy2 = _about(links["lwr_link_2"], shoulder, up)
    zz2 = _about(links["lwr_link_2"], shoulder, across)
    yy3 = _about(links["lwr_link_3"], elbow, across)
    link3 = links["lwr_link_3"]
    mz3 = link3["mass"] * (link3["origin"][2] + link3["com"][2] - elbow[2])
    m3_7 = sum(links[f"lwr_link_{k}"]["mass"] for k in range(3, 8))
    ia1 = _JUBIEN_ZZ1R - zz1 - yy2
    ia2 = _JUBIEN_ZZ2R - zz2 - yy3 - 2 * _R3 * mz3 - _R3**2 * m3_7
    assert ia1 > 0 and ia2 > 0  # physical
    derived = [ia1, ia2, *_JUBIEN_IA3_7]
    # The defaults are the derived values rounded to 1e-3 kg m^2.
    np.testing.assert_allclose(REFLECTED_INERTIA, derived, atol=5e-4)
    assert RobotConfig().reflected_inertia == REFLECTED_INERTIA
    # And they reach the robot's M(q) diagonal, over the link-side model.
    plant = make_arm_plant(RobotConfig())
    bare = make_arm_plant(RobotConfig(reflected_inertia=[0.0] * 7))
    q = np.array([0.3, 0.7, -0.4, -1.2, 0.5, 0.9, -0.2])
    M = []
    for p in (plant, bare):
        context = p.CreateDefaultContext()
        p.SetPositions(context, q)
        M.append(p.CalcMassMatrix(context))
    np.testing.assert_allclose(np.diag(M[0] - M[1]), REFLECTED_INERTIA, atol=1e-12)
