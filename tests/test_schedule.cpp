// Evaluation order: Diagram::schedule() puts every block after the drivers of its feedthrough
// inputs, whatever order the blocks are declared in; loops without a state are refused by name.
#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <regex>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

std::string block_of(const std::string& endpoint) {
  return endpoint.substr(0, endpoint.rfind('.'));
}
std::string port_of(const std::string& endpoint) {
  return endpoint.substr(endpoint.rfind('.') + 1);
}

/// Checks that schedule() is a permutation of the blocks and that, for every connection into a
/// feedthrough input, the driver comes first. Returns the number of feedthrough edges checked.
int expect_respects_feedthrough(Diagram& d, const json& doc) {
  const std::vector<std::string> order = d.schedule();
  std::map<std::string, std::size_t> pos;
  for (std::size_t k = 0; k < order.size(); ++k)
    pos[order[k]] = k;
  EXPECT_EQ(order.size(), doc["blocks"].size());
  EXPECT_EQ(pos.size(), order.size()) << "a block is scheduled twice";
  for (const auto& [id, b] : doc["blocks"].items())
    EXPECT_TRUE(pos.count(id)) << id;
  int edges = 0;
  for (const auto& c : doc["connections"]) {
    const std::string from = block_of(c["from"]), to = block_of(c["to"]);
    bool feedthrough = false;
    for (const PortSpec& p : d.block(to).input_ports())
      if (p.name == port_of(c["to"])) feedthrough = p.feedthrough;
    if (!feedthrough) continue;
    ++edges;
    EXPECT_LT(pos[from], pos[to]) << from << " drives " << c["to"] << " directly";
  }
  return edges;
}

/// prefix + number, built by appending (GCC 12 warns falsely on "literal" + std::to_string).
std::string numbered(const char* prefix, int i) {
  return std::string(prefix).append(std::to_string(i));
}

json short_sim() {
  return {{"t_end", 1}, {"dt", 0.1}};
}

GraphError loop_error(const json& doc) {
  try {
    build(doc);
  } catch (const GraphError& e) {
    return e;
  }
  ADD_FAILURE() << "expected an algebraic loop error";
  return GraphError("", "", "");
}

TEST(Schedule, ChainDeclaredInReverseAlphabeticalOrder) {
  // z -> y -> x -> w(+ v) -> u -> rec: the ids sort the opposite way to the data flow.
  // u = 2 * (x - v), x = -y, y = 3 z, z = sin t  =>  u = 2 (-3 sin t - 0.5).
  const json doc = graph(short_sim(),
                         {{"z", {{"type", "sine"}}},
                          {"y", {{"type", "gain"}, {"params", {{"k", 3}}}}},
                          {"x", {{"type", "gain"}, {"params", {{"k", -1}}}}},
                          {"w", {{"type", "sum"}, {"params", {{"signs", "+-"}}}}},
                          {"v", {{"type", "constant"}, {"params", {{"value", 0.5}}}}},
                          {"u", {{"type", "gain"}, {"params", {{"k", 2}}}}},
                          {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"a", "b"}}}}}}},
                         {{{"from", "u.y"}, {"to", "rec.a"}},
                          {{"from", "w.y"}, {"to", "u.u"}},
                          {{"from", "v.y"}, {"to", "w.u1"}},
                          {{"from", "x.y"}, {"to", "w.u0"}},
                          {{"from", "y.y"}, {"to", "x.u"}},
                          {{"from", "z.y"}, {"to", "y.u"}},
                          {{"from", "z.y"}, {"to", "rec.b"}}});
  auto d = build(doc);
  EXPECT_EQ(expect_respects_feedthrough(*d, doc), 5);
  const auto order = d->schedule();
  auto at = [&](const char* id) {
    return std::find(order.begin(), order.end(), id) - order.begin();
  };
  EXPECT_LT(at("z"), at("y"));
  EXPECT_LT(at("y"), at("x"));
  EXPECT_LT(at("x"), at("w"));
  EXPECT_LT(at("w"), at("u"));
  // In this order every value is of the same instant: no one-step lag anywhere in the chain.
  d->run();
  const Recording& r = d->recording("rec");
  for (std::size_t k = 0; k < r.rows(); ++k)
    EXPECT_NEAR(r.at(k, 1), 2 * (-3 * std::sin(r.at(k, 0)) - 0.5), 1e-14) << "t=" << r.at(k, 0);
}

