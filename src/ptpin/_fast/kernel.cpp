// The closed loop of ptpin.fast: any compiled controller (controllers.cpp, through
// ptpin::make_controller) on ptpin::Plant (plant.cpp), the arithmetic of
// ptpin.simulator.Simulator (zero-order hold at the control period, the log) and of
// ptpin.batch.BatchSimulator (B items in parallel, the streaming scores of
// ptpin.scores.Scorer). The reference and any time-only disturbance are sampled in
// Python into tables the loop reads; a batch's sinusoidal disturbance is given per
// item (layout "item"). The measurement wrappers (ptpin.measurement: Noisy, Delayed)
// are "measure" blocks applied to the state the controller sees, the noise pre-drawn in
// Python. tests/test_fast*.py check both against Python.
#include <pinocchio/algorithm/joint-configuration.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "controller.hpp"
#include "pin_util.hpp"
#include "plant.hpp"
#include "ptpin_layout.hpp"  // generated from ptpin/_fast/*_layouts.py

namespace {

using ptpin::Vec;
namespace L = ptpin::layout;

struct Tables {  // what the loop reads besides the blocks
  const double* ref;   // (n_ctrl, 3, n): q, v, a of the reference at each control instant
  const double* dist;  // (n_steps, n) sampled disturbance, or nullptr
  const double* measure = nullptr;  // (run.measurements, measure size) blocks, outermost first
  const double* noise = nullptr;    // (n_noise, n_ctrl + 1, 2, n): dq, dv of every call
};

// What the controller sees (ptpin.measurement.MeasurementWrapper.measure, the wrappers
// outermost first), at call c = 0 (the reset) and c = k + 1 (control step k): a noise
// stage moves q along row c of its table (pin.integrate) and adds dv; a delay stage
// keeps the last steps + 1 inputs (all the first one at c = 0) and gives the oldest.
class Measurement {
 public:
  Measurement(const pinocchio::Model& model, int count, const Tables& tables, int calls)
      : model_(model), nq_(model.nq), n_(model.nv), calls_(calls), noise_(tables.noise),
        q_(model.nq), v_(model.nv), q1_(model.nq), dq_(model.nv) {
    for (int i = 0; i < count; ++i) {
      L::measure::View M{tables.measure + std::size_t(i) * L::measure::size(n_), n_};
      Stage s{int(M.kind()), int(M.steps()), int(M.noise_index()), {}};
      if (s.kind == ptpin::MEASURE_DELAY) s.ring.resize(std::size_t(s.steps + 1) * (nq_ + n_));
      stages_.push_back(std::move(s));
    }
  }
  bool empty() const { return stages_.empty(); }
  // The state seen at call c from the true (q, v): pointers valid until the next call.
  void measure(int c, const Vec& q, const Vec& v) {
    if (c >= calls_) throw std::out_of_range("measurement call beyond the noise table");
    q_ = q;
    v_ = v;
    for (Stage& s : stages_) {
      if (s.kind == ptpin::MEASURE_NOISE) {
        const double* row = noise_ + (std::size_t(s.noise) * calls_ + c) * 2 * n_;
        dq_ = Eigen::Map<const Vec>(row, n_);
        ptpin::util::algo::integrate(model_, q_, dq_, q1_);
        q_.swap(q1_);
        v_ += Eigen::Map<const Vec>(row + n_, n_);
      } else {
        const std::size_t w = nq_ + n_, slots = s.steps + 1;
        auto put = [&](std::size_t slot) {
          std::memcpy(s.ring.data() + slot * w, q_.data(), nq_ * sizeof(double));
          std::memcpy(s.ring.data() + slot * w + nq_, v_.data(), n_ * sizeof(double));
        };
        if (c == 0) {
          for (std::size_t i = 0; i < slots; ++i) put(i);
        } else {
          put(std::size_t(c) % slots);
        }
        const double* old = s.ring.data() + (std::size_t(c) + 1) % slots * w;
        q_ = Eigen::Map<const Vec>(old, nq_);
        v_ = Eigen::Map<const Vec>(old + nq_, n_);
      }
    }
  }
  const double* q() const { return q_.data(); }
  const double* v() const { return v_.data(); }

