// Compiled kernel of lwr_safety.dynamics.CoriolisTransposeTimesV.
//
// The exact gradient of the kinetic energy, C^T(q, qd) qd = dT/dq, of a tree
// of 1-dof joints, from the bodies' poses that Drake computes (the kinematics
// stay Drake's: this file only does the "modified Newton-Euler" pass of the
// paper, see the derivation in the Python class's docstring):
//
//   S_k = X_WC_k S_C_k            joint twists, in W about Wo,
//   V_b = sum_{k in anc(b)} S_k qd_k,
//   h_b = I_b V_b                 spatial momenta, in W about Wo,
//   H_k = sum_{b in sub(k)} h_b,
//   dT/dq_k = (V_k x S_k) . H_k   with V_k the velocity of joint k's child.
//
// Spatial vectors are [angular; linear] (Drake's order). Everything is small
// (n ~ 7), so plain loops over fixed-size arrays: no linear-algebra library.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#ifndef LWR_SOURCE_SHA256
#define LWR_SOURCE_SHA256 "unknown"
#endif

namespace py = pybind11;

namespace {

using Vec3 = std::array<double, 3>;
using Vec6 = std::array<double, 6>;
using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IntArray = py::array_t<int64_t, py::array::c_style | py::array::forcecast>;

inline Vec3 Cross(const double* a, const double* b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
          a[0] * b[1] - a[1] * b[0]};
}

inline double Dot3(const double* a, const double* b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

// A shape as Python writes it: (7,) or (7, 3, 4).
std::string ShapeText(const std::vector<py::ssize_t>& shape) {
  std::string text = "(";
  for (size_t i = 0; i < shape.size(); ++i) {
    text += std::to_string(shape[i]);
    if (i + 1 < shape.size() || shape.size() == 1) text += ",";
    if (i + 1 < shape.size()) text += " ";
  }
  return text + ")";
}

// The shape of `array`, checked against `shape`; `what` names it in errors.
template <typename ArrayT>
void CheckShape(const ArrayT& array, const std::vector<py::ssize_t>& shape,
                const char* what) {
  bool ok = array.ndim() == static_cast<py::ssize_t>(shape.size());
  for (size_t i = 0; ok && i < shape.size(); ++i) {
    ok = array.shape(i) == shape[i];
  }
  if (!ok) {
    std::vector<py::ssize_t> actual(array.shape(), array.shape() + array.ndim());
    throw std::invalid_argument(std::string(what) + " must have shape " +
                                ShapeText(shape) + ", not " + ShapeText(actual));
  }
}

class KineticEnergyGradient {
 public:
  // ancestors: (nb, nv), ancestors[b, k] = 1 if joint k moves body b.
  // twists_C: (nv, 6), joint k's twist in its child body frame C, about Co.
  // inertias_B: (nb, 6, 6), body b's spatial inertia about Bo, in B.
  // Bodies 0..nv-1 are the children of joints 0..nv-1.
  KineticEnergyGradient(const Array& ancestors, const Array& twists_C,
                        const Array& inertias_B) {
    if (ancestors.ndim() != 2) {
      throw std::invalid_argument("ancestors must be a 2-d array (nb, nv)");
    }
    nb_ = ancestors.shape(0);
    nv_ = ancestors.shape(1);
    if (nb_ < nv_) {
      throw std::invalid_argument("ancestors needs a row per joint's child body");
    }
    CheckShape(twists_C, {nv_, 6}, "twists_C");
    CheckShape(inertias_B, {nb_, 6, 6}, "inertias_B");
    ancestors_.assign(ancestors.data(), ancestors.data() + nb_ * nv_);
    twists_C_.assign(twists_C.data(), twists_C.data() + nv_ * 6);
    inertias_B_.assign(inertias_B.data(), inertias_B.data() + nb_ * 36);
  }

  // dT/dq (nv) from the poses X_WB (nb, 3, 4) = [R_WB | p_WoBo_W] and qd.
  py::array_t<double> Calc(const Array& poses, const Array& v) const {
    CheckShape(poses, {nb_, 3, 4}, "poses");
    CheckShape(v, {nv_}, "v");
    const double* X = poses.data();
    const double* qd = v.data();
    std::vector<Vec6> S(nv_), V(nb_), H(nv_, Vec6{});

    // Joint twists in W about Wo: [R w_C; R v_C + p x (R w_C)].
    for (py::ssize_t k = 0; k < nv_; ++k) {
      const double* Xk = X + 12 * k;
      const double* s = twists_C_.data() + 6 * k;
      for (int i = 0; i < 3; ++i) {
        S[k][i] = Dot3(Xk + 4 * i, s);
        S[k][3 + i] = Dot3(Xk + 4 * i, s + 3);
      }
      const double p[3] = {Xk[3], Xk[7], Xk[11]};
      const Vec3 pxw = Cross(p, S[k].data());
      for (int i = 0; i < 3; ++i) S[k][3 + i] += pxw[i];
    }
    // Body velocities (forward pass) and momenta, summed into the subtree
    // momenta of the joints that move each body (backward pass).
    for (py::ssize_t b = 0; b < nb_; ++b) {
      Vec6& Vb = V[b];
      Vb.fill(0.0);
      const double* anc = ancestors_.data() + nv_ * b;
      for (py::ssize_t k = 0; k < nv_; ++k) {
        if (anc[k] == 0.0) continue;
        for (int i = 0; i < 6; ++i) Vb[i] += S[k][i] * qd[k];
      }
      const double* Xb = X + 12 * b;
      const double p[3] = {Xb[3], Xb[7], Xb[11]};
      // The velocity in B about Bo: w_B = R^T w, v_B = R^T (v_Wo + w x p).
      const Vec3 wxp = Cross(Vb.data(), p);
      const double v_Bo[3] = {Vb[3] + wxp[0], Vb[4] + wxp[1], Vb[5] + wxp[2]};
      Vec6 VB;
      for (int i = 0; i < 3; ++i) {
        VB[i] = Xb[i] * Vb[0] + Xb[4 + i] * Vb[1] + Xb[8 + i] * Vb[2];
        VB[3 + i] = Xb[i] * v_Bo[0] + Xb[4 + i] * v_Bo[1] + Xb[8 + i] * v_Bo[2];
      }
      // h_B = I_B V_B, then back to W about Wo: l = R l_B, k = R k_B + p x l.
      const double* I = inertias_B_.data() + 36 * b;
      Vec6 hB{};
      for (int i = 0; i < 6; ++i) {
        for (int j = 0; j < 6; ++j) hB[i] += I[6 * i + j] * VB[j];
      }
      Vec6 h;
      for (int i = 0; i < 3; ++i) {
        h[i] = Dot3(Xb + 4 * i, hB.data());
        h[3 + i] = Dot3(Xb + 4 * i, hB.data() + 3);
      }
      const Vec3 pxl = Cross(p, h.data() + 3);
      for (int i = 0; i < 3; ++i) h[i] += pxl[i];
      for (py::ssize_t k = 0; k < nv_; ++k) {
        if (anc[k] == 0.0) continue;
        for (int i = 0; i < 6; ++i) H[k][i] += h[i];
      }
    }
    // (V_k x S_k) . H_k, V x S = [w x a; w x s + v x a].
    py::array_t<double> result(nv_);
    double* out = result.mutable_data();
    for (py::ssize_t k = 0; k < nv_; ++k) {
      const double* w = V[k].data();
      const double* vl = V[k].data() + 3;
      const double* a = S[k].data();
      const double* s = S[k].data() + 3;
      const Vec3 wxa = Cross(w, a);
      const Vec3 wxs = Cross(w, s);
      const Vec3 vxa = Cross(vl, a);
      const double lin[3] = {wxs[0] + vxa[0], wxs[1] + vxa[1], wxs[2] + vxa[2]};
      out[k] = Dot3(wxa.data(), H[k].data()) + Dot3(lin, H[k].data() + 3);
    }
    return result;
  }

 private:
  py::ssize_t nb_{};
  py::ssize_t nv_{};
  std::vector<double> ancestors_;
  std::vector<double> twists_C_;
  std::vector<double> inertias_B_;
};


// ---------------------------------------------------------------------------
// ArmModel: the rigid-body dynamics of a tree of 1-dof joints, from the
// constants that lwr_safety.dynamics reads out of a finalized MultibodyPlant.
//
// Featherstone's algorithms in body coordinates: spatial vectors are
// [angular; linear], body i's quantities are expressed in its frame Bi about
// its origin, body i is the child of joint i (velocity i) and its parent has
// a lower index (-1 for the world). Welded bodies are folded into the body
// they are welded to before they get here.
// ---------------------------------------------------------------------------

using Mat3 = std::array<double, 9>;  // Row-major.
using Mat6 = std::array<double, 36>;

// The pose of frame B in frame A: R_AB (row-major) and p_AoBo_A.
struct Pose {
  Mat3 R{};
  Vec3 p{};
};

Pose PoseFromArray(const double* X) {  // A 3 x 4 [R | p], row-major.
  Pose pose;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) pose.R[3 * i + j] = X[4 * i + j];
    pose.p[i] = X[4 * i + 3];
  }
  return pose;
}

