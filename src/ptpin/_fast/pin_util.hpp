// Small Pinocchio helpers shared by the compiled controllers (and usable by the loop):
// the joint coordinate map of a robot of 1-DOF joints, the wrapped joint error
// (ptpin.Robot.joint_error), forward dynamics honouring mimic joints
// (ptpin.robot.forward_dynamics) and the repair of deserialised mimic joints.
#pragma once

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>

#include <cmath>
#include <vector>

namespace ptpin {
namespace util {

// std::fmax / std::fmin (a NaN argument gives the other one), written as comparisons so
// that they inline: -O2 without -ffinite-math-only calls libm for std::fmax.
inline double fmax(double a, double b) { return (a > b || b != b) ? a : b; }
inline double fmin(double a, double b) { return (a < b || b != b) ? a : b; }
// x clipped to [-lim, lim], as fmax(-lim, fmin(lim, x)).
inline double clip(double x, double lim) { return fmax(-lim, fmin(lim, x)); }

// e wrapped to [-pi, pi), as numpy.remainder(e + pi, 2 pi) - pi.
inline double wrap(double e) {
  double r = std::fmod(e + M_PI, 2.0 * M_PI);
  if (r < 0) r += 2.0 * M_PI;
  return r - M_PI;
}

// Where each velocity coordinate's angle lives in q (ptpin.Robot.joint_positions).
struct JointMap {
  int n = 0;
  std::vector<int> qidx;     // index in q of the coordinate (of cos for a continuous joint)
  std::vector<char> cont;    // continuous joint: (cos, sin) at qidx, qidx + 1

  explicit JointMap(const pinocchio::Model& m) : n(m.nv), qidx(m.nv, 0), cont(m.nv, 0) {
    for (std::size_t i = 1; i < m.joints.size(); ++i) {
      const auto& j = m.joints[i];
      if (j.nq() <= 0 || j.nv() != 1) continue;  // mimic joints have no coordinate of their own
      qidx[j.idx_v()] = j.idx_q();
      cont[j.idx_v()] = j.nq() == 2;
    }
  }
  double angle(const double* q, int j) const {
    return cont[j] ? std::atan2(q[qidx[j] + 1], q[qidx[j]]) : q[qidx[j]];
  }
  // angle(q) - ref, wrapped on continuous joints (Robot.joint_error).
  double error(const double* q, const double* ref, int j) const {
    return cont[j] ? wrap(angle(q, j) - ref[j]) : q[qidx[j]] - ref[j];
  }
};

// Pinocchio's algorithms, called only through the signatures that libpinocchio_default
// instantiates (the build defines PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION and links it):
// inputs as Eigen::Ref<const VectorXd>, integrate on VectorXd. The kernel then compiles none
// of these templates itself (a test unit calling all six: 72 s -> 5 s of g++ -O2), and runs
// the same machine code as pin.aba & co. called from Python.
namespace algo {
using In = Eigen::Ref<const Eigen::VectorXd>;
using Vec = Eigen::VectorXd;
// LOCAL is pin.aba's default; WORLD is what Pinocchio's abaInParallel runs (the numpy
// BatchSimulator's free steps): the same q'' to rounding, ~15 % fewer instructions on Panda.
inline const Vec& aba(const pinocchio::Model& m, pinocchio::Data& d, In q, In v, In tau,
                      pinocchio::Convention c = pinocchio::Convention::LOCAL) {
  return pinocchio::aba(m, d, q, v, tau, c);
}
// The joint-space inertia M(q) in d.M (upper triangle only).
inline const Eigen::MatrixXd& crba(const pinocchio::Model& m, pinocchio::Data& d, In q) {
  return pinocchio::crba(m, d, q, pinocchio::Convention::WORLD);
}
inline const Vec& rnea(const pinocchio::Model& m, pinocchio::Data& d, In q, In v, In a) {
  return pinocchio::rnea(m, d, q, v, a);
}
inline const Vec& nle(const pinocchio::Model& m, pinocchio::Data& d, In q, In v) {
  return pinocchio::nonLinearEffects(m, d, q, v);
}
inline const Vec& gravity(const pinocchio::Model& m, pinocchio::Data& d, In q) {
  return pinocchio::computeGeneralizedGravity(m, d, q);
}
inline void integrate(const pinocchio::Model& m, const Vec& q, const Vec& dq, Vec& out) {
  pinocchio::integrate(m, q, dq, out);
}
}  // namespace algo

// A copy of m without gravity (RNEA at v = 0 then gives M a).
inline pinocchio::Model gravity_free(const pinocchio::Model& m) {
  pinocchio::Model out(m);
  out.gravity.setZero();
  return out;
}

// q'' = M^-1 (tau - C v - G): ABA, or for a model with mimic joints CRBA + NLE and a solve.
inline Eigen::VectorXd forward_dynamics(const pinocchio::Model& m, pinocchio::Data& d, algo::In q,
                                        algo::In v, algo::In tau) {
  if (m.mimicking_joints.empty()) return algo::aba(m, d, q, v, tau);
  algo::crba(m, d, q);
  d.M.triangularView<Eigen::StrictlyLower>() = d.M.transpose().triangularView<Eigen::StrictlyLower>();
  const Eigen::VectorXd b = algo::nle(m, d, q, v);
  return d.M.llt().solve(tau - b);
}

// Pinocchio 4.1's deserialisation of a JointModelMimic leaves its extended sizes at -1:
// rebuild each mimic joint from what was loaded (see kernel.cpp).
inline void repair_mimics(pinocchio::Model& m) {
  using Mimic = pinocchio::JointModelMimicTpl<double, 0, pinocchio::JointCollectionDefaultTpl>;
  for (std::size_t i = 1; i < m.joints.size(); ++i) {
    Mimic* jm = boost::get<Mimic>(&m.joints[i].toVariant());
    if (!jm) continue;
    Mimic fixed(jm->jmodel(), jm->scaling(), jm->offset());
    fixed.setMimicIndexes(jm->jmodel().id(), jm->idx_q(), jm->idx_v(), jm->jmodel().idx_vExtended());
    fixed.setIndexes(jm->id(), 0, 0, jm->idx_vExtended());
    m.joints[i] = fixed;
  }
}

}  // namespace util
}  // namespace ptpin
