// ptpin::Plant (plant.hpp) and the per-step entry ptpin_plant_step, tested against
// ptpin.plant.Plant + SemiImplicitEuler from the same states (tests/test_fast_plant.py).
#include "plant.hpp"

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>

#include <cmath>
#include <cstring>
#include <exception>
#include <list>
#include <mutex>
#include <utility>

#include "pin_util.hpp"
#include "ptpin_layout.hpp"  // generated from ptpin/_fast/*_layouts.py

namespace ptpin {

pinocchio::Model load_model(const char* text) {
  pinocchio::Model m;
  m.loadFromString(std::string(text));
  util::repair_mimics(m);
  return m;
}

std::shared_ptr<const pinocchio::Model> cached_model(const char* text) {
  using Entry = std::pair<std::string, std::shared_ptr<const pinocchio::Model>>;
  static std::mutex mutex;
  static std::list<Entry> cache;  // most recently used first
  constexpr std::size_t max_entries = 8;
  const std::size_t size = std::strlen(text);
  {
    std::lock_guard<std::mutex> lock(mutex);
    for (auto it = cache.begin(); it != cache.end(); ++it) {
      if (it->first.size() == size && std::memcmp(it->first.data(), text, size) == 0) {
        cache.splice(cache.begin(), cache, it);
        return it->second;
      }
    }
  }
  auto model = std::make_shared<const pinocchio::Model>(load_model(text));  // parsed unlocked
  std::lock_guard<std::mutex> lock(mutex);
  cache.emplace_front(std::string(text, size), model);
  if (cache.size() > max_entries) cache.pop_back();
  return model;
}

static Vec copy(const double* p, int n) { return Eigen::Map<const Vec>(p, n); }

Plant::Plant(const pinocchio::Model& model, const double* block)
    : model_(model), data_(model), n_(model.nv) {
  layout::plant::View P{block, n_};
  dt_ = P.dt();
  vs_ = P.friction_smoothing();
  max_velocity_ = P.max_velocity();
  saturate_ = P.saturate() != 0.0;
  convention_ = P.world_aba() != 0.0 ? pinocchio::Convention::WORLD : pinocchio::Convention::LOCAL;
  limit_ = copy(P.effort_limit(), n_);
  damping_ = copy(P.damping(), n_);
  coulomb_ = copy(P.coulomb(), n_);
  armature_ = copy(P.armature(), n_);
  lower_ = copy(P.stop_lower(), n_);
  upper_ = copy(P.stop_upper(), n_);
  k_ = copy(P.stop_stiffness(), n_);
  c_ = copy(P.stop_damping(), n_);
  for (int j = 0; j < n_; ++j) {
    qidx_.push_back(int(P.q_index(j)));
    continuous_.push_back(P.continuous(j) != 0.0);
    if (P.stop(j) != 0.0) stopped_.push_back(j);
  }
  rhs_.resize(n_);
  arm_.resize(n_);
  dq_.resize(n_);
}

void Plant::saturate(const double* tau_cmd, double* tau, unsigned char* sat) const {
  for (int j = 0; j < n_; ++j) {
    const double lim = limit_[j];
    tau[j] = saturate_ ? util::clip(tau_cmd[j], lim) : tau_cmd[j];
    sat[j] = saturate_ && std::fabs(tau[j]) >= lim * (1.0 - 1e-12);
  }
}

void Plant::step(const Vec& q, const Vec& v, const Vec& tau, const double* tau_d, Vec& a,
                 Vec& v_next, Vec& q_next, unsigned char* contact) {
  const double h = dt_;
  for (int j = 0; j < n_; ++j) {
    rhs_[j] = tau_d ? tau[j] - tau_d[j] : tau[j];
    arm_[j] = armature_[j];
    contact[j] = 0;
  }
  for (int j : stopped_) {  // JointStops.torque_and_slope, implicit at the end of the step
    const double x = q[qidx_[j]], above = x - upper_[j], below = lower_[j] - x;
    const bool up = above >= below;
    const double p = up ? above : below, s = up ? 1.0 : -1.0, vs = s * v[j];
    const double push = k_[j] * (p + h * vs) + c_[j] * vs;
    if (util::fmax(p, p + h * vs) > 0.0 && push > 0.0) {
      rhs_[j] += -s * push;
      arm_[j] += h * c_[j] + h * h * k_[j];
      contact[j] = 1;
    }
  }
  for (int j = 0; j < n_; ++j) {  // JointFriction.torque / slope, linearly implicit
    if (coulomb_[j] == 0.0) {  // viscous only: no tanh (its terms would be 0 * tanh)
      rhs_[j] -= damping_[j] * v[j];
      arm_[j] += h * damping_[j];
      continue;
    }
    const double th = std::tanh(v[j] / vs_);
    rhs_[j] -= damping_[j] * v[j] + coulomb_[j] * th;
    arm_[j] += h * (damping_[j] + coulomb_[j] / vs_ * (1.0 - th * th));
  }
  model_.armature = arm_;
  if (model_.mimicking_joints.empty())
    a = util::algo::aba(model_, data_, q, v, rhs_, convention_);  // into a's storage: no allocation
  else
    a = util::forward_dynamics(model_, data_, q, v, rhs_);
  v_next.noalias() = h * a;
  v_next += v;
  dq_.noalias() = h * v_next;
  util::algo::integrate(model_, q, dq_, q_next);
}

void Plant::error(const Vec& q, const double* ref, double* out) const {
  for (int j = 0; j < n_; ++j)
    out[j] = continuous_[j] ? util::wrap(position(q, j) - ref[j]) : q[qidx_[j]] - ref[j];
}

}  // namespace ptpin

// One physics step (ptpin.fast.plant_step): saturation, disturbance, stops, friction,
// forward dynamics, semi-implicit Euler. Returns 0, or -1 with the message in err.
extern "C" int ptpin_plant_step(const char* model_txt, const double* block, const double* q,
                                const double* v, const double* tau_cmd, const double* tau_d,
                                double* q_next, double* v_next, double* a, double* tau,
                                unsigned char* sat, unsigned char* contact, char* err, int errlen) {
  try {
    const auto model = ptpin::cached_model(model_txt);
    const pinocchio::Model& m = *model;
    ptpin::Plant plant(m, block);
    const int n = m.nv, nq = m.nq;
    plant.saturate(tau_cmd, tau, sat);
    ptpin::Vec qv = Eigen::Map<const ptpin::Vec>(q, nq), vv = Eigen::Map<const ptpin::Vec>(v, n);
    ptpin::Vec tv = Eigen::Map<const ptpin::Vec>(tau, n), av(n), vn(n), qn(nq);
    plant.step(qv, vv, tv, tau_d, av, vn, qn, contact);
    std::memcpy(q_next, qn.data(), nq * sizeof(double));
    std::memcpy(v_next, vn.data(), n * sizeof(double));
    std::memcpy(a, av.data(), n * sizeof(double));
    return 0;
  } catch (const std::exception& ex) {
    std::strncpy(err, ex.what(), errlen - 1);
    err[errlen - 1] = 0;
    return -1;
  }
}
