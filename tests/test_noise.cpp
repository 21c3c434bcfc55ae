// gaussian_noise: reproducible from its seed, N(0, sigma^2) in distribution, one draw per element
// per major step held over the step, independent between elements. uniform_noise: bounded by +-a,
// reproducible from its seed, uniform in distribution, held over its sample period; and the
// parameter errors it shares with gaussian_noise.
#include <cmath>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

struct NoiseRun {
  json sigma = 1.0, seed = 1, input = 0.0, period = 0.0;
  double t_end = 100, dt = 1;
  const char* solver = "rk4";
  bool integrate = false;

  std::unique_ptr<Diagram> run() const {
    json blocks = {{"u", {{"type", "constant"}, {"params", {{"value", input}}}}},
                   {"n",
                    {{"type", "gaussian_noise"},
                     {"params", {{"sigma", sigma}, {"seed", seed}, {"period", period}}}}},
                   {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y"}}}}}}};
    json conns = {{{"from", "u.y"}, {"to", "n.u"}}, {{"from", "n.y"}, {"to", "rec.y"}}};
    if (integrate) {
      blocks["i"] = {{"type", "integrator"}};
      blocks["rec"]["params"]["inputs"].push_back("x");
      conns.push_back({{"from", "n.y"}, {"to", "i.u"}});
      conns.push_back({{"from", "i.y"}, {"to", "rec.x"}});
    }
    auto d = build(graph({{"t_end", t_end}, {"dt", dt}, {"solver", solver}}, blocks, conns));
    d->run();
    return d;
  }
};

/// Column c of a recording, from row `first` on.
std::vector<double> column_from(const Recording& r, std::size_t c, std::size_t first = 0) {
  std::vector<double> v;
  for (std::size_t k = first; k < r.rows(); ++k)
    v.push_back(r.at(k, c));
  return v;
}

/// Draw j holds on (t_start + j dt, t_start + (j+1) dt] and is recorded at t_start + (j+1) dt, so
/// rows 1, 2, ... hold every draw once (draw 0 is also the value at t_start, row 0).
constexpr std::size_t kFirstDrawRow = 1;

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v)
    s += x;
  return s / static_cast<double>(v.size());
}

double variance(const std::vector<double>& v) {
  const double m = mean(v);
  double s = 0;
  for (double x : v)
    s += (x - m) * (x - m);
  return s / static_cast<double>(v.size() - 1);
}

/// Sample correlation of a[i] and b[i].
double correlation(const std::vector<double>& a, const std::vector<double>& b) {
  const double ma = mean(a), mb = mean(b);
  double sab = 0, saa = 0, sbb = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(saa * sbb);
}

TEST(Noise, SameSeedIsBitIdentical) {
  NoiseRun c;
  c.seed = 42;
  c.sigma = {0.5, 1, 2};
  c.input = {0, 1, 2};
  c.integrate = true;
  auto a = c.run();
  auto b = c.run();
  EXPECT_EQ(a->recording("rec").data, b->recording("rec").data);
  // And a second run of the same diagram starts the stream over.
  const std::vector<double> first = a->recording("rec").data;
  a->run();
  EXPECT_EQ(a->recording("rec").data, first);
}

TEST(Noise, DifferentSeedsDiffer) {
  NoiseRun c;
  c.seed = 1;
  auto a = c.run();
  c.seed = 2;
  auto b = c.run();
  const auto ya = column_from(a->recording("rec"), 1), yb = column_from(b->recording("rec"), 1);
  std::size_t same = 0;
  for (std::size_t k = 0; k < ya.size(); ++k)
    same += ya[k] == yb[k];
  EXPECT_EQ(same, 0u);
  // The extreme seeds are accepted.
  c.seed = 0;
  EXPECT_NO_THROW(c.run());
  c.seed = std::int64_t{1} << 53;
  EXPECT_NO_THROW(c.run());
}

