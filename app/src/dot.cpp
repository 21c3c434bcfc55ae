// `blockflow dot GRAPH`: the built diagram as Graphviz DOT, written by Boost.Graph's
// write_graphviz_dp. Render it with `blockflow dot g.json | dot -Tsvg -o g.svg`.
#include "blockflow/app/dot.hpp"

#include <map>
#include <ostream>
#include <string>
#include <vector>

// GCC 12 at -O3 reports Boost.Graph's edge iterator (a boost::optional) inside write_graphviz as
// maybe uninitialized, falsely.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <boost/graph/adjacency_list.hpp>
#include <boost/graph/graphviz.hpp>
#include <boost/property_map/dynamic_property_map.hpp>

namespace blockflow::app {

namespace {

struct BlockVertex {
  std::string name, label, tooltip;  // name: the DOT node's, see node_name()
};
struct ConnectionEdge {
  std::string label, style;
};
using DotGraph =
    boost::adjacency_list<boost::vecS, boost::vecS, boost::directedS, BlockVertex, ConnectionEdge>;

/// Text safe inside a DOT quoted string once write_graphviz has escaped its quotes: no
/// backslashes or double quotes of its own, no line breaks.
std::string dot_safe(std::string s) {
  for (char& c : s)
    if (c == '"')
      c = '\'';
    else if (c == '\\')
      c = '/';
    else if (c == '\n' || c == '\r' || c == '\t')
      c = ' ';
  return s;
}

/// write_graphviz writes a name or value unquoted where DOT allows it, and so writes DOT's
/// keywords (in any case) bare, where they are a syntax error: such a text gets `mark` appended,
/// which makes write_graphviz quote it.
std::string unless_keyword(std::string s, char mark) {
  std::string lower;
  for (char c : s)
    lower += static_cast<char>(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c);
  for (const char* keyword : {"node", "edge", "graph", "digraph", "subgraph", "strict"})
    if (lower == keyword) return s + mark;
  return s;
}

/// The DOT name of block `id`: the id itself, or for a keyword the id and a '.', which no block
/// id contains, so that no other block has the name ("node."). The label shows the id.
std::string node_name(const std::string& id) {
  return unless_keyword(id, '.');
}

std::string short_value(const json& v) {
  std::string s = v.is_string() ? v.get<std::string>() : v.dump();
  if (s.size() > 36) s = s.substr(0, 33) + "...";
  return dot_safe(s);
}

}  // namespace

void write_dot(std::ostream& out, const Diagram& d, const GraphSpec& spec) {
  DotGraph g;
  std::map<std::string, DotGraph::vertex_descriptor> vertex;
  const json& blocks = spec.doc.at("blocks");
  for (const std::string& id : d.schedule()) {
    // The label: id, type, then the parameters the graph sets (the ones that tell blocks apart).
    std::string label = dot_safe(id) + "\\n" + dot_safe(d.block_type(id));
    const json& entry = blocks.at(id);
    if (entry.contains("params") && entry["params"].is_object()) {
      std::size_t shown = 0;
      for (const auto& [k, v] : entry["params"].items()) {
        if (++shown > 6) {
          label += "\\n...";
          break;
        }
        label += "\\n" + dot_safe(k) + " = " + short_value(v);
      }
    }
    // A space after a keyword: the text on hover is the same.
    std::string tooltip =
        unless_keyword(entry.contains("description") && entry["description"].is_string()
                           ? dot_safe(entry["description"].get<std::string>())
                           : dot_safe(id),
                       ' ');
    vertex[id] = boost::add_vertex(BlockVertex{node_name(id), label, tooltip}, g);
  }
  for (const ConnectionInfo& c : d.connections())
    boost::add_edge(
        vertex.at(c.from_block), vertex.at(c.to_block),
        ConnectionEdge{dot_safe(c.from_port) + " -> " + dot_safe(c.to_port) + " [" +
                           std::to_string(c.width) + "]",
                       // Inputs without direct feedthrough (delays, integrators) break loops.
                       c.feedthrough ? "solid" : "dashed"},
        g);

  boost::dynamic_properties dp;
  dp.property("node_id", boost::get(&BlockVertex::name, g));
  dp.property("label", boost::get(&BlockVertex::label, g));
  dp.property("tooltip", boost::get(&BlockVertex::tooltip, g));
  dp.property("shape",
              boost::make_constant_property<DotGraph::vertex_descriptor>(std::string("box")));
  dp.property("style",
              boost::make_constant_property<DotGraph::vertex_descriptor>(std::string("rounded")));
  dp.property("label", boost::get(&ConnectionEdge::label, g));
  dp.property("style", boost::get(&ConnectionEdge::style, g));
  dp.property("rankdir", boost::make_constant_property<DotGraph*>(std::string("LR")));
  dp.property("fontname", boost::make_constant_property<DotGraph*>(std::string("Helvetica")));
  boost::write_graphviz_dp(out, g, dp);
}

}  // namespace blockflow::app
