// `blockflow dot`: the diagram as Graphviz DOT, and the connection list the builder keeps for it.
#include <map>
#include <regex>
#include <set>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

struct Dot {
  std::string header;
  std::map<std::string, std::string> node_labels;  // id -> label
  struct Edge {
    std::string from, to, label, style;
  };
  std::vector<Edge> edges;
  std::vector<std::string> graph_attributes;
  bool closed = false;
};

/// Parses the DOT that write_graphviz writes: a header line, graph attributes, one node or edge
/// statement per line, a closing brace. Fails the test on anything else.
Dot parse_dot(const std::string& text) {
  Dot d;
  std::istringstream in(text);
  std::string line;
  std::getline(in, d.header);
  const std::regex node(R"re(^("[^"]*"|\w+) \[label="((?:[^"\\]|\\.)*)"(.*)\];$)re");
  const std::regex edge(
      R"re(^("[^"]*"|\w+)->("[^"]*"|\w+)\s+\[label="((?:[^"\\]|\\.)*)", style=(\w+)\];$)re");
  const std::regex attribute(R"re(^\w+=("[^"]*"|\w+);$)re");
  std::smatch m;
  while (std::getline(in, line)) {
    if (line == "}") {
      d.closed = true;
      continue;
    }
    EXPECT_FALSE(d.closed) << "text after the closing brace: " << line;
    if (std::regex_match(line, m, edge))
      d.edges.push_back({m[1], m[2], m[3], m[4]});
    else if (std::regex_match(line, m, node))
      d.node_labels[m[1]] = m[2];
    else if (std::regex_match(line, m, attribute))
      d.graph_attributes.push_back(line);
    else
      ADD_FAILURE() << "not a DOT statement: " << line;
  }
  return d;
}

TEST(Dot, OneNodePerBlockOneEdgePerConnection) {
  const auto g = source_dir() / "graphs/paper/two_step_fig4-6.json";
  const auto r = run_cli("dot " + g.string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << r.err;
  const Dot d = parse_dot(r.out);
  EXPECT_EQ(d.header, "digraph G {");
  EXPECT_TRUE(d.closed);
  EXPECT_THAT(d.graph_attributes, testing::Contains("rankdir=LR;"));

  const json doc = load_graph(g).doc;
  ASSERT_EQ(d.node_labels.size(), doc["blocks"].size());
  for (const auto& [id, block] : doc["blocks"].items()) {
    ASSERT_TRUE(d.node_labels.count(id)) << id;
    const std::string& label = d.node_labels.at(id);
    EXPECT_EQ(label.rfind(id + "\\n" + block["type"].get<std::string>(), 0), 0u) << label;
  }
  // key parameters in the label
  EXPECT_THAT(d.node_labels.at("delay"), testing::HasSubstr("delay = 0.5"));
  EXPECT_THAT(d.node_labels.at("diff"), testing::HasSubstr("k = [4,6,4,1]"));

  ASSERT_EQ(d.edges.size(), doc["connections"].size());
  std::multiset<std::string> want, got;
  for (const auto& c : doc["connections"]) {
    const std::string from = c["from"], to = c["to"];
    want.insert(from.substr(0, from.find('.')) + " " + to.substr(0, to.find('.')) + " " +
                from.substr(from.find('.') + 1) + " -> " + to.substr(to.find('.') + 1));
  }
  for (const auto& e : d.edges)
    got.insert(e.from + " " + e.to + " " + e.label.substr(0, e.label.rfind(" [")));
  EXPECT_EQ(got, want);
  // widths as the builder resolved them: the 4th-order stage 2 and the muxed truth are 4 wide
  bool stage2 = false;
  for (const auto& e : d.edges) {
    if (e.from == "diff" && e.label == "stage2 -> estimate [4]") stage2 = true;
    if (e.from == "delay" && e.to == "diff") {
      EXPECT_EQ(e.label, "y -> u [1]");
    }
    if (e.to == "sink") {
      EXPECT_EQ(e.style, "dashed") << "sinks do not feed through";
    }
    if (e.from == "source" && e.to == "truth") {
      EXPECT_EQ(e.style, "solid");
    }
  }
  EXPECT_TRUE(stage2);
}

TEST(Dot, QuotesIdsAndValuesThatNeedIt) {
  TempDir dir;
  write_file(dir / "g.json",
             graph({{"t_end", 1}, {"dt", 0.1}},
                   {{"my-source", {{"type", "constant"}, {"params", {{"value", 2}}}}},
                    {"sink",
                     {{"type", "csv_sink"},
                      {"params", {{"path", "a \"quoted\" name.csv"}, {"inputs", {"u"}}}}}}},
                   json::array({{{"from", "my-source.y"}, {"to", "sink.u"}}}))
                 .dump());
  const auto r = run_cli("dot " + (dir / "g.json").string());
  ASSERT_EQ(r.status, 0) << r.err;
  const Dot d = parse_dot(r.out);
  ASSERT_TRUE(d.node_labels.count("\"my-source\"")) << r.out;
  ASSERT_EQ(d.edges.size(), 1u);
  EXPECT_EQ(d.edges[0].from, "\"my-source\"");
  EXPECT_THAT(d.node_labels.at("sink"), testing::HasSubstr("a 'quoted' name.csv"));
}

// DOT's keywords cannot name a node unquoted: blocks called node, Edge, graph ... are still
// drawn, each its own node, with its id in the label.
TEST(Dot, BlocksNamedLikeDotKeywordsAreDrawn) {
  if (std::system("command -v dot >/dev/null 2>&1") != 0) GTEST_SKIP() << "graphviz not installed";
  TempDir dir;
  json blocks = json::object(), connections = json::array();
  const std::vector<std::string> ids = {"node", "Edge", "graph", "DIGRAPH", "subgraph", "strict"};
  for (std::size_t i = 0; i < ids.size(); ++i) {
    blocks[ids[i]] = {{"type", i == 0 ? "sine" : "gain"}};
    if (i > 0) connections.push_back({{"from", ids[i - 1] + ".y"}, {"to", ids[i] + ".u"}});
  }
  write_file(dir / "g.json", graph({{"t_end", 1}, {"dt", 0.1}}, blocks, connections).dump());
  const auto r = run_cli("dot " + (dir / "g.json").string());
  ASSERT_EQ(r.status, 0) << r.err;
  const Dot d = parse_dot(r.out);
  EXPECT_EQ(d.node_labels.size(), ids.size()) << r.out;
  EXPECT_EQ(d.edges.size(), ids.size() - 1) << r.out;
  for (const std::string& id : ids)
    EXPECT_TRUE(d.node_labels.count("\"" + id + ".\"")) << id << " in " << r.out;
  write_file(dir / "g.dot", r.out);
  const std::string cmd = "dot -Tsvg -o " + (dir / "g.svg").string() + " " +
                          (dir / "g.dot").string() + " 2>" + (dir / "err").string();
  EXPECT_EQ(std::system(cmd.c_str()), 0) << read_file(dir / "err");
  for (const std::string& id : ids)  // each block's label, once
    EXPECT_THAT(read_file(dir / "g.svg"), testing::HasSubstr(">" + id + "</text>"));
}

// dot builds the graph as run does, with run's options on paths and buffers.
TEST(Dot, TakesRunsBuildOptions) {
  TempDir dir;
  write_file(dir / "data.csv", "t,y\n0,1\n1,2\n");
  write_file(dir / "g" / "g.json",
             graph({{"t_end", 1}, {"dt", 0.1}},
                   {{"src", {{"type", "csv_source"}, {"params", {{"path", "../data.csv"}}}}},
                    {"sink", {{"type", "memory_sink"}}}},
                   json::array({{{"from", "src.y"}, {"to", "sink.u"}}}))
                 .dump());
  const std::string g = (dir / "g" / "g.json").string();
  const auto refused = run_cli("dot " + g);
  EXPECT_EQ(refused.status, 2);
  EXPECT_THAT(refused.err, testing::HasSubstr("--allow-outside-paths"));
  const auto r = run_cli("dot " + g + " --allow-outside-paths");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(parse_dot(r.out).node_labels.size(), 2u);
  const auto small = run_cli("dot " + g + " --allow-outside-paths --max-buffer-mb 1e-9");
  EXPECT_EQ(small.status, 2) << small.err;
  EXPECT_THAT(small.err, testing::HasSubstr("MiB limit"));
}

TEST(Dot, RendersWithGraphvizWhenInstalled) {
  if (std::system("command -v dot >/dev/null 2>&1") != 0) GTEST_SKIP() << "graphviz not installed";
  TempDir dir;
  const auto g = source_dir() / "graphs/paper/high_gain_fig1-3.json";
  const std::string cmd = std::string(BLOCKFLOW_EXE) + " dot " + g.string() + " | dot -Tsvg -o " +
                          (dir / "g.svg").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  EXPECT_THAT(read_file(dir / "g.svg"), testing::HasSubstr("<svg"));
}

TEST(Dot, BadGraphsAreRefusedLikeValidate) {
  TempDir dir;
  write_file(dir / "g.json", R"({"format": "blockflow-graph/1"})");
  const auto r = run_cli("dot " + (dir / "g.json").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_TRUE(r.out.empty());
  EXPECT_THAT(r.err, testing::HasSubstr("/simulation"));
}

TEST(DiagramConnections, KeepResolvedWidthsInGraphOrder) {
  // the gain's input and output inherit their width from the 3-wide mux
  auto d = build(graph({{"t_end", 1}, {"dt", 0.1}},
                       {{"a", {{"type", "constant"}, {"params", {{"value", json::array({1, 2})}}}}},
                        {"b", {{"type", "constant"}, {"params", {{"value", 3}}}}},
                        {"m", {{"type", "mux"}, {"params", {{"inputs", 2}}}}},
                        {"g", {{"type", "gain"}, {"params", {{"k", 2}}}}},
                        {"s", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
                       json::array({{{"from", "a.y"}, {"to", "m.u0"}},
                                    {{"from", "b.y"}, {"to", "m.u1"}},
                                    {{"from", "m.y"}, {"to", "g.u"}},
                                    {{"from", "g.y"}, {"to", "s.u"}}})));
  const auto& c = d->connections();
  ASSERT_EQ(c.size(), 4u);
  EXPECT_EQ(c[0].from_block, "a");
  EXPECT_EQ(c[0].from_port, "y");
  EXPECT_EQ(c[0].to_block, "m");
  EXPECT_EQ(c[0].to_port, "u0");
  EXPECT_EQ(c[0].width, 2);
  EXPECT_EQ(c[1].width, 1);
  EXPECT_EQ(c[2].width, 3);
  EXPECT_EQ(c[3].width, 3);
  EXPECT_TRUE(c[2].feedthrough);
  EXPECT_FALSE(c[3].feedthrough);
  for (std::size_t i = 0; i < c.size(); ++i)
    EXPECT_EQ(c[i].index, i);
}

}  // namespace
}  // namespace blockflow::test