TEST(Noise, DrawsDoNotDependOnTheInput) {
  // y = u + sigma w: with the same seed, the difference of two runs is the difference of inputs.
  NoiseRun c;
  c.sigma = 3;
  c.input = 0.0;
  auto a = c.run();
  c.input = 10.0;
  auto b = c.run();
  const Recording &ra = a->recording("rec"), &rb = b->recording("rec");
  for (std::size_t k = 0; k < ra.rows(); ++k)
    EXPECT_NEAR(rb.at(k, 1) - ra.at(k, 1), 10.0, 1e-12);
}

TEST(Noise, MeanAndVarianceOf200kDraws) {
  // N = 2e5 draws of sigma w: the sample mean has standard deviation sigma / sqrt(N), the sample
  // variance sigma^2 sqrt(2 / (N - 1)); both are held within 5 of those.
  NoiseRun c;
  c.sigma = 2;
  c.input = 3;
  c.t_end = 200000;  // 2e5 steps, one draw each
  auto d = c.run();
  std::vector<double> w = column_from(d->recording("rec"), 1, kFirstDrawRow);
  ASSERT_EQ(w.size(), 200000u);
  for (double& x : w)
    x = (x - 3) / 2;  // standard normal
  const double n = static_cast<double>(w.size());
  EXPECT_LT(std::abs(mean(w)), 5 / std::sqrt(n));
  EXPECT_LT(std::abs(variance(w) - 1), 5 * std::sqrt(2 / (n - 1)));
  // Normal, not just unit variance: E w^4 = 3 (sd of the mean of w^4: sqrt(105 - 9) / sqrt(N)),
  // P(|w| < 1) = erf(1 / sqrt 2).
  double m4 = 0, inside = 0;
  for (double x : w) {
    m4 += x * x * x * x;
    inside += std::abs(x) < 1;
  }
  m4 /= n;
  inside /= n;
  EXPECT_LT(std::abs(m4 - 3), 5 * std::sqrt(96 / n));
  const double p = std::erf(1 / std::sqrt(2.0));
  EXPECT_LT(std::abs(inside - p), 5 * std::sqrt(p * (1 - p) / n));
  // Successive draws are uncorrelated.
  const std::vector<double> head(w.begin(), w.end() - 1), tail(w.begin() + 1, w.end());
  EXPECT_LT(std::abs(correlation(head, tail)), 5 / std::sqrt(n));
}

class NoiseHeldOverAStep : public testing::TestWithParam<const char*> {};

TEST_P(NoiseHeldOverAStep, IntegralIsTheSumOfDrawsTimesDt) {
  // An integrator of the noise: if the draw stayed constant through the solver's stages, each
  // step adds exactly dt times one draw. Draw j holds on (t_j, t_j+1] and is recorded at t_j+1;
  // draw 0 is also the value at t_start.
  NoiseRun c;
  c.solver = GetParam();
  c.integrate = true;
  c.dt = 0.125;
  c.t_end = 250;
  auto d = c.run();
  const Recording& r = d->recording("rec");
  const std::size_t y = r.column("n.y"), x = r.column("i.y");
  ASSERT_EQ(r.rows(), 2001u);
  EXPECT_EQ(r.at(0, x), 0.0);
  EXPECT_EQ(r.at(0, y), r.at(1, y));
  EXPECT_NE(r.at(1, y), r.at(2, y));
  double sum = 0;
  for (std::size_t k = 1; k < r.rows(); ++k) {
    const double step = r.at(k, x) - r.at(k - 1, x);
    EXPECT_NEAR(step, c.dt * r.at(k, y), 1e-13) << "k=" << k;
    sum += r.at(k, y);
  }
  EXPECT_NEAR(r.at(r.rows() - 1, x), c.dt * sum, 1e-11);
}

INSTANTIATE_TEST_SUITE_P(Solvers, NoiseHeldOverAStep, testing::Values("euler", "rk4"));

