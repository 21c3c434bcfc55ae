// The step-size check: each solver's stability function is what one of its steps does to
// x' = lambda x, and the builder refuses exactly the steps at which a block's decaying mode
// would grow, for the eigenvalues that lowpass, transfer_function and the differentiators report.
#include <cmath>
#include <complex>
#include <numbers>
#include <tuple>

#include "support.hpp"

#include "blockflow/differentiator/chain.hpp"
#include "blockflow/linear.hpp"
#include "blockflow/solver.hpp"

namespace blockflow::test {
namespace {

using cplx = std::complex<double>;

/// x' = lambda x for complex lambda = a + bi, as the real system (x0, x1)' = [a -b; b a] (x0, x1).
class Mode final : public OdeSystem {
 public:
  explicit Mode(cplx lambda) : lambda_(lambda) {}
  void operator()(const State& x, State& dxdt, double) override {
    const cplx d = lambda_ * cplx(x[0], x[1]);
    dxdt[0] = d.real();
    dxdt[1] = d.imag();
  }

 private:
  cplx lambda_;
};

TEST(StepStability, TheAmplificationIsWhatOneStepDoes) {
  for (const char* name : {"euler", "rk4"}) {  // the fixed-step ones
    auto solver = make_solver(name);
    for (const cplx lambda : {cplx(-1, 0), cplx(-3, 4), cplx(0.5, -2), cplx(0, 10)})
      for (const double dt : {0.01, 0.1, 0.5}) {
        Mode f(lambda);
        State x = {1, 0};
        solver->step(f, x, 0, dt);
        const auto r = solver->amplification(lambda * dt);
        ASSERT_TRUE(r.has_value()) << name;
        EXPECT_NEAR(std::abs(cplx(x[0], x[1]) - *r), 0, 1e-14) << name << " " << lambda << dt;
      }
  }
}

TEST(StepStability, Rk4AndEulerAreStableUpToTheirKnownBounds) {
  // On the negative real axis: euler |1 + z| <= 1 for z >= -2; rk4 for z >= -2.785293563405282
  // (the real root of |1 + z + z^2/2 + z^3/6 + z^4/24| = 1).
  const auto rk4 = make_solver("rk4"), euler = make_solver("euler");
  for (const auto& [solver, bound] :
       {std::pair{rk4.get(), -2.785293563405282}, std::pair{euler.get(), -2.0}}) {
    EXPECT_NEAR(std::abs(*solver->amplification(bound)), 1.0, 1e-12);
    EXPECT_LT(std::abs(*solver->amplification(bound * 0.999)), 1.0);
    EXPECT_GT(std::abs(*solver->amplification(bound * 1.001)), 1.0);
  }
  // rk4 reaches the imaginary axis up to 2 sqrt 2, where it damps no oscillation.
  EXPECT_NEAR(std::abs(*rk4->amplification(cplx(0, 2 * std::numbers::sqrt2))), 1.0, 1e-12);
}

/// sine -> <block> -> memory_sink, 100 steps of dt.
json through(const json& block, double dt, const std::string& solver = "rk4") {
  return graph({{"t_end", 100 * dt}, {"dt", dt}, {"solver", solver}},
               {{"source", {{"type", "sine"}}},
                {"f", block},
                {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
               {{{"from", "source.y"}, {"to", "f.u"}}, {{"from", "f.y"}, {"to", "rec.u"}}});
}

TEST(StepStability, ALowpassIsRefusedJustBeyondTheBoundAndRunsJustWithinIt) {
  const double tau = 0.01;
  const json lowpass = {{"type", "lowpass"}, {"params", {{"tau", tau}, {"order", 3}}}};
  for (const auto& [solver, bound] :
       {std::pair{"rk4", 2.785293563405282}, std::pair{"euler", 2.0}}) {
    // (Near the bound a chain of lags, a repeated eigenvalue, still swings far before it
    // decays: the check is for growth without end, not for accuracy.)
    auto d = build(through(lowpass, 0.999 * bound * tau, solver));
    EXPECT_EQ(d->run().status, RunStatus::kCompleted);
    expect_error(error_of(through(lowpass, 1.001 * bound * tau, solver)), "/blocks/f",
                 std::string("has a mode of eigenvalue -100 1/s, which ") + solver);
  }
  // The message names the growth, R(-3) = 1 - 3 + 9/2 - 27/6 + 81/24 = 1.375, and a step that
  // would do, 3 digits rounded down.
  expect_error(error_of(through(lowpass, 0.03)), "/blocks/f",
               "makes grow 1.38-fold a step instead of decay: the run would diverge. Take dt <= "
               "0.0278, or slower dynamics");
}

/// The dt that a refusal's message says would do.
double suggested_dt(const GraphError& e) {
  const std::string m = e.message();
  const auto at = m.find("Take dt <= ");
  EXPECT_NE(at, std::string::npos) << m;
  return std::stod(m.substr(at + 11));
}

TEST(StepStability, TheSuggestedStepSuitsEveryModeOfEveryBlock) {
  // A fast real mode (lowpass, -3000) that grows the most at dt = 1e-3, and a lightly damped
  // pair (-1 +- 100i) that needs the smaller step under euler (dt <= 2/10001): the step named
  // is the smaller one, and the graph builds with it.
  const json blocks = {{"source", {{"type", "sine"}}},
                       {"lp", {{"type", "lowpass"}, {"params", {{"tau", 1.0 / 3000}}}}},
                       {"tf",
                        {{"type", "transfer_function"},
                         {"params", {{"numerator", {1}}, {"denominator", {1, 2, 10001}}}}}},
                       {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"a", "b"}}}}}}};
  const json connections = {{{"from", "source.y"}, {"to", "lp.u"}},
                            {{"from", "source.y"}, {"to", "tf.u"}},
                            {{"from", "lp.y"}, {"to", "rec.a"}},
                            {{"from", "tf.y"}, {"to", "rec.b"}}};
  const auto doc = [&](double dt) {
    return graph({{"t_end", 100 * dt}, {"dt", dt}, {"solver", "euler"}}, blocks, connections);
  };
  const GraphError e = error_of(doc(1e-3));
  EXPECT_EQ(e.pointer(), "/blocks/tf") << e.message();
  const double dt = suggested_dt(e);
  EXPECT_LE(dt, 2.0 / 10001);
  EXPECT_GT(dt, 0.99 * 2.0 / 10001);
  EXPECT_NO_THROW(build(doc(dt)));
}

