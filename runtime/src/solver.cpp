#include "blockflow/solver.hpp"

#include <boost/numeric/odeint/algebra/default_operations.hpp>
#include <boost/numeric/odeint/algebra/range_algebra.hpp>
#include <boost/numeric/odeint/stepper/euler.hpp>
#include <boost/numeric/odeint/stepper/runge_kutta4_classic.hpp>

#include "blockflow/error.hpp"
#include "diagram_system.hpp"

namespace blockflow {
namespace {

namespace odeint = boost::numeric::odeint;

// GCC's ivdep only drops the overlap checks. Clang's nearest, vectorize(assume_safety), also
// demands vectorisation and is an error where it cannot happen (under sanitizers), so clang keeps
// its checks.
#if defined(__GNUC__) && !defined(__clang__)
#define BLOCKFLOW_NO_LOOP_DEPENDENCY _Pragma("GCC ivdep")
#else
#define BLOCKFLOW_NO_LOOP_DEPENDENCY
#endif

/// odeint's range_algebra with the elementwise loops the fixed-step steppers use (for_each3 for
/// each stage's state, for_each6 for RK4's update) declared free of loop-carried dependencies.
/// Each element is read and written at its own index only, and odeint's operands are either one
/// and the same vector (the in-place update x = x + ...) or distinct ones, never partly
/// overlapping, so the loops vectorise as they are; without the declaration the compiler checks
/// for overlap at run time and takes its scalar fallback when x is both input and output.
struct StateAlgebra : odeint::range_algebra {
  template <class S1, class S2, class S3, class Op>
  static void for_each3(S1& s1, S2& s2, S3& s3, Op op) {
    auto* a = s1.data();
    const auto* b = s2.data();
    const auto* c = s3.data();
    BLOCKFLOW_NO_LOOP_DEPENDENCY
    for (std::size_t i = 0, n = s1.size(); i < n; ++i)
      op(a[i], b[i], c[i]);
  }
  template <class S1, class S2, class S3, class S4, class S5, class S6, class Op>
  static void for_each6(S1& s1, S2& s2, S3& s3, S4& s4, S5& s5, S6& s6, Op op) {
    auto* a = s1.data();
    const auto *b = s2.data(), *c = s3.data(), *d = s4.data(), *e = s5.data(), *f = s6.data();
    BLOCKFLOW_NO_LOOP_DEPENDENCY
    for (std::size_t i = 0, n = s1.size(); i < n; ++i)
      op(a[i], b[i], c[i], d[i], e[i], f[i]);
  }
};

/// The runtime's solvers: each also steps a diagram with its stages inlined.
class RuntimeSolver : public Solver {
 public:
  virtual DiagramStepFunction diagram_step() const = 0;
};

/// Any odeint fixed-step stepper over State.
template <class Stepper, int Order>
class OdeintFixedStep final : public RuntimeSolver {
 public:
  void step(OdeSystem& f, State& x, double t, double dt) override { advance(f, x, t, dt); }
  int order() const override { return Order; }
  DiagramStepFunction diagram_step() const override { return &step_diagram; }

 private:
  /// One step of `f`: any OdeSystem through its virtual call, or the diagram's system, whose
  /// class is final, so that the call is direct and its stage inlines into the stepper.
  template <class System>
  void advance(System& f, State& x, double t, double dt) {
    stepper_.do_step([&f](const State& xs, State& dxdt, double ts) { f(xs, dxdt, ts); }, x, t, dt);
  }
  static void step_diagram(Solver& s, DiagramSystem& f, State& x, double t, double dt) {
    static_cast<OdeintFixedStep&>(s).advance(f, x, t, dt);
  }
  Stepper stepper_;
};

using Euler = OdeintFixedStep<
    odeint::euler<State, double, State, double, StateAlgebra, odeint::default_operations>, 1>;
// The classic RK4 written out: x + dt/2 k1, x + dt/2 k2, x + dt k3. odeint's generic
// runge_kutta4 is the same method through the Butcher tableau, and also sums its zeros (0 k1 in
// the third stage, 0 k1 + 0 k2 in the fourth): about 80 more instructions a step over 8 states.
// (Not bit-identical: it weighs by dt * (1/6) where classic divides, dt / 6; about an ulp.)
using Rk4 = OdeintFixedStep<odeint::runge_kutta4_classic<State, double, State, double, StateAlgebra,
                                                         odeint::default_operations>,
                            4>;

}  // namespace

DiagramStepFunction diagram_step_function(const Solver& solver) {
  if (const auto* own = dynamic_cast<const RuntimeSolver*>(&solver)) return own->diagram_step();
  return [](Solver& s, DiagramSystem& f, State& x, double t, double dt) { s.step(f, x, t, dt); };
}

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
