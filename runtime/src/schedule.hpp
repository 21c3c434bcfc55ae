// The evaluation order: a topological order of the blocks along the connections into inputs that
// feed straight through; a cycle of those is an algebraic loop, refused with its blocks named.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "assembly.hpp"

namespace blockflow::assembly {

/// The blocks of `w` (their places in w.nodes) in evaluation order. @throws GraphError (of graph
/// `file`) naming every algebraic loop.
std::vector<std::size_t> schedule(const std::string& file, const Wiring& w);

}  // namespace blockflow::assembly