TEST(Schedule, RandomLayeredDagInAnyDeclarationOrder) {
  // 40 gains and sums wired as a random DAG over a constant, named so that the declaration
  // (alphabetical) order is unrelated to the data flow. Each node's value is known exactly:
  // a gain doubles, a sum adds its two inputs.
  std::mt19937 rng(12345);
  const int n = 40;
  std::vector<std::string> ids(n);
  for (int i = 0; i < n; ++i)
    ids[static_cast<std::size_t>(i)] = numbered("n", 1000 - 7 * i);
  std::shuffle(ids.begin(), ids.end(), rng);
  json blocks = {{"src", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                 {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", json::array()}}}}}};
  json conns = json::array();
  std::vector<double> value(static_cast<std::size_t>(n));
  auto driver = [&](int i) -> std::pair<std::string, double> {
    if (i == 0) return {"src.y", 1.0};
    const auto j = std::uniform_int_distribution<int>(0, i)(rng);
    if (j == i) return {"src.y", 1.0};
    return {ids[static_cast<std::size_t>(j)] + ".y", value[static_cast<std::size_t>(j)]};
  };
  for (int i = 0; i < n; ++i) {
    const std::string& id = ids[static_cast<std::size_t>(i)];
    if (i % 3 == 2) {
      blocks[id] = {{"type", "sum"}};
      const auto [a, va] = driver(i);
      const auto [b, vb] = driver(i);
      conns.push_back({{"from", a}, {"to", id + ".u0"}});
      conns.push_back({{"from", b}, {"to", id + ".u1"}});
      value[static_cast<std::size_t>(i)] = va + vb;
    } else {
      blocks[id] = {{"type", "gain"}, {"params", {{"k", 2}}}};
      const auto [a, va] = driver(i);
      conns.push_back({{"from", a}, {"to", id + ".u"}});
      value[static_cast<std::size_t>(i)] = 2 * va;
    }
    blocks["rec"]["params"]["inputs"].push_back(numbered("p", i));
    conns.push_back({{"from", id + ".y"}, {"to", numbered("rec.p", i)}});
  }
  const json doc = graph(short_sim(), blocks, conns);
  auto d = build(doc);
  EXPECT_GE(expect_respects_feedthrough(*d, doc), n);
  d->run();
  const Recording& r = d->recording("rec");
  for (int i = 0; i < n; ++i) {
    const std::size_t c = r.column(ids[static_cast<std::size_t>(i)] + ".y");
    for (std::size_t k = 0; k < r.rows(); ++k)
      EXPECT_EQ(r.at(k, c), value[static_cast<std::size_t>(i)]) << ids[static_cast<std::size_t>(i)];
  }
}

TEST(Schedule, FeedbackThroughAnIntegratorSchedules) {
  // x'' = -x: integrators a (x) and b (x'), gain g = -x; a loop a -> g -> b -> a whose only
  // feedthrough edge is a -> g. x0 = [1] (an array) fixes the loop's width.
  const json doc = graph({{"t_end", 1}, {"dt", 0.01}},
                         {{"a", {{"type", "integrator"}, {"params", {{"x0", {1}}}}}},
                          {"b", {{"type", "integrator"}}},
                          {"g", {{"type", "gain"}, {"params", {{"k", -1}}}}},
                          {"rec", {{"type", "memory_sink"}}}},
                         {{{"from", "g.y"}, {"to", "b.u"}},
                          {{"from", "b.y"}, {"to", "a.u"}},
                          {{"from", "a.y"}, {"to", "g.u"}},
                          {{"from", "a.y"}, {"to", "rec.u"}}});
  auto d = build(doc);
  EXPECT_EQ(expect_respects_feedthrough(*d, doc), 1);
  EXPECT_EQ(d->num_states(), 2u);
  d->run();
  const Recording& r = d->recording("rec");
  EXPECT_NEAR(r.at(r.rows() - 1, 1), std::cos(1.0), 1e-9);
}

TEST(Schedule, FeedbackThroughADelaySchedules) {
  const json doc = graph({{"t_end", 1}, {"dt", 0.1}},
                         {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                          {"s", {{"type", "sum"}}},
                          {"g", {{"type", "gain"}, {"params", {{"k", 0.5}}}}},
                          {"d", {{"type", "transport_delay"}, {"params", {{"delay", 0.2}}}}}},
                         {{{"from", "c.y"}, {"to", "s.u0"}},
                          {{"from", "d.y"}, {"to", "s.u1"}},
                          {{"from", "s.y"}, {"to", "g.u"}},
                          {{"from", "g.y"}, {"to", "d.u"}}});
  auto d = build(doc);
  EXPECT_EQ(expect_respects_feedthrough(*d, doc), 3);
}

TEST(Schedule, TwoSeparateLoopsAreBothNamed) {
  // Loop 1: a1 -> b1 -> a1 (gain, sum); loop 2: a2 -> b2 -> c2 -> a2 (three gains and a sum);
  // src feeds both, tail hangs off loop 2. Neither src nor tail is in a loop.
  const json doc = graph(short_sim(),
                         {{"src", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                          {"a1", {{"type", "gain"}}},
                          {"b1", {{"type", "sum"}}},
                          {"a2", {{"type", "sum"}}},
                          {"b2", {{"type", "gain"}}},
                          {"c2", {{"type", "gain"}}},
                          {"tail", {{"type", "gain"}}}},
                         {{{"from", "src.y"}, {"to", "b1.u0"}},
                          {{"from", "a1.y"}, {"to", "b1.u1"}},
                          {{"from", "b1.y"}, {"to", "a1.u"}},
                          {{"from", "src.y"}, {"to", "a2.u0"}},
                          {{"from", "c2.y"}, {"to", "a2.u1"}},
                          {{"from", "a2.y"}, {"to", "b2.u"}},
                          {{"from", "b2.y"}, {"to", "c2.u"}},
                          {{"from", "c2.y"}, {"to", "tail.u"}}});
  const GraphError e = loop_error(doc);
  EXPECT_EQ(e.pointer(), "/connections");
  const std::string& m = e.message();
  const std::regex pattern(
      "^algebraic loop through blocks (a1, b1|a2, b2, c2); and through (a1, b1|a2, b2, c2): "
      "each feeds its input straight to its output");
  EXPECT_TRUE(std::regex_search(m, pattern)) << m;
  EXPECT_NE(m.find("a1, b1"), std::string::npos) << m;
  EXPECT_NE(m.find("a2, b2, c2"), std::string::npos) << m;
  EXPECT_EQ(m.find("src"), std::string::npos) << m;
  EXPECT_EQ(m.find("tail"), std::string::npos) << m;
}

TEST(Schedule, LoopAndSelfLoopTogether) {
  const json doc = graph(short_sim(),
                         {{"src", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                          {"p", {{"type", "gain"}}},
                          {"q", {{"type", "sum"}}},
                          {"self", {{"type", "sum"}}}},
                         {{{"from", "src.y"}, {"to", "q.u0"}},
                          {{"from", "p.y"}, {"to", "q.u1"}},
                          {{"from", "q.y"}, {"to", "p.u"}},
                          {{"from", "src.y"}, {"to", "self.u0"}},
                          {{"from", "self.y"}, {"to", "self.u1"}}});
  const std::string m = loop_error(doc).message();
  EXPECT_NE(m.find("p, q"), std::string::npos) << m;
  EXPECT_TRUE(std::regex_search(m, std::regex("(blocks|through) self[;:]"))) << m;
}

TEST(Schedule, OneIntegratorBreaksOnlyItsOwnLoop) {
  // Two loops; one goes through an integrator and is fine, the other is algebraic.
  const json doc = graph(short_sim(),
                         {{"src", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                          {"ok_sum", {{"type", "sum"}, {"params", {{"signs", "+-"}}}}},
                          {"ok_int", {{"type", "integrator"}}},
                          {"bad_sum", {{"type", "sum"}}},
                          {"bad_gain", {{"type", "gain"}}}},
                         {{{"from", "src.y"}, {"to", "ok_sum.u0"}},
                          {{"from", "ok_int.y"}, {"to", "ok_sum.u1"}},
                          {{"from", "ok_sum.y"}, {"to", "ok_int.u"}},
                          {{"from", "ok_int.y"}, {"to", "bad_sum.u0"}},
                          {{"from", "bad_gain.y"}, {"to", "bad_sum.u1"}},
                          {{"from", "bad_sum.y"}, {"to", "bad_gain.u"}}});
  const std::string m = loop_error(doc).message();
  EXPECT_NE(m.find("through blocks bad_gain, bad_sum:"), std::string::npos) << m;
  EXPECT_EQ(m.find("ok_"), std::string::npos) << m;
  EXPECT_EQ(m.find("; and through"), std::string::npos) << m;
}

}  // namespace
}  // namespace blockflow::test