 private:
  struct Stage {
    int kind, steps, noise;
    std::vector<double> ring;  // delay: steps + 1 states (q, v), slot c % (steps + 1)
  };
  const pinocchio::Model& model_;
  int nq_, n_, calls_;
  const double* noise_;
  std::vector<Stage> stages_;
  Vec q_, v_, q1_, dq_;
};

struct Log {  // one run's log (ptpin.fast.simulate): `rows` samples
  double *t, *q, *v, *ddq, *ref, *tau_cmd, *tau, *dist, *ints;
  unsigned char *sat, *contact;
  std::size_t rows;
  // Sample `row`: at `time`, the state and q'' at the start of the step, the held reference
  // and torques, the disturbance, the flags; one (rows, width) block per quantity, and
  // per component of the reference (q, v, a) and per internal signal, so that each is
  // one contiguous (rows, n) array on the Python side.
  void append(std::size_t row, double time, const Vec& q_, const Vec& v_, const Vec& a,
              const double* ref_, const Vec& cmd, const Vec& applied, const double* dist_,
              const double* ints_, int n_int, const unsigned char* sat_,
              const unsigned char* contact_) const {
    const int nq = int(q_.size()), n = int(v_.size());
    auto put = [](double* dst, std::size_t at, const double* src, int w) {
      std::memcpy(dst + at * w, src, w * sizeof(double));
    };
    t[row] = time;
    put(q, row, q_.data(), nq); put(v, row, v_.data(), n); put(ddq, row, a.data(), n);
    for (int c = 0; c < 3; ++c) put(ref, c * rows + row, ref_ + c * n, n);
    put(tau_cmd, row, cmd.data(), n); put(tau, row, applied.data(), n);
    put(dist, row, dist_, n);
    for (int i = 0; i < n_int; ++i) put(ints, i * rows + row, ints_ + i * n, n);
    std::memcpy(sat + row * n, sat_, n);
    std::memcpy(contact + row * n, contact_, n);
  }
};

// The disturbance at physics step k: the sampled time-only table (if any) plus the
// item's sinusoid A sin(w t + phi) + c (if any); nullptr when the run has neither.
class Disturbance {
 public:
  Disturbance(const L::run::View& R, const L::item::View& I, const double* table, int n)
      : I_(I), table_(R.dist_table() != 0.0 ? table : nullptr), n_(n), dist_(Vec::Zero(n)) {
    for (int j = 0; j < n; ++j) sinus_ |= I.amplitude(j) != 0.0 || I.offset(j) != 0.0;
  }
  const double* at(int k, double t) {
    if (!table_ && !sinus_) return nullptr;
    const double* row = table_ ? table_ + std::size_t(k) * n_ : nullptr;
    double arg = NAN, sin_arg = 0.0;  // joints sharing w and phi share one sin
    for (int j = 0; j < n_; ++j) {
      double sinus = 0.0;
      if (sinus_) {
        const double a = I_.omega(j) * t + I_.phase(j);
        if (!(a == arg)) sin_arg = std::sin(arg = a);
        sinus = I_.amplitude(j) * sin_arg + I_.offset(j);
      }
      dist_[j] = (row ? row[j] : 0.0) + sinus;
    }
    return dist_.data();
  }
  const double* last() const { return dist_.data(); }  // zeros until a disturbed step

