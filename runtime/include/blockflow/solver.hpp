// The seam between a diagram and its integrator. The solver sees the diagram as one system
// f(x, dxdt, t) over the diagram's contiguous state vector, the signature Boost.Odeint steppers
// take, so any odeint stepper (and later error-controlled, dense-output or implicit ones) plugs in
// here without changing a block.
#pragma once

#include <complex>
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
  /// The method's stability function: what one step multiplies the solution of x' = lambda x by,
  /// at z = lambda dt (1 + z for euler); nullopt when not known, which skips the step-size check.
  virtual std::optional<std::complex<double>> amplification(std::complex<double> /*z*/) const {
    return std::nullopt;
  }
};

/// "euler" or "rk4". @throws Error for an unknown name.
std::unique_ptr<Solver> make_solver(const std::string& name);
std::vector<std::string> solver_names();

}  // namespace blockflow
