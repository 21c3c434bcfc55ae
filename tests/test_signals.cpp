// The analytic sources (step, ramp, polynomial, chirp, sum_of_sines) against their closed forms,
// including the exact derivatives on dy.
#include <cmath>
#include <numbers>

#include "support.hpp"

namespace blockflow::test {
namespace {

const json kSim = {{"t_start", 0}, {"t_end", 2}, {"dt", 0.01}};

/// Runs one source "src" with `params`, recording y (and dy when present).
std::unique_ptr<Diagram> run_source(const std::string& type, json params, bool with_dy,
                                    json sim = kSim) {
  json blocks = {{"src", {{"type", type}, {"params", std::move(params)}}}};
  std::vector<std::pair<std::string, std::string>> probes = {{"y", "src.y"}};
  if (with_dy) probes.push_back({"dy", "src.dy"});
  return run_probe(std::move(sim), std::move(blocks), json::array(), probes);
}

json one(const std::string& type, json params) {
  return graph(kSim, {{"src", {{"type", type}, {"params", std::move(params)}}}}, json::array());
}

TEST(Step, ValuesAndZeroDerivatives) {
  auto d = run_source(
      "step", {{"time", {0.5, 1.0}}, {"before", {1, -1}}, {"after", 3}, {"derivatives", 2}}, true);
  const Recording& r = d->recording("sink");
  ASSERT_EQ(r.columns.size(), 1u + 2 + 4);
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    EXPECT_EQ(r.at(row, 1), t < 0.5 ? 1.0 : 3.0) << t;
    EXPECT_EQ(r.at(row, 2), t < 1.0 ? -1.0 : 3.0) << t;
    for (std::size_t c = 3; c < 7; ++c)
      EXPECT_EQ(r.at(row, c), 0.0);
  }
}

TEST(Ramp, ValuesAndExactDerivatives) {
  auto d = run_source(
      "ramp", {{"slope", 2}, {"start_time", 0.5}, {"initial", 1}, {"derivatives", 2}}, true);
  const Recording& r = d->recording("sink");
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    EXPECT_DOUBLE_EQ(r.at(row, 1), t < 0.5 ? 1.0 : 1 + 2 * (t - 0.5));
    EXPECT_EQ(r.at(row, 2), t < 0.5 ? 0.0 : 2.0);
    EXPECT_EQ(r.at(row, 3), 0.0);
  }
}

TEST(Polynomial, ValuesAndExactDerivatives) {
  // p(t) = 2t^3 - t + 5 and q(t) = t^2 + 1 (one polynomial per element).
  auto d = run_source("polynomial",
                      {{"coefficients", {{2, 0, -1, 5}, {1, 0, 1}}}, {"derivatives", 4}}, true);
  const Recording& r = d->recording("sink");
  ASSERT_EQ(r.columns.size(), 1u + 2 + 8);
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    const double p[5] = {2 * t * t * t - t + 5, 6 * t * t - 1, 12 * t, 12, 0};
    const double q[5] = {t * t + 1, 2 * t, 2, 0, 0};
    EXPECT_NEAR(r.at(row, 1), p[0], 1e-12);
    EXPECT_NEAR(r.at(row, 2), q[0], 1e-12);
    for (int k = 1; k <= 4; ++k) {  // dy[(k-1)*2 + i]
      EXPECT_NEAR(r.at(row, 3 + 2 * (k - 1)), p[k], 1e-12) << "p^(" << k << ") at " << t;
      EXPECT_NEAR(r.at(row, 4 + 2 * (k - 1)), q[k], 1e-12) << "q^(" << k << ") at " << t;
    }
  }
}

TEST(SumOfSines, ValuesAndDerivatives) {
  auto d = run_source("sum_of_sines",
                      {{"amplitudes", {1, 0.5}},
                       {"omegas", {1, 3}},
                       {"phases", {0, 0.2}},
                       {"bias", 1},
                       {"derivatives", 3}},
                      true);
  const Recording& r = d->recording("sink");
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0), a = 3 * t + 0.2;
    EXPECT_NEAR(r.at(row, 1), 1 + std::sin(t) + 0.5 * std::sin(a), 1e-12);
    EXPECT_NEAR(r.at(row, 2), std::cos(t) + 1.5 * std::cos(a), 1e-12);
    EXPECT_NEAR(r.at(row, 3), -std::sin(t) - 4.5 * std::sin(a), 1e-12);
    EXPECT_NEAR(r.at(row, 4), -std::cos(t) - 13.5 * std::cos(a), 1e-12);
  }
}

