#include "blockflow/registry.hpp"

namespace blockflow {

void Registry::add(BlockType type) {
  if (type.name.empty()) throw Error("a block type needs a name");
  if (!type.factory) throw Error("block type '" + type.name + "' has no factory");
  auto it = types_.find(type.name);
  if (it != types_.end())
    throw Error("block type '" + type.name + "' from " + type.origin +
                " is already registered by " + it->second.origin);
  std::string name = type.name;
  types_.emplace(std::move(name), std::move(type));
}

BlockPtr BlockType::make(const Params& params) const {
  BlockPtr block = factory(params);
  if (block) block->adopt_ports(*this);
  return block;
}

const BlockType* Registry::find(const std::string& name) const {
  auto it = types_.find(name);
  return it == types_.end() ? nullptr : &it->second;
}

std::vector<std::string> Registry::names() const {
  std::vector<std::string> out;
  for (const auto& [name, type] : types_)
    out.push_back(name);
  return out;
}

}  // namespace blockflow
