// uniform_noise: bounded by +-a, reproducible from its seed, uniform in distribution, held over
// its sample period; and the parameter errors it shares with gaussian_noise.
#include <cmath>

#include "support.hpp"

namespace blockflow::test {
namespace {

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
  expect_error(error_of(g({{"period", 0.015}})), at + "period", "must be a whole multiple of dt");
  expect_error(error_of(g({{"sigma", 1}})), at + "sigma", "unknown");
}

}  // namespace
}  // namespace blockflow::test
