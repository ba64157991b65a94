// The compiled twins of ptpin's built-in controllers (ptpin/controllers/*.py), step by
// step the same arithmetic, behind the interface of controller.hpp. Parameters arrive
// as one block of the kind's layout (ptpin/_fast/controller_layouts.py, read through
// the generated views of ptpin_layout.hpp). tests/test_fast_controllers.py feeds each
// Python controller and its twin the same states and compares torque and internals.
#include "controller.hpp"

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/serialization.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "pin_util.hpp"
#include "ptpin_layout.hpp"  // generated from ptpin/_fast/*_layouts.py

namespace ptpin {
namespace {

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using Vec = Eigen::VectorXd;
using util::JointMap;

// kinds, in the order of controller_layouts.KINDS
enum Kind { K_PD_GRAVITY = 0, K_PTC = 1, K_COUNT };
// codes of controller_layouts._CODES / _OBSERVER_KINDS
enum Compensation { C_NONE = 0, C_GRAVITY = 1, C_FULL = 2 };
enum ObserverKind { O_SIGN = 0, O_LINEAR = 1, O_ESO = 2 };

inline double clip(double x, double lim) { return std::fmax(-lim, std::fmin(lim, x)); }

// Base of the joint-space baselines: the model, its data, the coordinate map, the
// parameter block kept by value (the view points into it).
struct Owned {
  Model model;
  Data data;
  JointMap joints;
  std::vector<double> block;
  int n;
  Owned(const Model& m, const double* params, int size)
      : model(m), data(model), joints(model), block(params, params + size), n(model.nv) {}
};

// ---------------------------------------------------------------- PD + gravity
// ptpin.controllers.pd_gravity.PDGravityController
class PDGravity final : public Controller, Owned {
  layout::pd_gravity::View P;
  Vec kp, kd, tau;

 public:
  PDGravity(const Model& m, const double* params)
      : Owned(m, params, layout::pd_gravity::size(m.nv)),
        P{block.data(), m.nv}, kp(n), kd(n), tau(n) {}

  void reset(const Sample& s) override {
    const Eigen::Map<const Vec> q(s.q, model.nq);
    pinocchio::crba(model, data, q, pinocchio::Convention::WORLD);
    const double w = P.bandwidth(), z = P.damping_ratio();
    for (int j = 0; j < n; ++j) {
      const double J = data.M(j, j);
      kp[j] = P.has_kp() != 0 ? P.kp(j) : J * w * w;
      kd[j] = P.has_kd() != 0 ? P.kd(j) : 2.0 * z * J * w;
    }
  }

  void step(const Sample& s, double* out) override {
    const Eigen::Map<const Vec> q(s.q, model.nq);
    const Vec& g = pinocchio::computeGeneralizedGravity(model, data, q);
    for (int j = 0; j < n; ++j) {
      const double e = -joints.error(s.q, s.qd, j), ed = s.vd[j] - s.v[j];
      out[j] = clip(kp[j] * e + kd[j] * ed + g[j], P.effort_limit(j));
    }
  }
};

// ---------------------------------------------------------------- prescribed time
// ptpin.controllers.prescribed_time.PrescribedTimeController, variant "paper".
// Internals in the order of controller_layouts.INTERNALS["ptc"].
enum PtcInternal {
  I_E1, I_ETA, I_ETA_DOT, I_XI1, I_XI2, I_ALPHA1, I_ALPHA1_HAT, I_ALPHA1_HAT_DOT, I_U, I_U_APPLIED,
  I_Z1, I_Z2, I_Z3, I_PHI1, I_RHO, I_W, I_P, I_XI1_CLIPPED, I_XI2_CLIPPED, I_ETA_RELAXATION,
  I_COUNT
};

class PrescribedTime final : public Controller {
  layout::ptc::View P;
  std::vector<double> block;
  Model mc, mc0;  // with gravity; gravity-free (rnea at v = 0 gives M u)
  Data dc, dc0;
  JointMap joints;
  int n;
  int comp, obs;
  bool saturates, fric, coulomb;
  double t0 = 0.0, t_prev = 0.0, rho = 0.0, W = 1.0;
  bool have_prev = false;
  Vec arm, eta0, z1, z2, z3, lv, lr, alpha_prev, u_prev, phi_prev;
  Vec e1, eta, eta_dot, xi1, xi2, alpha1, u, u_obs, phi1, hit1, hit2, tau, mu, bias, fric_tau, rhs,
      zero;
  std::vector<double> ints;

