// The study's keys set in a run's graph by JSON pointer (graph_keys.hpp).
#include "graph_keys.hpp"

namespace blockflow::study {
namespace {

/// `value` as the JSON parser reads its text: a non-negative integer is unsigned (the typed
/// value of a search over integers is signed), in arrays and objects too.
json as_read(const json& value) {
  if (value.is_number_integer() && !value.is_number_unsigned() && value.get<std::int64_t>() >= 0)
    return json(value.get<std::uint64_t>());
  if (!value.is_structured()) return value;
  json out = value;
  for (auto& element : out)
    element = as_read(element);
  return out;
}

}  // namespace

GraphKeys::GraphKeys(const GraphSpec& graph, const std::vector<std::string>& keys,
                     const Registry& registry)
    : registry_(registry) {
  for (const std::string& key : keys) {
    Key k{.name = key};
    try {
      k.at = override_pointer(graph, key, &registry);
    } catch (const GraphError&) {
      // Left to apply_override at each run, which fails the run with its own message.
    }
    keys_.push_back(std::move(k));
  }
}

void GraphKeys::set(GraphSpec& graph, std::size_t k, const json& value) const {
  const Key& key = keys_[k];
  if (key.at)
    graph.doc[*key.at] = as_read(value);
  else
    apply_override(graph, key.name + "=" + value.dump(), &registry_);
}

}  // namespace blockflow::study
