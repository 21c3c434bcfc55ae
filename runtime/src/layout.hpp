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
};

/// Charges the signals (every output port) to the run's budget before the blocks are configured:
/// what a block allocates per element of its signals is then bounded too. @throws GraphError.
void charge_signals(const std::string& file, const Widths& widths, MemoryBudget& budget);

/// Lays out the blocks of `w` in `order` and moves its nodes into the Layout, charging the
/// states to `budget`. @throws GraphError (of graph `file`) when the budget cannot hold them, or
/// they are more than the call records' 32-bit indices reach.
Layout lay_out(const std::string& file, Wiring& w, const Widths& widths,
               const std::vector<std::size_t>& order, MemoryBudget& budget);

}  // namespace blockflow::assembly
