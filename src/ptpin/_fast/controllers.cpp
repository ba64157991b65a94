// The compiled twins of ptpin's built-in compositions, step by step the same arithmetic,
// behind the interface of controller.hpp: JointSpace (ptpin/controllers/joint_space.py,
// every joint-space baseline, its parts chosen by codes of its block), PrescribedTime
// (ptpin/controllers/prescribed_time.py) and Composed (the arrival and the governor
// around either). Parameters arrive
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

// The kinds (K_*), the codes of the string-valued choices (C_*, O_*, LAW_*, ...) and the
// order of the ptc internals (I_*) are enums of ptpin_layout.hpp, generated from
// controller_layouts.CODES.

using util::clip;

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

// ---------------------------------------------------------------- shared pieces
// JointFriction (ptpin/joint_friction.py): torque and the sampled-data armature.
struct Friction {
  const double *d, *c;
  double vs;
  bool coulomb;
  double torque(double v, int j) const {
    return coulomb ? d[j] * v + c[j] * std::tanh(v / vs) : d[j] * v;
  }
  double slope(double v, int j) const {
    if (!coulomb) return d[j];
    const double th = std::tanh(v / vs);
    return d[j] + c[j] / vs * (1.0 - th * th);
  }
};

// LinearESOParams.bandwidth_at: w_s held for 6 / w_s, blended down to w0 over 10 / w0
// (ws <= 0: no start window).
inline double eso_bandwidth_at(double t, double w0, double ws) {
  if (ws <= 0.0 || ws == w0) return w0;
  const double t_hold = 6.0 / ws;
  if (t < t_hold) return ws;
  const double s = (t - t_hold) * w0 / 10.0;
  if (s >= 1.0) return w0;
  return w0 + (ws - w0) * (1.0 - std::pow(s, 3.0) * (10.0 - 15.0 * s + 6.0 * s * s));
}

// A linear ESO (LinearESO, ptpin/observer.py), gains 3 w, 3 w^2, w^3 at w(t), explicit Euler.
struct LinearEso {
  Vec z1, z2, z3;
  double w0 = 0, ws = 0;
  void init(int n, double bandwidth, double start_bandwidth = 0.0) {
    z1.setZero(n); z2.setZero(n); z3.setZero(n);
    w0 = bandwidth; ws = start_bandwidth;
  }
  void update(double t, const Vec& phi1, const Vec& u, double h) {
    const double w = eso_bandwidth_at(t, w0, ws);
    for (int j = 0; j < z1.size(); ++j) {
      const double d1 = z2[j] + (3.0 * w) * phi1[j], d2 = z3[j] + u[j] + (3.0 * w * w) * phi1[j],
                   d3 = (w * w * w) * phi1[j];
      z1[j] += h * d1; z2[j] += h * d2; z3[j] += h * d3;
    }
  }
};

// argmin ||A x - b|| over lo <= x <= hi (scipy's lsq_linear, method "bvls"): a primal
// active-set method whose sub-problems are least-squares solves on the free columns, so
// the unique minimiser (A invertible) is found to rounding.
Vec box_least_squares(const Eigen::MatrixXd& A, const Vec& b, const Vec& lo, const Vec& hi) {
  const int n = int(A.cols());
  Vec x = Vec::Zero(n).cwiseMax(lo).cwiseMin(hi);
  std::vector<int> state(n, 0);  // 0 free, -1 at lo, +1 at hi
  for (int iter = 0; iter < 10 * n + 20; ++iter) {
    std::vector<int> F;
    for (int j = 0; j < n; ++j) if (state[j] == 0) F.push_back(j);
    Vec r = b;
    for (int j = 0; j < n; ++j) if (state[j] != 0) r -= A.col(j) * x[j];
    Vec z = x;
    if (!F.empty()) {
      Eigen::MatrixXd AF(A.rows(), F.size());
      for (std::size_t k = 0; k < F.size(); ++k) AF.col(k) = A.col(F[k]);
      const Vec zF = AF.colPivHouseholderQr().solve(r);
      for (std::size_t k = 0; k < F.size(); ++k) z[F[k]] = zF[k];
    }
    double alpha = 1.0;
    int hit = -1;
    for (int j : F) {
      if (z[j] < lo[j] && x[j] - z[j] > 0) {
        const double a = (x[j] - lo[j]) / (x[j] - z[j]);
        if (a < alpha) { alpha = a; hit = j; }
      } else if (z[j] > hi[j] && z[j] - x[j] > 0) {
        const double a = (hi[j] - x[j]) / (z[j] - x[j]);
        if (a < alpha) { alpha = a; hit = j; }
      }
    }
    if (hit >= 0) {  // step to the first bound crossed; fix what reached a bound
      for (int j : F) x[j] += alpha * (z[j] - x[j]);
      state[hit] = z[hit] < lo[hit] ? -1 : 1;
      x[hit] = state[hit] < 0 ? lo[hit] : hi[hit];
      for (int j : F) {
        if (state[j] != 0) continue;
        if (x[j] <= lo[j]) { x[j] = lo[j]; state[j] = -1; }
        else if (x[j] >= hi[j]) { x[j] = hi[j]; state[j] = 1; }
      }
      continue;
    }
    for (int j : F) x[j] = z[j];
    const Vec w = A.transpose() * (b - A * x);  // -gradient / 2
    int best = -1;
    double worst = 0.0;
    for (int j = 0; j < n; ++j) {
      const double viol = state[j] < 0 ? w[j] : state[j] > 0 ? -w[j] : 0.0;
      if (viol > worst) { worst = viol; best = j; }
    }
    if (best < 0) break;
    state[best] = 0;
  }
  return x;
}

