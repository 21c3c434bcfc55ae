// product, saturation and select against their definitions, and their parameter errors.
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

}  // namespace
}  // namespace blockflow::test
