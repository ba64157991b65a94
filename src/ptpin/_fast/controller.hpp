// The interface between the compiled loop (kernel.cpp) and the compiled controllers
// (controllers.cpp): every built-in controller of ptpin.controllers has a C++ twin
// implementing Controller, built by make_controller from one parameter block whose
// layout is defined once, in Python (ptpin/_fast/controller_layouts.py, generated
// into ptpin_layout.hpp by ptpin/_fast/schema.py).
#pragma once

#include <pinocchio/multibody.hpp>

#include <memory>

namespace ptpin {

// What Controller.step(t, q, v, ref) receives (ptpin.controllers.base).
struct Sample {
  double t;          // [s]
  const double* q;   // measured configuration, nq values
  const double* v;   // measured velocity, nv values
  const double* qd;  // reference position (ReferenceSample.q), nv values
  const double* vd;  // reference velocity, nv values
  const double* ad;  // reference acceleration, nv values
};

class Controller {
 public:
  virtual ~Controller() = default;
  // Controller.reset(t, q, v, ref): start at s.t in state (s.q, s.v).
  virtual void reset(const Sample& s) = 0;
  // Controller.step(t, q, v, ref): writes the commanded torque [N·m], nv values.
  virtual void step(const Sample& s, double* tau) = 0;
  // Number of internal signals report() logs (each nv values), in the order of
  // the kind's `internals` tuple in controller_layouts.py.
  virtual int n_internals() const { return 0; }
  // After step(): the internal signals, n_internals() * nv values.
  virtual void internals(double* /*out*/) const {}
  // After step(): internal signal i's nv values where the controller keeps them (valid
  // until the next step), else nullptr (then read it through internals()).
  virtual const double* internal(int /*i*/) const { return nullptr; }
  // Take another parameter block of this kind on the same model (a batch thread reusing
  // one controller for its items); false: not supported, build a new one.
  virtual bool configure(const double* /*params*/) { return false; }
};

// kind: index into controller_layouts.KINDS; params: one block of that kind's layout;
// model: the controller's model (its own copy is taken). Throws std::invalid_argument
// for an unknown kind.
std::unique_ptr<Controller> make_controller(int kind, const pinocchio::Model& model,
                                            const double* params);

}  // namespace ptpin
