// A diagram as Graphviz DOT (`blockflow dot`, blockflow.dot()), written with Boost.Graph.
#pragma once

#include <iosfwd>

#include "blockflow/diagram.hpp"

namespace blockflow::app {

/// Writes the diagram as Graphviz DOT: one node per block (id, type, the parameters the graph
/// sets), one edge per connection (port names and width).
void write_dot(std::ostream& out, const Diagram& d, const GraphSpec& spec);

}  // namespace blockflow::app