 public:
  PrescribedTime(const Model& m, const double* params)
      : P{params, m.nv},
        block(params, params + layout::ptc::size(m.nv)),
        mc(m), mc0(m), dc(m), dc0(m), joints(m), n(m.nv) {
    P.p = block.data();
    if (int(P.variant()) != 0) throw std::invalid_argument("ptc: only variant 'paper' is compiled");
    comp = int(P.compensation());
    obs = int(P.obs_kind());
    saturates = P.saturates() != 0;
    fric = comp == C_FULL && P.friction_active() != 0;
    coulomb = fric && P.friction_has_coulomb() != 0;
    mc0.gravity.setZero();
    arm = mc.armature;
    if (fric && !coulomb) {  // constant sampled-data inertia M + h d, set once
      for (int j = 0; j < n; ++j) mc.armature[j] = arm[j] + P.dt() * P.friction_damping(j);
      mc0.armature = mc.armature;
    }
    dc = Data(mc);
    dc0 = Data(mc0);
    for (Vec* x : {&eta0, &z1, &z2, &z3, &lv, &lr, &alpha_prev, &u_prev, &phi_prev, &e1, &eta,
                   &eta_dot, &xi1, &xi2, &alpha1, &u, &u_obs, &phi1, &hit1, &hit2, &tau, &mu, &bias,
                   &fric_tau, &rhs})
      x->setZero(n);
    zero = Vec::Zero(n);
    ints.assign(std::size_t(I_COUNT) * n, 0.0);
  }

  int n_internals() const override { return I_COUNT; }
  void internals(double* out) const override {
    std::memcpy(out, ints.data(), ints.size() * sizeof(double));
  }

  void reset(const Sample& s) override;
  void step(const Sample& s, double* out) override;

