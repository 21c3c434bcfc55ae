// What the registry's declarations say about every block type, for people and tools:
// `blockflow blocks` (text, Markdown for docs/blocks.md, JSON) and the JSON Schema of the graph
// format (docs/schema/blockflow-graph-1.schema.json), all made from the one declaration each
// type registers.
#pragma once

#include <string>

#include "blockflow/params.hpp"
#include "blockflow/registry.hpp"

namespace blockflow::app {

/// A parameter's doc with its declared type and limits: "time constant, s; number > 0".
std::string described(const ParamSpec& p);

/// The JSON Schema of a declared parameter's value (empty for ParamType::kAny).
json param_schema(const ParamSpec& p);

/// The JSON Schema (draft-07) of graph format v1, with every registered type's parameters.
json graph_schema(const Registry& registry);

/// Every block type (name, origin, doc, ports, parameters with their defaults) in name order,
/// and the plugins that were not loaded with the reason.
json blocks_json(const Registry& registry);

/// Every block type as text (`blockflow blocks`), or as the Markdown of docs/blocks.md.
std::string blocks_text(const Registry& registry, bool markdown);

}  // namespace blockflow::app