TEST(Chirp, InstantaneousFrequencyIsLinearThenHeld) {
  // f from 0.5 Hz to 2 Hz over 1 s, held after: phi' = 2 pi (0.5 + 1.5 t) on [0, 1], 4 pi after.
  auto d = run_source("chirp",
                      {{"f0", 0.5},
                       {"f1", 2},
                       {"duration", 1},
                       {"amplitude", 2},
                       {"phase", 0.3},
                       {"derivatives", 2}},
                      true);
  const Recording& r = d->recording("sink");
  const double pi2 = 2 * std::numbers::pi, c = pi2 * 1.5;
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    double phi, w, dw;
    if (t < 1) {
      phi = 0.3 + pi2 * 0.5 * t + 0.5 * c * t * t, w = pi2 * 0.5 + c * t, dw = c;
    } else {
      phi = 0.3 + pi2 * 0.5 + 0.5 * c + pi2 * 2 * (t - 1), w = pi2 * 2, dw = 0;
    }
    EXPECT_NEAR(r.at(row, 1), 2 * std::sin(phi), 1e-9) << t;
    EXPECT_NEAR(r.at(row, 2), 2 * w * std::cos(phi), 1e-9) << t;
    EXPECT_NEAR(r.at(row, 3), 2 * (dw * std::cos(phi) - w * w * std::sin(phi)), 1e-8) << t;
    // The instantaneous frequency recovered from y and y': w = |y'| / sqrt(A^2 - y^2) where
    // well conditioned.
    const double y = r.at(row, 1), dy = r.at(row, 2);
    if (std::abs(y) < 1.0) {
      EXPECT_NEAR(std::abs(dy) / std::sqrt(4 - y * y), w, 1e-9) << t;
    }
  }
}

TEST(Chirp, OmegaParametersAndContinuedSweep) {
  auto d = run_source(
      "chirp",
      {{"omega0", 1}, {"omega1", 3}, {"duration", 1}, {"after", "continue"}, {"derivatives", 1}},
      true);
  const Recording& r = d->recording("sink");
  const std::size_t last = r.rows() - 1;
  const double t = r.at(last, 0);  // 2 s: the sweep went on to omega = 5
  EXPECT_NEAR(r.at(last, 1), std::sin(t + t * t), 1e-9);
  EXPECT_NEAR(r.at(last, 2), (1 + 2 * t) * std::cos(t + t * t), 1e-9);
}

TEST(AnalyticSources, DyHasTheSineLayoutAndWidth) {
  auto d = build(one("ramp", {{"slope", {1, 2, 3}}, {"derivatives", 2}}));
  EXPECT_EQ(d->block("src").output_ports()[1].name, "dy");
  d = build(one("step", json::object()));
  EXPECT_EQ(d->block("src").output_ports().size(), 1u);
}

TEST(AnalyticSources, ParameterErrors) {
  expect_error(error_of(one("step", {{"derivatives", 17}})), "/blocks/src/params/derivatives",
               "must be in [0, 16]");
  expect_error(error_of(one("step", {{"time", {1, 2}}, {"before", {1, 2, 3}}})),
               "/blocks/src/params/time", "has 2 elements; other parameters have 3");
  expect_error(error_of(one("ramp", {{"slope", "x"}})), "/blocks/src/params/slope",
               "must be a number");
  expect_error(error_of(one("polynomial", {{"coefficients", json::array()}})),
               "/blocks/src/params/coefficients", "must not be an empty array");
  expect_error(error_of(one("polynomial", {{"coefficients", {{1, 2}, {1, "a"}}}})),
               "/blocks/src/params/coefficients/1/1", "must be a finite number");
  expect_error(error_of(one("polynomial", json::object())), "/blocks/src/params",
               "parameter 'coefficients' of polynomial is required");
  expect_error(error_of(one("chirp", {{"f0", 1}, {"omega1", 2}})), "/blocks/src/params/omega1",
               "not both");
  expect_error(error_of(one("chirp", json::object())), "/blocks/src/params/f0", "give f0 and f1");
  expect_error(error_of(one("chirp", {{"f0", 1}})), "/blocks/src/params/f1", "is required with f0");
  expect_error(error_of(one("chirp", {{"f0", 1}, {"f1", 2}, {"duration", {1, 0}}})),
               "/blocks/src/params/duration/1", "must be > 0");
  expect_error(error_of(one("chirp", {{"f0", 1}, {"f1", 2}, {"duration", 0}})),
               "/blocks/src/params/duration", "must be > 0");
  expect_error(error_of(one("chirp", {{"f0", 1}, {"f1", 2}, {"after", "stop"}})),
               "/blocks/src/params/after", "must be one of");
  expect_error(error_of(one("sum_of_sines", {{"amplitudes", {1, 2}}, {"omegas", {1, 2, 3}}})),
               "/blocks/src/params/amplitudes", "has 2 elements; other parameters have 3");
}

}  // namespace
}  // namespace blockflow::test
