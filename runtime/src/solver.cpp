#include "blockflow/solver.hpp"

#include <boost/numeric/odeint/stepper/euler.hpp>
#include <boost/numeric/odeint/stepper/runge_kutta4.hpp>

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
using Rk4 = OdeintFixedStep<odeint::runge_kutta4<State>, 4>;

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
