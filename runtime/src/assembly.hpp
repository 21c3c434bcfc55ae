// What Diagram::build's collaborators share. DiagramAssembler (builder.cpp) runs them in order:
//   graph_reader       the document's shape, the block ids and types, parameters, connections,
//   plots output_claims      the files the run writes and reads, and the checks on them
//   width_propagation  the widths of every port, inherited along the connections
//   block_configuration  each block's configure(), with what it may ask of the diagram
//   step_stability     a step at which the solver makes a decaying mode grow
//   schedule           the evaluation order, and the algebraic loops that have none
//   layout             signals and states laid out in that order, the nodes moved into the diagram
#pragma once

#include <cstddef>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "blockflow/diagram.hpp"

namespace blockflow {

/// Builds a Diagram by running the collaborators in order; a friend of Diagram.
class DiagramAssembler {
 public:
  /// A block of the diagram as the collaborators handle it (Diagram::Node is the diagram's own).
  using Node = Diagram::Node;

  DiagramAssembler(const GraphSpec& spec, const Registry& registry, const BuildOptions& options)
      : spec_(spec), registry_(registry), options_(options) {}

  std::unique_ptr<Diagram> build();

 private:
  const GraphSpec& spec_;
  const Registry& registry_;
  BuildOptions options_;
  std::unique_ptr<Diagram> d_;  // owns the blocks' arena, so it outlives the nodes build() holds
};

namespace assembly {

struct Endpoint {
  std::size_t block = 0;
  std::size_t port = 0;
};

struct Connection {
  Endpoint from, to;
  std::size_t index = 0;  // position in /connections
};

/// The graph's blocks and connections as read, the blocks in the order of their ids.
struct Wiring {
  std::vector<DiagramAssembler::Node> nodes;
  std::map<std::string, std::size_t> index;                      // block id -> its node
  std::vector<std::vector<std::optional<std::size_t>>> drivers;  // per block, per input
  std::vector<Connection> connections;

  /// "<block id>.<port>" of input or output port `e`.
  std::string port_name(Endpoint e, bool input) const;
};

/// Throws the GraphError of graph `file` at JSON pointer `where`.
[[noreturn]] inline void fail(const std::string& file, const std::string& where,
                              const std::string& message) {
  throw GraphError(file, where, message);
}

/// The width of every port, per block, per port.
struct Widths {
  std::vector<std::vector<int>> in, out;
};

}  // namespace assembly
}  // namespace blockflow
