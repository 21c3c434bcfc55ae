// constant and sine against closed-form answers, read back through memory_sink recordings.
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

using std::numbers::pi;

TEST(Constant, ScalarIsHeldAtEveryStep) {
  auto d = build(graph(
      sim(2, 0.1),
      {{"c", {{"type", "constant"}, {"params", {{"value", -2.5}}}}}, {"rec", memory_sink({"u"})}},
      {{{"from", "c.y"}, {"to", "rec.u"}}}));
  d->run();
  const auto y = column(d->recording("rec"), "c.y");
  ASSERT_EQ(y.size(), 21u);
  for (double v : y)
    EXPECT_EQ(v, -2.5);
}

TEST(Constant, ArrayGivesAVectorSignal) {
  auto d = build(graph(sim(1, 0.25),
                       {{"c", {{"type", "constant"}, {"params", {{"value", {1.5, -2, 1e300}}}}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "c.y"}, {"to", "rec.u"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.columns, (std::vector<std::string>{"t", "c.y[0]", "c.y[1]", "c.y[2]"}));
  for (std::size_t i = 0; i < r.rows(); ++i) {
    EXPECT_EQ(r.at(i, 1), 1.5);
    EXPECT_EQ(r.at(i, 2), -2.0);
    EXPECT_EQ(r.at(i, 3), 1e300);
  }
}

TEST(Sine, ScalarParametersGiveTheWave) {
  const double a = 2.5, w = 3, ph = 0.25, b = -1;
  auto d =
      build(graph(sim(5, 0.01),
                  {{"s",
                    {{"type", "sine"},
                     {"params", {{"amplitude", a}, {"omega", w}, {"phase", ph}, {"bias", b}}}}},
                   {"rec", memory_sink({"u"})}},
                  {{{"from", "s.y"}, {"to", "rec.u"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.rows(), 501u);
  for (std::size_t i = 0; i < r.rows(); ++i)
    EXPECT_NEAR(r.at(i, 1), a * std::sin(w * r.at(i, 0) + ph) + b, 1e-14);
}

TEST(Sine, VectorParametersBroadcast) {
  // Width 3 from the longest parameters; scalars apply to every element.
  const std::vector<double> a = {1, 2, 3}, ph = {0, pi / 2, pi};
  const double w = 2, b = 0.5;
  auto d =
      build(graph(sim(3, 0.01),
                  {{"s",
                    {{"type", "sine"},
                     {"params", {{"amplitude", a}, {"omega", w}, {"phase", ph}, {"bias", b}}}}},
                   {"rec", memory_sink({"u"})}},
                  {{{"from", "s.y"}, {"to", "rec.u"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.columns, (std::vector<std::string>{"t", "s.y[0]", "s.y[1]", "s.y[2]"}));
  for (std::size_t i = 0; i < r.rows(); ++i) {
    const double t = r.at(i, 0);
    for (std::size_t e = 0; e < 3; ++e)
      EXPECT_NEAR(r.at(i, 1 + e), a[e] * std::sin(w * t + ph[e]) + b, 1e-14) << "t=" << t;
  }
  // Element 1 is a cosine of amplitude 2, element 2 a negated sine of amplitude 3.
  const std::size_t last = r.rows() - 1;
  EXPECT_NEAR(r.at(last, 2), 2 * std::cos(2 * r.at(last, 0)) + b, 1e-14);
  EXPECT_NEAR(r.at(last, 3), -3 * std::sin(2 * r.at(last, 0)) + b, 1e-14);
}

}  // namespace
}  // namespace blockflow::test
