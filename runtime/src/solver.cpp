#include "blockflow/solver.hpp"

#include <array>
#include <cstddef>
#include <utility>
#include <variant>

#include <boost/numeric/odeint/algebra/default_operations.hpp>
#include <boost/numeric/odeint/algebra/range_algebra.hpp>
#include <boost/numeric/odeint/stepper/euler.hpp>
#include <boost/numeric/odeint/stepper/runge_kutta4_classic.hpp>

#include "blockflow/error.hpp"
#include "evaluation_plan.hpp"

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
///
/// `Size` > 0 fixes the number of states at compile time: the loops become straight-line vector
/// code, with no trip count, remainder or loop control (on the paper's diagram, 8 states, that
/// control was about a tenth of a step's instructions). `Size` = 0 loops over s1.size().
template <std::size_t Size>
struct StateAlgebra : odeint::range_algebra {
  template <class S>
  static std::size_t size(const S& s) {
    if constexpr (Size == 0) {
      return s.size();
    } else {
      return Size;
    }
  }
  template <class S1, class S2, class S3, class Op>
  static void for_each3(S1& s1, S2& s2, S3& s3, Op op) {
    auto* a = s1.data();
    const auto* b = s2.data();
    const auto* c = s3.data();
    BLOCKFLOW_NO_LOOP_DEPENDENCY
    for (std::size_t i = 0, n = size(s1); i < n; ++i)
      op(a[i], b[i], c[i]);
  }
  template <class S1, class S2, class S3, class S4, class S5, class S6, class Op>
  static void for_each6(S1& s1, S2& s2, S3& s3, S4& s4, S5& s5, S6& s6, Op op) {
    auto* a = s1.data();
    const auto *b = s2.data(), *c = s3.data(), *d = s4.data(), *e = s5.data(), *f = s6.data();
    BLOCKFLOW_NO_LOOP_DEPENDENCY
    for (std::size_t i = 0, n = size(s1); i < n; ++i)
      op(a[i], b[i], c[i], d[i], e[i], f[i]);
  }
};

/// Systems of 1 to kFixedSizes states are stepped with the loops' size fixed at compile time.
/// The paper's two-step differentiator has 2 n states: 16 covers it up to n = 8.
constexpr std::size_t kFixedSizes = 16;

/// The runtime's solvers: each also steps a StageSystem with its stages inlined.
class RuntimeSolver : public Solver {
 public:
  /// The step function for a system of `states` states; it steps only that size, until the
  /// next call.
  virtual StageStepFunction system_step(std::size_t states) = 0;
};

/// Any odeint fixed-step stepper over State. `Method` names it: `Method::Stepper<Algebra>` is the
/// stepper type, `Method::order` its order and `Method::stages` where its stages are, in the order
/// the stepper evaluates them.
template <class Method>
class OdeintFixedStep final : public RuntimeSolver {
 public:
  void step(OdeSystem& f, State& x, double t, double dt) override {
    any_size_.do_step([&f](const State& xs, State& dxdt, double ts) { f(xs, dxdt, ts); }, x, t, dt);
  }
  int order() const override { return Method::order; }
  int stages() const override { return static_cast<int>(Method::stages.size()); }
  std::optional<std::complex<double>> amplification(std::complex<double> z) const override {
    return Method::amplification(z);
  }
  StageStepFunction system_step(std::size_t states) override {
    return fixed_size_step(states, std::make_index_sequence<kFixedSizes + 1>{});
  }

 private:
  template <std::size_t Size>
  using Stepper = typename Method::template Stepper<StateAlgebra<Size>>;
  template <std::size_t... I>
  static std::variant<std::monostate, Stepper<I + 1>...> fixed_steppers(std::index_sequence<I...>);
  /// The stepper of size k at index k; none until a run picks one.
  using FixedSteppers = decltype(fixed_steppers(std::make_index_sequence<kFixedSizes>{}));