 private:
  L::item::View I_;
  const double* table_;
  int n_;
  bool sinus_ = false;
  Vec dist_;
};

// The reference at control call c (time t [s]): row c of the sampled table, or, for a
// batch Sinusoid with per-item parameters (run.ref_sinusoid), the item's own
// offset + A sin(w t + phi), A w cos(w t + phi), -A w^2 sin(w t + phi) (Sinusoid.sample).
class Reference {
 public:
  Reference(const L::run::View& R, const L::item::View& I, const double* table, int n)
      : I_(I), table_(table), n_(n), sinus_(R.ref_sinusoid() != 0.0), row_(sinus_ ? 3 * n : 0) {}
  const double* at(int c, double t) {
    if (!sinus_) return table_ + std::size_t(c) * 3 * n_;
    for (int j = 0; j < n_; ++j) {
      const double arg = I_.ref_omega(j) * t + I_.ref_phase(j), s = std::sin(arg);
      row_[j] = I_.ref_offset(j) + I_.ref_amplitude(j) * s;
      row_[n_ + j] = I_.ref_v_amp(j) * std::cos(arg);
      row_[2 * n_ + j] = I_.ref_a_amp(j) * s;
    }
    return row_.data();
  }

 private:
  L::item::View I_;
  const double* table_;
  int n_;
  bool sinus_;
  std::vector<double> row_;
};

// The running scores of one item (ptpin.scores.Scorer._one, sample by sample).
class Scorer {
 public:
  Scorer(const L::run::View& run, const L::item::View& item, double* out, int n)
      : R(run), I(item), S{out, n}, n_(n), prev_(n) {}
  void update(int k, double t, const double* e, const double* eta, const double* tau,
              const unsigned char* sat, const unsigned char* contact, const ptpin::Plant& plant,
              const Vec& q, const Vec& v) {
    bool out_bound = false, out_pos = false, out_vel = false, any_contact = false, any_sat = false;
    const bool after = t >= R.T_after();
    for (int j = 0; j < n_; ++j) {
      const double ae = std::fabs(e[j]);
      if (after) { S.max_e(j) = ptpin::util::fmax(S.max_e(j), ae); S.sum_e2(j) += e[j] * e[j]; }
      if (R.has_final_bound() != 0.0 && ae >= I.final_bound(j)) S.out_final(j) = k;
      if (ae >= 1e-3) S.out_mrad(j) = k;
      S.max_tau(j) = ptpin::util::fmax(S.max_tau(j), std::fabs(tau[j]));
      if (k > 0) S.tv(j) += std::fabs(tau[j] - prev_[j]);
      prev_[j] = tau[j];
      S.sat(j) += sat[j];
      any_sat |= sat[j] != 0;
      if (eta) out_bound |= ae >= eta[j];
      const double th = plant.position(q, j);
      out_pos |= th < R.position_lower(j) || th > R.position_upper(j);
      out_vel |= std::fabs(v[j]) > R.velocity_limit(j);
      any_contact |= contact[j] != 0;
    }
    if (after) S.n_after() += 1;
    S.bound() += out_bound;
    S.position() += out_pos;
    S.velocity() += out_vel;
    S.contacts() += any_contact;
    S.sat_any() += any_sat;
  }

 private:
  L::run::View R;
  L::item::View I;
  L::scores::Ref S;
  int n_;
  Vec prev_;
};

struct Run {  // what one closed-loop run reads besides its plant and controller
  const pinocchio::Model* mc;  // the controller's model (the measurement's noise moves q on it)
  const double* run;
  const double* item;
  Tables tables;
};

// The controller's internal signals of its last step: read where it keeps them
// (Controller::internal), else copied, once per step, through Controller::internals.
class Signals {
 public:
  Signals(const ptpin::Controller& c, int n)
      : c_(c), n_(n), count_(c.n_internals()), buf_(std::max(count_, 1) * std::size_t(n), 0.0) {}
  int count() const { return count_; }
  void stepped() { copied_ = false; }
  const double* all() {  // every signal, count() x n values
    if (count_ && !copied_) c_.internals(buf_.data());
    copied_ = true;
    return buf_.data();
  }
  const double* at(int i) {
    const double* p = c_.internal(i);
    return p ? p : all() + std::size_t(i) * n_;
  }