inline Vec3 Mul(const Mat3& R, const double* a) {
  return {R[0] * a[0] + R[1] * a[1] + R[2] * a[2],
          R[3] * a[0] + R[4] * a[1] + R[5] * a[2],
          R[6] * a[0] + R[7] * a[1] + R[8] * a[2]};
}

inline Vec3 MulT(const Mat3& R, const double* a) {
  return {R[0] * a[0] + R[3] * a[1] + R[6] * a[2],
          R[1] * a[0] + R[4] * a[1] + R[7] * a[2],
          R[2] * a[0] + R[5] * a[1] + R[8] * a[2]};
}

inline Mat3 MatMul(const Mat3& A, const Mat3& B) {
  Mat3 C{};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] +
                     A[3 * i + 2] * B[6 + j];
    }
  }
  return C;
}

// X_AC = X_AB X_BC.
inline Pose Compose(const Pose& X_AB, const Pose& X_BC) {
  Pose X_AC;
  X_AC.R = MatMul(X_AB.R, X_BC.R);
  const Vec3 Rp = Mul(X_AB.R, X_BC.p.data());
  for (int i = 0; i < 3; ++i) X_AC.p[i] = X_AB.p[i] + Rp[i];
  return X_AC;
}

// The rotation by angle theta about the unit axis a (Rodrigues).
Mat3 AxisAngle(const double* a, double theta) {
  const double c = std::cos(theta), s = std::sin(theta), t = 1.0 - c;
  const double x = a[0], y = a[1], z = a[2];
  return {t * x * x + c,     t * x * y - s * z, t * x * z + s * y,
          t * x * y + s * z, t * y * y + c,     t * y * z - s * x,
          t * x * z - s * y, t * y * z + s * x, t * z * z + c};
}

// A motion vector of the parent P, moved to the child B's coordinates:
// E = R_PB^T, r = p_PoBo_P; w_B = E w_P, v_B = E (v_P - r x w_P).
inline Vec6 MotionToChild(const Mat3& R_PB, const Vec3& r, const Vec6& m) {
  const Vec3 rxw = Cross(r.data(), m.data());
  const double lin[3] = {m[3] - rxw[0], m[4] - rxw[1], m[5] - rxw[2]};
  const Vec3 w = MulT(R_PB, m.data());
  const Vec3 v = MulT(R_PB, lin);
  return {w[0], w[1], w[2], v[0], v[1], v[2]};
}

// A force vector of the child B, moved to the parent P's coordinates:
// f_P = R_PB f_B, n_P = R_PB n_B + r x f_P.
inline Vec6 ForceToParent(const Mat3& R_PB, const Vec3& r, const Vec6& f) {
  const Vec3 fP = Mul(R_PB, f.data() + 3);
  const Vec3 nP = Mul(R_PB, f.data());
  const Vec3 rxf = Cross(r.data(), fP.data());
  return {nP[0] + rxf[0], nP[1] + rxf[1], nP[2] + rxf[2], fP[0], fP[1], fP[2]};
}

// v x m for motion vectors: [w x m_w; w x m_v + v x m_w].
inline Vec6 CrossMotion(const Vec6& v, const Vec6& m) {
  const Vec3 a = Cross(v.data(), m.data());
  const Vec3 b = Cross(v.data(), m.data() + 3);
  const Vec3 c = Cross(v.data() + 3, m.data());
  return {a[0], a[1], a[2], b[0] + c[0], b[1] + c[1], b[2] + c[2]};
}

// v x* f for a force vector: [w x n + v x f; w x f].
inline Vec6 CrossForce(const Vec6& v, const Vec6& f) {
  const Vec3 a = Cross(v.data(), f.data());
  const Vec3 b = Cross(v.data() + 3, f.data() + 3);
  const Vec3 c = Cross(v.data(), f.data() + 3);
  return {a[0] + b[0], a[1] + b[1], a[2] + b[2], c[0], c[1], c[2]};
}

inline Vec6 MulInertia(const Mat6& I, const Vec6& v) {
  Vec6 h{};
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) h[i] += I[6 * i + j] * v[j];
  }
  return h;
}

inline double Dot6(const Vec6& a, const Vec6& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] +
         a[5] * b[5];
}

// The motion transform from P to B coordinates as a 6 x 6 matrix X_BP:
// [E 0; -E [r]x E], E = R_PB^T.
Mat6 MotionTransform(const Mat3& R_PB, const Vec3& r) {
  Mat6 X{};
  const double rx[9] = {0, -r[2], r[1], r[2], 0, -r[0], -r[1], r[0], 0};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      const double E_ij = R_PB[3 * j + i];
      X[6 * i + j] = E_ij;
      X[6 * (i + 3) + j + 3] = E_ij;
      double Erx = 0.0;  // (E [r]x)_ij.
      for (int k = 0; k < 3; ++k) Erx += R_PB[3 * k + i] * rx[3 * k + j];
      X[6 * (i + 3) + j] = -Erx;
    }
  }
  return X;
}