// EffortLimiter (ptpin/saturation.py) on a gravity-free model: M u, "scale" and "closest".
struct Limiter {
  Model m0;  // gravity-free
  Data d0;
  Vec zero, mu, bias, lo, hi;
  explicit Limiter(const Model& m) : m0(util::gravity_free(m)), d0(m0), zero(Vec::Zero(m.nv)) {}
  template <class Q>
  const Vec& inertia_times(const Q& q, const Vec& u) { mu = util::algo::rnea(m0, d0, q, zero, u); return mu; }
  // EffortLimiter.scale: the largest s <= 1 with |b + s M u| inside; tau_fit (in tau) and s
  template <class Q>
  double scale(const Q& q, const Vec& u, Vec& tau, const double* lim) {
    inertia_times(q, u);
    bias = tau - mu;
    double sc = INFINITY;
    for (int j = 0; j < tau.size(); ++j) {
      double room = INFINITY;
      if (mu[j] > 0) room = (lim[j] - bias[j]) / mu[j];
      else if (mu[j] < 0) room = (-lim[j] - bias[j]) / mu[j];
      if (std::fabs(bias[j]) > lim[j]) room = -1.0;  // b alone outside: no s >= 0 fits
      sc = util::fmin(sc, room);
    }
    sc = util::fmin(sc, 1.0);
    if (sc >= 0.0) tau = bias + sc * mu;
    else for (int j = 0; j < tau.size(); ++j) tau[j] = clip(tau[j], lim[j]);
    return sc;
  }
  // EffortLimiter.fit, method "closest" (after "scale" failed, or directly): tau and u in place
  template <class Q>
  void closest(const Q& q, Vec& u, Vec& tau, const double* lim) {
    inertia_times(q, u);
    bias = tau - mu;
    util::algo::crba(m0, d0, q);
    d0.M.triangularView<Eigen::StrictlyLower>() = d0.M.transpose().triangularView<Eigen::StrictlyLower>();
    const Eigen::MatrixXd Minv = d0.M.inverse();
    const int n = int(u.size());
    lo.resize(n); hi.resize(n);
    for (int j = 0; j < n; ++j) { hi[j] = std::isfinite(lim[j]) ? lim[j] : 1e12; lo[j] = -hi[j]; }
    const Vec x = box_least_squares(Minv, u + Minv * bias, lo, hi);
    tau = x.cwiseMax(lo).cwiseMin(hi);
    u = Minv * (tau - bias);
  }
};

// PrescribedTimeBlend.evaluate at t: the quintic's weights on e0 and de0 for delta,
// delta' and delta'', the same for every joint (computed once per step); zeros from T on.
struct BlendWeights {
  double b0 = 0, b1 = 0, b2 = 0, g0 = 0, g1 = 0, g2 = 0;  // delta = e0 b0 + de0 g0, ...
  BlendWeights(double t, double T) {
    if (t >= T) return;
    const double s = util::fmax(t, 0.0) / T, s2 = s * s;
    b0 = 1.0 - s2 * s * (10.0 - 15.0 * s + 6.0 * s2);
    b1 = -30.0 * s2 * std::pow(1.0 - s, 2.0) / T;
    b2 = -60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / std::pow(T, 2.0);
    g0 = T * (s - 6.0 * s2 * s + 8.0 * s2 * s2 - 3.0 * s2 * s2 * s);
    g1 = 1.0 - 18.0 * s2 + 32.0 * s2 * s - 15.0 * s2 * s2;
    g2 = (-36.0 * s + 96.0 * s2 - 60.0 * s2 * s) / T;
  }
};

// ArrivalShaping (ptpin/shaping.py): the offset delta = e0 beta + e0' T gamma of the tracked
// reference from the start error e0 = x(0) - x_d(0) and its rate (both 0: NoShaping).
struct Arrival {
  Vec e0, de0;
  struct Offset { double d, dv, da; };  // delta, delta', delta'' of one joint
  void init(int n) { e0.setZero(n); de0.setZero(n); }
  Offset at(const BlendWeights& bw, int j) const {
    return {e0[j] * bw.b0 + de0[j] * bw.g0, e0[j] * bw.b1 + de0[j] * bw.g1,
            e0[j] * bw.b2 + de0[j] * bw.g2};
  }
};

// LimitGovernor (ptpin/governor.py) on the reference side: the relaxation zeta of the
// tracked reference (SaturationRelaxation, ptpin/arrival.py), one joint at a time.
struct Relaxation {
  Vec z, zv, za, kp, kd, hold, lo, hi;  // zeta, zeta', its loop part of zeta''; gains; hold; band
  void init(int n) {
    for (Vec* x : {&z, &zv, &za, &kp, &kd, &hold, &lo, &hi}) x->setZero(n);
  }
  // Joint j: return at w_r (kp = w_r^2, kd = 2 w_r), hold at `hold_at` [rad], the band
  // [lower + eta_T, upper - eta_T]; zeta = zeta' = 0.
  void start(int j, double w_r, double hold_at, double lower, double upper, double eta_T) {
    kp[j] = w_r * w_r;
    kd[j] = 2.0 * w_r;
    hold[j] = hold_at;
    lo[j] = lower + eta_T;
    hi[j] = upper - eta_T;
    z[j] = zv[j] = za[j] = 0.0;
  }
  // SaturationRelaxation.update by h [s] with the acceleration removed, u_applied - u
  void update(int j, double excess, double h) {
    zv[j] = zv[j] + h * (excess - kd[j] * zv[j] - kp[j] * z[j]);
    z[j] = z[j] + h * zv[j];
    za[j] = -kd[j] * zv[j] - kp[j] * z[j];
  }
  // LimitGovernor.relax: hold (error = x - x_d - delta) then keep_inside (target = x_d + delta)
  void relax(int j, double error, double target) {
    const double w = error - z[j], excess = w - clip(w, hold[j]);
    if (excess != 0.0) z[j] = z[j] + excess;
    const double x = target + z[j];
    if (x < lo[j] || x > hi[j]) {
      z[j] = util::fmax(lo[j], util::fmin(hi[j], x)) - target;
      zv[j] = 0.0;
      za[j] = 0.0;
    }
  }
};

