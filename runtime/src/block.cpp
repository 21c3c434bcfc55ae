// The out-of-line parts of block.hpp.
#include "blockflow/block.hpp"

#include <algorithm>

#include "blockflow/registry.hpp"

namespace blockflow {
namespace {

/// The width that a declaration's rule gives by itself: the number, kInherit, or -1 when the
/// rule is the block's to apply.
int width_of_rule(const std::string& rule) {
  if (!rule.empty() && rule.size() <= 9 &&
      std::all_of(rule.begin(), rule.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return std::stoi(rule);
  if (rule.starts_with("inherited") || rule.starts_with("as ")) return kInherit;
  return -1;
}

}  // namespace

void Block::adopt_ports(const BlockType& type) {
  const std::string who = "block type '" + type.name + "' (" + type.origin + ")";
  auto make = [&](const std::vector<PortDecl>& decls, const std::vector<int>& set,
                  const char* kind) {
    if (set.size() > decls.size())
      throw Error(who + " sets the width of " + kind + " " + std::to_string(set.size() - 1) +
                  ", but declares " + std::to_string(decls.size()) + " " + kind + "s");
    std::vector<PortSpec> ports;
    for (std::size_t i = 0; i < decls.size(); ++i) {
      const PortDecl& d = decls[i];
      const int width = i < set.size() && set[i] != kNotSet ? set[i] : width_of_rule(d.width);
      if (width == kNoPort) continue;
      if (ports.size() < i)
        throw Error(who + " leaves out " + kind + " '" + decls[ports.size()].name +
                    "' but not the later '" + d.name + "': only the last may be left out");
      if (width < 0)
        throw Error(who + ": the width of " + kind + " '" + d.name + "' is \"" + d.width +
                    "\", a rule for the block to apply (set_" + kind +
                    "_width in its constructor), and it did not");
      ports.push_back({d.name, width, d.feedthrough});
    }
    return ports;
  };
  if (type.variable_ports.empty()) {
    if (!inputs_.empty())
      throw Error(who + " declares input '" + inputs_.front().name +
                  "' itself: its inputs are those of its BlockType, unless variable_ports says "
                  "which parameter they come from");
    inputs_ = make(type.inputs, in_widths_, "input");
    if (in_feedthrough_.size() > inputs_.size())
      throw Error(who + " sets the feedthrough of input " +
                  std::to_string(in_feedthrough_.size() - 1) + ", but declares " +
                  std::to_string(inputs_.size()) + " inputs");
    for (std::size_t i = 0; i < in_feedthrough_.size(); ++i)
      if (in_feedthrough_[i] != kNotSet) inputs_[i].feedthrough = in_feedthrough_[i] == 1;
  } else if (!in_widths_.empty() || !in_feedthrough_.empty()) {
    throw Error(who + " sets an input by its place, but its inputs come from parameter '" +
                type.variable_ports + "' (declare_input)");
  }
  outputs_ = make(type.outputs, out_widths_, "output");
  in_widths_.clear();
  out_widths_.clear();
  in_feedthrough_.clear();
}

std::size_t Recording::column(const std::string& name) const {
  for (std::size_t i = 0; i < columns.size(); ++i)
    if (columns[i] == name) return i;
  throw Error("no column '" + name + "' (columns: " + join(columns) + ")");
}

}  // namespace blockflow
