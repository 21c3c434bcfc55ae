// The registry of block types. Built-in blocks and plugins register the same way: a function
// `void register_blocks(Registry&)` that adds BlockType entries.
#pragma once

#include <functional>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "blockflow/block.hpp"
#include "blockflow/params.hpp"

namespace blockflow {

// Every member has a default, so that a designated initialiser may leave any out without
// -Wmissing-field-initializers (-Wextra) in a plugin's build.
struct ParamSpec {
  std::string name{};
  json default_value{};  ///< null: the parameter is required (unless optional)
  std::string doc{};
  bool optional = false;  ///< may be absent, with no default (Params::has tells)
};

/// A port of a block type, declared once: every block of the type has it (BlockType::make), and
/// the catalogue shows it.
struct PortDecl {
  std::string name{};
  /// The width rule: a number ("1", "2") is the width; "inherited" or "as <port>..." (e.g. "as
  /// u") takes the driving signal's (width propagation); any other rule ("order",
  /// "len(value)") is the block's to apply, with set_input_width / set_output_width in its
  /// constructor.
  std::string width{};
  std::string doc{};
  /// Inputs: whether the outputs depend on this input at the same instant (a block whose
  /// feedthrough depends on its parameters says so with set_feedthrough).
  bool feedthrough = true;
};

struct BlockType {
  std::string name{};
  std::string doc{};  ///< one line
  std::vector<ParamSpec> params{};
  std::vector<PortDecl> inputs{}, outputs{};
  std::function<BlockPtr(const Params&)> factory{};
  std::string origin = "built-in";  ///< "built-in" or the plugin file it came from
  /// The parameter that a block's inputs come from (csv_sink's "inputs", sum's "signs"): the
  /// block declares each with declare_input, and `inputs` only describes them for the docs.
  std::string variable_ports{};

  /// Makes a block of this type from `params`: the factory, then the ports declared here.
  /// @throws what the factory throws, or Error when the block and the declaration disagree.
  BlockPtr make(const Params& params) const;
};

class Registry {
 public:
  /// Adds a type. @throws Error when the name is taken.
  void add(BlockType type);
  /// nullptr when unknown.
  const BlockType* find(const std::string& name) const;
  std::vector<std::string> names() const;
  const std::map<std::string, BlockType>& types() const { return types_; }
  /// Moves every type out, leaving the registry empty.
  std::map<std::string, BlockType> take_types() { return std::exchange(types_, {}); }

  /// Plugins that could not be loaded, file -> reason (shown by `blockflow blocks`).
  std::map<std::string, std::string>& failed_plugins() { return failed_; }
  const std::map<std::string, std::string>& failed_plugins() const { return failed_; }
  /// The types that refused plugins offered, type name -> plugin file (a key of
  /// failed_plugins()), as far as they are known: those of a plugin refused for a type name that
  /// was taken. The error for a graph that names one of them says why it is missing.
  std::map<std::string, std::string>& refused_types() { return refused_types_; }
  const std::map<std::string, std::string>& refused_types() const { return refused_types_; }
  /// Of failed_plugins(), the folders and files refused as untrusted (others than their owner
  /// could have written them): code that must not run, worth a warning on every command.
  std::set<std::string>& untrusted_plugins() { return untrusted_; }
  const std::set<std::string>& untrusted_plugins() const { return untrusted_; }

 private:
  std::map<std::string, BlockType> types_;
  std::map<std::string, std::string> failed_;
  std::map<std::string, std::string> refused_types_;
  std::set<std::string> untrusted_;
};

}  // namespace blockflow