// I_P += X^T I_B X: a child's inertia moved to its parent.
void AddInertiaToParent(const Mat6& X, const Mat6& I_B, Mat6* I_P) {
  Mat6 IX{};
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) {
      double sum = 0.0;
      for (int k = 0; k < 6; ++k) sum += I_B[6 * i + k] * X[6 * k + j];
      IX[6 * i + j] = sum;
    }
  }
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) {
      double sum = 0.0;
      for (int k = 0; k < 6; ++k) sum += X[6 * k + i] * IX[6 * k + j];
      (*I_P)[6 * i + j] += sum;
    }
  }
}

// Drake's RotationMatrix::ToQuaternion (w >= 0, unit), then its roll-pitch-
// yaw algorithm (RollPitchYaw(R)), step for step so that the angles agree
// to rounding, including which side of the +-pi wrap roll and yaw fall on.
Vec3 RollPitchYawOf(const Mat3& R) {
  auto M = [&R](int i, int j) { return R[3 * i + j]; };
  double w, x, y, z;
  const double trace = M(0, 0) + M(1, 1) + M(2, 2);
  if (trace >= M(0, 0) && trace >= M(1, 1) && trace >= M(2, 2)) {
    w = 1.0 + trace;
    x = M(2, 1) - M(1, 2);
    y = M(0, 2) - M(2, 0);
    z = M(1, 0) - M(0, 1);
  } else if (M(0, 0) >= M(1, 1) && M(0, 0) >= M(2, 2)) {
    w = M(2, 1) - M(1, 2);
    x = 1.0 - (trace - 2 * M(0, 0));
    y = M(0, 1) + M(1, 0);
    z = M(0, 2) + M(2, 0);
  } else if (M(1, 1) >= M(2, 2)) {
    w = M(0, 2) - M(2, 0);
    x = M(0, 1) + M(1, 0);
    y = 1.0 - (trace - 2 * M(1, 1));
    z = M(1, 2) + M(2, 1);
  } else {
    w = M(1, 0) - M(0, 1);
    x = M(0, 2) + M(2, 0);
    y = M(1, 2) + M(2, 1);
    z = 1.0 - (trace - 2 * M(2, 2));
  }
  const double scale =
      (w < 0 ? -1.0 : 1.0) / std::sqrt(w * w + x * x + y * y + z * z);
  w *= scale;
  x *= scale;
  y *= scale;
  z *= scale;
  const double Rsum = std::sqrt((M(2, 2) * M(2, 2) + M(2, 1) * M(2, 1) +
                                 M(1, 0) * M(1, 0) + M(0, 0) * M(0, 0)) /
                                2);
  const double pitch = std::atan2(-M(2, 0), Rsum);
  const double yA = x + z, xA = w - y, yB = z - x, xB = w + y;
  const double eps = std::numeric_limits<double>::epsilon();
  const double zA =
      (std::abs(yA) <= eps && std::abs(xA) <= eps) ? 0.0 : std::atan2(yA, xA);
  const double zB =
      (std::abs(yB) <= eps && std::abs(xB) <= eps) ? 0.0 : std::atan2(yB, xB);
  double roll = zA - zB, yaw = zA + zB;
  if (roll > M_PI) roll -= 2 * M_PI;
  if (roll < -M_PI) roll += 2 * M_PI;
  if (yaw > M_PI) yaw -= 2 * M_PI;
  if (yaw < -M_PI) yaw += 2 * M_PI;
  return {roll, pitch, yaw};
}

// Above this |cos(pitch)| the angle rates use closed forms; below it the
// caller uses Drake's RollPitchYaw routines (lwr_safety.kinematics).
constexpr double kAnalyticCosPitch = 0.02;

// Relative floor of the damped squared singular values (as in Python).
constexpr double kEigenFloor = 1e-14;

class ArmModel {
 public:
  // parents (n): the parent body of body i (< i), -1 for the world.
  // prismatic (n): 1 for a prismatic joint, 0 for a revolute one.
  // axes (n, 3): the joint axis, in its frames F and M (unit).
  // X_PF (n, 3, 4): joint i's frame F in the parent body's frame.
  // X_MB (n, 3, 4): body i's frame in joint i's frame M.
  // inertias (n, 6, 6): spatial inertia of body i about Bo, in B.
  // reflected (n): rotor inertia x gear ratio^2, added to M's diagonal.
  // damping (n): viscous joint damping (Nm s/rad or N s/m).
  // gravity (3): the gravity vector in the world (m/s^2).
  // frame_body: the body of the task frame E (-1: the world).
  // X_BE (3, 4): E in that body's frame.
  ArmModel(const IntArray& parents, const IntArray& prismatic,
           const Array& axes, const Array& X_PF, const Array& X_MB,
           const Array& inertias, const Array& reflected, const Array& damping,
           const Array& gravity, int frame_body, const Array& X_BE) {
    if (parents.ndim() != 1) {
      throw std::invalid_argument("parents must be a 1-d array (n,)");
    }
    n_ = parents.shape(0);
    CheckShape(prismatic, {n_}, "prismatic");
    CheckShape(axes, {n_, 3}, "axes");
    CheckShape(X_PF, {n_, 3, 4}, "X_PF");
    CheckShape(X_MB, {n_, 3, 4}, "X_MB");
    CheckShape(inertias, {n_, 6, 6}, "inertias");
    CheckShape(reflected, {n_}, "reflected");
    CheckShape(damping, {n_}, "damping");
    CheckShape(gravity, {3}, "gravity");
    CheckShape(X_BE, {3, 4}, "X_BE");
    if (frame_body < -1 || frame_body >= n_) {
      throw std::invalid_argument("frame_body must be in [-1, n)");
    }
    parent_.resize(n_);
    prismatic_.resize(n_);
    axis_.resize(n_);
    X_PF_.resize(n_);
    X_MB_.resize(n_);
    S_.resize(n_);
    inertia_.resize(n_);
    for (py::ssize_t i = 0; i < n_; ++i) {
      parent_[i] = parents.data()[i];
      if (parent_[i] < -1 || parent_[i] >= i) {
        throw std::invalid_argument(
            "parents[i] must be -1 (the world) or a body before i");
      }
      prismatic_[i] = prismatic.data()[i] != 0;
      for (int k = 0; k < 3; ++k) axis_[i][k] = axes.data()[3 * i + k];
      X_PF_[i] = PoseFromArray(X_PF.data() + 12 * i);
      X_MB_[i] = PoseFromArray(X_MB.data() + 12 * i);
      std::copy(inertias.data() + 36 * i, inertias.data() + 36 * (i + 1),
                inertia_[i].begin());
      // The joint's twist in B about Bo: R_BM = R_MB^T, p_BoMo_B = -R_BM p_MB.
      const Pose& X_MB_i = X_MB_[i];
      const Vec3 a_B = MulT(X_MB_i.R, axis_[i].data());
      const Vec3 p_BM = MulT(X_MB_i.R, X_MB_i.p.data());
      const double p_BoMo[3] = {-p_BM[0], -p_BM[1], -p_BM[2]};
      if (prismatic_[i]) {
        S_[i] = {0, 0, 0, a_B[0], a_B[1], a_B[2]};
      } else {
        const Vec3 pxa = Cross(p_BoMo, a_B.data());
        S_[i] = {a_B[0], a_B[1], a_B[2], pxa[0], pxa[1], pxa[2]};
      }
    }
    reflected_.assign(reflected.data(), reflected.data() + n_);
    damping_.assign(damping.data(), damping.data() + n_);
    for (int k = 0; k < 3; ++k) gravity_[k] = gravity.data()[k];
    frame_body_ = frame_body;
    X_BE_ = PoseFromArray(X_BE.data());
  }