  template <std::size_t... Size>
  StageStepFunction fixed_size_step(std::size_t states, std::index_sequence<Size...>) {
    StageStepFunction fn = &step_system<0>;
    // Kept from run to run: the plan's stage views point into the stepper's stage state.
    auto pick = [&](auto size) {
      constexpr std::size_t kSize = decltype(size)::value;
      if (fixed_.index() != kSize) fixed_.template emplace<kSize>();
      fn = &step_system<kSize>;
    };
    ((Size > 0 && states == Size ? pick(std::integral_constant<std::size_t, Size>{}) : void()),
     ...);
    return fn;
  }

  /// One step of the StageSystem, whose class is final, so that each stage is a direct call
  /// that inlines into the stepper, told where it is. `n` counts the stages: a local that
  /// nothing else sees, so that after inlining each stage's place is a constant.
  template <class S>
  static void advance(S& stepper, StageSystem& f, State& x, double t, double dt) {
    std::size_t n = 0;
    double last = t;
    // Inlined into every stage, which GCC would not do for all four in a step of unrolled loops.
    auto stage = [&](const State& xs, State& dxdt, double ts) __attribute__((always_inline)) {
      const auto at = n < Method::stages.size() ? Method::stages[n] : StageAt::kUnknown;
      ++n;
      last = ts;
      f.stage(at, xs, dxdt, ts);
    };
    stepper.do_step(stage, x, t, dt);
    f.stages_done(last);
  }
  template <std::size_t Size>
  static void step_system(Solver& s, StageSystem& f, State& x, double t, double dt) {
    auto& self = static_cast<OdeintFixedStep&>(s);
    if constexpr (Size == 0) {
      advance(self.any_size_, f, x, t, dt);
    } else {
      advance(std::get<Size>(self.fixed_), f, x, t, dt);
    }
  }

  Stepper<0> any_size_;
  FixedSteppers fixed_;
};

using At = StageAt;

struct EulerMethod {
  template <class Algebra>
  using Stepper = odeint::euler<State, double, State, double, Algebra, odeint::default_operations>;
  static constexpr int order = 1;
  static constexpr std::array stages = {At::kStepStart};
  static std::complex<double> amplification(std::complex<double> z) { return 1.0 + z; }
};
// The classic RK4 written out: x + dt/2 k1, x + dt/2 k2, x + dt k3. odeint's generic
// runge_kutta4 is the same method through the Butcher tableau, and also sums its zeros (0 k1 in
// the third stage, 0 k1 + 0 k2 in the fourth): about 80 more instructions a step over 8 states.
// (Not bit-identical: it weighs by dt * (1/6) where classic divides, dt / 6; about an ulp.)
struct Rk4Method {
  template <class Algebra>
  using Stepper = odeint::runge_kutta4_classic<State, double, State, double, Algebra,
                                               odeint::default_operations>;
  static constexpr int order = 4;
  /// 1 + z + z^2/2 + z^3/6 + z^4/24, the Taylor polynomial of e^z: on the negative real axis
  /// the step is stable up to z = -2.785.
  static std::complex<double> amplification(std::complex<double> z) {
    return 1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6 + z / 24.0)));
  }
  // At t, t + dt/2, t + dt/2 and t + dt (the same t + dt/2 twice: odeint computes it once).
  static constexpr std::array stages = {At::kStepStart, At::kNewTime, At::kSameTime, At::kNewTime};
};
using Euler = OdeintFixedStep<EulerMethod>;
using Rk4 = OdeintFixedStep<Rk4Method>;

}  // namespace

StageStepFunction stage_step_function(Solver& solver, std::size_t states) {
  if (auto* own = dynamic_cast<RuntimeSolver*>(&solver)) return own->system_step(states);
  return [](Solver& s, StageSystem& f, State& x, double t, double dt) { s.step(f, x, t, dt); };
}

std::vector<std::string> solver_names() {
  return {"bdf", "euler", "rk4", "rk45"};
}

bool is_variable_step(const std::string& name) {
  return name == "rk45" || name == "bdf";
}

std::unique_ptr<Solver> make_solver(const std::string& name) {
  if (name == "euler") return std::make_unique<Euler>();
  if (name == "rk4") return std::make_unique<Rk4>();
  const std::vector<std::string> fixed = {"euler", "rk4"};
  throw Error("unknown fixed-step solver '" + name + "' (known: " + join(fixed) + ")" +
              did_you_mean(name, fixed));
}

}  // namespace blockflow
