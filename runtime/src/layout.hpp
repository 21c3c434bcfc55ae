// The built diagram's memory: the nodes in evaluation order, each block's outputs and states laid
// out one after another in that order, and what the diagram keeps of the connections.
#pragma once

#include <cstddef>
#include <string>
#include <unordered_map>
#include <vector>

#include "assembly.hpp"

namespace blockflow::assembly {

/// The resolved connections, kept on the diagram for `blockflow dot` and other tools. Runs
/// before lay_out() moves the nodes out of `w`.
std::vector<ConnectionInfo> describe_connections(const Wiring& w, const Widths& widths);

/// What the diagram holds once built; the nodes' views point into `signals`.
struct Layout {
  std::vector<double> signals;                              // every output port, contiguous
  std::vector<double> x;                                    // every continuous state, contiguous
  std::vector<DiagramAssembler::Node> nodes;                // in evaluation order
  std::unordered_map<std::string, std::size_t> node_index;  // id -> its place in nodes
  std::vector<std::size_t> output_nodes, state_nodes, update_nodes;
};

/// Lays out the blocks of `w` in `order` and moves its nodes into the Layout. @throws GraphError
/// (of graph `file`) when the signals and states would need more than `max_buffer_bytes`, or
/// more than the call records' 32-bit indices reach.
Layout lay_out(const std::string& file, Wiring& w, const Widths& widths,
               const std::vector<std::size_t>& order, std::size_t max_buffer_bytes);

}  // namespace blockflow::assembly
