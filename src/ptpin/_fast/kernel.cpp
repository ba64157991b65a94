// The closed loop of ptpin.fast in one compiled function: PrescribedTimeController
// (ptpin/controllers/prescribed_time.py) + Simulator with the semi-implicit Euler
// integrator (ptpin/simulator.py, ptpin/integrators.py, ptpin/plant.py), step by step
// the same arithmetic, on Pinocchio's C++ API. tests/test_fast.py checks that both
// give the same result to floating-point tolerance.
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/serialization.hpp>

#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "ptpin_layout.hpp"  // generated from ptpin/_fast/*_layouts.py

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using Vec = Eigen::VectorXd;

namespace {

// scalar parameters, in the order ptpin/fast.py packs them
enum S {
  S_T, S_M, S_RHO_MAX, S_W_MAX, S_W_AFTER, S_T_F, S_OBS, S_G1, S_G2, S_G3, S_C1, S_C2, S_C3,
  S_B1, S_B2, S_B3, S_MARGIN, S_COMP, S_VS_CTRL, S_VS_PLANT, S_SAT_CTRL, S_SAT_PLANT, S_MAXV,
  S_CTRL_COULOMB, S_PLANT_COULOMB, S_CTRL_FRICTION, S_PLANT_FRICTION, S_COUNT
};
// per-joint arrays
enum P {
  P_ETA0, P_ETA_T, P_K_ETA, P_C_ETA, P_K_A, P_C_A, P_K_U, P_C_U, P_L2, P_R1, P_CD, P_CF, P_PD, P_PF,
  P_LIM_C, P_LIM_P, P_RA, P_RW, P_RPH, P_ROFF, P_DA, P_DW, P_DC, P_CONT, P_ARM_C, P_ARM_P, P_COUNT
};

inline double wrap(double e) {
  double r = std::fmod(e + M_PI, 2.0 * M_PI);
  if (r < 0) r += 2.0 * M_PI;
  return r - M_PI;
}

struct Joints {
  int n;
  const double* p;
  const int* qidx;
  bool any_cont;
  double par(int k, int j) const { return p[k * n + j]; }
  bool cont(int j) const { return p[P_CONT * n + j] != 0.0; }
  // angles of q minus ref, wrapped on continuous joints (Robot.joint_error)
  void error(const Vec& q, const Vec& ref, Vec& out) const {
    for (int j = 0; j < n; ++j) {
      if (cont(j)) {
        double th = std::atan2(q[qidx[j] + 1], q[qidx[j]]);
        out[j] = wrap(th - ref[j]);
      } else {
        out[j] = q[qidx[j]] - ref[j];
      }
    }
  }
};

// Pinocchio 4.1's deserialisation of a JointModelMimic leaves its extended sizes
// (nq/nvExtended) at -1, and every algorithm then reads out of bounds: rebuild each
// mimic joint from what was loaded (mimicked joint, scaling, offset, indexes).
void repair_mimics(Model& m) {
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

// q'' = M^-1 (tau - C v - G): ABA, or for a model with mimic joints (which ABA
// refuses) CRBA + nonLinearEffects and a Cholesky solve (ptpin.robot.forward_dynamics).
Vec forward_dynamics(const Model& m, Data& d, const Vec& q, const Vec& v, const Vec& tau) {
  if (m.mimicking_joints.empty()) return pinocchio::aba(m, d, q, v, tau);
  pinocchio::crba(m, d, q, pinocchio::Convention::WORLD);
  d.M.triangularView<Eigen::StrictlyLower>() = d.M.transpose().triangularView<Eigen::StrictlyLower>();
  const Vec b = pinocchio::nonLinearEffects(m, d, q, v);
  return d.M.llt().solve(tau - b);
}

}  // namespace

struct Logs {  // one run's full log (ptpin.fast.simulate)
  double *t, *q, *v, *ddq, *ref, *tau_cmd, *tau;
  unsigned char* sat;
  double *dist, *ints;
};

struct Metrics {  // one batch item's running scores (ptpin.batch.BatchResult)
  long long *bound, *limits, *n_after;
  double *max_e, *sum_e2, *max_tau, *sat_count, *diverged_at;
  const double *lo, *hi;
  double T_after;
};

// One closed-loop run; exactly one of logs / met is non-null. Returns the
// number of samples, negated when the run diverged after them.
static int run_one(const Model& mc_in, const Model& mp_in, int n_steps, double dt, const double* s,
                   const double* p, const int* qidx, double* state, const Logs* logs, const Metrics* met) {
    Model mc = mc_in, mp = mp_in;
    const int n = mc.nv, nq = mc.nq;
    Joints J{n, p, qidx, false};
    auto par = [&](int k, int j) { return p[k * n + j]; };

    Model mc0 = mc;  // gravity-free: rnea at v = 0 gives M u
    mc0.gravity.setZero();
    Data dc(mc), dc0(mc0), dp(mp);
    Vec arm_c(n), arm_p(n);
    for (int j = 0; j < n; ++j) { arm_c[j] = par(P_ARM_C, j); arm_p[j] = par(P_ARM_P, j); }

    const double T = s[S_T], m = s[S_M], rho_max = s[S_RHO_MAX], w_max = s[S_W_MAX],
                 w_after = s[S_W_AFTER], tF = s[S_T_F], margin = s[S_MARGIN], maxv = s[S_MAXV];
    const int obs = int(s[S_OBS]), comp = int(s[S_COMP]);
    const bool sat_c = s[S_SAT_CTRL] != 0, sat_p = s[S_SAT_PLANT] != 0;
    const bool ctrl_fric = s[S_CTRL_FRICTION] != 0, plant_fric = s[S_PLANT_FRICTION] != 0;
    const bool ctrl_coul = s[S_CTRL_COULOMB] != 0, plant_coul = s[S_PLANT_COULOMB] != 0;
    const double vs_c = s[S_VS_CTRL], vs_p = s[S_VS_PLANT];

    Vec q = Eigen::Map<Vec>(state, nq), v = Eigen::Map<Vec>(state + nq, n);
    Vec z1 = Eigen::Map<Vec>(state + nq + n, n), z2 = Eigen::Map<Vec>(state + nq + 2 * n, n),
        z3 = Eigen::Map<Vec>(state + nq + 3 * n, n), lv = Eigen::Map<Vec>(state + nq + 4 * n, n),
        lr = Eigen::Map<Vec>(state + nq + 5 * n, n);
    Vec zero = Vec::Zero(n), qd(n), vd(n), ad(n), e1(n), eta(n), eta_dot(n), xi1(n), xi2(n), alpha1(n),
        u(n), tau(n), u_obs(n), phi1(n), alpha_prev(n), u_prev(n), phi_prev(n), taup(n), rhs(n), a(n),
        mu(n), bias(n), dist(n);
    Vec fric_c(n), v_next(n), dq(n), q_next(nq);
    bool shared_kc = true;
    for (int j = 1; j < n; ++j)
      shared_kc &= par(P_K_ETA, j) == par(P_K_ETA, 0) && par(P_C_ETA, j) == par(P_C_ETA, 0);
    std::vector<unsigned char> sat_vec(n, 0);
    unsigned char* sat_row = sat_vec.data();
    bool have_prev = false;
    double t_prev = 0.0;

    // constant sampled-data inertia (damping only) is set once, as the Python code does
    if (comp == 2 && ctrl_fric && !ctrl_coul) {
      for (int j = 0; j < n; ++j) mc.armature[j] = arm_c[j] + dt * par(P_CD, j);
      mc0.armature = mc.armature;
    }
    if (plant_fric && !plant_coul) {
      for (int j = 0; j < n; ++j) mp.armature[j] = arm_p[j] + dt * par(P_PD, j);
    }

    for (int k = 0; k < n_steps; ++k) {
      const double t = k * dt;
      // ---- controller: advance observer and LTD from the previous call
      if (have_prev) {
        const double h = t - t_prev;
        for (int j = 0; j < n; ++j) {
          double d1, d2, d3, ph = phi_prev[j];
          if (obs == 2) {  // linear ESO
            d1 = z2[j] + s[S_B1] * ph; d2 = z3[j] + u_prev[j] + s[S_B2] * ph; d3 = s[S_B3] * ph;
          } else if (t_prev < tF || obs == 1) {
            double w;
            if (t_prev >= tF) w = w_after;
            else { double c = std::cos(0.5 * M_PI * t_prev / tF), c2 = c * c; w = (c2 * w_max <= 1.0) ? w_max : 1.0 / c2; }
            d1 = z2[j] + (w * s[S_G1]) * ph; d2 = z3[j] + u_prev[j] + (w * w * s[S_G2]) * ph;
            d3 = (w * w * w * s[S_G3]) * ph;
          } else {
            double ab = std::fabs(ph), sg = (ph > 0) - (ph < 0);
            d1 = z2[j] + s[S_C1] * std::cbrt(ab * ab) * sg; d2 = z3[j] + u_prev[j] + s[S_C2] * std::cbrt(ph);
            d3 = s[S_C3] * sg;
          }
          z1[j] += h * d1; z2[j] += h * d2; z3[j] += h * d3;
          const double r1 = par(P_R1, j);
          const double acc = -2.0 * r1 * lr[j] - r1 * r1 * (lv[j] - alpha_prev[j]);
          lv[j] += h * lr[j]; lr[j] += h * acc;
        }
      }
      // ---- reference (Sinusoid)
      for (int j = 0; j < n; ++j) {
        const double A = par(P_RA, j), w = par(P_RW, j), arg = w * t + par(P_RPH, j);
        double sn, cs;
        sincos(arg, &sn, &cs);
        qd[j] = par(P_ROFF, j) + A * sn; vd[j] = A * w * cs; ad[j] = -A * w * w * sn;
      }
      // ---- errors, bound, rate, barriers, laws (16), (22)
      J.error(q, qd, e1);
      double rho;
      if (t >= T) rho = 0.0; else { const double gap = T - t; rho = (m >= rho_max * gap) ? rho_max : m / gap; }
      bool hit1 = false, hit2 = false;
      double shape_cached = 0.0;  // exp(-k t) (1 - t/T)^(c m), once when every joint shares k and c
      if (shared_kc && t < T) shape_cached = std::exp(-par(P_K_ETA, 0) * t) * std::pow(1.0 - t / T, par(P_C_ETA, 0) * m);
      for (int j = 0; j < n; ++j) {
        const double eta0 = par(P_ETA0, j), etaT = par(P_ETA_T, j), ke = par(P_K_ETA, j), ce = par(P_C_ETA, j);
        if (t >= T) { eta[j] = etaT; eta_dot[j] = 0.0; }
        else {
          const double gap = 1.0 - t / T;
          const double decay = (eta0 - etaT) * (shared_kc ? shape_cached : std::exp(-ke * t) * std::pow(gap, ce * m));
          eta[j] = etaT + decay; eta_dot[j] = -(ke + ce * m / (T - t)) * decay;
        }
        double x1 = e1[j] / eta[j];
        const double lim1 = 1.0 - margin;
        if (std::fabs(x1) > lim1) { x1 = std::copysign(lim1, x1); hit1 = true; }
        xi1[j] = x1;
        alpha1[j] = (eta_dot[j] - par(P_K_A, j) - par(P_C_A, j) * rho) * x1 + vd[j];
        double x2 = v[j] - alpha1[j];
        const double L2 = par(P_L2, j), lim2 = (1.0 - margin) * L2;
        if (std::fabs(x2) > lim2) { x2 = std::copysign(lim2, x2); hit2 = true; }
        xi2[j] = x2;
        const double room = L2 * L2 - x2 * x2;
        u[j] = -(par(P_K_U, j) + par(P_C_U, j) * rho) * x2 - z3[j] + lr[j] -
               x1 * room / (eta[j] * (1.0 - x1 * x1)) - x2 * room;
      }
      (void)hit1; (void)hit2;
      // ---- torque by compensation mode
      fric_c.setZero();
      if (comp == 2 && ctrl_fric) {
        for (int j = 0; j < n; ++j) {
          const double th = std::tanh(v[j] / vs_c);
          fric_c[j] = par(P_CD, j) * v[j] + (ctrl_coul ? par(P_CF, j) * th : 0.0);
          if (ctrl_coul) mc.armature[j] = arm_c[j] + dt * (par(P_CD, j) + par(P_CF, j) / vs_c * (1.0 - th * th));
        }
        if (ctrl_coul) mc0.armature = mc.armature;
      }
      if (comp == 0) tau = pinocchio::rnea(mc0, dc0, q, zero, u);
      else if (comp == 1) tau = pinocchio::rnea(mc, dc, q, zero, u);
      else tau = pinocchio::rnea(mc, dc, q, v, u) + fric_c;
      u_obs = u;
      if (sat_c) {
        bool over = false;
        for (int j = 0; j < n; ++j) over |= std::fabs(tau[j]) > par(P_LIM_C, j);
        if (over) {  // EffortLimiter.scale
          mu = pinocchio::rnea(mc0, dc0, q, zero, u);
          bias = tau - mu;
          double sc = INFINITY;
          for (int j = 0; j < n; ++j) {
            const double lim = par(P_LIM_C, j);
            double room = INFINITY;
            if (mu[j] > 0) room = (lim - bias[j]) / mu[j]; else if (mu[j] < 0) room = (-lim - bias[j]) / mu[j];
            sc = std::fmin(sc, room);
          }
          sc = std::fmin(sc, 1.0);
          if (sc >= 0.0) { tau = bias + sc * mu; u_obs = sc * u; }
          else {
            // tau clipped per joint, as EffortLimiter.scale does (not the bias: that drops the feedback)
            for (int j = 0; j < n; ++j) tau[j] = std::fmax(-par(P_LIM_C, j), std::fmin(par(P_LIM_C, j), tau[j]));
            if (comp == 0) u_obs = forward_dynamics(mc0, dc0, q, zero, tau);
            else if (comp == 1) u_obs = forward_dynamics(mc, dc, q, zero, tau);
            else { rhs.noalias() = tau - fric_c; u_obs = forward_dynamics(mc, dc, q, v, rhs); }
          }
        }
      }
      J.error(q, z1, phi1);
      alpha_prev = alpha1; u_prev = u_obs; phi_prev = phi1; t_prev = t; have_prev = true;
      // ---- plant: saturation, disturbance, friction, ABA, semi-implicit Euler
      for (int j = 0; j < n; ++j) {
        const double lim = par(P_LIM_P, j);
        taup[j] = sat_p ? std::fmax(-lim, std::fmin(lim, tau[j])) : tau[j];
        sat_row[j] = sat_p && std::fabs(taup[j]) >= lim * (1.0 - 1e-12);
        dist[j] = par(P_DA, j) * std::sin(par(P_DW, j) * t) + par(P_DC, j);
        rhs[j] = taup[j] - dist[j];
        if (plant_fric) {
          const double th = plant_coul ? std::tanh(v[j] / vs_p) : 0.0;
          rhs[j] -= par(P_PD, j) * v[j] + (plant_coul ? par(P_PF, j) * th : 0.0);
          if (plant_coul) mp.armature[j] = arm_p[j] + dt * (par(P_PD, j) + par(P_PF, j) / vs_p * (1.0 - th * th));
        }
      }
      a = forward_dynamics(mp, dp, q, v, rhs);
      // ---- log the sample, or score it
      if (logs) {
        logs->t[k] = t;
        std::memcpy(logs->q + k * nq, q.data(), nq * sizeof(double));
        std::memcpy(logs->v + k * n, v.data(), n * sizeof(double));
        std::memcpy(logs->ddq + k * n, a.data(), n * sizeof(double));
        std::memcpy(logs->ref + (3 * k) * n, qd.data(), n * sizeof(double));
        std::memcpy(logs->ref + (3 * k + 1) * n, vd.data(), n * sizeof(double));
        std::memcpy(logs->ref + (3 * k + 2) * n, ad.data(), n * sizeof(double));
        std::memcpy(logs->tau_cmd + k * n, tau.data(), n * sizeof(double));
        std::memcpy(logs->tau + k * n, taup.data(), n * sizeof(double));
        std::memcpy(logs->dist + k * n, dist.data(), n * sizeof(double));
        std::memcpy(logs->sat + k * n, sat_row, n);
        const Vec* ints[10] = {&e1, &eta, &xi1, &xi2, &alpha1, &u, &u_obs, &z2, &z3, &phi1};
        for (int i = 0; i < 10; ++i) std::memcpy(logs->ints + (10 * k + i) * n, ints[i]->data(), n * sizeof(double));
      } else {
        bool out_of_bound = false, out_of_limits = false;
        for (int j = 0; j < n; ++j) {
          const double ae = std::fabs(e1[j]);
          out_of_bound |= ae >= eta[j];
          const double th = J.cont(j) ? std::atan2(q[qidx[j] + 1], q[qidx[j]]) : q[qidx[j]];
          out_of_limits |= (th < met->lo[j]) || (th > met->hi[j]);
          if (t >= met->T_after) { met->max_e[j] = std::fmax(met->max_e[j], ae); met->sum_e2[j] += e1[j] * e1[j]; }
          met->max_tau[j] = std::fmax(met->max_tau[j], std::fabs(taup[j]));
          met->sat_count[j] += sat_row[j];
        }
        *met->bound += out_of_bound;
        *met->limits += out_of_limits;
        if (t >= met->T_after) *met->n_after += 1;
      }
      // ---- step
      v_next.noalias() = v + dt * a;
      dq.noalias() = dt * v_next;
      pinocchio::integrate(mp, q, dq, q_next);
      if (!(v_next.cwiseAbs().maxCoeff() <= maxv)) {
        std::memcpy(state, q_next.data(), nq * sizeof(double));
        std::memcpy(state + nq, v_next.data(), n * sizeof(double));
        if (met) *met->diverged_at = t + dt;
        return -(k + 1);  // diverged after k + 1 logged samples
      }
      q.swap(q_next); v.swap(v_next);
    }
    std::memcpy(state, q.data(), nq * sizeof(double));
    std::memcpy(state + nq, v.data(), n * sizeof(double));
    return n_steps;
}

extern "C" int ptpin_simulate(const char* ctrl_txt, const char* plant_txt, int n_steps, double dt,
                              const double* s, const double* p, const int* qidx, double* state,
                              double* log_t, double* log_q, double* log_v, double* log_ddq,
                              double* log_ref, double* log_tau_cmd, double* log_tau,
                              unsigned char* log_sat, double* log_dist, double* log_int,
                              char* err, int errlen) {
  try {
    Model mc, mp;
    mc.loadFromString(std::string(ctrl_txt));
    mp.loadFromString(std::string(plant_txt));
    repair_mimics(mc);
    repair_mimics(mp);
    Logs logs{log_t, log_q, log_v, log_ddq, log_ref, log_tau_cmd, log_tau, log_sat, log_dist, log_int};
    return run_one(mc, mp, n_steps, dt, s, p, qidx, state, &logs, nullptr);
  } catch (const std::exception& ex) {
    std::strncpy(err, ex.what(), errlen - 1);
    err[errlen - 1] = 0;
    return -1000000000;
  }
}

// B independent runs, item b with its own per-joint block p + b P_COUNT n and
// state block, scored into the metric arrays (row b); items run in parallel.
extern "C" int ptpin_simulate_batch(const char* ctrl_txt, const char* plant_txt, int batch, int threads,
                                    int n_steps, double dt, const double* s, const double* p,
                                    const int* qidx, double* state, const double* lo, const double* hi,
                                    double T_after, long long* bound, long long* limits, long long* n_after,
                                    double* max_e, double* sum_e2, double* max_tau, double* sat_count,
                                    double* diverged_at, char* err, int errlen) {
  try {
    Model mc, mp;
    mc.loadFromString(std::string(ctrl_txt));
    mp.loadFromString(std::string(plant_txt));
    repair_mimics(mc);
    repair_mimics(mp);
    const int n = mc.nv, nq = mc.nq, stride = nq + 6 * n;
    bool failed = false;
#pragma omp parallel for num_threads(threads) schedule(dynamic, 8)
    for (int b = 0; b < batch; ++b) {
      Metrics met{bound + b, limits + b, n_after + b, max_e + b * n, sum_e2 + b * n, max_tau + b * n,
                  sat_count + b * n, diverged_at + b, lo, hi, T_after};
      try {
        run_one(mc, mp, n_steps, dt, s, p + (long long)b * P_COUNT * n, qidx, state + (long long)b * stride, nullptr, &met);
      } catch (...) {
        failed = true;
      }
    }
    if (failed) throw std::runtime_error("a batch item failed");
    return batch;
  } catch (const std::exception& ex) {
    std::strncpy(err, ex.what(), errlen - 1);
    err[errlen - 1] = 0;
    return -1000000000;
  }
}
