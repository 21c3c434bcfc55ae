// The built-in block library. It registers through the same Registry path as plugins do.
#pragma once

#include "blockflow/registry.hpp"

namespace blockflow {

/// Adds every built-in block type to `registry`.
void register_builtin_blocks(Registry& registry);

}  // namespace blockflow