TEST(Noise, WidthThreeElementsAreIndependent) {
  const double sigma[3] = {1, 2, 3};
  NoiseRun c;
  c.sigma = {1, 2, 3};
  c.input = {0, 0, 0};
  c.t_end = 60000;
  auto d = c.run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.columns, (std::vector<std::string>{"t", "n.y[0]", "n.y[1]", "n.y[2]"}));
  const double n = static_cast<double>(r.rows() - kFirstDrawRow);
  std::vector<std::vector<double>> w;
  for (std::size_t e = 0; e < 3; ++e) {
    w.push_back(column_from(r, 1 + e, kFirstDrawRow));
    for (double& v : w.back())
      v /= sigma[e];
    EXPECT_LT(std::abs(mean(w[e])), 5 / std::sqrt(n)) << e;
    EXPECT_LT(std::abs(variance(w[e]) - 1), 5 * std::sqrt(2 / (n - 1))) << e;
  }
  for (std::size_t i = 0; i < 3; ++i)
    for (std::size_t j = i + 1; j < 3; ++j) {
      EXPECT_LT(std::abs(correlation(w[i], w[j])), 5 / std::sqrt(n)) << i << "," << j;
      std::size_t equal = 0;
      for (std::size_t k = 0; k < w[i].size(); ++k)
        equal += w[i][k] == w[j][k];
      EXPECT_EQ(equal, 0u);
    }
  // Also across steps: element 2 now against element 0 one step later (consecutive in the
  // stream).
  const std::vector<double> a(w[2].begin(), w[2].end() - 1), b(w[0].begin() + 1, w[0].end());
  EXPECT_LT(std::abs(correlation(a, b)), 5 / std::sqrt(n));
}

TEST(Noise, StreamIsMarsagliaPolarOnMt19937_64) {
  // The documented stream, derived independently: uniforms (engine() >> 11) 2^-53 from a
  // std::mt19937_64 (whose output the C++ standard fixes), pairs (a, b) = 2 u - 1 accepted when
  // 0 < r = a^2 + b^2 < 1, giving a f and then b f with f = sqrt(-2 ln r / r). Element-minor:
  // step k's draws for elements 0, 1, 2 are consecutive.
  std::mt19937_64 engine(7);
  auto uniform = [&] { return static_cast<double>(engine() >> 11) * 0x1.0p-53; };
  std::vector<double> expected;
  while (expected.size() < 300) {
    double a, b, r;
    do {
      a = 2.0 * uniform() - 1.0;
      b = 2.0 * uniform() - 1.0;
      r = a * a + b * b;
    } while (r >= 1.0 || r == 0.0);
    const double f = std::sqrt(-2.0 * std::log(r) / r);
    expected.push_back(a * f);
    expected.push_back(b * f);
  }
  NoiseRun c;
  c.seed = 7;
  c.sigma = 1;
  c.input = {0, 0, 0};
  c.t_end = 100;
  auto d = c.run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.rows(), 101u);
  for (std::size_t k = 0; k < r.rows(); ++k) {
    const std::size_t j = k == 0 ? 0 : k - 1;  // the draw recorded at row k
    for (std::size_t e = 0; e < 3; ++e)
      ASSERT_EQ(r.at(k, 1 + e), expected[3 * j + e]) << "row " << k << " element " << e;
  }
}

// ---- period ----------------------------------------------------------------------------------

TEST(Noise, PeriodHoldsEachDrawOverWholePeriods) {
  // period = 4 dt: draw j holds on (4j dt, 4(j+1) dt], draw 0 also at t_start; the draws are the
  // same stream as with period = dt.
  NoiseRun c;
  c.dt = 0.25;
  c.t_end = 50;
  auto every_step = c.run();
  c.period = 1.0;
  auto every_period = c.run();
  const Recording &a = every_step->recording("rec"), &b = every_period->recording("rec");
  ASSERT_EQ(b.rows(), 201u);
  EXPECT_EQ(b.at(0, 1), a.at(1, 1));  // draw 0
  for (std::size_t k = 1; k < b.rows(); ++k) {
    const std::size_t j = (k - 1) / 4;  // k in (4j, 4(j+1)]
    EXPECT_EQ(b.at(k, 1), a.at(j + 1, 1)) << "k=" << k;
  }
}

