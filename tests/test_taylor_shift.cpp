// taylor_shift against its mathematics: the shift exp(Delta A) is exact on polynomials of degree
// < n, and the two-step differentiator's stage 2 is the shift of its stage 1 along a whole run
// (the gain schedule included), so high_gain_differentiator -> taylor_shift reproduces it.
#include <algorithm>
#include <cmath>

#include "blockflow/differentiator/chain.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

json schedule() {
  return {{"R0", 40}, {"p", 3}, {"t_max", 1}};
}

TEST(TaylorShift, AfterTheHighGainDifferentiatorIsTheTwoStepStageTwo) {
  // x_{.,2}(t) = exp(Delta A) x_{.,1}(t) is an invariant of the two-step differentiator's
  // linear dynamics (g(Delta) = exp(Delta A) g(0), and exp(Delta A) commutes with the chain), and
  // RK4 keeps linear invariants: the two agree to rounding at every step, from the start.
  for (const int n : {2, 3, 4, 6})
    for (const double delta : {0.1, 0.5}) {
      SCOPED_TRACE("order " + std::to_string(n) + ", delta " + std::to_string(delta));
      const json chain = {{"order", n}, {"R", schedule()}};
      json two_step = chain;
      two_step["delta"] = delta;
      json blocks = {
          {"src",
           {{"type", "sum_of_sines"},
            {"params", {{"amplitudes", {1, 0.3}}, {"omegas", {1.1, 2.9}}, {"phases", {0, 1}}}}}},
          {"delay", {{"type", "transport_delay"}, {"params", {{"delay", delta}}}}},
          {"hg", {{"type", "high_gain_differentiator"}, {"params", chain}}},
          {"shift", {{"type", "taylor_shift"}, {"params", {{"delta", delta}}}}},
          {"ts", {{"type", "two_step_differentiator"}, {"params", two_step}}},
          {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"shifted", "stage2"}}}}}}};
      auto d = build(graph({{"t_end", 4}, {"dt", 1e-3}}, blocks,
                           json::array({{{"from", "src.y"}, {"to", "delay.u"}},
                                        {{"from", "delay.y"}, {"to", "hg.u"}},
                                        {{"from", "delay.y"}, {"to", "ts.u"}},
                                        {{"from", "hg.x"}, {"to", "shift.u"}},
                                        {{"from", "shift.y"}, {"to", "sink.shifted"}},
                                        {{"from", "ts.stage2"}, {"to", "sink.stage2"}}})),
                     {}, with_plugins());
      d->run();
      const Recording& r = d->recording("sink");
      const auto w = static_cast<std::size_t>(n);
      double largest = 0;
      for (std::size_t row = 0; row < r.rows(); ++row)
        for (std::size_t i = 0; i < w; ++i) {
          const double a = r.at(row, 1 + i), b = r.at(row, 1 + w + i);
          largest = std::max(largest, std::abs(a - b) / (1 + std::abs(b)));
        }
      EXPECT_LT(largest, 1e-9);
    }
}

TEST(TaylorShift, CarriesAPolynomialsDerivativesForwardExactly) {
  // v = the cubic p(t); its exact derivatives delayed by Delta (the cubic interpolation of
  // transport_delay is exact on a cubic), shifted by Delta: p, p', p'', p''' at t, to rounding,
  // once t >= Delta. And -Delta takes them back.
  const std::vector<double> c = {0.5, -1, 2, 3};  // 0.5 t^3 - t^2 + 2 t + 3
  for (const double delta : {0.25, 0.7}) {
    SCOPED_TRACE(delta);
    json blocks = {
        {"src", {{"type", "polynomial"}, {"params", {{"coefficients", c}, {"derivatives", 3}}}}},
        {"all", {{"type", "mux"}, {"params", {{"inputs", 2}}}}},
        {"delay", {{"type", "transport_delay"}, {"params", {{"delay", delta}}}}},
        {"shift", {{"type", "taylor_shift"}, {"params", {{"delta", delta}}}}},
        {"back", {{"type", "taylor_shift"}, {"params", {{"delta", -delta}}}}},
        {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"y", "back"}}}}}}};
    auto d = build(graph({{"t_end", 2}, {"dt", 0.01}}, blocks,
                         json::array({{{"from", "src.y"}, {"to", "all.u0"}},
                                      {{"from", "src.dy"}, {"to", "all.u1"}},
                                      {{"from", "all.y"}, {"to", "delay.u"}},
                                      {{"from", "delay.y"}, {"to", "shift.u"}},
                                      {{"from", "shift.y"}, {"to", "back.u"}},
                                      {{"from", "shift.y"}, {"to", "sink.y"}},
                                      {{"from", "back.y"}, {"to", "sink.back"}}})),
                   {}, with_plugins());
    d->run();
    const Recording& r = d->recording("sink");
    std::size_t checked = 0;
    for (std::size_t row = 0; row < r.rows(); ++row) {
      const double t = r.at(row, 0);
      if (t < delta + 0.05) continue;  // the delay's initial output, then its first samples
      const double p[] = {((c[0] * t + c[1]) * t + c[2]) * t + c[3],
                          (3 * c[0] * t + 2 * c[1]) * t + c[2], 6 * c[0] * t + 2 * c[1], 6 * c[0]};
      for (std::size_t i = 0; i < 4; ++i) {
        EXPECT_NEAR(r.at(row, 1 + i), p[i], 1e-10 * (1 + std::abs(p[i]))) << "t " << t;
        const double s = t - delta;
        const double q[] = {((c[0] * s + c[1]) * s + c[2]) * s + c[3],
                            (3 * c[0] * s + 2 * c[1]) * s + c[2], 6 * c[0] * s + 2 * c[1],
                            6 * c[0]};
        EXPECT_NEAR(r.at(row, 5 + i), q[i], 1e-10 * (1 + std::abs(q[i]))) << "t " << t;
      }
      ++checked;
    }
    EXPECT_GT(checked, 100u);
  }
}