// ---------------------------------------------------------------- joint-space composition
// ptpin.controllers.joint_space.JointSpaceController, every joint-space baseline: observer
// (none, or a linear ESO), feedback law (ptpin.feedback: PDLaw on the measurement or on
// z1, z2; JointPDLaw; PIDLaw), actuation and effort limit, each a code of the block.
// Internals with an ESO: z1, z2, z3, u, u_applied, phi1; none without.
class JointSpace final : public Controller, Owned {
  layout::joint_space::View P;
  Friction fr;
  bool eso_on;
  int law, act, lim_mode;
  Limiter lim;
  LinearEso eso;
  Vec arm, kp, kd, ki, t_track, integral, e, e_prev, wind, b0, g, phi1, phi_prev, u, u_applied,
      u_prev, tau;
  double t_prev = 0.0;
  bool have_prev = false;

 public:
  JointSpace(const Model& m, const double* params)
      : Owned(m, params, layout::joint_space::size(m.nv)), P{block.data(), m.nv},
        fr{P.friction_damping(), P.friction_coulomb(), P.friction_smoothing(), P.friction_has_coulomb() != 0},
        eso_on(int(P.observer()) == JO_ESO), law(int(P.law())), act(int(P.actuation())), lim_mode(int(P.limit())),
        lim(m), arm(m.armature), kp(n), kd(n), ki(n), t_track(n), integral(n), e(n), e_prev(n),
        wind(n), b0(n), g(n), phi1(n), phi_prev(n), u(n), u_applied(n), u_prev(n), tau(n) {}

  int n_internals() const override { return eso_on ? 6 : 0; }
  void internals(double* out) const override {
    if (!eso_on) return;
    const Vec* rows[] = {&eso.z1, &eso.z2, &eso.z3, &u, &u_applied, &phi1};
    for (int i = 0; i < 6; ++i) std::memcpy(out + i * n, rows[i]->data(), n * sizeof(double));
  }

  // JointSpaceController.reset: the law tuned on J = diag M(q0) (b0 = 1 / J), the PID's
  // integral at G(q0), the ESO at the measured state.
  void reset(const Sample& s) override {
    const Eigen::Map<const Vec> q(s.q, model.nq);
    util::algo::crba(model, data, q);
    const double w = P.bandwidth(), z = P.damping_ratio();
    for (int j = 0; j < n; ++j) {
      const double J = data.M(j, j);
      b0[j] = 1.0 / J;
      if (law == JL_JOINT_PD) {
        kp[j] = P.has_kp() != 0 ? P.kp(j) : J * w * w;
        kd[j] = P.has_kd() != 0 ? P.kd(j) : 2.0 * z * J * w;
      } else if (law == JL_PID) {
        kd[j] = 3 * J * w; kp[j] = 3 * J * w * w; ki[j] = J * std::pow(w, 3.0);
        t_track[j] = std::sqrt((kp[j] / ki[j]) * (kd[j] / kp[j]));
      } else {
        kp[j] = P.kp(j); kd[j] = P.kd(j);
      }
    }
    if (law == JL_PID) integral = util::algo::gravity(model, data, q);
    if (eso_on) {
      eso.init(n, P.observer_bandwidth(), P.observer_start_bandwidth());
      for (int j = 0; j < n; ++j) { eso.z1[j] = joints.angle(s.q, j); eso.z2[j] = s.v[j]; }
    }
    have_prev = false;
  }

  void step(const Sample& s, double* out) override {
    const Eigen::Map<const Vec> q(s.q, model.nq), v(s.v, n);
    if (eso_on && have_prev) eso.update(t_prev, phi_prev, u_prev, s.t - t_prev);
    command(s);
    actuate(q, v);
    limit(q);
    if (law == JL_PID)  // PIDLaw.settle
      for (int j = 0; j < n; ++j) { e_prev[j] = e[j]; wind[j] = (tau[j] - u[j]) / t_track[j]; }
    if (eso_on) { phi_prev = phi1; u_prev = u_applied; }
    t_prev = s.t; have_prev = true;
    std::memcpy(out, tau.data(), n * sizeof(double));
  }

 private:
  // The law's command u (ptpin.feedback, command): an acceleration, or a torque.
  void command(const Sample& s) {
    for (int j = 0; j < n; ++j) {
      e[j] = -joints.error(s.q, s.qd, j);
      const double z3 = eso_on ? eso.z3[j] : 0.0;
      if (eso_on) phi1[j] = joints.error(s.q, eso.z1.data(), j);
      double ed = s.vd[j] - s.v[j];
      switch (law) {
        case JL_PD_OBSERVER:
          ed = s.vd[j] - eso.z2[j];
          u[j] = s.ad[j] + kd[j] * ed + kp[j] * (e[j] + phi1[j]) - z3;
          break;
        case JL_JOINT_PD: u[j] = kp[j] * e[j] + kd[j] * ed; break;
        case JL_PID:
          if (have_prev) integral[j] = integral[j] + (s.t - t_prev) * (ki[j] * e_prev[j] + wind[j]);
          u[j] = kp[j] * e[j] + integral[j] + kd[j] * ed;
          break;
        default: u[j] = s.ad[j] + kd[j] * ed + kp[j] * e[j] - z3;  // JL_PD
      }
    }
  }