 private:
  // PrescribedTimePerformance.evaluate with eta0 = eta0_used
  void bound(double t) {
    const double T = P.T(), m = P.m();
    for (int j = 0; j < n; ++j) {
      if (t >= T) {
        eta[j] = P.eta_T(j);
        eta_dot[j] = 0.0;
        continue;
      }
      const double gap = 1.0 - t / T, k = P.k_eta(j), c = P.c_eta(j);
      const double decay = (eta0[j] - P.eta_T(j)) * std::exp(-k * t) * std::pow(gap, c * m);
      eta[j] = P.eta_T(j) + decay;
      eta_dot[j] = -(k + c * m / (T - t)) * decay;
    }
  }
  // PrescribedTimeScaling.rate(t, rho_max)
  double rate(double t) const {
    const double T = P.T(), m = P.m(), cap = P.rho_max();
    if (t >= T) return 0.0;
    const double gap = T - t;
    return m >= cap * gap ? cap : m / gap;
  }
  // PrescribedTimeESO.W / LinearESO.W
  double observer_gain(double t) const {
    if (obs == O_ESO) return 1.0;
    if (t >= P.t_F()) return obs == O_LINEAR ? P.obs_w_after() : 0.0;
    const double c = std::cos(0.5 * M_PI * t / P.t_F()), c2 = c * c;
    return c2 * P.w_max() <= 1.0 ? P.w_max() : 1.0 / c2;
  }
  void advance(double tl);
  void law(double tl, const Sample& s);
  void torque(const Sample& s);
  void limit(const Sample& s);
  void log(double tl);
};

void PrescribedTime::reset(const Sample& s) {
  t0 = s.t;
  have_prev = false;
  const double margin = P.eta0_margin();
  for (int j = 0; j < n; ++j) {
    e1[j] = joints.error(s.q, s.qd, j);
    eta0[j] = P.eta0(j);
    if (P.auto_eta0() != 0 && std::fabs(e1[j]) >= eta0[j]) eta0[j] = margin * std::fabs(e1[j]);
  }
  if (P.auto_eta0() == 0)
    for (int j = 0; j < n; ++j)
      if (std::fabs(e1[j]) >= eta0[j]) throw std::domain_error("ptc: Assumption A2 |e1(0)| < eta0 fails");
  z1.setZero(); z2.setZero(); z3.setZero(); lv.setZero(); lr.setZero();
  if (int(P.observer_init()) == 1) {  // "measured"
    bound(0.0);
    const double r = rate(0.0);
    for (int j = 0; j < n; ++j) {
      z1[j] = joints.angle(s.q, j);
      z2[j] = s.v[j];
      lv[j] = (eta_dot[j] - P.k_alpha(j) - P.c_alpha(j) * r) * (e1[j] / eta[j]) + s.vd[j];
    }
  }
}

void PrescribedTime::advance(double tl) {
  if (!have_prev) return;
  const double h = tl - t_prev;
  if (h <= 0) return;
  const double w = observer_gain(t_prev);
  const bool linear = obs == O_ESO || obs == O_LINEAR || t_prev < P.t_F();
  double g1, g2, g3;
  if (obs == O_ESO) {
    const double b = P.obs_bandwidth();
    g1 = 3.0 * b; g2 = 3.0 * b * b; g3 = std::pow(b, 3.0);
  } else {
    g1 = w * P.obs_G1(); g2 = w * w * P.obs_G2(); g3 = w * w * w * P.obs_G3();
  }
  const double c1 = P.obs_k1() * std::pow(P.obs_K(), 1.0 / 3.0),
               c2 = P.obs_k2() * std::pow(P.obs_K(), 2.0 / 3.0), c3 = P.obs_k3() * P.obs_K();
  for (int j = 0; j < n; ++j) {
    const double ph = phi_prev[j];
    double d1, d2, d3;
    if (linear) {
      d1 = z2[j] + g1 * ph; d2 = z3[j] + u_prev[j] + g2 * ph; d3 = g3 * ph;
    } else {
      const double a = std::fabs(ph), sg = (ph > 0) - (ph < 0);
      d1 = z2[j] + c1 * std::cbrt(a * a) * sg; d2 = z3[j] + u_prev[j] + c2 * std::cbrt(ph);
      d3 = c3 * sg;
    }
    z1[j] += h * d1; z2[j] += h * d2; z3[j] += h * d3;
    const double r1 = P.r1(j);
    const double acc = -2.0 * r1 * lr[j] - r1 * r1 * (lv[j] - alpha_prev[j]);
    lv[j] += h * lr[j]; lr[j] += h * acc;
  }
}

// laws (7), (16), (22)
void PrescribedTime::law(double tl, const Sample& s) {
  bound(tl);
  rho = rate(tl);
  const double lim = 1.0 - P.barrier_margin();
  for (int j = 0; j < n; ++j) {
    e1[j] = joints.error(s.q, s.qd, j);
    double x1 = e1[j] / eta[j];
    hit1[j] = std::fabs(x1) > lim;
    if (hit1[j] != 0) x1 = clip(x1, lim);
    xi1[j] = x1;
    alpha1[j] = (eta_dot[j] - P.k_alpha(j) - P.c_alpha(j) * rho) * x1 + s.vd[j];
    const double L2 = P.L2(j), lim2 = lim * L2;
    double x2 = s.v[j] - alpha1[j];
    hit2[j] = std::fabs(x2) > lim2;
    if (hit2[j] != 0) x2 = clip(x2, lim2);
    xi2[j] = x2;
    const double room = L2 * L2 - x2 * x2;
    u[j] = -(P.k_u(j) + P.c_u(j) * rho) * x2 - z3[j] + lr[j] -
           x1 * room / (eta[j] * (1.0 - x1 * x1)) - x2 * room;
  }
}

// tau by compensation mode (PrescribedTimeController._torque)
void PrescribedTime::torque(const Sample& s) {
  const Eigen::Map<const Vec> q(s.q, mc.nq), v(s.v, n);
  if (comp == C_NONE) { tau = pinocchio::rnea(mc0, dc0, q, zero, u); return; }
  if (comp == C_GRAVITY) { tau = pinocchio::rnea(mc, dc, q, zero, u); return; }
  if (!fric) { tau = pinocchio::rnea(mc, dc, q, v, u); return; }
  const double vs = P.friction_smoothing();
  for (int j = 0; j < n; ++j) {
    const double th = coulomb ? std::tanh(v[j] / vs) : 0.0;
    fric_tau[j] = P.friction_damping(j) * v[j] + (coulomb ? P.friction_coulomb(j) * th : 0.0);
    if (coulomb)
      mc.armature[j] = arm[j] + P.dt() * (P.friction_damping(j) + P.friction_coulomb(j) / vs * (1.0 - th * th));
  }
  if (coulomb) mc0.armature = mc.armature;
  tau = pinocchio::rnea(mc, dc, q, v, u);
  tau += fric_tau;
}

// EffortLimiter.scale with the observer's anti-windup (PrescribedTimeController._limit)
void PrescribedTime::limit(const Sample& s) {
  u_obs = u;
  if (!saturates) return;
  bool over = false;
  for (int j = 0; j < n; ++j) over |= std::fabs(tau[j]) > P.effort_limit(j);
  if (!over) return;
  const Eigen::Map<const Vec> q(s.q, mc.nq), v(s.v, n);
  mu = pinocchio::rnea(mc0, dc0, q, zero, u);
  bias = tau - mu;
  double sc = INFINITY;
  for (int j = 0; j < n; ++j) {
    const double lim = P.effort_limit(j);
    double room = INFINITY;
    if (mu[j] > 0) room = (lim - bias[j]) / mu[j];
    else if (mu[j] < 0) room = (-lim - bias[j]) / mu[j];
    sc = std::fmin(sc, room);
  }
  sc = std::fmin(sc, 1.0);
  if (sc >= 0.0) {
    tau = bias + sc * mu;
    u_obs = sc * u;
    return;
  }
  for (int j = 0; j < n; ++j) tau[j] = clip(tau[j], P.effort_limit(j));  // keeps each joint's sign
  if (comp == C_NONE) u_obs = util::forward_dynamics(mc0, dc0, q, zero, tau);
  else if (comp == C_GRAVITY) u_obs = util::forward_dynamics(mc, dc, q, zero, tau);
  else {
    rhs = tau;
    if (fric) rhs -= fric_tau;
    u_obs = util::forward_dynamics(mc, dc, q, v, rhs);
  }
}

void PrescribedTime::log(double tl) {
  W = observer_gain(tl);
  const double Pv = tl < P.t_F() ? 1.0 : 0.0;
  const Vec* rows[] = {&e1, &eta, &eta_dot, &xi1, &xi2, &alpha1, &lv, &lr, &u, &u_obs,
                       &z1, &z2, &z3, &phi1};
  for (int i = 0; i < I_RHO; ++i) std::memcpy(&ints[i * n], rows[i]->data(), n * sizeof(double));
  for (int j = 0; j < n; ++j) {
    ints[I_RHO * n + j] = rho;
    ints[I_W * n + j] = W;
    ints[I_P * n + j] = Pv;
    ints[I_XI1_CLIPPED * n + j] = hit1[j];
    ints[I_XI2_CLIPPED * n + j] = hit2[j];
    ints[I_ETA_RELAXATION * n + j] = 0.0;
  }
}

void PrescribedTime::step(const Sample& s, double* out) {
  const double tl = s.t - t0;
  advance(tl);
  law(tl, s);
  torque(s);
  limit(s);
  for (int j = 0; j < n; ++j) phi1[j] = joints.error(s.q, z1.data(), j);
  alpha_prev = alpha1;
  u_prev = u_obs;
  phi_prev = phi1;
  t_prev = tl;
  have_prev = true;
  log(tl);
  std::memcpy(out, tau.data(), n * sizeof(double));
}

}  // namespace

std::unique_ptr<Controller> make_controller(int kind, const pinocchio::Model& model,
                                            const double* params) {
  switch (kind) {
    case K_PD_GRAVITY: return std::make_unique<PDGravity>(model, params);
    case K_PTC: return std::make_unique<PrescribedTime>(model, params);
    default:
      throw std::invalid_argument("make_controller: unknown controller kind " + std::to_string(kind));
  }
}

}  // namespace ptpin

