// metrics on signals with a known error, bias and lag, its window, the lag's definition
// (sign, grid and sub-step refinement), its bounded buffer, its parameter errors, and the CLI's
// lag column.
#include <cmath>

#include "support.hpp"

namespace blockflow::test {
namespace {

/// metrics "m" on estimate = sine(omega, phase = -omega*shift) + offset, reference = sine(omega).
json lag_graph(double shift, double offset, json metrics_params, double t_end = 12,
               double dt = 0.001) {
  return graph({{"t_end", t_end}, {"dt", dt}},
               {{"ref", {{"type", "sine"}, {"params", {{"omega", 2.0}}}}},
                {"est",
                 {{"type", "sine"},
                  {"params", {{"omega", 2.0}, {"phase", -2.0 * shift}, {"bias", offset}}}}},
                {"m", {{"type", "metrics"}, {"params", std::move(metrics_params)}}}},
               json::array({{{"from", "est.y"}, {"to", "m.estimate"}},
                            {{"from", "ref.y"}, {"to", "m.reference"}}}));
}

json report(const json& doc, const BuildOptions& opts = {}) {
  auto d = build(doc, opts);
  RunSummary s = d->run();
  EXPECT_EQ(s.reports.size(), 1u);
  return s.reports.at(0).second;
}

TEST(MetricsLag, KnownErrorAndBias) {
  // A pure offset: error 0.25 everywhere. The best alignment is close to no shift: over a window
  // that is not a whole number of periods the cross term 2 * 0.25 * mean(sine differences) moves
  // the minimum by about a millisecond.
  json r = report(lag_graph(0, 0.25, {{"t_from", 2}, {"max_lag", 0.5}}));
  const json& e = r["elements"][0];
  EXPECT_NEAR(e["max_abs_error"].get<double>(), 0.25, 1e-12);
  EXPECT_NEAR(e["rmse"].get<double>(), 0.25, 1e-12);
  EXPECT_NEAR(e["bias"].get<double>(), 0.25, 1e-12);
  EXPECT_NEAR(e["lag"].get<double>(), 0.0, 2e-3);
  EXPECT_NEAR(e["rmse_at_lag"].get<double>(), 0.25, 1e-3);
  EXPECT_EQ(r["max_lag"], 0.5);
}

TEST(MetricsLag, LateEstimateHasPositiveLagEarlyNegative) {
  for (double shift : {0.1234, -0.0567, 0.3}) {
    // Default grid (max_lag/50 = 0.01 s) and a coarse one, both refined between grid points.
    for (json step : {json(), json(0.02)}) {
      json p = {{"t_from", 2}, {"max_lag", 0.5}};
      if (!step.is_null()) p["lag_step"] = step;
      json r = report(lag_graph(shift, 0, p));
      const json& e = r["elements"][0];
      EXPECT_NEAR(e["lag"].get<double>(), shift, 2e-5) << shift << " step " << step;
      EXPECT_LT(e["rmse_at_lag"].get<double>(), 0.02) << shift;
      EXPECT_FALSE(e["lag_at_limit"].get<bool>());
      // The plain error of a shifted sine: amplitude 2 sin(omega shift / 2).
      EXPECT_NEAR(e["max_abs_error"].get<double>(), 2 * std::abs(std::sin(shift)), 1e-3);
    }
  }
}

TEST(MetricsLag, ShiftBeyondMaxLagIsReportedAtTheLimit) {
  json r = report(lag_graph(0.4, 0, {{"t_from", 2}, {"max_lag", 0.2}}));
  EXPECT_TRUE(r["elements"][0]["lag_at_limit"].get<bool>());
  EXPECT_NEAR(r["elements"][0]["lag"].get<double>(), 0.2, 1e-9);
}

TEST(MetricsLag, AbsentWithoutMaxLag) {
  json r = report(lag_graph(0.1, 0, {{"t_from", 2}}));
  EXPECT_FALSE(r.contains("max_lag"));
  EXPECT_FALSE(r["elements"][0].contains("lag"));
}

TEST(MetricsLag, BufferIsBoundedAndChecked) {
  // 100 s of lag at dt = 1 ms: two rings of 2^17 samples, refused under a 1 MiB limit.
  GraphError e =
      error_of(lag_graph(0, 0, {{"max_lag", 100}}, 200), builtins(), {.max_buffer_bytes = 1 << 20});
  expect_error(e, "/blocks/m/params/max_lag", "needs lag buffers of ");
  EXPECT_NE(e.message().find("more than the 1 MiB limit"), std::string::npos);
  // The window's length does not matter: a long run with a short max_lag fits in 1 MiB.
  EXPECT_NO_THROW(build(lag_graph(0, 0, {{"max_lag", 0.1}}, 500), {.max_buffer_bytes = 1 << 20}));
}

TEST(Metrics, TheWindowStartsWithTheRunUnlessTFromSaysOtherwise) {
  // t_start = -2: an error of 1 before t = 0 and none after. Without t_from the window holds
  // every step from t_start on (so the error is seen); t_from = 0 leaves it out.
  const auto doc = [](json params) {
    return graph(
        {{"t_start", -2}, {"t_end", 2}, {"dt", 0.5}},
        {{"est", {{"type", "step"}, {"params", {{"time", 0}, {"before", 1}, {"after", 0}}}}},
         {"ref", {{"type", "constant"}, {"params", {{"value", 0}}}}},
         {"m", {{"type", "metrics"}, {"params", std::move(params)}}}},
        json::array({{{"from", "est.y"}, {"to", "m.estimate"}},
                     {{"from", "ref.y"}, {"to", "m.reference"}}}));
  };
  const json whole = report(doc(json::object()));
  EXPECT_EQ(whole["t_from"], -2.0);
  EXPECT_EQ(whole["samples"], 9);  // t = -2, -1.5, ..., 2
  EXPECT_EQ(whole["elements"][0]["max_abs_error"], 1.0);
  const json late = report(doc({{"t_from", 0}}));
  EXPECT_EQ(late["t_from"], 0.0);
  EXPECT_EQ(late["samples"], 5);
  EXPECT_EQ(late["elements"][0]["max_abs_error"], 0.0);
  expect_error(error_of(graph({{"t_start", 5}, {"t_end", 6}, {"dt", 0.5}},
                              {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                               {"m", {{"type", "metrics"}, {"params", {{"t_to", 4}}}}}},
                              json::array({{{"from", "c.y"}, {"to", "m.estimate"}},
                                           {{"from", "c.y"}, {"to", "m.reference"}}}))),
               "/blocks/m/params/t_to", "must be > the start of the run (t_start = 5), got 4");
}

/// metrics "m" on estimate = ramp(slope), reference = 0: error = slope * t.
json ramp_error(double slope, json sim, json metrics_params) {
  return graph(std::move(sim),
               {{"est", {{"type", "ramp"}, {"params", {{"slope", slope}}}}},
                {"ref", {{"type", "constant"}, {"params", {{"value", 0}}}}},
                {"m", {{"type", "metrics"}, {"params", std::move(metrics_params)}}}},
               json::array({{{"from", "est.y"}, {"to", "m.estimate"}},
                            {{"from", "ref.y"}, {"to", "m.reference"}}}));
}

TEST(Metrics, TheWindowsEndsAreTheGridPointsTheyName) {
  // Grid times t_start + k dt round away from the decimals they stand for (3 x 0.1 is
  // 0.30000000000000004, above 0.3): each window [k_from/10, k_to/10] takes its grid points.
  for (int k_to = 1; k_to <= 9; ++k_to)
    for (int k_from = 0; k_from < k_to; ++k_from) {
      const double t_from = k_from / 10.0, t_to = k_to / 10.0;
      const json r =
          report(ramp_error(1, {{"t_end", 1}, {"dt", 0.1}}, {{"t_from", t_from}, {"t_to", t_to}}));
      EXPECT_EQ(r["samples"], k_to - k_from + 1) << t_from << " .. " << t_to;
      EXPECT_DOUBLE_EQ(r["elements"][0]["max_abs_error"].get<double>(), t_to);
      EXPECT_NEAR(r["elements"][0]["bias"].get<double>(), (t_from + t_to) / 2, 1e-15);
    }
}

TEST(Metrics, TheWindowsEndsHoldFarFromTZero) {
  // At t = 1e9 the doubles are 1.2e-7 apart, far more than 1e-9 dt: t_to = 1e9 + 0.3 still
  // takes the grid point it names.
  const json r = report(ramp_error(1, {{"t_start", 1e9}, {"t_end", 1e9 + 1}, {"dt", 0.1}},
                                   {{"t_from", 1e9 + 0.1}, {"t_to", 1e9 + 0.3}}));
  EXPECT_EQ(r["samples"], 3);
}

TEST(Metrics, RmseAndBiasOfErrorsWhoseSquaresOverflowADouble) {
  // error = s t at t = 0, 0.5, 1: rmse = s sqrt((0 + 0.25 + 1) / 3), bias = s / 2, for s from
  // 1e-300 (squares below the smallest double) to 1e300 (squares above the largest).
  for (double s : {1e-300, 1e-160, 1.0, 1e150, 1e160, 1e300}) {
    const json e =
        report(ramp_error(s, {{"t_end", 1}, {"dt", 0.5}}, json::object()))["elements"][0];
    EXPECT_DOUBLE_EQ(e["max_abs_error"].get<double>(), s);
    ASSERT_TRUE(e["rmse"].is_number()) << s;
    EXPECT_NEAR(e["rmse"].get<double>() / s, std::sqrt(1.25 / 3), 1e-15) << s;
    EXPECT_NEAR(e["bias"].get<double>() / s, 0.5, 1e-15) << s;
  }
  // Errors of both sizes in one window: 1 and 1e300.
  const json both = report(graph(
      {{"t_end", 1}, {"dt", 1}},
      {{"est", {{"type", "step"}, {"params", {{"time", 0.5}, {"before", 1}, {"after", 1e300}}}}},
       {"ref", {{"type", "constant"}, {"params", {{"value", 0}}}}},
       {"m", {{"type", "metrics"}}}},
      json::array({{{"from", "est.y"}, {"to", "m.estimate"}},
                   {{"from", "ref.y"}, {"to", "m.reference"}}})))["elements"][0];
  EXPECT_DOUBLE_EQ(both["rmse"].get<double>(), 1e300 / std::sqrt(2.0));
  EXPECT_DOUBLE_EQ(both["bias"].get<double>(), 0.5e300);
  // The lag's sums too: an estimate 1e200 above a sine is best aligned anywhere, at an RMSE of
  // 1e200, not at an infinite one.
  const json lag = report(lag_graph(0, 1e200, {{"t_from", 2}, {"max_lag", 0.5}}));
  ASSERT_TRUE(lag["elements"][0]["rmse_at_lag"].is_number()) << lag.dump();
  EXPECT_NEAR(lag["elements"][0]["rmse_at_lag"].get<double>() / 1e200, 1.0, 1e-12);
}

TEST(MetricsLag, ParameterErrors) {
  const std::string at = "/blocks/m/params/";
  expect_error(error_of(lag_graph(0, 0, {{"max_lag", 0}})), at + "max_lag", "must be > 0");
  expect_error(error_of(lag_graph(0, 0, {{"max_lag", "x"}})), at + "max_lag", "must be a number");
  expect_error(error_of(lag_graph(0, 0, {{"lag_step", 0.01}})), at + "lag_step", "needs max_lag");
  expect_error(error_of(lag_graph(0, 0, {{"max_lag", 1}, {"lag_step", 0.0015}})), at + "lag_step",
               "must be a whole multiple of the sample period (0.001)");
  expect_error(error_of(lag_graph(0, 0, {{"max_lag", 0.01}, {"lag_step", 0.02}})), at + "max_lag",
               "must be >= lag_step (0.02)");
  // a step beyond any whole number of dt, and a window beyond any buffer, in plain numbers
  expect_error(error_of(lag_graph(0, 0, {{"max_lag", 1}, {"lag_step", 1e30}})), at + "max_lag",
               "must be >= lag_step (1e+30), got 1");
  // (two rings of 1e303 samples of 9 bytes each at the least)
  expect_error(error_of(lag_graph(0, 0, {{"max_lag", 1e300}})), at + "max_lag",
               "needs lag buffers of 1.72e+298 MiB (max_lag/period = 1e+303 samples x width 1)");
  expect_error(error_of(lag_graph(0, 0, {{"max_lag", 1}, {"lag_step", -1}})), at + "lag_step",
               "must be > 0");
}

TEST(MetricsLag, CliPrintsTheLagColumn) {
  TempDir dir;
  write_file(dir / "g.json", lag_graph(0.1, 0, {{"t_from", 2}, {"max_lag", 0.5}}, 6).dump());
  auto r = run_cli("run " + (dir / "g.json").string() + " --out " + (dir / "out").string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, testing::HasSubstr("bias        lag\n"));
  EXPECT_THAT(r.out, testing::ContainsRegex("est\\.y +ref\\.y +[^ ]+ +[^ ]+ +[^ ]+ +"
                                            "(9\\.99[0-9]e-02|1\\.000e-01)\n"));
  json m = json::parse(read_file(dir / "out" / "metrics.json"));
  EXPECT_NEAR(m["m"]["elements"][0]["lag"].get<double>(), 0.1, 2e-5);
}

}  // namespace
}  // namespace blockflow::test
