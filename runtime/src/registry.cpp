#include "blockflow/registry.hpp"

#include <algorithm>
#include <cmath>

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

std::string Limits::text() const {
  const bool has_lo = lo != -HUGE_VAL, has_hi = hi != HUGE_VAL;
  if (has_lo && has_hi)
    return std::string("in ") + (lo_open ? "(" : "[") + Params::show(lo) + ", " + Params::show(hi) +
           (hi_open ? ")" : "]");
  if (has_lo) return (lo_open ? "> " : ">= ") + Params::show(lo);
  if (has_hi) return (hi_open ? "< " : "<= ") + Params::show(hi);
  return {};
}

std::string ParamSpec::type_text() const {
  const std::string limit = limits.text();
  switch (type) {
    case ParamType::kAny:
      return {};
    case ParamType::kNumber:
      return limit.empty() ? "number" : "number " + limit;
    case ParamType::kNumbers:
      return limit.empty() ? "number or array of numbers"
                           : "number or array of numbers, each " + limit;
    case ParamType::kInteger:
      return limit.empty() ? "integer" : "integer " + limit;
    case ParamType::kBoolean:
      return "true or false";
    case ParamType::kString:
      return "string";
    case ParamType::kStrings:
      return "array of strings";
    case ParamType::kChoice: {
      std::string out;
      for (std::size_t i = 0; i < choices.size(); ++i)
        out += (i == 0 ? "" : i + 1 == choices.size() ? " or " : ", ") + ("'" + choices[i] + "'");
      return out;
    }
  }
  return {};
}

void ParamSpec::check(const Params& p) const {
  if (!p.has(name)) return;
  auto limited = [&](double v) {
    if (!limits.admits(v)) p.fail(name, "must be " + limits.text() + ", got " + Params::show(v));
  };
  switch (type) {
    case ParamType::kAny:
      return;
    case ParamType::kNumber:
      return limited(p.number(name));
    case ParamType::kNumbers: {
      const std::vector<double> v = p.numbers(name);
      for (std::size_t i = 0; i < v.size(); ++i)
        if (!limits.admits(v[i]))
          p.fail_element(name, i, "must be " + limits.text() + ", got " + Params::show(v[i]));
      return;
    }
    case ParamType::kInteger: {
      constexpr double kExact = 9007199254740992.0;  // 2^53: every integer below is a double
      const double lo = std::max(limits.lo, -kExact), hi = std::min(limits.hi, kExact);
      p.integer(name, static_cast<std::int64_t>(lo), static_cast<std::int64_t>(hi));
      return;
    }
    case ParamType::kBoolean:
      p.boolean(name);
      return;
    case ParamType::kString:
      p.string(name);
      return;
    case ParamType::kStrings:
      p.strings(name);
      return;
    case ParamType::kChoice:
      p.choice(name, choices);
      return;
  }
}

BlockPtr BlockType::make(const Params& params) const {
  for (const ParamSpec& spec : this->params)
    spec.check(params);
  BlockPtr block = factory(params);
  if (block) block->adopt_ports(*this, params);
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