TEST(Noise, PeriodMakesTheRealisationIndependentOfDt) {
  // With a fixed period, refining dt leaves the integral at the period boundaries unchanged:
  // x(t_start + m period) = period * (draws 0 .. m-1), for any dt dividing the period.
  std::vector<std::vector<double>> at_boundaries;
  for (double dt : {0.1, 0.05, 0.025}) {
    NoiseRun c;
    c.period = 0.2;
    c.dt = dt;
    c.t_end = 20;
    c.integrate = true;
    auto d = c.run();
    const Recording& r = d->recording("rec");
    const auto per = static_cast<std::size_t>(std::lround(0.2 / dt));
    std::vector<double> x;
    for (std::size_t k = 0; k < r.rows(); k += per)
      x.push_back(r.at(k, r.column("i.y")));
    at_boundaries.push_back(x);
  }
  ASSERT_EQ(at_boundaries[0].size(), 101u);
  for (std::size_t i = 1; i < at_boundaries.size(); ++i)
    for (std::size_t m = 0; m < at_boundaries[0].size(); ++m)
      EXPECT_NEAR(at_boundaries[i][m], at_boundaries[0][m], 1e-12) << "m=" << m;
}

TEST(Noise, PeriodMustBeAWholeMultipleOfDt) {
  NoiseRun c;
  c.dt = 0.1;
  c.t_end = 1;
  c.period = 0.25;
  try {
    c.run();
    ADD_FAILURE() << "expected a GraphError";
  } catch (const GraphError& e) {
    EXPECT_EQ(e.pointer(), "/blocks/n/params/period");
    EXPECT_EQ(e.message().rfind("samples with period 0.25 s, which is not a whole number of steps "
                                "of dt (0.1)",
                                0),
              0u)
        << e.what();
  }
  c.period = -1;
  EXPECT_THROW(c.run(), GraphError);
}

// A period longer than the run (even beyond any whole number of steps) holds draw 0 throughout.
TEST(Noise, PeriodLongerThanTheRunHoldsTheFirstDraw) {
  NoiseRun c;
  auto every_step = c.run();
  for (double period : {1e6, 1e300}) {
    c.period = period;
    auto held = c.run();
    const Recording& r = held->recording("rec");
    ASSERT_EQ(r.rows(), 101u);
    for (std::size_t k = 0; k < r.rows(); ++k)
      EXPECT_EQ(r.at(k, 1), every_step->recording("rec").at(1, 1)) << period << " k=" << k;
  }
}

// An element of a per-element parameter that fails is named by its place in the array.
TEST(Noise, AFailingElementIsNamedByItsIndex) {
  NoiseRun c;
  c.sigma = {1, -1};
  try {
    c.run();
    ADD_FAILURE() << "expected a GraphError";
  } catch (const GraphError& e) {
    EXPECT_EQ(e.pointer(), "/blocks/n/params/sigma/1");
    EXPECT_EQ(e.message(), "must be >= 0, got -1");
  }
  c.sigma = -1;
  try {
    c.run();
    ADD_FAILURE() << "expected a GraphError";
  } catch (const GraphError& e) {
    EXPECT_EQ(e.pointer(), "/blocks/n/params/sigma");
  }
}

// ---- uniform_noise ------------------------------------------------------------------------------

std::unique_ptr<Diagram> run_noise(json params, double t_end = 20, double dt = 0.001,
                                   json value = 0) {
  return run_probe({{"t_end", t_end}, {"dt", dt}},
                   {{"c", {{"type", "constant"}, {"params", {{"value", std::move(value)}}}}},
                    {"n", {{"type", "uniform_noise"}, {"params", std::move(params)}}}},
                   json::array({{{"from", "c.y"}, {"to", "n.u"}}}), {{"y", "n.y"}});
}