TEST(StepStability, UndampedModesAreTheModelsNotRefused) {
  // (s^2 + 1)(s^2 + 4): poles +-i and +-2i, whose computed real parts are rounding either
  // side of 0; euler grows them, rk4 barely damps them, and neither is refused for it.
  for (const std::string solver : {"euler", "rk4"})
    EXPECT_NO_THROW(
        build(through({{"type", "transfer_function"},
                       {"params", {{"numerator", {1}}, {"denominator", {1, 0, 5, 0, 4}}}}},
                      0.1, solver)))
        << solver;
  // A time constant no double step can follow: -1/tau is not finite.
  expect_error(error_of(through({{"type", "lowpass"}, {"params", {{"tau", 1e-310}}}}, 0.01)),
               "/blocks/f", "eigenvalue is not a finite number (-Inf 1/s)");
}

TEST(StepStability, TransferFunctionsAreCheckedAtTheirPoles) {
  // (s^2 + 2 zeta w s + w^2): poles -zeta w +- i w sqrt(1 - zeta^2); lightly damped, they leave
  // rk4's region (up to about 2.8 i along the axis) once w dt passes it.
  const double w = 100, zeta = 0.01;
  const json tf = {{"type", "transfer_function"},
                   {"params", {{"numerator", {w * w}}, {"denominator", {1, 2 * zeta * w, w * w}}}}};
  EXPECT_NO_THROW(build(through(tf, 0.02)));
  const GraphError e = error_of(through(tf, 0.05));
  EXPECT_EQ(e.pointer(), "/blocks/f");
  EXPECT_THAT(e.message(), testing::ContainsRegex("has a mode of eigenvalue -1 [+-] 100i 1/s"));
  // Poles with Re >= 0 grow whatever the step: not the check's business.
  EXPECT_NO_THROW(build(through(
      {{"type", "transfer_function"}, {"params", {{"numerator", {1}}, {"denominator", {1, -50}}}}},
      0.1)));
}

