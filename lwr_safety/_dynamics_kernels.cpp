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

#include <array>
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
void CheckShape(const Array& array, const std::vector<py::ssize_t>& shape,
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
}