  // JointSpaceController._actuate: the torque of u.
  template <class Q, class V>
  void actuate(const Q& q, const V& v) {
    switch (act) {
      case ACT_GRAVITY: tau = u + util::algo::gravity(model, data, q); return;
      case ACT_TORQUE: tau = u; return;
      case ACT_INERTIA_DIAGONAL: for (int j = 0; j < n; ++j) tau[j] = u[j] / b0[j]; return;
      default: break;
    }
    const bool friction = P.compensates_friction() != 0;
    if (friction)  // the sampled-data inertia M + h D; the inverse dynamics' model too
      for (int j = 0; j < n; ++j) {
        lim.m0.armature[j] = arm[j] + P.dt() * fr.slope(v[j], j);
        if (act != ACT_INERTIA) model.armature[j] = lim.m0.armature[j];
      }
    if (act == ACT_INERTIA) { tau = lim.inertia_times(q, u); return; }
    tau = util::algo::rnea(model, data, q, v, u);
    if (friction) for (int j = 0; j < n; ++j) tau[j] += fr.torque(v[j], j);
  }

  // JointSpaceController._limit: tau inside the effort limits, u_applied what it gives.
  template <class Q>
  void limit(const Q& q) {
    const double* L = P.effort_limit();
    u_applied = u;
    if (act == ACT_INERTIA_DIAGONAL) {
      for (int j = 0; j < n; ++j) {
        if (lim_mode != LIM_NONE) tau[j] = clip(tau[j], L[j]);
        u_applied[j] = b0[j] * tau[j];
      }
      return;
    }
    bool over = false;
    for (int j = 0; j < n; ++j) over |= std::fabs(tau[j]) > L[j];
    if (lim_mode == LIM_CLIP) {
      if (!over) return;
      Vec fitted(n);
      for (int j = 0; j < n; ++j) fitted[j] = clip(tau[j], L[j]);
      if (eso_on) {  // EffortLimiter.clip: u + M^-1 (tau_fit - tau)
        const Vec zero = Vec::Zero(n), dtau = fitted - tau;
        u_applied = u + util::forward_dynamics(lim.m0, lim.d0, q, zero, dtau);
      }
      tau = fitted;
      return;
    }
    if (lim_mode == LIM_NONE || !over) return;
    if (lim_mode == LIM_SCALE_CLOSEST) {
      Vec tau_in = tau;
      const double sc = lim.scale(q, u, tau, L);
      if (sc >= 0.0) { u_applied = sc * u; return; }
      tau = tau_in;
    }
    lim.closest(q, u_applied, tau, L);
  }
};

// ---------------------------------------------------------------- prescribed time
// ptpin.controllers.prescribed_time.PrescribedTimeController, variants "paper" (with or
// without the arrival) and "blend".
// Internals in the order of controller_layouts.INTERNALS["ptc"] (the generated PtcInternal).

class PrescribedTime final : public Controller {
  layout::ptc::View P;
  std::vector<double> block;
  Model mc, mc0;  // with gravity; gravity-free (rnea at v = 0 gives M u)
  Data dc, dc0;
  Limiter limiter;  // EffortLimiter on mc0's inertia (its armature kept equal to mc0's)
  JointMap joints;
  int n;
  int comp, obs;
  bool saturates, fric, coulomb, coulomb_ff, blend;  // coulomb_ff: dry friction at x_r' (blend)
  bool arrival, governor, law_pd, pd_observer;  // the blend's parts (shaping, governor, PD law)
  double t0 = 0.0, t_prev = 0.0, rho = 0.0, c1 = 0.0, c2 = 0.0, c3 = 0.0;
  bool have_prev = false;
  Vec arm, eta0, z1, z2, z3, lv, lr, alpha_prev, u_prev, u_law_prev, phi_prev;
  Arrival shaping;  // the arrival's delta (both variants; zero without it)
  Relaxation zeta;  // blend: the governor's relaxation zeta and band
  Vec vr;           // blend: x_r'
  Vec law_e1, v_ref0;  // paper, at the start: x - x_r and x_r' (x - x_d, x_d' without the arrival)
  Vec e1, eta, eta_dot, xi1, xi2, alpha1, u, u_cmd, u_obs, phi1, hit1, hit2, tau, tau_in, fric_tau, rhs,
      zero;

 public:
  PrescribedTime(const Model& m, const double* params)
      : P{params, m.nv}, mc(m), mc0(util::gravity_free(m)), dc(mc), dc0(mc0), limiter(m), joints(m),
        n(m.nv), arm(m.armature) {
    for (Vec* x : {&eta0, &z1, &z2, &z3, &lv, &lr, &alpha_prev, &u_prev, &u_law_prev, &phi_prev,
                   &vr, &law_e1, &v_ref0, &e1, &eta, &eta_dot, &xi1, &xi2,
                   &alpha1, &u, &u_cmd, &u_obs, &phi1, &hit1, &hit2, &tau, &tau_in, &fric_tau, &rhs})
      x->setZero(n);
    zero = Vec::Zero(n);
    shaping.init(n);
    zeta.init(n);
    configure(params);
  }

