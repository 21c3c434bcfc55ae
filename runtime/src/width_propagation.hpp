// The width of every port: declared, or inherited along the connections from the driving output
// (Block::propagate_widths fills a block's outputs from its inputs), then checked to be known and
// to match at both ends of every connection.
#pragma once

#include <string>

#include "assembly.hpp"

namespace blockflow::assembly {

/// The widths of the ports of `w`'s blocks. @throws GraphError (of graph `file`).
Widths propagate_widths(const std::string& file, const Wiring& w);

}  // namespace blockflow::assembly
