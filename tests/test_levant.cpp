// levant_differentiator against its mathematics. Sampled at tau, the differentiator of order k
// is homogeneous: scaling tau by s and the errors e_i by s^(k+1-i) maps its error dynamics onto
// themselves, so once converged its errors are mu_i L tau^(k+1-i) (Livne and Levant 2014): on a
// polynomial of degree <= k (exact in finite time in continuous time), halving tau divides the
// error of estimate i by 2^(k+1-i). Both methods are checked for that; the non-recursive gains
// derived from the recursive sequence are the published ones.
#include <cmath>

#include "support.hpp"

namespace blockflow::test {
namespace {

/// The largest |estimate i - p^(i)| over t in [t_from, t_end] for p(t) = 0.5 t^2 - t + 2
/// (order 3, so k = 2 and p''' = 0 <= L).
std::array<double, 3> errors(const std::string& method, double dt, const std::string& solver) {
  json blocks = {{"src", {{"type", "polynomial"}, {"params", {{"coefficients", {0.5, -1, 2}}}}}},
                 {"lv",
                  {{"type", "levant_differentiator"},
                   {"params", {{"order", 3}, {"L", 2.0}, {"method", method}}}}},
                 {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", 12}, {"dt", dt}, {"solver", solver}}, blocks,
                       json::array({{{"from", "src.y"}, {"to", "lv.u"}},
                                    {{"from", "lv.x"}, {"to", "sink.u"}}})),
                 {}, with_plugins());
  d->run();
  const Recording& r = d->recording("sink");
  std::array<double, 3> worst{};
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    if (t < 8) continue;
    const double p[] = {(0.5 * t - 1) * t + 2, t - 1, 1};
    for (std::size_t i = 0; i < 3; ++i)
      worst[i] = std::max(worst[i], std::abs(r.at(row, 1 + i) - p[i]));
  }
  return worst;
}

TEST(Levant, TheDiscreteErrorsScaleAsTauToTheKPlusOneMinusI) {
  // k = 2, L = 2: halving tau divides the errors by 8, 4 and 2 (within 30%: the largest error
  // over a window samples the converged motion, not its exact envelope), and each is a
  // modest multiple mu_i of L tau^(k+1-i).
  const double tau = 0.01;
  const auto a = errors("discrete", tau, "rk4"), b = errors("discrete", tau / 2, "rk4");
  for (std::size_t i = 0; i < 3; ++i) {
    SCOPED_TRACE("estimate " + std::to_string(i));
    const double expected = std::pow(2.0, 3.0 - static_cast<double>(i));
    EXPECT_GT(a[i] / b[i], 0.7 * expected);
    EXPECT_LT(a[i] / b[i], 1.3 * expected);
    EXPECT_LT(a[i], 10 * 2.0 * std::pow(tau, 3.0 - static_cast<double>(i)));
    EXPECT_GT(a[i], 0.0) << "the sign term keeps the estimates moving";
  }
}

TEST(Levant, TheContinuousFormConvergesUnderEitherSolverButLosesTheTaylorTerms) {
  // Integrated by the diagram's solver, the discontinuous right-hand side gives up the solver's
  // order: the errors shrink with dt under Euler and RK4, but explicit Euler lacks the Taylor
  // terms of the proper discretisation (z_0 gains tau z_1 only, not tau^2/2 z_2), and its
  // error in v' is several times the discrete method's at the same step.
  for (const char* solver : {"euler", "rk4"}) {
    SCOPED_TRACE(solver);
    const auto a = errors("continuous", 0.01, solver), b = errors("continuous", 0.005, solver);
    for (std::size_t i = 0; i < 3; ++i)
      EXPECT_LT(b[i], a[i]) << i;
  }
  EXPECT_GT(errors("continuous", 0.01, "euler")[1], 3 * errors("discrete", 0.01, "rk4")[1]);
}

TEST(Levant, BadParametersAreOneLineNamingThem) {
  auto error = [](json params, double dt = 0.01) {
    json blocks = {{"src", {{"type", "sine"}}},
                   {"lv", {{"type", "levant_differentiator"}, {"params", params}}},
                   {"sink", {{"type", "memory_sink"}}}};
    return error_of(graph({{"t_end", 10 * dt}, {"dt", dt}}, blocks,
                          json::array({{{"from", "src.y"}, {"to", "lv.u"}},
                                       {{"from", "lv.x"}, {"to", "sink.u"}}})),
                    with_plugins());
  };
  expect_error(error({{"order", 3}, {"lambda", {1.1, 1.5}}}), "/blocks/lv/params/lambda",
               "must have order = 3 elements");
  expect_error(error({{"order", 2}, {"lambda", {1.1, -1}}}), "/blocks/lv/params/lambda/1",
               "must be > 0, got -1");
  expect_error(error({{"method", "rk4"}}), "/blocks/lv/params/method", "");
  expect_error(error({{"method", "continuous"}, {"period", 0.02}}), "/blocks/lv/params/period",
               "applies to method \"discrete\" only");
  expect_error(error({{"period", 0.015}}), "/blocks/lv/params/period",
               "is not a whole number of steps of dt (0.01)");
  // Gains that overflow a double: the run would be NaN from its first correction.
  expect_error(error({{"order", 8}, {"lambda", std::vector<double>(8, 1e300)}}),
               "/blocks/lv/params/lambda", "overflows a double");
  expect_error(error({{"L", 1.7e308}}), "/blocks/lv/params/L",
               "gives a gain lambda~_0 L^(3/3) that overflows a double");
  expect_error(error({{"L", 1e300}}, 1e10), "/blocks/lv/params/period",
               "overflow a double at period");
}

}  // namespace
}  // namespace blockflow::test