  // The parameter block of another item on the same model: what the constructor reads
  // from it, without copying the models again (a batch thread reuses one controller).
  bool configure(const double* params) override {
    block.assign(params, params + layout::ptc::size(n));
    P.p = block.data();
    blend = int(P.variant()) == V_BLEND;
    arrival = P.arrival() != 0;
    governor = P.governor() != 0;
    law_pd = int(P.law()) == LAW_PD || int(P.law()) == LAW_PD_OBSERVER;  // ptpin.feedback.PDLaw
    pd_observer = int(P.law()) == LAW_PD_OBSERVER;
    comp = int(P.compensation());
    obs = int(P.obs_kind());
    saturates = P.saturates() != 0;
    fric = comp == C_FULL && P.friction_active() != 0;
    coulomb = fric && P.friction_has_coulomb() != 0;
    coulomb_ff = P.friction_at_reference() != 0 && coulomb;
    mc.armature = arm;
    if (fric && (!coulomb || coulomb_ff))  // constant sampled-data inertia M + h d, set once
      for (int j = 0; j < n; ++j) mc.armature[j] = arm[j] + P.dt() * P.friction_damping(j);
    mc0.armature = limiter.m0.armature = mc.armature;
    c1 = P.obs_k1() * std::pow(P.obs_K(), 1.0 / 3.0);
    c2 = P.obs_k2() * std::pow(P.obs_K(), 2.0 / 3.0);
    c3 = P.obs_k3() * P.obs_K();
    return true;
  }

  int n_internals() const override { return I_COUNT; }
  void internals(double* out) const override;
  const double* internal(int i) const override {
    return i >= 0 && i < I_RHO ? (this->*kRows[i]).data() : nullptr;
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
    if (obs == O_NONE) return 0.0;
    if (obs == O_ESO) return eso_bandwidth_at(t, P.obs_bandwidth(), P.obs_start_bandwidth()) / P.obs_bandwidth();
    if (t >= P.t_F()) return obs == O_LINEAR ? P.obs_w_after() : 0.0;
    const double c = std::cos(0.5 * M_PI * t / P.t_F()), c2 = c * c;
    return c2 * P.w_max() <= 1.0 ? P.w_max() : 1.0 / c2;
  }
  void advance(double tl);
  void law(double tl, const Sample& s);
  void law_blend(double tl, const Sample& s);
  void start_blend(const Sample& s);
  void torque(const Sample& s);
  void limit(const Sample& s);
  // The vector internals, in PtcInternal order up to I_RHO.
  static constexpr Vec PrescribedTime::*kRows[I_RHO] = {
      &PrescribedTime::e1, &PrescribedTime::eta, &PrescribedTime::eta_dot, &PrescribedTime::xi1,
      &PrescribedTime::xi2, &PrescribedTime::alpha1, &PrescribedTime::lv, &PrescribedTime::lr,
      &PrescribedTime::u, &PrescribedTime::u_obs, &PrescribedTime::z1, &PrescribedTime::z2,
      &PrescribedTime::z3, &PrescribedTime::phi1};
};