  py::ssize_t num_velocities() const { return n_; }

  // From now on this model and `other` keep the last recursive passes
  // (M, g, C qd, C^T qd and the bodies' motion) that either ran, and reuse
  // them at the same (q, qd), bit for bit. The trees must be the same
  // (their task frames may differ).
  void ShareDynamics(ArmModel* other) {
    if (other == nullptr) {
      throw std::invalid_argument("share_dynamics: other must be a model");
    }
    if (other == this) return;
    if (other->n_ != n_ || other->parent_ != parent_ ||
        other->prismatic_ != prismatic_ || !SameTree(*other)) {
      throw std::invalid_argument(
          "share_dynamics: the models' trees differ");
    }
    if (!other->shared_) other->shared_ = std::make_shared<Passes>();
    shared_ = other->shared_;
  }

  // Everything at (q, v) in one flat array; see the Python wrapper.
  py::array_t<double> Calc(const Array& q, const Array& v) const {
    CheckShape(q, {n_}, "q");
    CheckShape(v, {n_}, "v");
    const py::ssize_t n = n_;
    py::array_t<double> result(DynamicsSize());
    Terms t;
    Compute(q.data(), v.data(), &t);
    double* out = result.mutable_data();
    std::copy(t.M.begin(), t.M.end(), out);
    out += n * n;
    std::copy(t.g.begin(), t.g.end(), out);
    out += n;
    std::copy(t.Cv.begin(), t.Cv.end(), out);
    out += n;
    std::copy(t.CTv.begin(), t.CTv.end(), out);
    out += n;
    for (py::ssize_t i = 0; i < n; ++i) out[i] = damping_[i] * v.data()[i];
    out += n;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) out[4 * i + j] = t.X_WE.R[3 * i + j];
      out[4 * i + 3] = t.X_WE.p[i];
    }
    out += 12;
    std::copy(t.J.begin(), t.J.end(), out);
    out += 6 * n;
    std::copy(t.A_bias.begin(), t.A_bias.end(), out);
    return result;
  }

  // The observer's terms: p = M v, C^T v - g - f and -C v - g - f (n each,
  // one array).
  py::array_t<double> ObserverTerms(const Array& q, const Array& v) const {
    CheckShape(q, {n_}, "q");
    CheckShape(v, {n_}, "v");
    const py::ssize_t n = n_;
    Terms t;
    Compute(q.data(), v.data(), &t, /*kinematics=*/false);
    py::array_t<double> result(3 * n);
    double* out = result.mutable_data();
    const double* qd = v.data();
    for (py::ssize_t i = 0; i < n; ++i) {
      double p = 0.0;
      for (py::ssize_t j = 0; j < n; ++j) p += t.M[n * i + j] * qd[j];
      out[i] = p;
      out[n + i] = t.CTv[i] - t.g[i] - damping_[i] * qd[i];
      out[2 * n + i] = -t.Cv[i] - t.g[i] - damping_[i] * qd[i];
    }
    return result;
  }

  py::ssize_t DynamicsSize() const { return n_ * n_ + 4 * n_ + 12 + 6 * n_ + 6; }

  // The task-space controller's terms at (q, v) for its first `rows` task
  // rows (6: the full task, 3: the position only, 0: none), one flat array:
  //   x (6), J (6 x n, analytical), Jdot v (6), xdot (6), g (n),
  //   Lambda (rows x rows), I - J^T H_M (n x n), bias (rows),
  //   then singular (1: the rpy rates were not computed here), damped (1).
  // With singular = 1 only x, the geometric J (angular rows first, in
  // place of J), the bias acceleration of E (angular first, in place of
  // Jdot v) and g are filled; the caller finishes with Drake's routines.
  py::array_t<double> ControllerTerms(const Array& q, const Array& v, int rows,
                                      double singularity_damping) const {
    CheckShape(q, {n_}, "q");
    CheckShape(v, {n_}, "v");
    if (rows != 0 && rows != 3 && rows != 6) {
      throw std::invalid_argument("rows must be 0, 3 or 6");
    }
    const py::ssize_t n = n_;
    const int m = rows;
    py::array_t<double> result(ControllerSize(m));
    double* out = result.mutable_data();
    std::fill(out, out + ControllerSize(m), 0.0);
    Terms t;
    Compute(q.data(), v.data(), &t);
    const double* qd = v.data();
    double* x = out;
    double* J = x + 6;
    double* Jdot_v = J + 6 * n;
    double* xdot = Jdot_v + 6;
    double* g = xdot + 6;
    double* Lambda = g + n;
    double* P = Lambda + m * m;
    double* bias = P + n * n;
    double* flags = bias + m;
    std::copy(t.g.begin(), t.g.end(), g);
    const Vec3 rpy = RollPitchYawOf(t.X_WE.R);
    for (int i = 0; i < 3; ++i) {
      x[i] = t.X_WE.p[i];
      x[3 + i] = rpy[i];
    }
    const double pitch = rpy[1], yaw = rpy[2];
    const double sp = std::sin(pitch), cp = std::cos(pitch);
    if (!(std::abs(cp) > kAnalyticCosPitch)) {
      std::copy(t.J.begin(), t.J.end(), J);
      std::copy(t.A_bias.begin(), t.A_bias.end(), Jdot_v);
      flags[0] = 1.0;
      return result;
    }
    // N(rpy) and rpyddot = N alpha + Ndot w (Drake's formulas, closed form).
    const double sy = std::sin(yaw), cy = std::cos(yaw);
    const double cy_cp = cy / cp, sy_cp = sy / cp, tp = sp / cp;
    const double N[9] = {cy_cp, sy_cp, 0.0, -sy, cy, 0.0, tp * cy, tp * sy, 1.0};
    double w[3] = {0, 0, 0};
    for (int i = 0; i < 3; ++i) {
      for (py::ssize_t j = 0; j < n; ++j) w[i] += t.J[n * i + j] * qd[j];
    }
    const double* alpha = t.A_bias.data();
    const double r_dt = cy_cp * w[0] + sy_cp * w[1];
    const double p_dt = -sy * w[0] + cy * w[1];
    const double y_dt = sp * r_dt + w[2];
    const double r_ddt = cy_cp * alpha[0] + sy_cp * alpha[1] +
                         (p_dt * y_dt + r_dt * sp * p_dt) / cp;
    const double p_ddt = -sy * alpha[0] + cy * alpha[1] - cp * r_dt * y_dt;
    const double y_ddt = sp * r_ddt + cp * p_dt * r_dt + alpha[2];
    // J = [Jv; N Jw], Jdot v = [a_E; rpyddot], xdot = J v.
    for (py::ssize_t j = 0; j < n; ++j) {
      for (int i = 0; i < 3; ++i) {
        J[n * i + j] = t.J[n * (3 + i) + j];
        J[n * (3 + i) + j] = N[3 * i] * t.J[j] + N[3 * i + 1] * t.J[n + j] +
                             N[3 * i + 2] * t.J[2 * n + j];
      }
    }
    for (int i = 0; i < 3; ++i) Jdot_v[i] = t.A_bias[3 + i];
    Jdot_v[3] = r_ddt;
    Jdot_v[4] = p_ddt;
    Jdot_v[5] = y_ddt;
    for (int i = 0; i < 6; ++i) {
      double sum = 0.0;
      for (py::ssize_t j = 0; j < n; ++j) sum += J[n * i + j] * qd[j];
      xdot[i] = sum;
    }
    if (m > 0) {
      TaskTerms(t, J, Jdot_v, m, singularity_damping, Lambda, P, bias,
                flags + 1);
    }
    return result;
  }

  py::ssize_t ControllerSize(int m) const {
    return 6 + 6 * n_ + 6 + 6 + n_ + m * m + n_ * n_ + m + 2;
  }

 private:
  struct Terms {
    std::vector<double> M, g, Cv, CTv, J;  // J: 6 x n, angular rows first.
    Pose X_WE;
    Vec6 A_bias{};  // E's bias acceleration in W, angular first.
  };

  // What the recursive passes compute at one (q, qd); see RunPasses.
  struct Passes {
    bool valid = false;
    std::vector<double> q, v;
    std::vector<Pose> X_WB;
    std::vector<Vec6> V, A;  // Bias accelerations (qdd = 0, no gravity).
    std::vector<double> M, g, Cv, CTv;
  };

  // The recursive passes at (q, qd): the bodies' poses, velocities and
  // bias accelerations, M, g, C qd and C^T qd.
  void RunPasses(const double* q, const double* qd, Passes* passes) const {
    const py::ssize_t n = n_;
    passes->valid = false;
    std::vector<Pose> X_PB(n);
    std::vector<Pose>& X_WB = passes->X_WB;
    std::vector<Vec6>& V = passes->V;
    std::vector<Vec6>& A = passes->A;
    X_WB.assign(n, Pose{});
    V.assign(n, Vec6{});
    A.assign(n, Vec6{});
    std::vector<Vec6> Ag(n), F(n), Fg(n), H(n);
    std::vector<Mat6> Ic(inertia_);
    Passes* t = passes;
    t->M.assign(n * n, 0.0);
    t->g.assign(n, 0.0);
    t->Cv.assign(n, 0.0);
    t->CTv.assign(n, 0.0);
    // Forward pass: poses, velocities, bias accelerations (qdd = 0, no
    // gravity), the acceleration that holds gravity (-g in the world),
    // bias forces and momenta.
    for (py::ssize_t i = 0; i < n; ++i) {
      Pose joint;  // X_FM(q).
      if (prismatic_[i]) {
        joint.R = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        for (int k = 0; k < 3; ++k) joint.p[k] = axis_[i][k] * q[i];
      } else {
        joint.R = AxisAngle(axis_[i].data(), q[i]);
      }
      X_PB[i] = Compose(Compose(X_PF_[i], joint), X_MB_[i]);
      const int p = parent_[i];
      Vec6 Sqd;
      for (int k = 0; k < 6; ++k) Sqd[k] = S_[i][k] * qd[i];
      if (p < 0) {
        X_WB[i] = X_PB[i];
        V[i] = Sqd;
        A[i] = Vec6{};
        const double minus_g[3] = {-gravity_[0], -gravity_[1], -gravity_[2]};
        const Vec3 a = MulT(X_WB[i].R, minus_g);
        Ag[i] = {0, 0, 0, a[0], a[1], a[2]};
      } else {
        X_WB[i] = Compose(X_WB[p], X_PB[i]);
        V[i] = MotionToChild(X_PB[i].R, X_PB[i].p, V[p]);
        for (int k = 0; k < 6; ++k) V[i][k] += Sqd[k];
        A[i] = MotionToChild(X_PB[i].R, X_PB[i].p, A[p]);
        Ag[i] = MotionToChild(X_PB[i].R, X_PB[i].p, Ag[p]);
      }
      const Vec6 c = CrossMotion(V[i], Sqd);
      for (int k = 0; k < 6; ++k) A[i][k] += c[k];
      H[i] = MulInertia(inertia_[i], V[i]);
      const Vec6 gyro = CrossForce(V[i], H[i]);
      F[i] = MulInertia(inertia_[i], A[i]);
      for (int k = 0; k < 6; ++k) F[i][k] += gyro[k];
      Fg[i] = MulInertia(inertia_[i], Ag[i]);
    }
    // Backward pass: joint torques, dT/dq (the time derivative of the joint
    // twist dotted with the subtree momentum, see KineticEnergyGradient) and
    // the composite inertias.
    for (py::ssize_t i = n - 1; i >= 0; --i) {
      t->Cv[i] = Dot6(S_[i], F[i]);
      t->g[i] = Dot6(S_[i], Fg[i]);
      t->CTv[i] = Dot6(CrossMotion(V[i], S_[i]), H[i]);
      const int p = parent_[i];
      if (p >= 0) {
        const Vec6 f = ForceToParent(X_PB[i].R, X_PB[i].p, F[i]);
        const Vec6 fg = ForceToParent(X_PB[i].R, X_PB[i].p, Fg[i]);
        const Vec6 h = ForceToParent(X_PB[i].R, X_PB[i].p, H[i]);
        for (int k = 0; k < 6; ++k) {
          F[p][k] += f[k];
          Fg[p][k] += fg[k];
          H[p][k] += h[k];
        }
        AddInertiaToParent(MotionTransform(X_PB[i].R, X_PB[i].p), Ic[i], &Ic[p]);
      }
    }
    // CRBA: M_ii = S_i^T Ic_i S_i; off-diagonal terms up the path to the root.
    for (py::ssize_t i = 0; i < n; ++i) {
      Vec6 f = MulInertia(Ic[i], S_[i]);
      t->M[n * i + i] = Dot6(S_[i], f) + reflected_[i];
      py::ssize_t j = i;
      while (parent_[j] >= 0) {
        f = ForceToParent(X_PB[j].R, X_PB[j].p, f);
        j = parent_[j];
        const double Mij = Dot6(f, S_[j]);
        t->M[n * i + j] = Mij;
        t->M[n * j + i] = Mij;
      }
    }
    passes->q.assign(q, q + n);
    passes->v.assign(qd, qd + n);
    passes->valid = true;
  }

  // Whether the passes were run at exactly (q, qd), bit for bit.
  bool PassesAt(const Passes& passes, const double* q, const double* qd) const {
    const std::size_t bytes = sizeof(double) * static_cast<std::size_t>(n_);
    return passes.valid && std::memcmp(passes.q.data(), q, bytes) == 0 &&
           std::memcmp(passes.v.data(), qd, bytes) == 0;
  }

  void Compute(const double* q, const double* qd, Terms* t,
               bool kinematics = true) const {
    const py::ssize_t n = n_;
    // The passes of a model sharing them (share_dynamics) at this very
    // (q, qd) serve as they are: the same constants give the same values.
    Passes local;
    Passes* passes = shared_ ? shared_.get() : &local;
    if (!PassesAt(*passes, q, qd)) RunPasses(q, qd, passes);
    t->M = passes->M;
    t->g = passes->g;
    t->Cv = passes->Cv;
    t->CTv = passes->CTv;
    const std::vector<Pose>& X_WB = passes->X_WB;
    const std::vector<Vec6>& V = passes->V;
    const std::vector<Vec6>& A = passes->A;
    if (!kinematics) return;
    // Task frame E: pose, geometric Jacobian about Eo in W, bias acceleration.
    t->J.assign(6 * n, 0.0);
    t->A_bias = Vec6{};
    const int b = frame_body_;
    if (b < 0) {
      t->X_WE = X_BE_;
      return;
    }
    t->X_WE = Compose(X_WB[b], X_BE_);
    const Vec3& p_WE = t->X_WE.p;
    for (int k = b; k >= 0; k = parent_[k]) {
      const Vec3 w = Mul(X_WB[k].R, S_[k].data());
      const Vec3 v = Mul(X_WB[k].R, S_[k].data() + 3);
      const double p_KE[3] = {p_WE[0] - X_WB[k].p[0], p_WE[1] - X_WB[k].p[1],
                              p_WE[2] - X_WB[k].p[2]};
      const Vec3 wxp = Cross(w.data(), p_KE);
      for (int i = 0; i < 3; ++i) {
        t->J[n * i + k] = w[i];
        t->J[n * (3 + i) + k] = v[i] + wxp[i];
      }
    }
    // In B: the classical acceleration of Bo is a_lin + w x v_Bo, then that
    // of Eo adds alpha x p_BE + w x (w x p_BE).
    const Vec6& Vb = V[b];
    const Vec6& Ab = A[b];
    const Vec3 wxv = Cross(Vb.data(), Vb.data() + 3);
    const Vec3 axp = Cross(Ab.data(), X_BE_.p.data());
    const Vec3 wxp = Cross(Vb.data(), X_BE_.p.data());
    const Vec3 wxwxp = Cross(Vb.data(), wxp.data());
    double a_E[3];
    for (int i = 0; i < 3; ++i) a_E[i] = Ab[3 + i] + wxv[i] + axp[i] + wxwxp[i];
    const Vec3 alpha_W = Mul(X_WB[b].R, Ab.data());
    const Vec3 a_W = Mul(X_WB[b].R, a_E);
    t->A_bias = {alpha_W[0], alpha_W[1], alpha_W[2], a_W[0], a_W[1], a_W[2]};
  }

  // Lambda, I - J^T H_M and the bias of the first m task rows, as
  // lwr_safety.systems.task_space_controller._DampedSvd computes them:
  // M = L L^T, B = L^-1 J^T D (columns scaled to unit norm) = U S V^T by
  // one-sided Jacobi, squared singular values floored at
  // max(delta, 1e-14) s_1^2.
  void TaskTerms(const Terms& t, const double* J, const double* Jdot_v, int m,
                 double delta, double* Lambda, double* P, double* bias,
                 double* damped) const {
    const py::ssize_t n = n_;
    // Cholesky factor L (lower) and its inverse.
    std::vector<double> L(n * n, 0.0), Li(n * n, 0.0);
    for (py::ssize_t j = 0; j < n; ++j) {
      double d = t.M[n * j + j];
      for (py::ssize_t k = 0; k < j; ++k) d -= L[n * j + k] * L[n * j + k];
      if (!(d > 0.0)) throw std::runtime_error("M(q) is not positive definite");
      L[n * j + j] = std::sqrt(d);
      for (py::ssize_t i = j + 1; i < n; ++i) {
        double s = t.M[n * i + j];
        for (py::ssize_t k = 0; k < j; ++k) s -= L[n * i + k] * L[n * j + k];
        L[n * i + j] = s / L[n * j + j];
      }
    }
    for (py::ssize_t j = 0; j < n; ++j) {
      Li[n * j + j] = 1.0 / L[n * j + j];
      for (py::ssize_t i = j + 1; i < n; ++i) {
        double s = 0.0;
        for (py::ssize_t k = j; k < i; ++k) s -= L[n * i + k] * Li[n * k + j];
        Li[n * i + j] = s / L[n * i + i];
      }
    }
    // M^-1 C v = L^-T L^-1 C v.
    std::vector<double> y(n, 0.0), Minv_Cv(n, 0.0);
    for (py::ssize_t i = 0; i < n; ++i) {
      for (py::ssize_t k = 0; k <= i; ++k) y[i] += Li[n * i + k] * t.Cv[k];
    }
    for (py::ssize_t i = 0; i < n; ++i) {
      for (py::ssize_t k = i; k < n; ++k) Minv_Cv[i] += Li[n * k + i] * y[k];
    }
    for (int r = 0; r < m; ++r) {
      double s = -Jdot_v[r];
      for (py::ssize_t j = 0; j < n; ++j) s += J[n * r + j] * Minv_Cv[j];
      bias[r] = s;
    }
    // B = L^-1 J^T (n x m, column-major: B[c * n + i]), columns scaled.
    std::vector<double> B(n * m, 0.0);
    for (int c = 0; c < m; ++c) {
      for (py::ssize_t i = 0; i < n; ++i) {
        double s = 0.0;
        for (py::ssize_t k = 0; k <= i; ++k) s += Li[n * i + k] * J[n * c + k];
        B[c * n + i] = s;
      }
    }
    std::vector<double> norms(m), d(m);
    double largest = 0.0;
    for (int c = 0; c < m; ++c) {
      double s = 0.0;
      for (py::ssize_t i = 0; i < n; ++i) s += B[c * n + i] * B[c * n + i];
      norms[c] = std::sqrt(s);
      largest = std::max(largest, norms[c]);
    }
    // A task row that is exactly lost keeps scale 1 (its singular value is
    // then 0 and is damped).
    for (int c = 0; c < m; ++c) {
      d[c] = norms[c] > 1e-12 * largest ? 1.0 / norms[c] : 1.0;
      for (py::ssize_t i = 0; i < n; ++i) B[c * n + i] *= d[c];
    }
    // One-sided Jacobi: rotate column pairs of B (and of V = I) until they
    // are orthogonal; then B = U S, U's columns the normalized columns.
    std::vector<double> Vm(m * m, 0.0);  // Column-major.
    for (int c = 0; c < m; ++c) Vm[c * m + c] = 1.0;
    for (int sweep = 0; sweep < 60; ++sweep) {
      bool rotated = false;
      for (int a = 0; a < m - 1; ++a) {
        for (int c = a + 1; c < m; ++c) {
          double alpha = 0.0, beta = 0.0, gamma = 0.0;
          for (py::ssize_t i = 0; i < n; ++i) {
            const double ba = B[a * n + i], bc = B[c * n + i];
            alpha += ba * ba;
            beta += bc * bc;
            gamma += ba * bc;
          }
          if (std::abs(gamma) <= 1e-15 * std::sqrt(alpha * beta)) continue;
          rotated = true;
          const double zeta = (beta - alpha) / (2.0 * gamma);
          const double tan = (zeta >= 0 ? 1.0 : -1.0) /
                             (std::abs(zeta) + std::sqrt(1.0 + zeta * zeta));
          const double cs = 1.0 / std::sqrt(1.0 + tan * tan), sn = cs * tan;
          for (py::ssize_t i = 0; i < n; ++i) {
            const double ba = B[a * n + i], bc = B[c * n + i];
            B[a * n + i] = cs * ba - sn * bc;
            B[c * n + i] = sn * ba + cs * bc;
          }
          for (int i = 0; i < m; ++i) {
            const double va = Vm[a * m + i], vc = Vm[c * m + i];
            Vm[a * m + i] = cs * va - sn * vc;
            Vm[c * m + i] = sn * va + cs * vc;
          }
        }
      }
      if (!rotated) break;
    }
    std::vector<double> s(m);
    for (int c = 0; c < m; ++c) {
      double sum = 0.0;
      for (py::ssize_t i = 0; i < n; ++i) sum += B[c * n + i] * B[c * n + i];
      s[c] = std::sqrt(sum);
    }
    double s_max = 0.0;
    for (int c = 0; c < m; ++c) s_max = std::max(s_max, s[c]);
    const double floor = std::max(delta, kEigenFloor) * s_max * s_max;
    bool is_damped = false;
    std::vector<double> s2d(m), keep(m);
    for (int c = 0; c < m; ++c) {
      const double s2 = s[c] * s[c];
      s2d[c] = std::max(s2, floor);
      if (s2 < floor) is_damped = true;
      keep[c] = s2 / s2d[c];  // Exactly 1 unless damped.
    }
    *damped = is_damped ? 1.0 : 0.0;
    // Lambda = D V diag(1 / s2d) V^T D, symmetrized.
    for (int i = 0; i < m; ++i) {
      for (int j = 0; j <= i; ++j) {
        double sum = 0.0;
        for (int c = 0; c < m; ++c) sum += Vm[c * m + i] * Vm[c * m + j] / s2d[c];
        const double value = d[i] * d[j] * sum;
        Lambda[m * i + j] = value;
        Lambda[m * j + i] = value;
      }
    }
    // I - L U diag(keep) U^T L^-1, with U S = B (a lost column's U is 0).
    std::vector<double> LU(n * m, 0.0), LiTU(n * m, 0.0);
    for (int c = 0; c < m; ++c) {
      if (s[c] == 0.0) continue;
      for (py::ssize_t i = 0; i < n; ++i) {
        double a = 0.0, b = 0.0;
        for (py::ssize_t k = 0; k <= i; ++k) a += L[n * i + k] * B[c * n + k];
        for (py::ssize_t k = i; k < n; ++k) b += Li[n * k + i] * B[c * n + k];
        LU[c * n + i] = a / s[c] * keep[c];
        LiTU[c * n + i] = b / s[c];
      }
    }
    for (py::ssize_t i = 0; i < n; ++i) {
      for (py::ssize_t j = 0; j < n; ++j) {
        double sum = 0.0;
        for (int c = 0; c < m; ++c) sum += LU[c * n + i] * LiTU[c * n + j];
        P[n * i + j] = (i == j ? 1.0 : 0.0) - sum;
      }
    }
  }

  bool SameTree(const ArmModel& o) const {
    for (py::ssize_t i = 0; i < n_; ++i) {
      if (axis_[i] != o.axis_[i] || X_PF_[i].R != o.X_PF_[i].R ||
          X_PF_[i].p != o.X_PF_[i].p || X_MB_[i].R != o.X_MB_[i].R ||
          X_MB_[i].p != o.X_MB_[i].p || inertia_[i] != o.inertia_[i]) {
        return false;
      }
    }
    return reflected_ == o.reflected_ && damping_ == o.damping_ &&
           gravity_ == o.gravity_;
  }

  py::ssize_t n_{};
  std::vector<int> parent_;
  std::vector<bool> prismatic_;
  std::vector<Vec3> axis_;
  std::vector<Pose> X_PF_, X_MB_;
  std::vector<Vec6> S_;
  std::vector<Mat6> inertia_;
  std::vector<double> reflected_, damping_;
  Vec3 gravity_{};
  int frame_body_{-1};
  Pose X_BE_;
  // The passes shared with other models of the same tree (share_dynamics):
  // the last (q, qd) any of them computed; none by default.
  std::shared_ptr<Passes> shared_;
};

