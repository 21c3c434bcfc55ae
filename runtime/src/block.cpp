// The out-of-line parts of block.hpp.
#include "blockflow/block.hpp"

namespace blockflow {

std::size_t Recording::column(const std::string& name) const {
  for (std::size_t i = 0; i < columns.size(); ++i)
    if (columns[i] == name) return i;
  throw Error("no column '" + name + "' (columns: " + join(columns) + ")");
}

}  // namespace blockflow
