// The seam between a diagram and its integrator. The solver sees the diagram as one system
// f(x, dxdt, t) over the diagram's contiguous state vector, the signature Boost.Odeint steppers
// take, so any odeint stepper (and later error-controlled, dense-output or implicit ones) plugs in
// here without changing a block.
#pragma once

#include <cmath>
#include <complex>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace blockflow {

using State = std::vector<double>;

/// dx/dt = f(x, t) of a whole diagram; each call re-evaluates every block's outputs at t.
class OdeSystem {
 public:
  virtual ~OdeSystem() = default;
  virtual void operator()(const State& x, State& dxdt, double t) = 0;
};

class Solver {
 public:
  virtual ~Solver() = default;
  /// Advances x from t to t + dt. Allocates nothing after the first call at a given size.
  virtual void step(OdeSystem& f, State& x, double t, double dt) = 0;
  /// Convergence order of the method (1 for euler, 4 for rk4).
  virtual int order() const = 0;
  /// Derivative evaluations a step makes (1 for euler, 4 for rk4).
  virtual int stages() const = 0;
  /// The method's stability function: what one step multiplies the solution of x' = lambda x by,
  /// at z = lambda dt (1 + z for euler); nullopt when not known, which skips the step-size check.
  virtual std::optional<std::complex<double>> amplification(std::complex<double> /*z*/) const {
    return std::nullopt;
  }
};

/// A fixed-step solver, "euler" or "rk4". @throws Error for another name.
std::unique_ptr<Solver> make_solver(const std::string& name);
/// Every solver a graph may name: the fixed-step ones and the variable-step ones.
std::vector<std::string> solver_names();
/// Whether `name` is a variable-step solver ("rk45", "bdf").
bool is_variable_step(const std::string& name);

/// The graph's "simulation" choice of solver and its tolerances.
struct SolverSettings {
  std::string name = "rk4";
  double rtol = 1e-6;          ///< variable step: relative tolerance of every state
  double atol = 1e-9;          ///< ... absolute tolerance, in units of each state's scale
  double max_step = HUGE_VAL;  ///< variable step: the longest step, s
};

/// What the run's solver did and how accurate it says the run is (RunSummary::accuracy).
///
/// Error-controlled solvers (rk45, bdf) report the achieved tolerance: the largest weighted
/// error norm of an accepted step (1 = exactly the tolerance; each state weighed by
/// atol scale + rtol |x|). Fixed-step solvers report an estimate of the global error of each
/// state relative to its scale, from step doubling (docs/graph-format.md, "Choosing a solver").
struct SolverReport {
  std::string solver;
  bool variable_step = false;
  std::int64_t steps = 0;        ///< accepted steps
  std::int64_t rejected = 0;     ///< steps tried and refused by the error control
  std::int64_t evaluations = 0;  ///< derivative evaluations of the whole diagram
  std::int64_t jacobians = 0;    ///< Jacobian evaluations (bdf)
  double rtol = 0, atol = 0;     ///< variable step: as asked
  /// Variable step: the largest error norm of an accepted step (<= 1 within tolerance). Fixed
  /// step: the largest estimated global error of a state relative to its scale.
  double error_estimate = 0;
  std::string worst_block;      ///< the block of the state of error_estimate ("" when none)
  std::size_t worst_state = 0;  ///< ... and the state's index in its block
  /// Fixed step: a step that would bring the worst estimate under the warning threshold, when
  /// it is over (0 otherwise).
  double suggested_dt = 0;
};

/// Fixed-step runs whose estimated error (SolverReport::error_estimate) passes this warn.
inline constexpr double kAccuracyWarning = 1e-3;

}  // namespace blockflow
