// Small Pinocchio helpers shared by the compiled controllers (and usable by the loop):
// the joint coordinate map of a robot of 1-DOF joints, the wrapped joint error
// (ptpin.Robot.joint_error), forward dynamics honouring mimic joints
// (ptpin.robot.forward_dynamics) and the repair of deserialised mimic joints.
#pragma once

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <cmath>
#include <vector>

namespace ptpin {
namespace util {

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

// q'' = M^-1 (tau - C v - G): ABA, or for a model with mimic joints CRBA + NLE and a solve.
template <class V1, class V2, class V3>
inline Eigen::VectorXd forward_dynamics(const pinocchio::Model& m, pinocchio::Data& d, const V1& q,
                                        const V2& v, const V3& tau) {
  if (m.mimicking_joints.empty()) return pinocchio::aba(m, d, q, v, tau);
  pinocchio::crba(m, d, q, pinocchio::Convention::WORLD);
  d.M.triangularView<Eigen::StrictlyLower>() = d.M.transpose().triangularView<Eigen::StrictlyLower>();
  const Eigen::VectorXd b = pinocchio::nonLinearEffects(m, d, q, v);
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
