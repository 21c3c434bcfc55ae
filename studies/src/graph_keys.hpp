// The study's keys set in a run's graph: each value, as the JSON value it is, put at the key's
// JSON pointer in the graph document ("<block>.<param>" at /blocks/<block>/params/<param>,
// "simulation.<key>" at /simulation/<key>), without making text of it to parse again.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "blockflow/diagram.hpp"

namespace blockflow::study {

class GraphKeys {
 public:
  /// Resolves each of `keys` in `graph` once, as apply_override resolves it (by its rules and
  /// with its checks against `registry`), writing nothing: each run then sets the value where
  /// apply_override would have put it.
  GraphKeys(const GraphSpec& graph, const std::vector<std::string>& keys, const Registry& registry);

  /// Sets key `k` (an index into the keys given) to `value` in `graph`, a copy of the graph
  /// given to the constructor. @throws GraphError as apply_override would for a key that does
  /// not resolve (the study's check resolves every key first, so only a key of a sink left out
  /// of the runs could, which the check refuses too).
  void set(GraphSpec& graph, std::size_t k, const json& value) const;

 private:
  struct Key {
    std::string name;
    std::optional<json::json_pointer> at;  // nullopt: apply_override refused it
  };
  std::vector<Key> keys_;
  const Registry& registry_;
};

}  // namespace blockflow::study
