// One physics step of ptpin.plant.Plant under ptpin.integrators.SemiImplicitEuler, with
// the effort saturation of ptpin.simulator.Simulator, on Pinocchio's C++ API. Its
// parameters are one block of the "plant" layout (ptpin/_fast/plant_layouts.py).
#pragma once

#include <pinocchio/multibody.hpp>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

namespace ptpin {

using Vec = Eigen::VectorXd;

// A model from Model.saveToString() (mimic joints repaired: ptpin::util::repair_mimics).
pinocchio::Model load_model(const char* text);
// load_model(text), kept for the next call with the same text (parsing it was most of a
// run's fixed cost, docs/benchmarks.md): the last few distinct texts (compared byte for
// byte), shared and immutable, safe to call from any thread.
std::shared_ptr<const pinocchio::Model> cached_model(const char* text);

class Plant {
 public:
  Plant(const pinocchio::Model& model, const double* block);
  int nq() const { return model_.nq; }
  int nv() const { return model_.nv; }
  double dt() const { return dt_; }
  double max_velocity() const { return max_velocity_; }
  // Simulator: the applied torque (clipped at the effort limits when saturating) and
  // whether each joint is at its limit (|tau| >= limit (1 - 1e-12)).
  void saturate(const double* tau_cmd, double* tau, unsigned char* sat) const;
  // Plant.acceleration + SemiImplicitEuler.step from (q, v) under the applied tau and
  // the disturbance tau_d (nullptr: none): a (at the start), v_next, q_next; the joints
  // in contact with a stop.
  void step(const Vec& q, const Vec& v, const Vec& tau, const double* tau_d, Vec& a, Vec& v_next,
            Vec& q_next, unsigned char* contact);
  // The joint position of velocity coordinate j [rad] (atan2 on continuous joints).
  double position(const Vec& q, int j) const {
    const int i = qidx_[j];
    return continuous_[j] ? std::atan2(q[i + 1], q[i]) : q[i];
  }
  // Robot.joint_error(q, ref): q - ref, wrapped on continuous joints.
  void error(const Vec& q, const double* ref, double* out) const;

 private:
  pinocchio::Model model_;
  pinocchio::Data data_;
  int n_;
  double dt_, vs_, max_velocity_;
  bool saturate_;
  pinocchio::Convention convention_;
  std::vector<int> qidx_, stopped_;
  std::vector<unsigned char> continuous_;
  Vec limit_, damping_, coulomb_, armature_, lower_, upper_, k_, c_, rhs_, arm_, dq_;
};

}  // namespace ptpin
