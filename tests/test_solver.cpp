// Order of accuracy of the fixed-step solvers on a closed loop of several blocks with a known exact
// solution, and the solver named in the simulation block.
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "support.hpp"

#include "blockflow/solver.hpp"

namespace blockflow::test {
namespace {

/// The forced oscillator x'' = -w^2 x + F sin(W t), x(0) = 1, x'(0) = 0, as a diagram:
///   ix (integrator, x) -> g (gain -w^2) -> s.u0;  f (sine F, W) -> s.u1;  s -> iv (x') -> ix.
struct Oscillator {
  double w = 2, W = 1, F = 1, t_end = 4;

  json doc(double dt, const std::string& solver) const {
    const auto steps = static_cast<int>(std::lround(t_end / dt));
    json sim = {{"t_end", t_end}, {"dt", dt}};
    if (!solver.empty()) sim["solver"] = solver;
    return graph(
        sim,
        {{"ix", {{"type", "integrator"}, {"params", {{"x0", {1}}}}}},
         {"iv", {{"type", "integrator"}, {"params", {{"x0", {0}}}}}},
         {"g", {{"type", "gain"}, {"params", {{"k", -w * w}}}}},
         {"f", {{"type", "sine"}, {"params", {{"amplitude", F}, {"omega", W}}}}},
         {"s", {{"type", "sum"}}},
         {"rec",
          {{"type", "memory_sink"}, {"params", {{"inputs", {"x", "v"}}, {"every", steps}}}}}},
        {{{"from", "ix.y"}, {"to", "g.u"}},
         {{"from", "g.y"}, {"to", "s.u0"}},
         {{"from", "f.y"}, {"to", "s.u1"}},
         {{"from", "s.y"}, {"to", "iv.u"}},
         {{"from", "iv.y"}, {"to", "ix.u"}},
         {{"from", "ix.y"}, {"to", "rec.x"}},
         {{"from", "iv.y"}, {"to", "rec.v"}}});
  }

  // x = cos(wt) + B sin(wt) + C sin(Wt), C = F / (w^2 - W^2), B = -C W / w.
  double C() const { return F / (w * w - W * W); }
  double B() const { return -C() * W / w; }
  double x(double t) const {
    return std::cos(w * t) + B() * std::sin(w * t) + C() * std::sin(W * t);
  }
  double v(double t) const {
    return -w * std::sin(w * t) + B() * w * std::cos(w * t) + C() * W * std::cos(W * t);
  }

