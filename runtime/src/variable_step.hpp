// Variable-step solvers over the evaluation plan: each step is chosen by an error estimate, ends
// where the run needs it to (a sample hit, t_end), and leaves a dense output for the times
// inside it. Diagram::run drives them (diagram.cpp); the fixed-step solvers are solver.cpp's.
//
//   rk45  Dormand-Prince 5(4), written over StageSystem rather than through odeint's
//         controlled dense-output stepper, because the plan needs to know where each stage is:
//         the first is the major step's own (t, x), the seventh repeats the sixth's time (only
//         what depends on x is evaluated again), the first of a step is the last of the one
//         before when the major step between them changed nothing (FSAL), a step must land on a
//         sample hit exactly, and a rejected step keeps its first stage. Shampine's fourth-order
//         continuous extension gives x between steps at no further evaluation.
//   bdf   CVODE's variable-order BDF (SUNDIALS), Newton iteration with a dense direct solver and
//         a Jacobian by finite differences of the plan's stages (cvode.cpp).
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "blockflow/solver.hpp"
#include "evaluation_plan.hpp"

namespace blockflow {

/// A step that the solver could not take within its tolerance.
struct StepFailure {
  double t = 0;           ///< where the solver was
  std::size_t state = 0;  ///< the state of the largest weighted error (the diagram's index)
  std::string what;       ///< why, e.g. "the step fell below 1e-14 s"
};

class VariableStepSolver {
 public:
  struct Options {
    double rtol = 1e-6, atol = 1e-9;
    double max_step = HUGE_VAL;
    double first_step = 0;  ///< 0: the solver's own choice
    /// Per state: what its tolerance is multiplied by (Block::state_weight), and the least
    /// tolerance it may have, kRoundingFloor times its scale (Block::state_scale).
    std::vector<double> weights, floors;
  };
  virtual ~VariableStepSolver() = default;
  /// A new run from (t0, x), just after the major step at t0.
  virtual void start(StageSystem& f, State& x, double t0) = 0;
  /// One accepted step from t (the last step's end, whose major step has run) towards t_limit,
  /// which it never passes and lands on exactly when it reaches it; x becomes the state at the
  /// time returned. `changed`: the major step at t changed what a stage there computes
  /// (EvaluationPlan::major_changed). @throws StepFailure.
  virtual double step(StageSystem& f, State& x, double t, double t_limit, bool changed) = 0;
  /// The major step after the last step changed the diagram discontinuously (a hit of an
  /// update that is not a mere sample): a multistep method restarts from there.
  virtual void discontinuity() {}
  /// x(t) for t in the last step, from its dense output; `x` has num_states() values.
  virtual void dense(double t, double* x) const = 0;
  /// Adds steps, rejections, evaluations and the achieved error norm to `r`.
  virtual void report(SolverReport& r) const = 0;
  /// The state with the largest error of the worst step (for the report).
  virtual std::size_t worst_state() const = 0;
};

/// "rk45" or "bdf" for a system of `n` states. @throws Error for another name.
std::unique_ptr<VariableStepSolver> make_variable_step_solver(
    const std::string& name, std::size_t n, const VariableStepSolver::Options& options);

/// The tolerance of state i, of size `size`, in both solvers' error control:
/// max(weight_i (atol + rtol size), floor_i).
inline double error_weight(const VariableStepSolver::Options& o, std::size_t i, double size) {
  return std::max(o.weights[i] * (o.atol + o.rtol * size), o.floors[i]);
}

/// The weighted RMS norm of rk45's error control: sqrt(mean((e_i / w_i)^2)), w_i the
/// error_weight of max(|x_i|, |y_i|); `worst` gets the largest term's index.
double error_norm(const double* e, const double* x, const double* y,
                  const VariableStepSolver::Options& o, std::size_t n, std::size_t& worst);

}  // namespace blockflow