 private:
  const ptpin::Controller& c_;
  int n_, count_;
  bool copied_ = false;
  std::vector<double> buf_;
};

void store(double* state, const Vec& q, const Vec& v) {
  std::memcpy(state, q.data(), q.size() * sizeof(double));
  std::memcpy(state + q.size(), v.data(), v.size() * sizeof(double));
}

// One closed-loop run of `ctrl` on `plant` from the state (q, v) in `state` (left there
// at the end, or at divergence). Logs into `log` or scores into `scores` (either may be
// null; with a log, `scores` only receives the time of a divergence: a logged run is
// scored from its log). Returns the number of logged samples, negated (minus one) when
// it diverged.
int run_one(const Run& in, ptpin::Plant& plant, ptpin::Controller& ctrl, double* state,
            const Log* log, double* scores) {
  L::run::View R{in.run, plant.nv()};
  L::item::View I{in.item, plant.nv()};
  const int n = plant.nv(), nq = plant.nq(), n_steps = int(R.n_steps()), ratio = int(R.ratio());
  const int every = ratio * int(R.log_every());
  const int e_at = int(R.e_internal()), eta_at = int(R.eta_internal());
  const double dt = plant.dt(), maxv = plant.max_velocity();
  std::unique_ptr<Scorer> scorer;
  if (scores && !log) scorer = std::make_unique<Scorer>(R, I, scores, n);
  Vec q = Eigen::Map<Vec>(state, nq), v = Eigen::Map<Vec>(state + nq, n);
  Vec q1(nq), v1(n), a(n), tau_cmd = Vec::Zero(n), tau = Vec::Zero(n), e(n);
  std::vector<unsigned char> sat(n, 0), contact(n, 0);
  Disturbance dist(R, I, in.tables.dist, n);
  Reference reference(R, I, in.tables.ref, n);
  Measurement seen(*in.mc, int(R.measurements()), in.tables, (n_steps + ratio - 1) / ratio + 1);
  Signals ints(ctrl, n);
  const double* ref = reference.at(0, 0.0);
  auto sample = [&](int call, double t) {  // what the controller is given at this call
    if (seen.empty()) return ptpin::Sample{t, q.data(), v.data(), ref, ref + n, ref + 2 * n};
    seen.measure(call, q, v);
    return ptpin::Sample{t, seen.q(), seen.v(), ref, ref + n, ref + 2 * n};
  };
  ctrl.reset(sample(0, 0.0));
  int logged = 0;
  for (int k = 0; k < n_steps; ++k) {
    const double t = double(k) * dt;
    if (k % ratio == 0) {
      ref = reference.at(k / ratio, t);
      ctrl.step(sample(k / ratio + 1, t), tau_cmd.data());
      plant.saturate(tau_cmd.data(), tau.data(), sat.data());
      ints.stepped();
      if (log) ints.all();  // the log keeps every internal, held between control steps
    }
    plant.step(q, v, tau, dist.at(k, t), a, v1, q1, contact.data());
    if (log && k % every == 0)
      log->append(logged++, t, q, v, a, ref, tau_cmd, tau, dist.last(), ints.all(), ints.count(),
                  sat.data(), contact.data());
    if (scorer) {
      const double* ep = e.data();
      if (e_at >= 0) ep = ints.at(e_at); else plant.error(q, ref, e.data());
      const double* eta = eta_at >= 0 ? ints.at(eta_at) : nullptr;
      scorer->update(k, t, ep, eta, tau.data(), sat.data(), contact.data(), plant, q, v);
    }
    if (!(v1.cwiseAbs().maxCoeff() <= maxv)) {  // Simulator / BatchSimulator: diverged
      store(state, q1, v1);
      if (scores) L::scores::Ref{scores, n}.diverged_at() = t + dt;
      return -logged - 1;
    }
    q.swap(q1);
    v.swap(v1);
  }
  store(state, q, v);
  return logged;
}

int fail(const std::exception& ex, char* err, int errlen) {
  std::strncpy(err, ex.what(), errlen - 1);
  err[errlen - 1] = 0;
  return -1000000000;
}

}  // namespace