  /// Error at t_end in the energy norm sqrt(ex^2 + (ev / w)^2).
  double error(double dt, const std::string& solver) const {
    auto d = build(doc(dt, solver));
    d->run();
    const Recording& r = d->recording("rec");
    EXPECT_EQ(r.rows(), 2u);
    const std::size_t last = r.rows() - 1;
    const double t = r.at(last, 0);
    EXPECT_NEAR(t, t_end, 1e-12);
    const double ex = r.at(last, r.column("ix.y")) - x(t);
    const double ev = r.at(last, r.column("iv.y")) - v(t);
    return std::hypot(ex, ev / w);
  }
};

TEST(Solver, ExactSolutionSatisfiesTheOscillator) {
  // The closed form itself, checked by finite differences: x'' + w^2 x = F sin(W t), x(0) = 1,
  // x'(0) = 0.
  const Oscillator o;
  EXPECT_NEAR(o.x(0), 1.0, 1e-15);
  EXPECT_NEAR(o.v(0), 0.0, 1e-15);
  const double h = 1e-4;
  for (double t : {0.3, 1.7, 3.9}) {
    const double xpp = (o.x(t + h) - 2 * o.x(t) + o.x(t - h)) / (h * h);
    EXPECT_NEAR(xpp + o.w * o.w * o.x(t), o.F * std::sin(o.W * t), 1e-5);
    EXPECT_NEAR((o.x(t + h) - o.x(t - h)) / (2 * h), o.v(t), 1e-7);
  }
}

TEST(Solver, Rk4IsFourthOrder) {
  const Oscillator o;
  const std::vector<double> dts = {0.04, 0.02, 0.01};
  std::vector<double> err;
  for (double dt : dts)
    err.push_back(o.error(dt, "rk4"));
  EXPECT_LT(err[0], 1e-4);
  for (std::size_t i = 1; i < err.size(); ++i) {
    const double ratio = err[i - 1] / err[i];
    EXPECT_GE(ratio, 12) << "dt " << dts[i - 1] << " -> " << dts[i] << ": " << err[i - 1] << " -> "
                         << err[i];
    EXPECT_LE(ratio, 20) << "dt " << dts[i - 1] << " -> " << dts[i] << ": " << err[i - 1] << " -> "
                         << err[i];
  }
}

TEST(Solver, EulerIsFirstOrder) {
  const Oscillator o;
  const std::vector<double> dts = {1e-3, 5e-4, 2.5e-4};
  std::vector<double> err;
  for (double dt : dts)
    err.push_back(o.error(dt, "euler"));
  for (std::size_t i = 1; i < err.size(); ++i) {
    const double ratio = err[i - 1] / err[i];
    EXPECT_GE(ratio, 1.8) << err[i - 1] << " -> " << err[i];
    EXPECT_LE(ratio, 2.2) << err[i - 1] << " -> " << err[i];
  }
  // At the same step, rk4 is far more accurate.
  EXPECT_LT(o.error(1e-3, "rk4"), 1e-6 * err[0]);
}

TEST(Solver, NamedInTheSimulationBlock) {
  const Oscillator o;
  EXPECT_EQ(build(o.doc(0.1, "euler"))->solver_name(), "euler");
  EXPECT_EQ(build(o.doc(0.1, "rk4"))->solver_name(), "rk4");
  EXPECT_EQ(build(o.doc(0.1, ""))->solver_name(), "rk4");  // the default
}

/// One step of the unforced oscillator from (1, 0), recorded at t = dt.
std::pair<double, double> one_step(const Oscillator& o, double dt, const std::string& solver) {
  json doc = o.doc(dt, solver);
  doc["simulation"]["t_end"] = dt;
  doc["blocks"]["f"]["params"]["amplitude"] = 0;
  doc["blocks"]["rec"]["params"]["every"] = 1;
  auto d = build(doc);
  d->run();
  const Recording& r = d->recording("rec");
  EXPECT_EQ(r.rows(), 2u);
  return {r.at(1, r.column("ix.y")), r.at(1, r.column("iv.y"))};
}

TEST(Solver, OneEulerStepIsTheEulerFormula) {
  // (x, v) + h (v, -w^2 x) from (1, 0): (1, -w^2 h).
  const Oscillator o;
  const double h = 0.125;
  const auto [x1, v1] = one_step(o, h, "euler");
  EXPECT_DOUBLE_EQ(x1, 1.0);
  EXPECT_DOUBLE_EQ(v1, -o.w * o.w * h);
}

TEST(Solver, OneRk4StepIsTheTaylorPolynomialOfTheFlow) {
  // For a linear system rk4 applies 1 + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24. With
  // A = [[0, 1], [-w^2, 0]], A^2 = -w^2 I: from (1, 0),
  //   x1 = 1 - (wh)^2/2 + (wh)^4/24,  v1 = -w^2 (h - w^2 h^3/6).
  const Oscillator o;
  const double h = 0.125, z = o.w * h;
  const auto [x1, v1] = one_step(o, h, "rk4");
  EXPECT_NEAR(x1, 1 - z * z / 2 + z * z * z * z / 24, 1e-15);
  EXPECT_NEAR(v1, -o.w * o.w * (h - o.w * o.w * h * h * h / 6), 1e-15);
}

// ---- the solver objects on their own -------------------------------------------------------

struct Exponential final : OdeSystem {
  int calls = 0;
  std::vector<double> times;
  void operator()(const State& x, State& dxdt, double t) override {
    ++calls;
    times.push_back(t);
    dxdt[0] = x[0];
  }
};

TEST(Solver, MakeSolverStepsAndOrders) {
  EXPECT_EQ(solver_names(), (std::vector<std::string>{"bdf", "euler", "rk4", "rk45"}));
  EXPECT_TRUE(is_variable_step("rk45"));
  EXPECT_TRUE(is_variable_step("bdf"));
  EXPECT_FALSE(is_variable_step("rk4"));
  auto rk4 = make_solver("rk4");
  auto euler = make_solver("euler");
  EXPECT_EQ(rk4->order(), 4);
  EXPECT_EQ(euler->order(), 1);
  const double h = 0.25;
  {
    Exponential f;
    State x = {1};
    rk4->step(f, x, 2.0, h);
    EXPECT_NEAR(x[0], 1 + h + h * h / 2 + h * h * h / 6 + h * h * h * h / 24, 1e-15);
    EXPECT_EQ(f.calls, 4);
    // Stages at t, t + h/2, t + h/2, t + h.
    EXPECT_EQ(f.times, (std::vector<double>{2.0, 2.125, 2.125, 2.25}));
  }
  {
    Exponential f;
    State x = {1};
    euler->step(f, x, 0.0, h);
    EXPECT_EQ(x[0], 1 + h);
    EXPECT_EQ(f.calls, 1);
  }
}

/// A unit step through n first-order lowpasses (tau each), every output recorded at every step.
std::unique_ptr<Diagram> lowpass_chain(int n, double tau, const std::string& solver) {
  json blocks = {{"u", {{"type", "constant"}, {"params", {{"value", 1}}}}}};
  json connections = json::array();
  json inputs = json::array();
  std::string from = "u.y";
  for (int i = 0; i < n; ++i) {
    const std::string id = "l" + std::to_string(i);
    blocks[id] = {{"type", "lowpass"}, {"params", {{"tau", tau}}}};
    connections.push_back({{"from", from}, {"to", id + ".u"}});
    connections.push_back({{"from", id + ".y"}, {"to", "rec." + id}});
    inputs.push_back(id);
    from = id + ".y";
  }
  blocks["rec"] = {{"type", "memory_sink"}, {"params", {{"inputs", inputs}}}};
  return build(graph({{"t_end", 1}, {"dt", 1e-3}, {"solver", solver}}, blocks, connections));
}

TEST(Solver, EveryNumberOfStatesStepsAlike) {
  // The runtime's solvers step diagrams of up to 16 states with loops of that size fixed at
  // compile time, larger ones with loops over the size. Lowpass k of the chain is the lowpass of
  // order k + 1: y_k(t) = 1 - e^(-t/tau) sum_{j <= k} (t/tau)^j / j!, whatever comes after it,
  // so every size has a closed form, and the first lowpasses of a chain of any length are the same
  // numbers, bit for bit, as those of a longer chain stepped by the other loops.
  const double tau = 0.25;
  for (const std::string solver : {"rk4", "euler"}) {
    const int longest = 24;
    auto reference = lowpass_chain(longest, tau, solver);
    reference->run();
    const Recording& ref = reference->recording("rec");
    for (int n = 1; n < longest; ++n) {
      auto d = lowpass_chain(n, tau, solver);
      d->run();
      const Recording& r = d->recording("rec");
      ASSERT_EQ(r.rows(), ref.rows());
      for (std::size_t row = 0; row < r.rows(); row += 97) {
        const double s = r.at(row, 0) / tau;
        double term = 1, sum = 0;
        for (int k = 0; k < n; ++k) {
          sum += term;
          term *= s / (k + 1);
          const std::size_t col = static_cast<std::size_t>(k) + 1;
          ASSERT_EQ(r.at(row, col), ref.at(row, col))
              << solver << ", " << n << " states, lowpass " << k << ", row " << row;
          EXPECT_NEAR(r.at(row, col), 1 - std::exp(-s) * sum, solver == "rk4" ? 1e-11 : 2e-3)
              << solver << ", " << n << " states, lowpass " << k << ", t = " << r.at(row, 0);
        }
      }
    }
  }
}

TEST(Solver, UnknownNameSuggests) {
  try {
    make_solver("eular");
    ADD_FAILURE() << "expected an Error";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "unknown fixed-step solver 'eular' (known: euler, rk4) (did you mean 'euler'?)");
  }
}

}  // namespace
}  // namespace blockflow::test
