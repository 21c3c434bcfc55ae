// A delay parameter that the delay-compensating blocks share: two_step_differentiator's delta_g
// (eq. 18) and taylor_shift's delta. It is
//   a number                                    the delay itself, s;
//   {"group_delay_of": "<id>" | ["<id>", ...]}  the sum of their group delays (LinearFilter)
//                                               (linear filters such as lowpass: m tau),
// found when the diagram is configured.
#pragma once

#include <string>
#include <vector>

#include "blockflow/block.hpp"
#include "blockflow/capabilities.hpp"
#include "blockflow/params.hpp"

namespace blockflow::differentiator {

/// One block id or a non-empty list of them, the JSON value `v` at `at` below the block's params.
inline std::vector<std::string> block_ids(const Params& p, const std::string& at, const json& v) {
  std::vector<std::string> ids;
  if (v.is_string()) {
    ids.push_back(v.get<std::string>());
  } else if (v.is_array() && !v.empty()) {
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (!v[i].is_string())
        p.fail_at(at + "/" + std::to_string(i),
                  "must be a block id (a string), got " + v[i].dump());
      ids.push_back(v[i].get<std::string>());
    }
  } else {
    p.fail_at(at, "must be a block id or a non-empty list of block ids, got " + v.dump());
  }
  return ids;
}

class DelaySpec {
 public:
  /// Reads parameter `key` of `p`. False, with nothing read, for an object that holds neither
  /// form (a block with forms of its own reads it then); a malformed group_delay_of fails.
  bool parse(const Params& p, const std::string& key) {
    key_ = key;
    const json& v = p.raw(key);
    if (v.is_number()) {
      value_ = p.number(key);
      return true;
    }
    if (!v.is_object() || v.size() != 1 || !v.contains("group_delay_of")) return false;
    from_blocks_ = true;
    list_ = v["group_delay_of"].is_array();
    ids_ = block_ids(p, key + "/group_delay_of", v["group_delay_of"]);
    return true;
  }

  /// Given as group_delay_of: resolve() finds the value when the diagram is configured.
  bool from_blocks() const { return from_blocks_; }
  const std::vector<std::string>& blocks() const { return ids_; }
  /// The number given, or after resolve() the sum of the group delays.
  double value() const { return value_; }

  /// The sum of the named blocks' group delays, each checked to be a block of the graph other
  /// than `self` that is a linear filter.
  double resolve(const Configuration& c, const Params& p, const Block* self,
                 const std::string& self_name) {
    double sum = 0;
    for (std::size_t i = 0; i < ids_.size(); ++i) {
      const Block* b = c.find_block ? c.find_block(ids_[i]) : nullptr;
      if (!b) p.fail_at(at(i), "no block '" + ids_[i] + "' in the graph");
      if (b == self) p.fail_at(at(i), "'" + ids_[i] + "' is this " + self_name + " itself");
      // A linear filter's group delay may be negative (a phase lead).
      const auto* filter = capability<LinearFilter>(*b);
      if (!filter)
        p.fail_at(at(i),
                  "block '" + ids_[i] + "' is not a linear filter: it reports no group delay");
      sum += filter->group_delay();
    }
    value_ = sum;
    return sum;
  }

  /// The JSON pointer (below the block's params) of the i-th id.
  std::string at(std::size_t i) const {
    const std::string base = key_ + "/group_delay_of";
    return list_ ? base + "/" + std::to_string(i) : base;
  }

 private:
  std::string key_;
  double value_ = 0;
  bool from_blocks_ = false, list_ = false;
  std::vector<std::string> ids_;
};

}  // namespace blockflow::differentiator