// One run with its log (ptpin.fast.simulate; `scores` receives only the time of a
// divergence); `measure` and `noise` are the run.measurements measure blocks and their
// noise tables (see Measurement). Returns the logged samples, or -(logged + 1) when it
// diverged, or -1e9 with the message in err.
extern "C" int ptpin_simulate(const char* ctrl_txt, const char* plant_txt, int kind,
                              const double* ctrl, const double* plant, const double* run,
                              const double* item, const double* ref, const double* dist,
                              const double* measure, const double* noise, double* state, double* log_t, double* log_q, double* log_v,
                              double* log_ddq, double* log_ref, double* log_tau_cmd,
                              double* log_tau, double* log_dist, double* log_int,
                              unsigned char* log_sat, unsigned char* log_contact, double* scores,
                              char* err, int errlen) {
  try {
    const auto cached_c = ptpin::cached_model(ctrl_txt), cached_p = ptpin::cached_model(plant_txt);
    const pinocchio::Model &mc = *cached_c, &mp = *cached_p;  // parsed once per text (cached_model)
    L::run::View R{run, mc.nv};
    const std::size_t every = std::size_t(R.ratio() * R.log_every());
    Log log{log_t, log_q, log_v, log_ddq, log_ref, log_tau_cmd, log_tau, log_dist, log_int,
            log_sat, log_contact, (std::size_t(R.n_steps()) + every - 1) / every};
    Run in{&mc, run, item, Tables{ref, dist, measure, noise}};
    ptpin::Plant p(mp, plant);
    std::unique_ptr<ptpin::Controller> c = ptpin::make_controller(kind, mc, ctrl);
    return run_one(in, p, *c, state, &log, scores);
  } catch (const std::exception& ex) {
    return fail(ex, err, errlen);
  }
}

// B runs in parallel (ptpin.fast.simulate_batch): item b reads row b of the controller
// blocks (ctrl_size values each), of the item blocks, of the states (nq + nv), and of
// the reference tables when run.ref_stride is 1 (none with run.ref_sinusoid); writes row
// b of the score blocks.
extern "C" int ptpin_simulate_batch(const char* ctrl_txt, const char* plant_txt, int batch,
                                    int threads, int kind, const double* ctrl, int ctrl_size,
                                    const double* plant, const double* run, const double* items,
                                    const double* ref, const double* dist, double* states,
                                    double* scores, char* err, int errlen) {
  try {
    const auto cached_c = ptpin::cached_model(ctrl_txt), cached_p = ptpin::cached_model(plant_txt);
    const pinocchio::Model &mc = *cached_c, &mp = *cached_p;  // parsed once per text (cached_model)
    const int n = mc.nv, nq = mc.nq;
    L::run::View R{run, n};
    const std::size_t n_ctrl = std::size_t(R.n_steps() + R.ratio() - 1) / std::size_t(R.ratio());
    const std::size_t ref_stride = R.ref_stride() != 0.0 ? n_ctrl * 3 * n : 0;
    std::string first_error;
#pragma omp parallel num_threads(threads)
    {
      // one plant and one controller per thread, reconfigured for each of its items
      std::unique_ptr<ptpin::Plant> p;
      std::unique_ptr<ptpin::Controller> c;
#pragma omp for schedule(dynamic, 4)
      for (int b = 0; b < batch; ++b) {
        try {
          const double* block = ctrl + std::size_t(b) * ctrl_size;
          Run in{&mc, run, items + std::size_t(b) * L::item::size(n),
                 Tables{ref + b * ref_stride, dist}};
          if (!p) p = std::make_unique<ptpin::Plant>(mp, plant);
          if (!c || !c->configure(block)) c = ptpin::make_controller(kind, mc, block);
          run_one(in, *p, *c, states + std::size_t(b) * (nq + n), nullptr,
                  scores + std::size_t(b) * L::scores::size(n));
        } catch (const std::exception& ex) {
#pragma omp critical
          if (first_error.empty()) first_error = "batch item " + std::to_string(b) + ": " + ex.what();
        }
      }
    }
    if (!first_error.empty()) throw std::runtime_error(first_error);
    return batch;
  } catch (const std::exception& ex) {
    return fail(ex, err, errlen);
  }
}
