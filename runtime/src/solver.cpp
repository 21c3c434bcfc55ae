#include "blockflow/solver.hpp"

#include <boost/numeric/odeint/stepper/euler.hpp>
#include <boost/numeric/odeint/stepper/runge_kutta4_classic.hpp>

#include "blockflow/error.hpp"

namespace blockflow {
namespace {

namespace odeint = boost::numeric::odeint;

/// Any odeint fixed-step stepper over State.
template <class Stepper, int Order>
class OdeintFixedStep final : public Solver {
 public:
  void step(OdeSystem& f, State& x, double t, double dt) override {
    stepper_.do_step([&f](const State& xs, State& dxdt, double ts) { f(xs, dxdt, ts); }, x, t, dt);
  }
  int order() const override { return Order; }

 private:
  Stepper stepper_;
};

using Euler = OdeintFixedStep<odeint::euler<State>, 1>;
// The classic RK4 written out: x + dt/2 k1, x + dt/2 k2, x + dt k3. odeint's generic
// runge_kutta4 reaches the same through the Butcher tableau and also sums its zeros (0 k1 in the
// third stage, 0 k1 + 0 k2 in the fourth): about 80 more instructions a step over 8 states.
using Rk4 = OdeintFixedStep<odeint::runge_kutta4_classic<State>, 4>;

}  // namespace

std::vector<std::string> solver_names() {
  return {"euler", "rk4"};
}

std::unique_ptr<Solver> make_solver(const std::string& name) {
  if (name == "euler") return std::make_unique<Euler>();
  if (name == "rk4") return std::make_unique<Rk4>();
  throw Error("unknown solver '" + name + "' (known: " + join(solver_names()) + ")" +
              did_you_mean(name, solver_names()));
}

}  // namespace blockflow