// numpy's float remainder a % b (floored, the sign of b), as
// lwr_safety.kinematics.wrap_angle computes it.
inline double FlooredMod(double a, double b) {
  double mod = std::fmod(a, b);
  if (mod != 0.0) {
    if ((b < 0) != (mod < 0)) mod += b;
  } else {
    mod = std::copysign(0.0, b);
  }
  return mod;
}

// The torque laws of lwr_safety.systems.TaskSpaceController, from the terms
// of ArmModel::ControllerTerms at one state and the inputs.
class TaskSpaceLaw {
 public:
  TaskSpaceLaw(const Array& K_P, const Array& K_D, const Array& K_V0,
               const Array& K_R0, const Array& K_R, const Array& K_V,
               const Array& effort_limits) {
    n_ = K_V0.shape(0);
    CheckShape(K_P, {6}, "K_P");
    CheckShape(K_D, {6}, "K_D");
    for (const auto* gain : {&K_V0, &K_R0, &K_R, &K_V, &effort_limits}) {
      CheckShape(*gain, {n_}, "gains");
    }
    K_P_.assign(K_P.data(), K_P.data() + 6);
    K_D_.assign(K_D.data(), K_D.data() + 6);
    K_V0_.assign(K_V0.data(), K_V0.data() + n_);
    K_R0_.assign(K_R0.data(), K_R0.data() + n_);
    K_R_.assign(K_R.data(), K_R.data() + n_);
    K_V_.assign(K_V.data(), K_V.data() + n_);
    limits_.assign(effort_limits.data(), effort_limits.data() + n_);
  }

