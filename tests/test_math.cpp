// product, saturation and select against their definitions, and their parameter errors; gain and
// sum against closed-form answers, with scalar and per-element factors.
#include "support.hpp"

namespace blockflow::test {
namespace {

const json kSim = {{"t_end", 1}, {"dt", 0.1}};

json constant(json v) {
  return {{"type", "constant"}, {"params", {{"value", std::move(v)}}}};
}

std::vector<double> last_row(const Diagram& d) {
  const Recording& r = d.recording("sink");
  std::vector<double> out;
  for (std::size_t c = 1; c < r.columns.size(); ++c)
    out.push_back(r.at(r.rows() - 1, c));
  return out;
}

TEST(Product, ElementwiseWithDivisionAndScalarExpansion) {
  auto d = run_probe(kSim,
                     {{"a", constant({1, 2, 3})},
                      {"b", constant({4, 5, 6})},
                      {"c", constant(2)},
                      {"p", {{"type", "product"}, {"params", {{"inputs", 3}}}}},
                      {"q", {{"type", "product"}, {"params", {{"inputs", "*/"}}}}}},
                     json::array({{{"from", "a.y"}, {"to", "p.u0"}},
                                  {{"from", "c.y"}, {"to", "p.u1"}},
                                  {{"from", "b.y"}, {"to", "p.u2"}},
                                  {{"from", "b.y"}, {"to", "q.u0"}},
                                  {{"from", "a.y"}, {"to", "q.u1"}}}),
                     {{"p", "p.y"}, {"q", "q.y"}});
  EXPECT_EQ(last_row(*d), (std::vector<double>{8, 20, 36, 4, 2.5, 2}));
}

TEST(Saturation, ClampsEachElement) {
  auto d = run_probe(
      kSim,
      {{"a", constant({-3, 0.5, 7})},
       {"s", {{"type", "saturation"}, {"params", {{"lower", {-1, 0, 0}}, {"upper", 2}}}}}},
      json::array({{{"from", "a.y"}, {"to", "s.u"}}}), {{"s", "s.y"}});
  EXPECT_EQ(last_row(*d), (std::vector<double>{-1, 0.5, 2}));
}

TEST(Select, PicksElementsByIndex) {
  auto d =
      run_probe(kSim,
                {{"a", constant({10, 11, 12, 13})},
                 {"s", {{"type", "select"}, {"params", {{"indices", {3, 0, 0}}}}}},
                 {"one", {{"type", "select"}, {"params", {{"indices", 2}}}}}},
                json::array({{{"from", "a.y"}, {"to", "s.u"}}, {{"from", "a.y"}, {"to", "one.u"}}}),
                {{"s", "s.y"}, {"one", "one.y"}});
  EXPECT_EQ(last_row(*d), (std::vector<double>{13, 10, 10, 12}));
}

// A mux whose inputs' widths add up past the largest int is refused at the mux, in words.
TEST(Mux, AWidthBeyondIntIsRefused) {
  json blocks = {{"c", constant(std::vector<double>(2048, 1.0))},
                 {"wide", {{"type", "mux"}, {"params", {{"inputs", 1024}}}}},
                 {"wider", {{"type", "mux"}, {"params", {{"inputs", 1024}}}}}};
  json conns = json::array();
  for (int i = 0; i < 1024; ++i) {
    conns.push_back({{"from", "c.y"}, {"to", "wide.u" + std::to_string(i)}});      // 2^21 wide
    conns.push_back({{"from", "wide.y"}, {"to", "wider.u" + std::to_string(i)}});  // 2^31
  }
  expect_error(error_of(graph(kSim, blocks, conns)), "/blocks/wider",
               "the inputs' widths add up to more than the largest width, 2147483647");
}

json with(const std::string& type, json params, json value = {1, 2, 3}) {
  return graph(
      kSim,
      {{"a", constant(std::move(value))},
       {"b", constant({1, 2})},
       {"m", {{"type", type}, {"params", std::move(params)}}}},
      json::array({{{"from", "a.y"}, {"to", "m.u" + std::string(type == "product" ? "0" : "")}}}));
}

TEST(MathBlocks, ParameterErrors) {
  const std::string at = "/blocks/m/params/";
  expect_error(error_of(with("product", {{"inputs", 0}})), at + "inputs", "must be in [1, 1024]");
  expect_error(error_of(with("product", {{"inputs", "*x"}})), at + "inputs",
               "string of '*' and '/'");
  json g = with("product", {{"inputs", 2}});
  g["connections"].push_back({{"from", "b.y"}, {"to", "m.u1"}});
  expect_error(error_of(g), at + "inputs",
               "input u1 (b.y) has width 2; every input must have width 1 or 3");
  expect_error(error_of(with("saturation", {{"lower", 1}, {"upper", 0}})), at + "upper",
               "must be >= lower (element 0");
  expect_error(error_of(with("saturation", {{"lower", {0, 1}}})), at + "lower", "has 2 elements");
  expect_error(error_of(with("select", {{"indices", {0, 3}}})), at + "indices/1",
               "index 3 is out of range: input u (a.y) has width 3");
  expect_error(error_of(with("select", {{"indices", {0, -1}}})), at + "indices/1",
               "must be an index >= 0");
  expect_error(error_of(with("select", {{"indices", 1.5}})), at + "indices",
               "must be an index >= 0");
  expect_error(error_of(with("select", {{"indices", json::array()}})), at + "indices",
               "must not be an empty array");
}

// ---- gain and sum -------------------------------------------------------------------------------

TEST(Gain, ScalarFactor) {
  auto d = build(graph(sim(2, 0.05),
                       {{"s", {{"type", "sine"}, {"params", {{"omega", 2}}}}},
                        {"g", {{"type", "gain"}, {"params", {{"k", -3.5}}}}},
                        {"rec", memory_sink({"u", "v"})}},
                       {{{"from", "s.y"}, {"to", "g.u"}},
                        {{"from", "g.y"}, {"to", "rec.u"}},
                        {{"from", "s.y"}, {"to", "rec.v"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  const auto y = column(r, "g.y"), u = column(r, "s.y"), t = column(r, "t");
  for (std::size_t i = 0; i < r.rows(); ++i) {
    EXPECT_EQ(y[i], -3.5 * u[i]);
    EXPECT_NEAR(y[i], -3.5 * std::sin(2 * t[i]), 1e-14);
  }
}

TEST(Gain, PerElementFactors) {
  auto d = build(graph(sim(1, 0.5),
                       {{"c", {{"type", "constant"}, {"params", {{"value", {1, 2, 3}}}}}},
                        {"g", {{"type", "gain"}, {"params", {{"k", {2, -1, 0.5}}}}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "c.y"}, {"to", "g.u"}}, {{"from", "g.y"}, {"to", "rec.u"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.columns, (std::vector<std::string>{"t", "g.y[0]", "g.y[1]", "g.y[2]"}));
  for (std::size_t i = 0; i < r.rows(); ++i) {
    EXPECT_EQ(r.at(i, 1), 2.0);
    EXPECT_EQ(r.at(i, 2), -2.0);
    EXPECT_EQ(r.at(i, 3), 1.5);
  }
}

TEST(Sum, SignsPlusMinusPlus) {
  // y = sin(t) - 2 sin(3t) + 0.75
  auto d = build(graph(sim(4, 0.01),
                       {{"a", {{"type", "sine"}}},
                        {"b", {{"type", "sine"}, {"params", {{"amplitude", 2}, {"omega", 3}}}}},
                        {"c", {{"type", "constant"}, {"params", {{"value", 0.75}}}}},
                        {"s", {{"type", "sum"}, {"params", {{"signs", "+-+"}}}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "a.y"}, {"to", "s.u0"}},
                        {{"from", "b.y"}, {"to", "s.u1"}},
                        {{"from", "c.y"}, {"to", "s.u2"}},
                        {{"from", "s.y"}, {"to", "rec.u"}}}));
  EXPECT_EQ(d->block("s").input_ports().size(), 3u);
  d->run();
  const Recording& r = d->recording("rec");
  for (std::size_t i = 0; i < r.rows(); ++i) {
    const double t = r.at(i, 0);
    EXPECT_NEAR(r.at(i, 1), std::sin(t) - 2 * std::sin(3 * t) + 0.75, 1e-14) << "t=" << t;
  }
}

TEST(Sum, SingleMinusNegates) {
  auto d = build(graph(sim(1, 0.5),
                       {{"c", {{"type", "constant"}, {"params", {{"value", {4, -5}}}}}},
                        {"s", {{"type", "sum"}, {"params", {{"signs", "-"}}}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "c.y"}, {"to", "s.u0"}}, {{"from", "s.y"}, {"to", "rec.u"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  EXPECT_EQ(r.at(0, r.column("s.y[0]")), -4.0);
  EXPECT_EQ(r.at(0, r.column("s.y[1]")), 5.0);
}

class VectorGain : public testing::TestWithParam<int> {};

TEST_P(VectorGain, PerElementKMatchesTheWidth) {
  const int w = GetParam();
  std::vector<double> k, one(static_cast<std::size_t>(w), 1.0);
  for (int i = 0; i < w; ++i)
    k.push_back(i - 1.5);
  auto d = build(graph(sim(1, 0.5),
                       {{"s", {{"type", "sine"}, {"params", {{"bias", one}}}}},
                        {"g", {{"type", "gain"}, {"params", {{"k", k}}}}},
                        {"rec", memory_sink({"u"})}},
                       {{{"from", "s.y"}, {"to", "g.u"}}, {{"from", "g.y"}, {"to", "rec.u"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  const auto names = names_of("g.y", w);
  for (std::size_t row = 0; row < r.rows(); ++row)
    for (int e = 0; e < w; ++e)
      EXPECT_NEAR(r.at(row, r.column(names[static_cast<std::size_t>(e)])),
                  k[static_cast<std::size_t>(e)] * (std::sin(r.at(row, 0)) + 1), 1e-14);
}

INSTANTIATE_TEST_SUITE_P(Widths, VectorGain, testing::Values(1, 2, 3, 4));

}  // namespace
}  // namespace blockflow::test