void PrescribedTime::reset(const Sample& s) {
  t0 = s.t;
  have_prev = false;
  z1.setZero(); z2.setZero(); z3.setZero(); lv.setZero(); lr.setZero();
  if (blend) { start_blend(s); return; }
  // _start: with the arrival the laws act on x - x_r, x_r = x_d + delta (law_e1 = e1 - delta(0))
  const double margin = P.eta0_margin();
  const BlendWeights bw0 = arrival ? BlendWeights(0.0, P.T()) : BlendWeights(0.0, 0.0);  // 0: none
  for (int j = 0; j < n; ++j) {
    e1[j] = joints.error(s.q, s.qd, j);
    shaping.e0[j] = arrival ? e1[j] : 0.0;
    shaping.de0[j] = arrival ? s.v[j] - s.vd[j] : 0.0;
    const Arrival::Offset d0 = shaping.at(bw0, j);
    law_e1[j] = arrival ? e1[j] - d0.d : e1[j];
    v_ref0[j] = arrival ? s.vd[j] + d0.dv : s.vd[j];
    eta0[j] = P.eta0(j);
    if (P.auto_eta0() != 0 && std::fabs(law_e1[j]) >= eta0[j]) eta0[j] = margin * std::fabs(law_e1[j]);
  }
  if (P.auto_eta0() == 0)
    for (int j = 0; j < n; ++j)
      if (std::fabs(law_e1[j]) >= eta0[j]) throw std::domain_error("ptc: Assumption A2 |e1(0)| < eta0 fails");
  if (int(P.observer_init()) == INIT_MEASURED) {
    bound(0.0);
    const double r = rate(0.0);
    for (int j = 0; j < n; ++j) {
      z1[j] = joints.angle(s.q, j);
      z2[j] = s.v[j];
      lv[j] = (eta_dot[j] - P.k_alpha(j) - P.c_alpha(j) * r) * (law_e1[j] / eta[j]) + v_ref0[j];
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
    const double b = eso_bandwidth_at(t_prev, P.obs_bandwidth(), P.obs_start_bandwidth());
    g1 = 3.0 * b; g2 = 3.0 * b * b; g3 = b * b * b;
  } else {
    g1 = w * P.obs_G1(); g2 = w * w * P.obs_G2(); g3 = w * w * w * P.obs_G3();
  }
  for (int j = 0; j < n; ++j) {
    const double ph = phi_prev[j];
    double d1, d2, d3;
    if (obs == O_NONE) {  // NoObserver: z1 follows the measurement, z2 and z3 stay
      d1 = d2 = d3 = 0.0;
      z1[j] += ph;
    } else if (linear) {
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
    if (blend && governor) zeta.update(j, u_prev[j] - u_law_prev[j], h);  // excess u_applied - u
  }
}

// laws (7), (16), (22) (PrescribedTimeController._law_paper); with the arrival on
// x - x_r, x_r = x_d + delta, and the bound reported on the error to x_d: eta + |delta|
void PrescribedTime::law(double tl, const Sample& s) {
  bound(tl);
  rho = rate(tl);
  const double lim = 1.0 - P.barrier_margin();
  const BlendWeights bw = arrival ? BlendWeights(tl, P.T()) : BlendWeights(0.0, 0.0);  // 0: none
  for (int j = 0; j < n; ++j) {
    e1[j] = joints.error(s.q, s.qd, j);
    const Arrival::Offset d = shaping.at(bw, j);
    const double e_law = arrival ? e1[j] - d.d : e1[j], v_ref = arrival ? s.vd[j] + d.dv : s.vd[j];
    double x1 = e_law / eta[j];
    hit1[j] = std::fabs(x1) > lim;
    if (hit1[j] != 0) x1 = clip(x1, lim);
    xi1[j] = x1;
    alpha1[j] = (eta_dot[j] - P.k_alpha(j) - P.c_alpha(j) * rho) * x1 + v_ref;
    const double L2 = P.L2(j), lim2 = lim * L2;
    double x2 = s.v[j] - alpha1[j];
    hit2[j] = std::fabs(x2) > lim2;
    if (hit2[j] != 0) x2 = clip(x2, lim2);
    xi2[j] = x2;
    const double room = L2 * L2 - x2 * x2;
    u[j] = -(P.k_u(j) + P.c_u(j) * rho) * x2 - z3[j] + lr[j] -
           x1 * room / (eta[j] * (1.0 - x1 * x1)) - x2 * room;
    if (arrival) eta[j] = eta[j] + std::fabs(d.d);
  }
}

// tau by compensation mode (PrescribedTimeController._torque)
void PrescribedTime::torque(const Sample& s) {
  const Eigen::Map<const Vec> q(s.q, mc.nq), v(s.v, n);
  if (comp == C_NONE) { tau = util::algo::rnea(mc0, dc0, q, zero, u_cmd); return; }
  if (comp == C_GRAVITY) { tau = util::algo::rnea(mc, dc, q, zero, u_cmd); return; }
  if (!fric) { tau = util::algo::rnea(mc, dc, q, v, u_cmd); return; }
  const double vs = P.friction_smoothing();
  for (int j = 0; j < n; ++j) {
    const double th = coulomb ? std::tanh((coulomb_ff ? vr[j] : v[j]) / vs) : 0.0;
    fric_tau[j] = P.friction_damping(j) * v[j] + (coulomb ? P.friction_coulomb(j) * th : 0.0);
    if (coulomb && !coulomb_ff)
      mc.armature[j] = arm[j] + P.dt() * (P.friction_damping(j) + P.friction_coulomb(j) / vs * (1.0 - th * th));
  }
  if (coulomb && !coulomb_ff) mc0.armature = limiter.m0.armature = mc.armature;
  tau = util::algo::rnea(mc, dc, q, v, u_cmd);
  tau += fric_tau;
}

// EffortLimiter.scale (or .fit for "scale-closest") with the observer's anti-windup
// (PrescribedTimeController._limit)
void PrescribedTime::limit(const Sample& s) {
  u_obs = u_cmd;
  if (!saturates) return;
  bool over = false;
  for (int j = 0; j < n; ++j) over |= std::fabs(tau[j]) > P.effort_limit(j);
  if (!over) return;
  const Eigen::Map<const Vec> q(s.q, mc.nq), v(s.v, n);
  if (int(P.saturation()) == SAT_CLIP) {  // EffortLimiter.clip: u + M^-1 (tau_fit - tau)
    for (int j = 0; j < n; ++j) rhs[j] = clip(tau[j], P.effort_limit(j)) - tau[j];
    tau += rhs;
    u_obs = u_cmd + util::forward_dynamics(mc0, dc0, q, zero, rhs);
    return;
  }
  const bool closest = int(P.saturation()) == SAT_SCALE_CLOSEST;
  if (closest) tau_in = tau;
  const double sc = limiter.scale(q, u_cmd, tau, P.effort_limit());
  if (sc >= 0.0) {
    u_obs = sc * u_cmd;
    return;
  }
  if (closest) {  // EffortLimiter.fit, method "scale": no scale fits, the closest torque
    tau = tau_in;
    limiter.closest(q, u_obs, tau, P.effort_limit());
    return;
  }
  // "scale": tau clipped joint by joint (Limiter::scale), which keeps each joint's sign
  if (comp == C_NONE) u_obs = util::forward_dynamics(mc0, dc0, q, zero, tau);
  else if (comp == C_GRAVITY) u_obs = util::forward_dynamics(mc, dc, q, zero, tau);
  else {
    rhs = tau;
    if (fric) rhs -= fric_tau;
    u_obs = util::forward_dynamics(mc, dc, q, v, rhs);
  }
}

// After step(): the internals of the step at t_prev (computed here, not in step())
void PrescribedTime::internals(double* out) const {
  const double W = observer_gain(t_prev), Pv = t_prev < P.t_F() ? 1.0 : 0.0;
  for (int i = 0; i < I_RHO; ++i) std::memcpy(out + i * n, internal(i), n * sizeof(double));
  for (int j = 0; j < n; ++j) {
    out[I_RHO * n + j] = rho;
    out[I_W * n + j] = W;
    out[I_P * n + j] = Pv;
    out[I_XI1_CLIPPED * n + j] = hit1[j];
    out[I_XI2_CLIPPED * n + j] = hit2[j];
    out[I_ETA_RELAXATION * n + j] = blend ? std::fabs(zeta.z[j]) : 0.0;
  }
}

// PrescribedTimeController._start for the blend: delta's start errors, relaxation, band
void PrescribedTime::start_blend(const Sample& s) {
  for (int j = 0; j < n; ++j) {
    const double w_r = P.return_ratio() * P.bandwidth(j);  // the relaxation's return pace
    zeta.start(j, w_r, P.barrier_hold() * P.eta_T(j), P.position_lower(j), P.position_upper(j), P.eta_T(j));
    e1[j] = joints.error(s.q, s.qd, j);
    shaping.e0[j] = arrival ? e1[j] : 0.0;  // NoShaping: delta = 0
    shaping.de0[j] = arrival ? s.v[j] - s.vd[j] : 0.0;
    eta0[j] = P.eta_T(j) + std::fabs(e1[j]);
  }
  if (int(P.observer_init()) == INIT_MEASURED) {
    for (int j = 0; j < n; ++j) { z1[j] = joints.angle(s.q, j); z2[j] = s.v[j]; lv[j] = s.v[j]; }
  }
}

// PrescribedTimeController._law_blend: backstepping on x - x_r, x_r = x_d + delta + zeta
void PrescribedTime::law_blend(double tl, const Sample& s) {
  rho = 0.0;
  const double lim = 1.0 - P.barrier_margin();
  const BlendWeights bw(tl, P.T());
  for (int j = 0; j < n; ++j) {
    const auto [d, dv, da] = shaping.at(bw, j);
    e1[j] = joints.error(s.q, s.qd, j);
    const double eta_e = P.eta_T(j), ka = P.k_alpha(j), L2 = P.L2(j);
    if (governor) zeta.relax(j, e1[j] - d, s.qd[j] + d);  // yield before the barrier, keep in band
    const Vec &zr = zeta.z, &zr_v = zeta.zv, &zr_a = zeta.za;  // zeta, zeta', zeta'' (0: no governor)
    if (law_pd) {  // PDLaw: computed torque on x - x_r, kp = omega^2, kd = 2 zeta omega
      const double w = e1[j] - (d + zr[j]), v_r = s.vd[j] + dv + zr_v[j], om = P.bandwidth(j);
      const double a_r = s.ad[j] + da + zr_a[j], kp = om * om, kd = 2.0 * P.damping(j) * om;
      hit1[j] = 0.0;
      hit2[j] = 0.0;
      xi1[j] = w / eta_e;
      xi2[j] = s.v[j] - v_r;
      vr[j] = v_r;
      alpha1[j] = v_r;
      if (pd_observer) {  // ADRC's PD on z1, z2: -(w - phi1), v_r - z2
        const double ph = joints.error(s.q, z1.data(), j);
        u[j] = a_r + kd * (v_r - z2[j]) + kp * (-(w - ph)) - z3[j];
      } else {
        u[j] = a_r + kd * (v_r - s.v[j]) + kp * (-w) - z3[j];
      }
      eta[j] = eta_e + std::fabs(d) + std::fabs(zr[j]);
      eta_dot[j] = -double((d > 0) - (d < 0)) * dv;
      continue;
    }
    double x1 = (e1[j] - (d + zr[j])) / eta_e;
    hit1[j] = std::fabs(x1) > lim;
    if (hit1[j] != 0) x1 = clip(x1, lim);
    xi1[j] = x1;
    const double v_r = s.vd[j] + dv + zr_v[j];
    vr[j] = v_r;
    alpha1[j] = v_r - ka * x1;
    double x2 = s.v[j] - alpha1[j];
    hit2[j] = std::fabs(x2) > lim * L2;
    if (hit2[j] != 0) x2 = clip(x2, lim * L2);
    xi2[j] = x2;
    const double alpha1_dot = s.ad[j] + da + zr_a[j] - ka * (s.v[j] - v_r) / eta_e;
    const double room = L2 * L2 - x2 * x2;
    u[j] = -P.k_u(j) * x2 - z3[j] + alpha1_dot - P.cross(j) * x1 * room / (eta_e * (1.0 - x1 * x1));
    eta[j] = eta_e + std::fabs(d) + std::fabs(zr[j]);
    eta_dot[j] = -double((d > 0) - (d < 0)) * dv;
  }
}

void PrescribedTime::step(const Sample& s, double* out) {
  const double tl = s.t - t0;
  advance(tl);
  if (blend) law_blend(tl, s);
  else law(tl, s);
  u_cmd = u;
  if (blend && governor) {  // LimitGovernor.govern: u + z3 kept in k_v ([-v_bar, v_bar] - v)
    for (int j = 0; j < n; ++j) {
      const double vb = P.velocity_share() * P.velocity_limit(j), kv = P.bandwidth(j);
      const double lo = kv * (-vb - s.v[j]), hi = kv * (vb - s.v[j]);
      u_cmd[j] = util::fmin(util::fmax(u[j] + z3[j], lo), hi) - z3[j];
    }
  }
  torque(s);
  limit(s);
  for (int j = 0; j < n; ++j) phi1[j] = joints.error(s.q, z1.data(), j);
  alpha_prev = alpha1;
  u_prev = u_obs;
  u_law_prev = u;
  phi_prev = phi1;
  t_prev = tl;
  have_prev = true;
  std::memcpy(out, tau.data(), n * sizeof(double));
}

// ---------------------------------------------------------------- composition
// ptpin.composition.ComposedController: any compiled controller (its block follows this
// one in the parameters) handed the reference shaped by the arrival (ArrivalShaping) and
// relaxed by the limit governor on the reference side (LimitGovernor.relax and .update,
// driven by the excess u_applied - u the inner controller logs, 0 if it logs neither).
// Internals: the inner controller's, then reference_offset and, with the governor,
// eta_relaxation (controller_layouts.INTERNALS of a composition).
class Composed final : public Controller {
  std::vector<double> block;
  layout::composed::View P;
  JointMap joints;
  int n;
  std::unique_ptr<Controller> inner;
  int n_inner, at_u, at_u_applied;  // the inner's internals: how many; where u, u_applied are
  bool arrival, governed;
  Arrival shaping;
  Relaxation zeta;
  double t0 = 0.0, t_prev = 0.0;
  bool have_prev = false;
  Vec qd, vd, ad, offset, relaxation, excess, e1;
  std::vector<double> signals;  // the inner's internals, where it keeps them nowhere

  // ComposedController._shaped at tl [s]: the reference handed on and its offset
  void shape(double tl, const Sample& s) {
    const BlendWeights bw = arrival ? BlendWeights(tl, P.T()) : BlendWeights(0.0, 0.0);  // 0: none
    for (int j = 0; j < n; ++j) {
      auto [d, dv, da] = shaping.at(bw, j);
      if (governed) {
        zeta.relax(j, e1[j] - d, s.qd[j] + d);
        d = d + zeta.z[j];
        dv = dv + zeta.zv[j];
        da = da + zeta.za[j];
      }
      offset[j] = d;
      qd[j] = s.qd[j] + d;
      vd[j] = s.vd[j] + dv;
      ad[j] = s.ad[j] + da;
    }
  }
  Sample shaped(const Sample& s) const { return {s.t, s.q, s.v, qd.data(), vd.data(), ad.data()}; }

 public:
  Composed(const Model& m, const double* params)
      : block(params, params + layout::composed::size(m.nv)), P{block.data(), m.nv}, joints(m),
        n(m.nv), inner(make_controller(int(P.inner_kind()), m, params + layout::composed::size(m.nv))),
        n_inner(inner->n_internals()), at_u(int(P.u_internal())),
        at_u_applied(int(P.u_applied_internal())), arrival(P.arrival() != 0), governed(P.governor() != 0),
        signals(std::size_t(std::max(n_inner, 1)) * n, 0.0) {
    for (Vec* x : {&qd, &vd, &ad, &offset, &relaxation, &excess, &e1}) x->setZero(n);
    shaping.init(n);
    zeta.init(n);
  }

  int n_internals() const override { return n_inner + 1 + (governed ? 1 : 0); }
  void internals(double* out) const override {
    if (n_inner > 0) inner->internals(out);
    std::memcpy(out + std::size_t(n_inner) * n, offset.data(), n * sizeof(double));
    if (governed) std::memcpy(out + std::size_t(n_inner + 1) * n, relaxation.data(), n * sizeof(double));
  }
  const double* internal(int i) const override {
    if (i < n_inner) return inner->internal(i);
    if (i == n_inner) return offset.data();
    return governed && i == n_inner + 1 ? relaxation.data() : nullptr;
  }

  // ComposedController.reset / _start: the blend from the measured start, zeta = 0
  void reset(const Sample& s) override {
    t0 = s.t;
    have_prev = false;
    for (int j = 0; j < n; ++j) {
      e1[j] = joints.error(s.q, s.qd, j);
      shaping.e0[j] = arrival ? e1[j] : 0.0;
      shaping.de0[j] = arrival ? s.v[j] - s.vd[j] : 0.0;
      if (governed)
        zeta.start(j, P.return_ratio() * P.bandwidth(), P.barrier_hold() * P.eta_T(j),
                   P.position_lower(j), P.position_upper(j), P.eta_T(j));
    }
    excess.setZero();
    relaxation.setZero();
    shape(0.0, s);
    inner->reset(shaped(s));
  }

  // ComposedController.step and _govern
  void step(const Sample& s, double* out) override {
    const double tl = s.t - t0;
    if (governed) {
      if (have_prev && tl > t_prev)
        for (int j = 0; j < n; ++j) zeta.update(j, excess[j], tl - t_prev);
      t_prev = tl;
      have_prev = true;
      for (int j = 0; j < n; ++j) e1[j] = joints.error(s.q, s.qd, j);
    }
    shape(tl, s);
    inner->step(shaped(s), out);
    if (!governed) return;
    if (at_u >= 0 && at_u_applied >= 0) {  // read where the inner keeps them, else copied once
      const double *u = inner->internal(at_u), *u_applied = inner->internal(at_u_applied);
      if (!u || !u_applied) inner->internals(signals.data());
      if (!u) u = signals.data() + std::size_t(at_u) * n;
      if (!u_applied) u_applied = signals.data() + std::size_t(at_u_applied) * n;
      for (int j = 0; j < n; ++j) excess[j] = u_applied[j] - u[j];
    }
    for (int j = 0; j < n; ++j) relaxation[j] = std::fabs(zeta.z[j]);
  }
};

}  // namespace

std::unique_ptr<Controller> make_controller(int kind, const pinocchio::Model& model,
                                            const double* params) {
  switch (kind) {
    case K_JOINT_SPACE: return std::make_unique<JointSpace>(model, params);
    case K_PTC: return std::make_unique<PrescribedTime>(model, params);
    case K_COMPOSED: return std::make_unique<Composed>(model, params);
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