  // [tau; tau clipped at the effort limits] (2n). mode: the Mode code
  // (0 NOMINAL, 1 REACTING, 2 RELAXED, 3 ABORTED, 4 REFLEX); rows: the
  // task rows the terms were computed for (6 for modes 0 and 1, 3 for 2).
  py::array_t<double> Torque(const Array& terms, int rows, int mode,
                             const Array& x_d, const Array& xdot_d,
                             const Array& xddot_d, const Array& r,
                             const Array& v) const {
    const py::ssize_t n = n_;
    const int m = rows;
    CheckShape(terms, {6 + 6 * n + 6 + 6 + n + m * m + n * n + m + 2}, "terms");
    CheckShape(r, {n}, "r");
    CheckShape(v, {n}, "v");
    const double* x = terms.data();
    const double* J = x + 6;
    const double* xdot = J + 6 * n + 6;
    const double* g = xdot + 6;
    const double* Lambda = g + n;
    const double* P = Lambda + m * m;
    const double* bias = P + n * n;
    const double* rr = r.data();
    const double* qd = v.data();
    py::array_t<double> result(2 * n);
    double* tau = result.mutable_data();
    if (mode == 3) {  // ABORTED, eq. (26).
      for (py::ssize_t i = 0; i < n; ++i) {
        tau[i] = K_R_[i] * rr[i] - K_V_[i] * qd[i] + g[i];
      }
    } else if (mode == 4) {  // REFLEX, eq. (9).
      for (py::ssize_t i = 0; i < n; ++i) tau[i] = g[i] + K_R_[i] * rr[i];
    } else {
      const int expected = mode == 2 ? 3 : 6;
      if (m != expected) throw std::invalid_argument("rows do not fit the mode");
      CheckShape(x_d, {6}, "x_d");
      CheckShape(xdot_d, {6}, "xdot_d");
      CheckShape(xddot_d, {6}, "xddot_d");
      // F = Lambda (xddot_d + K_P e + K_D edot + bias), angle errors wrapped.
      double a[6];
      for (int i = 0; i < m; ++i) {
        double e = x_d.data()[i] - x[i];
        if (i >= 3) e = FlooredMod(e + M_PI, 2.0 * M_PI) - M_PI;
        a[i] = xddot_d.data()[i] + K_P_[i] * e +
               K_D_[i] * (xdot_d.data()[i] - xdot[i]) + bias[i];
      }
      double F[6];
      for (int i = 0; i < m; ++i) {
        double sum = 0.0;
        for (int j = 0; j < m; ++j) sum += Lambda[m * i + j] * a[j];
        F[i] = sum;
      }
      // tau_0 = -K_V0 qd (+ K_R0 r when reacting), eqs. (20), (24).
      std::vector<double> tau_0(n);
      for (py::ssize_t i = 0; i < n; ++i) {
        tau_0[i] = -K_V0_[i] * qd[i];
        if (mode != 0) tau_0[i] += K_R0_[i] * rr[i];
      }
      for (py::ssize_t i = 0; i < n; ++i) {
        double sum = g[i];
        for (int k = 0; k < m; ++k) sum += J[n * k + i] * F[k];
        for (py::ssize_t j = 0; j < n; ++j) sum += P[n * i + j] * tau_0[j];
        tau[i] = sum;
      }
    }
    for (py::ssize_t i = 0; i < n; ++i) {
      tau[n + i] = std::min(std::max(tau[i], -limits_[i]), limits_[i]);
    }
    return result;
  }