// The per-step entry: one controller of `kind` built from `params` on the model in
// `model_txt` (Model::saveToString), reset at call 0 then stepped at every call k with
// (t[k], q[k], v[k], qd[k], vd[k], ad[k]); writes tau_out[k] (nv) and
// internals_out[k] (n_internals x nv). Returns n_internals, or -1 with a message in err.
extern "C" int ptpin_controller_run(const char* model_txt, int kind, const double* params,
                                    int n_calls, const double* t, const double* q, const double* v,
                                    const double* qd, const double* vd, const double* ad,
                                    double* tau_out, double* internals_out, char* err, int errlen) {
  try {
    pinocchio::Model model;
    model.loadFromString(std::string(model_txt));
    ptpin::util::repair_mimics(model);
    auto ctrl = ptpin::make_controller(kind, model, params);
    const int nq = model.nq, nv = model.nv, ni = ctrl->n_internals();
    for (int k = 0; k < n_calls; ++k) {
      const ptpin::Sample s{t[k], q + k * nq, v + k * nv, qd + k * nv, vd + k * nv, ad + k * nv};
      if (k == 0) ctrl->reset(s);
      ctrl->step(s, tau_out + k * nv);
      if (ni > 0) ctrl->internals(internals_out + (long long)k * ni * nv);
    }
    return ni;
  } catch (const std::exception& ex) {
    std::strncpy(err, ex.what(), errlen - 1);
    err[errlen - 1] = 0;
    return -1;
  }
}
