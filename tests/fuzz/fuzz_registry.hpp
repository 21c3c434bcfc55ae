// The registry both fuzz targets build against: the built-in blocks and the project's plugins,
// loaded once for the whole fuzzing session.
#pragma once

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/plugins.hpp"

namespace blockflow::fuzz {

inline const Registry& registry() {
  static const Registry r = [] {
    Registry reg;
    register_builtin_blocks(reg);
    load_plugins(reg);
    return reg;
  }();
  return r;
}

}  // namespace blockflow::fuzz