 private:
  py::ssize_t n_{};
  std::vector<double> K_P_, K_D_, K_V0_, K_R0_, K_R_, K_V_, limits_;
};

}  // namespace

PYBIND11_MODULE(_dynamics_kernels, m) {
  m.doc() =
      "Compiled kernels of lwr_safety.dynamics (use that module, not this).";
  m.attr("source_sha256") = LWR_SOURCE_SHA256;
  py::class_<KineticEnergyGradient>(m, "KineticEnergyGradient")
      .def(py::init<const Array&, const Array&, const Array&>(),
           py::arg("ancestors"), py::arg("twists_C"), py::arg("inertias_B"),
           "Constants of the tree: ancestors (nb, nv), joint twists in the "
           "child frames (nv, 6), spatial inertias about Bo in B (nb, 6, 6).")
      .def("__call__", &KineticEnergyGradient::Calc, py::arg("poses"),
           py::arg("v"),
           "dT/dq = C^T(q, qd) qd (nv) from the poses X_WB (nb, 3, 4) and qd.");

  py::class_<ArmModel>(m, "ArmModel")
      .def(py::init<const IntArray&, const IntArray&, const Array&,
                    const Array&, const Array&, const Array&, const Array&,
                    const Array&, const Array&, int, const Array&>(),
           py::arg("parents"), py::arg("prismatic"), py::arg("axes"),
           py::arg("X_PF"), py::arg("X_MB"), py::arg("inertias"),
           py::arg("reflected"), py::arg("damping"), py::arg("gravity"),
           py::arg("frame_body"), py::arg("X_BE"),
           "The constants of a tree of 1-dof joints (see "
           "lwr_safety.dynamics.ArmDynamics).")
      .def_property_readonly("num_velocities", &ArmModel::num_velocities)
      .def("share_dynamics", &ArmModel::ShareDynamics, py::arg("other"),
           "Keeps the last recursive passes (M, g, C v, C^T v) in common "
           "with `other`, a model of the same tree, reused at the same (q, "
           "v) bit for bit.")
      .def("calc", &ArmModel::Calc, py::arg("q"), py::arg("v"),
           "M, g, C v, C^T v, f, X_WE (3 x 4), J (6 x n), A_bias, flat.")
      .def("observer_terms", &ArmModel::ObserverTerms, py::arg("q"),
           py::arg("v"),
           "p = M v, then C^T v - g - f, then -C v - g - f, flat (3n).")
      .def("controller_terms", &ArmModel::ControllerTerms, py::arg("q"),
           py::arg("v"), py::arg("rows"), py::arg("singularity_damping"),
           "The task-space controller's terms at (q, v), flat.");

  py::class_<TaskSpaceLaw>(m, "TaskSpaceLaw")
      .def(py::init<const Array&, const Array&, const Array&, const Array&,
                    const Array&, const Array&, const Array&>(),
           py::arg("K_P"), py::arg("K_D"), py::arg("K_V0"), py::arg("K_R0"),
           py::arg("K_R"), py::arg("K_V"), py::arg("effort_limits"),
           "The controller's gains and effort limits.")
      .def("torque", &TaskSpaceLaw::Torque, py::arg("terms"), py::arg("rows"),
           py::arg("mode"), py::arg("x_d"), py::arg("xdot_d"),
           py::arg("xddot_d"), py::arg("r"), py::arg("v"),
           "[tau; tau clipped at the effort limits] (2n) from "
           "ArmModel.controller_terms and the inputs.");
}