TEST(StepStability, DifferentiatorsAreCheckedAtTheirLargestGain) {
  // The chain's eigenvalues are R times the roots of s^n + k_1 s^(n-1) + ... + k_n (binomial k:
  // n-fold at -1), at the schedule's largest R.
  differentiator::ChainConfig c{.order = 3, .k = {3, 3, 1}, .R = {.R0 = 50}};
  for (const cplx r : differentiator::chain_eigenvalues(c))
    EXPECT_NEAR(std::abs(r + 50.0), 0, 1e-2);
  c.R = {.R0 = 10, .p = 2, .t_max = 3, .scheduled = true};  // R0 t_max^p = 90
  for (const cplx r : differentiator::chain_eigenvalues(c))
    EXPECT_NEAR(std::abs(r + 90.0), 0, 1e-2);
  // Over the run's span only: a run to t = 2 reaches R0 2^p = 40; one from t = 4 only R0; one
  // that ends at t = 0 has R = 0 throughout.
  for (const auto& [t_first, t_last, R] :
       {std::tuple{0.0, 2.0, 40.0}, std::tuple{4.0, 9.0, 10.0}, std::tuple{0.0, 9.0, 90.0},
        std::tuple{-1.0, 0.0, 0.0}}) {
    c.R.t_first = t_first;
    c.R.t_last = t_last;
    EXPECT_DOUBLE_EQ(c.R.largest(), R) << t_first << " .. " << t_last;
  }
  // Through the plugin: R = 100 t^2 up to t_max = 1 (largest R 100, eigenvalues -100) is
  // refused at dt = 0.03 (z = -3 < -2.785) and built at dt = 0.025.
  const auto diff = [](double dt) {
    return graph({{"t_end", 100 * dt}, {"dt", dt}},
                 {{"source", {{"type", "sine"}}},
                  {"d",
                   {{"type", "high_gain_differentiator"},
                    {"params", {{"order", 2}, {"R", {{"R0", 100}, {"p", 2}, {"t_max", 1}}}}}}},
                  {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
                 {{{"from", "source.y"}, {"to", "d.u"}}, {{"from", "d.x"}, {"to", "rec.u"}}});
  };
  EXPECT_NO_THROW(build(diff(0.025), {}, with_plugins()));
  expect_error(error_of(diff(0.03), with_plugins()), "/blocks/d",
               "has a mode of eigenvalue -100 1/s, which rk4 at dt = 0.03");
  // R = 100 t^2 up to t_max = 2: a run to t = 1 reaches R = 100 and builds at dt = 0.025; a
  // run to t = 2.5 reaches 400 and is refused at that step.
  const auto ramp = [](double t_end) {
    return graph(
        {{"t_end", t_end}, {"dt", 0.025}},
        {{"source", {{"type", "sine"}}},
         {"d",
          {{"type", "two_step_differentiator"},
           {"params",
            {{"order", 2}, {"delta", 0.1}, {"R", {{"R0", 100}, {"p", 2}, {"t_max", 2}}}}}}},
         {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
        {{{"from", "source.y"}, {"to", "d.u"}}, {{"from", "d.stage2"}, {"to", "rec.u"}}});
  };
  EXPECT_NO_THROW(build(ramp(1), {}, with_plugins()));
  expect_error(error_of(ramp(2.5), with_plugins()), "/blocks/d",
               "has a mode of eigenvalue -400 1/s");
}

TEST(PolynomialRoots, CoefficientsNearTheLimitsOfADouble) {
  // s^2 + c: roots +-i sqrt(c), for c from 1e-300 to 1e300 (the companion matrix of the
  // unscaled polynomial overflows at the top).
  for (const double c : {1e-300, 1e-100, 1.0, 1e100, 1e300}) {
    const std::vector<double> k = {0, c};
    for (const cplx r : polynomial_roots(k))
      EXPECT_NEAR(std::abs(r) / std::sqrt(c), 1.0, 1e-12) << c;
  }
}

}  // namespace
}  // namespace blockflow::test