TEST(TaylorShift, AfterTheHighGainDifferentiatorGivesThePresentOfADelayedPolynomial) {
  // The high-gain loop is of type n: on p(t - Delta) of degree < n its error vanishes after the
  // transient, and the shift by Delta of p's derivatives at t - Delta is p's at t, exactly.
  const double delta = 0.4, c0 = 0.25, c1 = -1, c2 = 0.5;
  json blocks = {
      {"src", {{"type", "polynomial"}, {"params", {{"coefficients", {c0, c1, c2}}}}}},
      {"delay", {{"type", "transport_delay"}, {"params", {{"delay", delta}}}}},
      {"hg", {{"type", "high_gain_differentiator"}, {"params", {{"order", 3}, {"R", 20}}}}},
      {"shift", {{"type", "taylor_shift"}, {"params", {{"delta", delta}}}}},
      {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", 6}, {"dt", 1e-3}}, blocks,
                       json::array({{{"from", "src.y"}, {"to", "delay.u"}},
                                    {{"from", "delay.y"}, {"to", "hg.u"}},
                                    {{"from", "hg.x"}, {"to", "shift.u"}},
                                    {{"from", "shift.y"}, {"to", "sink.u"}}})),
                 {}, with_plugins());
  d->run();
  const Recording& r = d->recording("sink");
  std::size_t checked = 0;
  for (std::size_t row = 0; row < r.rows(); row += 10) {
    const double t = r.at(row, 0);
    if (t < 4) continue;  // the transient: e^{-R t} modes of R = 20 from t = delta
    const double p[] = {(c0 * t + c1) * t + c2, 2 * c0 * t + c1, 2 * c0};
    // (To RK4's own error on the forced loop: its order-5 elementary differentials do not vanish
    // on a polynomial solution, which leaves a bias of about (R dt)^4 |p'| ~ 1e-9 in v''.)
    for (std::size_t i = 0; i < 3; ++i)
      EXPECT_NEAR(r.at(row, 1 + i), p[i], 1e-8) << "t " << t;
    ++checked;
  }
  EXPECT_GT(checked, 100u);
}

TEST(TaylorShift, TheShiftIsTheMatrixExponentialOfTheChain) {
  // exp(D A) for the nilpotent shift A: the finite Taylor series, so shifting by a then b is
  // shifting by a + b (to rounding), and the coefficients are D^m / m!.
  const std::size_t n = 6;
  const std::vector<double> u = {1.5, -2, 0.25, 3, -1, 0.5};
  std::vector<double> ab(n), once(n), mid(n);
  const auto a = differentiator::taylor_coefficients(0.3, n);
  const auto b = differentiator::taylor_coefficients(0.45, n);
  const auto sum = differentiator::taylor_coefficients(0.75, n);
  for (std::size_t m = 0; m < n; ++m)
    EXPECT_NEAR(sum[m], std::pow(0.75, static_cast<double>(m)) / std::tgamma(m + 1.0), 1e-16);
  differentiator::taylor_shift(a.data(), u.data(), mid.data(), n);
  differentiator::taylor_shift(b.data(), mid.data(), ab.data(), n);
  differentiator::taylor_shift(sum.data(), u.data(), once.data(), n);
  for (std::size_t i = 0; i < n; ++i)
    EXPECT_NEAR(ab[i], once[i], 1e-14 * (1 + std::abs(once[i])));
  EXPECT_EQ(once[n - 1], u[n - 1]) << "the highest derivative is constant under the shift";
}

