// The registry of block types. Built-in blocks and plugins register the same way: a function
// `void register_blocks(Registry&)` that adds BlockType entries.
#pragma once

#include <cmath>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "blockflow/block.hpp"
#include "blockflow/params.hpp"

namespace blockflow {

/// What a parameter's value must be. The build checks every declared parameter of a block
/// against its ParamSpec before the block is made, so the block reads it (Params::number and the
/// rest) without checking it again, and the catalogue, the Markdown docs and the JSON Schema say
/// the same. kAny: a value whose shape the block checks itself (a number or an object).
enum class ParamType { kAny, kNumber, kNumbers, kInteger, kBoolean, kString, kStrings, kChoice };

/// The values a number (kNumber, kInteger, or every element of kNumbers) may take: from `lo` to
/// `hi`, either end open (excluded) or infinite (absent).
struct Limits {
  double lo = -HUGE_VAL, hi = HUGE_VAL;
  bool lo_open = false, hi_open = false;

  bool admits(double v) const {
    return (lo_open ? v > lo : v >= lo) && (hi_open ? v < hi : v <= hi);
  }
  /// "> 0", ">= 0", "<= 1", "in [1, 64]", "in (0, 1]"; "" when there are none.
  std::string text() const;
};
inline constexpr Limits kPositive{.lo = 0, .lo_open = true};
inline constexpr Limits kNonNegative{.lo = 0};
/// [lo, hi], both ends included.
constexpr Limits closed(double lo, double hi) {
  return {.lo = lo, .hi = hi};
}
/// lo and up.
constexpr Limits at_least(double lo) {
  return {.lo = lo};
}

// Every member has a default, so that a designated initialiser may leave any out without
// -Wmissing-field-initializers (-Wextra) in a plugin's build. The functions of namespace `param`
// below write the usual declarations in one line each.
struct ParamSpec {
  std::string name{};
  json default_value{};   ///< null: the parameter is required (unless optional)
  std::string doc{};      ///< what it is and its unit; the type and limits are added from below
  bool optional = false;  ///< may be absent, with no default (Params::has tells)
  ParamType type = ParamType::kAny;
  Limits limits{};                     ///< kNumber, kNumbers (each element), kInteger
  std::vector<std::string> choices{};  ///< kChoice: the values it may take

  /// "number > 0", "integer in [1, 64]", "'cubic' or 'linear'", "true or false", "" for kAny.
  std::string type_text() const;
  /// Throws GraphError at this parameter in `p` when its value there is not of the type and
  /// limits declared; nothing when absent or null.
  void check(const Params& p) const;
};

/// One-line parameter declarations: `param::number("tau", 0.01, "time constant, s", kPositive)`.
/// A default of `param::kOptional` makes the parameter optional (no default), nullptr required.
namespace param {
/// The default of a parameter that may be left out and has no value then (ParamSpec::optional).
struct Optional {};
inline constexpr Optional kOptional{};
/// A declared default: a value, nullptr (required) or kOptional.
struct Default {
  template <class T>
  requires(!std::is_same_v<std::decay_t<T>, Optional>) Default(T&& v)
      : value(std::forward<T>(v)) {}     // NOLINT: implicit by design
  Default(Optional) : optional(true) {}  // NOLINT
  json value;
  bool optional = false;
};
inline ParamSpec make(std::string name, Default d, std::string doc, ParamType type,
                      Limits limits = {}, std::vector<std::string> choices = {}) {
  return {std::move(name), std::move(d.value), std::move(doc), d.optional, type,
          limits,          std::move(choices)};
}
/// A finite number within `limits`.
inline ParamSpec number(std::string name, Default d, std::string doc, Limits limits = {}) {
  return make(std::move(name), std::move(d), std::move(doc), ParamType::kNumber, limits);
}
/// A number or a non-empty array of numbers (a vector; one number is a vector of length 1), each
/// element within `limits`.
inline ParamSpec numbers(std::string name, Default d, std::string doc, Limits limits = {}) {
  return make(std::move(name), std::move(d), std::move(doc), ParamType::kNumbers, limits);
}
/// An integer in [lo, hi].
inline ParamSpec integer(std::string name, Default d, std::string doc, double lo, double hi) {
  return make(std::move(name), std::move(d), std::move(doc), ParamType::kInteger, closed(lo, hi));
}
inline ParamSpec boolean(std::string name, Default d, std::string doc) {
  return make(std::move(name), std::move(d), std::move(doc), ParamType::kBoolean);
}
inline ParamSpec string(std::string name, Default d, std::string doc) {
  return make(std::move(name), std::move(d), std::move(doc), ParamType::kString);
}
/// An array of strings.
inline ParamSpec strings(std::string name, Default d, std::string doc) {
  return make(std::move(name), std::move(d), std::move(doc), ParamType::kStrings);
}
/// One of `choices`.
inline ParamSpec choice(std::string name, Default d, std::string doc,
                        std::vector<std::string> choices) {
  return make(std::move(name), std::move(d), std::move(doc), ParamType::kChoice, {},
              std::move(choices));
}
/// A value whose shape the block checks itself (`doc` says what it may be).
inline ParamSpec any(std::string name, Default d, std::string doc) {
  return make(std::move(name), std::move(d), std::move(doc), ParamType::kAny);
}
}  // namespace param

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
  /// Adds a type whose blocks are B(params), made by make_block<B> (so fast with nothing more to
  /// write), unless `type` gives a factory of its own (one that picks a class by a parameter).
  template <class B>
  void add(BlockType type) {
    if (!type.factory) type.factory = [](const Params& p) { return make_block<B>(p); };
    add(std::move(type));
  }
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
