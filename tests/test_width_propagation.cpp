// Widths inherited from port to port through a chain of blocks, exact values at every width.
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

class WidthInheritance : public testing::TestWithParam<int> {};

TEST_P(WidthInheritance, FlowsThroughGainSumDelayNoiseAndSinks) {
  // constant(w) -> gain -> sum(+-) <- constant(w); sum -> delay -> noise(sigma 0) -> sinks.
  // Every inherited port takes width w; the values are exact.
  const int w = GetParam();
  std::vector<double> a, b;
  for (int i = 0; i < w; ++i) {
    a.push_back(i + 1.0);
    b.push_back(0.25 * i);
  }
  TempDir dir;
  auto d = build(
      graph(sim(1, 0.1),
            {{"a", {{"type", "constant"}, {"params", {{"value", a}}}}},
             {"b", {{"type", "constant"}, {"params", {{"value", b}}}}},
             {"g", {{"type", "gain"}, {"params", {{"k", 3}}}}},
             {"s", {{"type", "sum"}, {"params", {{"signs", "+-"}}}}},
             {"dl", {{"type", "transport_delay"}, {"params", {{"delay", 0.2}, {"initial", -7}}}}},
             {"n", {{"type", "gaussian_noise"}, {"params", {{"sigma", 0}}}}},
             {"rec", memory_sink({"x", "y", "z"})},
             {"csv", {{"type", "csv_sink"}, {"params", {{"path", "w.csv"}}}}}},
            {{{"from", "a.y"}, {"to", "g.u"}},
             {{"from", "g.y"}, {"to", "s.u0"}},
             {{"from", "b.y"}, {"to", "s.u1"}},
             {{"from", "s.y"}, {"to", "dl.u"}},
             {{"from", "dl.y"}, {"to", "n.u"}},
             {{"from", "n.y"}, {"to", "rec.x"}},
             {{"from", "s.y"}, {"to", "rec.y"}},
             {{"from", "a.y"}, {"to", "rec.z"}},
             {{"from", "n.y"}, {"to", "csv.u"}}}),
      {.output_dir = dir.path()});
  // Signals: one slot per element of every output port (a, b, g, s, dl, n).
  EXPECT_EQ(d->num_signals(), static_cast<std::size_t>(6 * w));
  d->run();
  const Recording& r = d->recording("rec");
  std::vector<std::string> expected = {"t"};
  for (const auto* src : {"n.y", "s.y", "a.y"})
    for (const auto& c : names_of(src, w))
      expected.push_back(c);
  ASSERT_EQ(r.columns, expected);
  ASSERT_EQ(r.rows(), 11u);
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    for (int e = 0; e < w; ++e) {
      const double s = 3 * a[e] - b[e];
      // The delay holds `initial` until t_start + delay, then repeats the (constant) sum.
      const double delayed = t < 0.2 - 1e-9 ? -7.0 : s;
      EXPECT_NEAR(r.at(row, 1 + e), delayed, 1e-12) << "t=" << t << " e=" << e;
      EXPECT_EQ(r.at(row, 1 + w + e), s);
      EXPECT_EQ(r.at(row, 1 + 2 * w + e), a[e]);
    }
  }
  // The CSV sink names its columns the same way.
  const std::string text = read_file(dir / "w.csv");
  std::string header = "t";
  for (const auto& c : names_of("n.y", w))
    header += "," + c;
  EXPECT_EQ(text.substr(0, text.find('\n')), header);
}

INSTANTIATE_TEST_SUITE_P(Widths, WidthInheritance, testing::Values(1, 2, 3, 5));

}  // namespace
}  // namespace blockflow::test