TEST(TaylorShift, TakesItsShiftFromTheGroupDelaysOfFilters) {
  // delta = the lowpass chain's group delay, m tau = 3 x 0.05: reported in the run's summary.
  json blocks = {
      {"src", {{"type", "sine"}, {"params", {{"derivatives", 1}}}}},
      {"both", {{"type", "mux"}, {"params", {{"inputs", 2}}}}},
      {"lp", {{"type", "lowpass"}, {"params", {{"tau", 0.05}, {"order", 3}}}}},
      {"shift", {{"type", "taylor_shift"}, {"params", {{"delta", {{"group_delay_of", "lp"}}}}}}},
      {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", 0.1}, {"dt", 0.01}}, blocks,
                       json::array({{{"from", "src.y"}, {"to", "both.u0"}},
                                    {{"from", "src.dy"}, {"to", "both.u1"}},
                                    {{"from", "both.y"}, {"to", "lp.u"}},
                                    {{"from", "lp.y"}, {"to", "shift.u"}},
                                    {{"from", "shift.y"}, {"to", "sink.u"}}})),
                 {}, with_plugins());
  const RunSummary s = d->run();
  const auto report = std::find_if(s.reports.begin(), s.reports.end(),
                                   [](const auto& r) { return r.first == "shift"; });
  ASSERT_NE(report, s.reports.end());
  EXPECT_NEAR(report->second["delta"].get<double>(), 0.15, 1e-15);
}

TEST(TaylorShift, TheLeaderboardsTwoStepScoresAreTheShiftedHighGains) {
  // graphs/estimators/leaderboard_*.json: with the same R, the two-step differentiator's stage 2
  // and high-gain -> taylor_shift score the same against the present truth (the oracle above),
  // for each signal, with noise.
  for (const char* signal : {"sine", "chirp", "sum_of_sines"}) {
    SCOPED_TRACE(signal);
    GraphSpec g = load_graph(source_dir() / "graphs/estimators" /
                             ("leaderboard_" + std::string(signal) + ".json"));
    const TempDir out;
    BuildOptions opts;
    opts.output_dir = out.path();
    const RunSummary s = Diagram::build(g, with_plugins(), opts)->run();
    auto report = [&](const std::string& id) {
      const auto it = std::find_if(s.reports.begin(), s.reports.end(),
                                   [&](const auto& r) { return r.first == id; });
      EXPECT_NE(it, s.reports.end()) << id;
      return it->second["elements"];
    };
    const json hg = report("m_hg"), ts = report("m_ts");
    ASSERT_EQ(hg.size(), 4u);
    for (std::size_t i = 0; i < 4; ++i)
      EXPECT_NEAR(ts[i]["rmse"].get<double>(), hg[i]["rmse"].get<double>(),
                  1e-9 * (1 + hg[i]["rmse"].get<double>()));
  }
}

TEST(TaylorShift, BadParametersAreOneLineNamingThem) {
  auto error = [](json delta, json src = {{"type", "sine"}}) {
    json blocks = {{"src", src},
                   {"shift", {{"type", "taylor_shift"}, {"params", {{"delta", delta}}}}},
                   {"sink", {{"type", "memory_sink"}}}};
    return error_of(graph({{"t_end", 0.1}, {"dt", 0.01}}, blocks,
                          json::array({{{"from", "src.y"}, {"to", "shift.u"}},
                                       {{"from", "shift.y"}, {"to", "sink.u"}}})),
                    with_plugins());
  };
  expect_error(error("0.5"), "/blocks/shift/params/delta", "must be a number (s) or");
  expect_error(error({{"group_delay_of", "src"}}), "/blocks/shift/params/delta/group_delay_of",
               "block 'src' is not a linear filter: it reports no group delay");
  expect_error(error({{"group_delay_of", "nope"}}), "/blocks/shift/params/delta/group_delay_of",
               "no block 'nope' in the graph");
  expect_error(error({{"group_delay_of", {"src", 3}}}),
               "/blocks/shift/params/delta/group_delay_of/1", "must be a block id (a string)");
  expect_error(
      error(0.1, {{"type", "constant"}, {"params", {{"value", std::vector<double>(13, 1.0)}}}}),
      "/connections/0", "taylor_shift takes at most 12 estimates");
  // delta^2 / 2 overflows: every run would be NaN from t = 0.
  const json three = {{"type", "constant"}, {"params", {{"value", {1.0, 2.0, 3.0}}}}};
  expect_error(error(1e300, three), "/blocks/shift/params/delta",
               "gives a coefficient delta^2/2! that overflows a double at delta = 1e+300");
  expect_error(error(-1e300, three), "/blocks/shift/params/delta", "overflows a double");
}

}  // namespace
}  // namespace blockflow::test
