// The out-of-line parts of block.hpp.
#include "blockflow/block.hpp"

#include <algorithm>

#include "blockflow/capabilities.hpp"
#include "blockflow/registry.hpp"

namespace blockflow {
namespace {

/// The width that a declaration's rule gives: the number; kInherit; the value of the integer
/// parameter it names ("order"), when that is a width (>= 1: a 0 would read as kInherit); the
/// length of the parameter in "len(<param>)" (1 for a number); or -1 when the rule is the
/// block's to apply.
int width_of_rule(const std::string& rule, const BlockType& type, const Params& params) {
  if (!rule.empty() && rule.size() <= 9 &&
      std::all_of(rule.begin(), rule.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return std::stoi(rule);
  if (rule.starts_with("inherited") || rule.starts_with("as ")) return kInherit;
  auto declared = [&](std::string_view name, ParamType t) {
    return std::any_of(type.params.begin(), type.params.end(), [&](const ParamSpec& s) {
      return s.name == name && (t == ParamType::kAny || s.type == t);
    });
  };
  if (declared(rule, ParamType::kInteger) && params.has(rule))
    if (const std::int64_t w = params.integer(rule); w >= 1 && w <= (1 << 30))
      return static_cast<int>(w);
  if (rule.starts_with("len(") && rule.ends_with(")")) {
    const std::string name = rule.substr(4, rule.size() - 5);
    if (declared(name, ParamType::kAny) && params.has(name)) {
      const json& v = params.raw(name);
      return v.is_array() ? static_cast<int>(std::min<std::size_t>(v.size(), 1 << 30)) : 1;
    }
  }
  return -1;
}

}  // namespace

std::size_t Block::output_index(std::string_view port) const {
  for (std::size_t i = 0; i < structure_->outputs.size(); ++i)
    if (structure_->outputs[i].name == port) return i;
  throw Error("declare_output_states: the block has no output '" + std::string(port) + "'");
}

std::size_t Block::input_index(std::string_view port) const {
  for (std::size_t i = 0; i < structure_->inputs.size(); ++i)
    if (structure_->inputs[i].name == port) return i;
  throw Error("record_input: the block has no input '" + std::string(port) + "'");
}

void Block::declare_output_states(std::string_view port, std::size_t first) {
  if (!structure_->adopted) {
    structure_->pending.push_back(
        {Pending::kOutputStates, std::string(port), static_cast<std::int64_t>(first)});
    return;
  }
  const std::size_t i = output_index(port);
  if (structure_->output_states.size() <= i) structure_->output_states.resize(i + 1, kNoStates);
  structure_->output_states[i] = first;
}

void Block::adopt_ports(const BlockType& type, const Params& params) {
  const std::string who = "block type '" + type.name + "' (" + type.origin + ")";
  auto find = [&](const std::vector<PortDecl>& decls, const std::string& name, const char* kind) {
    for (std::size_t i = 0; i < decls.size(); ++i)
      if (decls[i].name == name) return i;
    std::string known;
    for (const PortDecl& d : decls)
      known += (known.empty() ? "" : ", ") + d.name;
    throw Error(who + " sets " + kind + " '" + name + "', which it does not declare (" + kind +
                "s: " + (known.empty() ? "none" : known) + ")");
  };
  const bool variable_inputs = !type.variable_ports.empty();
  std::vector<int> in_set(type.inputs.size(), kNotSet), out_set(type.outputs.size(), kNotSet);
  std::vector<int> feedthrough(type.inputs.size(), kNotSet);
  for (const Pending& s : structure_->pending) {
    if (variable_inputs && s.kind != Pending::kOutputWidth && s.kind != Pending::kOutputStates)
      throw Error(who + " sets input '" + s.port + "', but its inputs come from parameter '" +
                  type.variable_ports + "' (declare_input)");
    if (s.kind == Pending::kInputWidth)
      in_set[find(type.inputs, s.port, "input")] = static_cast<int>(s.value);
    else if (s.kind == Pending::kFeedthrough)
      feedthrough[find(type.inputs, s.port, "input")] = static_cast<int>(s.value);
    else if (s.kind == Pending::kOutputWidth)
      out_set[find(type.outputs, s.port, "output")] = static_cast<int>(s.value);
    else
      find(type.outputs, s.port, "output");
  }
  auto make = [&](const std::vector<PortDecl>& decls, const std::vector<int>& set,
                  const char* kind) {
    std::vector<PortSpec> ports;
    for (std::size_t i = 0; i < decls.size(); ++i) {
      const PortDecl& d = decls[i];
      const int width = set[i] != kNotSet ? set[i] : width_of_rule(d.width, type, params);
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
  if (!variable_inputs) {
    if (!structure_->inputs.empty())
      throw Error(who + " declares input '" + structure_->inputs.front().name +
                  "' itself: its inputs are those of its BlockType, unless variable_ports says "
                  "which parameter they come from");
    structure_->inputs = make(type.inputs, in_set, "input");
    for (std::size_t i = 0; i < structure_->inputs.size(); ++i)
      if (feedthrough[i] != kNotSet) structure_->inputs[i].feedthrough = feedthrough[i] == 1;
  }
  structure_->outputs = make(type.outputs, out_set, "output");
  structure_->adopted = true;
  for (const Pending& s : structure_->pending)
    if (s.kind == Pending::kOutputStates)
      declare_output_states(s.port, static_cast<std::size_t>(s.value));
  structure_->pending.clear();
  structure_->pending.shrink_to_fit();
}

// The capabilities' key functions: their type information lives in the runtime library, one for
// every plugin, so that capability<C>() finds them in plugins' blocks and plugins in the runtime's.
Sink::~Sink() = default;
Reporter::~Reporter() = default;
LinearFilter::~LinearFilter() = default;
KnownModes::~KnownModes() = default;

std::size_t Recording::column(const std::string& name) const {
  for (std::size_t i = 0; i < columns.size(); ++i)
    if (columns[i] == name) return i;
  throw Error("no column '" + name + "' (columns: " + join(columns) + ")");
}

}  // namespace blockflow
