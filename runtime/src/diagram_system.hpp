// The diagram as the solver's ODE system, and the solver step that calls its stages directly.
// Internal to the runtime: diagram.cpp runs the stages, solver.cpp inlines them into its
// steppers.
#pragma once

#include "blockflow/diagram.hpp"
#include "blockflow/solver.hpp"

namespace blockflow {

inline void Diagram::run_calls(const CallList& list, double t, const double* x, double* dx) {
  const Call* c = list.data();
  const Call* const end = c + list.size();
  // The failing block is named from the call that threw, so the loop stores nothing for it.
  try {
    for (; c != end; c += c->run)
      c->fn(c, t, x, dx, current_);
  } catch (...) {
    if (c->run == 1) current_ = c->node;  // a batch sets `current_` to each of its calls
    throw;
  }
}

/// dx/dt = f(x, t) of the whole diagram: one solver stage, the program that prepare() derived
/// for where the stage is (diagram.cpp explains which).
class DiagramSystem final : public OdeSystem {
 public:
  /// Where a stage is. A solver that knows its method's stages says so (the stage times are fixed
  /// by its tableau, and an explicit method's first stage is at the step's own t and x);
  /// otherwise the stage finds out from t and x.
  enum class At : unsigned char {
    kUnknown,
    kStepStart,  ///< the step's own t and x, just after Diagram::major_step at that t
    kNewTime,    ///< a stage state at a time no earlier stage of the step had
    kSameTime,   ///< a stage state at the time of the stage before it
  };

  explicit DiagramSystem(Diagram& d) : d_(d) {}
  /// One stage, for any Solver: it finds out where it is from t and x.
  [[gnu::always_inline]] void operator()(const State& x, State& dxdt, double t) override {
    stage(At::kUnknown, x, dxdt, t);
  }
  /// One stage `at` a known place. The class is final, so the runtime's solvers, which know they
  /// step a DiagramSystem, call this directly and inline it with `at` a constant: the choice of
  /// program folds away. A solver that names the places calls stages_done() after the last stage
  /// of its step.
  [[gnu::always_inline]] void stage(At at, const State& x, State& dxdt, double t) {
    if (at == At::kUnknown) {
      at = d_.major_fresh_ && &x == &d_.x_ && t == d_.major_t_ ? At::kStepStart
           : d_.fresh_valid_ && t == d_.fresh_t_               ? At::kSameTime
                                                               : At::kNewTime;
      stages_done(t);
    }
    // The first stage is at x_ and reads states there; the others read the stage's states.
    const Diagram::CallList* program = &d_.stage_program_;
    if (at == At::kStepStart) {
      program = &d_.first_program_;
    } else {
      if (at == At::kSameTime) program = &d_.same_t_program_;
      if (x.data() != d_.stage_base_) [[unlikely]]
        d_.rebind_stage_reads(x.data());
    }
    d_.run_calls(*program, t, x.data(), dxdt.data());
  }
  /// What the major step and an unknown stage need to know: a stage has run since the major step,
  /// the last one at `t`.
  [[gnu::always_inline]] void stages_done(double t) {
    d_.major_fresh_ = false;
    d_.fresh_valid_ = true;
    d_.fresh_t_ = t;
  }

 private:
  Diagram& d_;
};

/// One step of `solver` over the diagram's system. For the runtime's own solvers (make_solver)
/// the stages are inlined into the stepper instead of a virtual call each (on the paper's
/// diagram 80 of 1 343 instructions a step), and small diagrams get loops of their size; any
/// other Solver is stepped through Solver::step. The function steps states of `states` values
/// only, with `solver` until the next call for it.
using DiagramStepFunction = void (*)(Solver& solver, DiagramSystem& f, State& x, double t,
                                     double dt);
DiagramStepFunction diagram_step_function(Solver& solver, std::size_t states);

}  // namespace blockflow
