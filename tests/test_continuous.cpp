// integrator against closed-form answers, read back through memory_sink recordings.
#include <algorithm>
#include <cmath>
#include <numbers>

#include "support.hpp"

namespace blockflow::test {
namespace {

using std::numbers::pi;

class IntegratorOfConstant : public testing::TestWithParam<const char*> {};

TEST_P(IntegratorOfConstant, IsAnExactRamp) {
  // x(t) = x0 + c (t - t_start); both solvers integrate a constant exactly (up to round-off).
  const double c = 2.5, x0 = -1, t0 = 0.5;
  auto d = build(graph({{"t_start", t0}, {"t_end", 10.5}, {"dt", 0.01}, {"solver", GetParam()}},
                       {{"c", {{"type", "constant"}, {"params", {{"value", c}}}}},
                        {"i", {{"type", "integrator"}, {"params", {{"x0", x0}}}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "c.y"}, {"to", "i.u"}}, {{"from", "i.y"}, {"to", "rec.u"}}}));
  EXPECT_EQ(d->num_states(), 1u);
  d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.rows(), 1001u);
  EXPECT_EQ(r.at(0, 1), x0);
  for (std::size_t i = 0; i < r.rows(); ++i) {
    const double t = r.at(i, 0);
    EXPECT_NEAR(r.at(i, 1), x0 + c * (t - t0), 1e-11) << "t=" << t;
  }
}

INSTANTIATE_TEST_SUITE_P(Solvers, IntegratorOfConstant, testing::Values("euler", "rk4"));

TEST(Integrator, OfCosineGivesSineWithinSimpsonBound) {
  // Over one step of an input that depends on t only, rk4 is Simpson's rule on [t, t + dt], so the
  // global error is at most (t_end - t_start) dt^4 / 2880 max|cos''''| = T dt^4 / 2880.
  const double T = 10, dt = 0.05;
  auto d = build(graph(sim(T, dt),
                       {{"cos", {{"type", "sine"}, {"params", {{"phase", pi / 2}}}}},
                        {"i", {{"type", "integrator"}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "cos.y"}, {"to", "i.u"}}, {{"from", "i.y"}, {"to", "rec.u"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  const double bound = T * std::pow(dt, 4) / 2880 + 1e-13;
  double worst = 0;
  for (std::size_t i = 0; i < r.rows(); ++i)
    worst = std::max(worst, std::abs(r.at(i, 1) - std::sin(r.at(i, 0))));
  EXPECT_LE(worst, bound);
  EXPECT_GT(worst, 0.0);  // not exact: it is a quadrature
  EXPECT_LT(worst, 1e-7);
}

TEST(Integrator, VectorInitialStateSetsTheWidth) {
  // An x0 array fixes the integrator's width (here 2, the input's width too).
  auto d = build(graph(sim(2, 0.25),
                       {{"c", {{"type", "constant"}, {"params", {{"value", {1, -3}}}}}},
                        {"i", {{"type", "integrator"}, {"params", {{"x0", {10, 20}}}}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "c.y"}, {"to", "i.u"}}, {{"from", "i.y"}, {"to", "rec.u"}}}));
  EXPECT_EQ(d->num_states(), 2u);
  d->run();
  const Recording& r = d->recording("rec");
  const std::size_t last = r.rows() - 1;
  EXPECT_NEAR(r.at(last, r.column("i.y[0]")), 10 + 1 * 2.0, 1e-12);
  EXPECT_NEAR(r.at(last, r.column("i.y[1]")), 20 - 3 * 2.0, 1e-12);
}

TEST(Integrator, ScalarInitialStateBroadcastsOverAWideInput) {
  auto d = build(graph(sim(1, 0.125),
                       {{"c", {{"type", "constant"}, {"params", {{"value", {1, 2, 4}}}}}},
                        {"i", {{"type", "integrator"}, {"params", {{"x0", 0.5}}}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "c.y"}, {"to", "i.u"}}, {{"from", "i.y"}, {"to", "rec.u"}}}));
  EXPECT_EQ(d->num_states(), 3u);
  d->run();
  const Recording& r = d->recording("rec");
  for (std::size_t e = 0; e < 3; ++e) {
    EXPECT_EQ(r.at(0, 1 + e), 0.5);
    EXPECT_NEAR(r.at(r.rows() - 1, 1 + e), 0.5 + std::ldexp(1.0, static_cast<int>(e)), 1e-13);
  }
}

}  // namespace
}  // namespace blockflow::test
