// The diagram as the solver's ODE system, and the solver step that calls its stages directly.
// Internal to the runtime: diagram.cpp runs the stages, solver.cpp inlines them into its
// steppers.
#pragma once

#include "blockflow/diagram.hpp"
#include "blockflow/solver.hpp"

namespace blockflow {

inline void Diagram::run_calls(const CallList& list, double t, const double* x, double* dx) {
  const Call* const end = list.data() + list.size();
  for (const Call* c = list.data(); c != end; c += c->run) {
    current_ = c->node;
    c->fn(c, t, x, dx, current_);
  }
}

/// dx/dt = f(x, t) of the whole diagram: one solver stage, the program that prepare() derived
/// for where the stage is (diagram.cpp explains which).
class DiagramSystem final : public OdeSystem {
 public:
  explicit DiagramSystem(Diagram& d) : d_(d) {}
  /// One stage. The class is final, so a caller that knows it is a DiagramSystem (the runtime's
  /// solvers) calls this directly and inlines it.
  [[gnu::always_inline]] void operator()(const State& x, State& dxdt, double t) override {
    // The first stage is at x_ and reads states there; the others read the stage's states.
    const Diagram::CallList* program = &d_.stage_program_;
    if (d_.major_fresh_ && &x == &d_.x_ && t == d_.major_t_) {
      program = &d_.first_program_;
    } else {
      if (d_.fresh_valid_ && t == d_.fresh_t_) program = &d_.same_t_program_;
      if (x.data() != d_.stage_base_) [[unlikely]]
        d_.rebind_stage_reads(x.data());
    }
    d_.major_fresh_ = false;
    d_.fresh_valid_ = true;
    d_.fresh_t_ = t;
    d_.run_calls(*program, t, x.data(), dxdt.data());
  }

 private:
  Diagram& d_;
};

/// One step of `solver` over the diagram's system. For the runtime's own solvers (make_solver)
/// the stages are inlined into the stepper instead of a virtual call each (on the paper's
/// diagram 80 of 1 343 instructions a step); any other Solver is stepped through Solver::step.
using DiagramStepFunction = void (*)(Solver& solver, DiagramSystem& f, State& x, double t,
                                     double dt);
DiagramStepFunction diagram_step_function(const Solver& solver);

}  // namespace blockflow