TEST(UniformNoise, BoundedWithUniformMoments) {
  auto d = run_noise({{"a", 0.3}, {"seed", 5}});
  const Recording& r = d->recording("sink");
  double sum = 0, sq = 0, lo = 1, hi = -1;
  for (std::size_t i = 0; i < r.rows(); ++i) {
    const double v = r.at(i, 1);
    EXPECT_GE(v, -0.3);
    EXPECT_LT(v, 0.3);
    sum += v, sq += v * v, lo = std::min(lo, v), hi = std::max(hi, v);
  }
  const double n = static_cast<double>(r.rows());
  // 20001 draws: the mean's standard error is 0.3/sqrt(3 n) = 1.2e-3; the variance a^2/3 = 0.03.
  EXPECT_NEAR(sum / n, 0.0, 5e-3);
  EXPECT_NEAR(sq / n, 0.03, 1.5e-3);
  EXPECT_LT(lo, -0.299);
  EXPECT_GT(hi, 0.299);
}

TEST(UniformNoise, SameSeedIsBitIdenticalAndSeedsDiffer) {
  auto a = run_noise({{"a", 1}, {"seed", 3}}, 1);
  auto b = run_noise({{"a", 1}, {"seed", 3}}, 1);
  auto c = run_noise({{"a", 1}, {"seed", 4}}, 1);
  EXPECT_EQ(a->recording("sink").data, b->recording("sink").data);
  EXPECT_NE(a->recording("sink").data, c->recording("sink").data);
  // A second run of the same diagram starts the stream again.
  const auto first = a->recording("sink").data;
  a->run();
  EXPECT_EQ(a->recording("sink").data, first);
}

TEST(UniformNoise, IsTheMt19937Stream) {
  auto d = run_noise({{"a", 2}, {"seed", 11}}, 0.005);
  std::mt19937_64 e(11);
  std::vector<double> draws;
  for (int i = 0; i < 10; ++i)
    draws.push_back(2 * (2.0 * (static_cast<double>(e() >> 11) * 0x1.0p-53) - 1.0));
  const Recording& r = d->recording("sink");
  // Draw j holds on (t_j, t_j+1], draw 0 also at t_0.
  for (std::size_t i = 0; i < r.rows(); ++i)
    EXPECT_EQ(r.at(i, 1), draws[i == 0 ? 0 : i - 1]) << i;
}

TEST(UniformNoise, HeldOverThePeriodAndPerElement) {
  auto d = run_noise({{"a", {1, 0}}, {"period", 0.01}}, 0.1, 0.001, json{5, 7});
  const Recording& r = d->recording("sink");
  for (std::size_t i = 0; i < r.rows(); ++i) {
    // Draw j holds on (j*period, (j+1)*period], draw 0 also at t = 0.
    const std::size_t j = i == 0 ? 0 : (i - 1) / 10;
    const std::size_t first = j == 0 ? 0 : j * 10 + 1;
    EXPECT_EQ(r.at(i, 1), r.at(first, 1)) << i;
    if (j > 0) {
      EXPECT_NE(r.at(first, 1), r.at(first - 1, 1)) << i;
    }
    EXPECT_EQ(r.at(i, 2), 7.0);  // a = 0: no noise on element 1
    EXPECT_LE(std::abs(r.at(i, 1) - 5), 1.0);
  }
}

TEST(UniformNoise, ParameterErrors) {
  const auto g = [](json p) {
    return graph({{"t_end", 1}, {"dt", 0.01}},
                 {{"c", {{"type", "constant"}, {"params", {{"value", {0, 0}}}}}},
                  {"n", {{"type", "uniform_noise"}, {"params", std::move(p)}}}},
                 json::array({{{"from", "c.y"}, {"to", "n.u"}}}));
  };
  const std::string at = "/blocks/n/params/";
  expect_error(error_of(g({{"a", -1}})), at + "a", "must be >= 0, got -1");
  expect_error(error_of(g({{"a", {1, 2, 3}}})), at + "a",
               "has 3 elements but the signal has width 2");
  expect_error(error_of(g({{"seed", -1}})), at + "seed", "must be in [0,");
  expect_error(error_of(g({{"period", 0.015}})), at + "period", "is not a whole number of steps of dt");
  expect_error(error_of(g({{"sigma", 1}})), at + "sigma", "unknown");
}

}  // namespace
}  // namespace blockflow::test
