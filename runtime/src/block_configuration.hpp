// Each block's configure(), in the order of the graph's ids, with what it may ask of the diagram
// (its ports' widths and drivers, other blocks, the files it writes and reads); then the check
// that the outputs a block declares as states are among its states.
#pragma once

#include <string>

#include "assembly.hpp"

namespace blockflow::assembly {

class OutputClaims;

/// Configures the blocks of `w`, which claim in `claims` the files they write and record those
/// they read. @throws GraphError (of graph `file`), Error for a block type's own fault.
void configure_blocks(const std::string& file, Wiring& w, const Widths& widths,
                      const BuildInfo& info, OutputClaims& claims);

}  // namespace blockflow::assembly
