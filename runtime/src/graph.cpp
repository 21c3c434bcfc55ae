// Reading graph files and applying --set overrides. Semantic checks live in the builder.
#include <algorithm>
#include <fstream>
#include <sstream>
#include <unordered_set>

#include "blockflow/diagram.hpp"

namespace blockflow {

namespace {

/// "line L, column C" of a byte offset.
std::string line_column(const std::string& text, std::size_t byte) {
  std::size_t line = 1, col = 1;
  for (std::size_t i = 0; i < byte && i < text.size(); ++i) {
    if (text[i] == '\n') {
      ++line;
      col = 1;
    } else {
      ++col;
    }
  }
  return "line " + std::to_string(line) + ", column " + std::to_string(col);
}

/// nlohmann's message without its "[json.exception...] " and "parse error at ...: " prefixes.
std::string parse_reason(std::string what) {
  if (!what.empty() && what[0] == '[') {
    auto p = what.find("] ");
    if (p != std::string::npos) what = what.substr(p + 2);
  }
  if (what.rfind("parse error", 0) == 0) {
    auto p = what.find(": ");
    if (p != std::string::npos) what = what.substr(p + 2);
  }
  return what;
}

}  // namespace

GraphSpec parse_graph(const std::string& text, const std::string& file) {
  GraphSpec spec;
  spec.file = file;
  // JSON allows repeated keys and nlohmann keeps the last; in a graph a repeated block id or
  // parameter is a mistake, so the parser callback tracks the keys of every open container.
  struct Frame {
    bool object;
    std::string name;  // JSON pointer token of this container in its parent
    std::unordered_set<std::string> keys;
    std::string last_key;
    std::size_t items = 0;  // arrays: elements seen so far
  };
  std::vector<Frame> stack;
  std::string duplicate;
  auto child_name = [&]() -> std::string {
    if (stack.empty()) return "";
    Frame& f = stack.back();
    return f.object ? f.last_key : std::to_string(f.items++);
  };
  auto callback = [&](int /*depth*/, json::parse_event_t event, json& parsed) {
    if (!duplicate.empty()) return true;
    switch (event) {
      case json::parse_event_t::object_start:
      case json::parse_event_t::array_start: {
        std::string name = child_name();
        stack.push_back({event == json::parse_event_t::object_start, std::move(name), {}, {}, 0});
        break;
      }
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        if (!stack.empty()) stack.pop_back();
        break;
      case json::parse_event_t::key: {
        Frame& f = stack.back();
        const auto& key = parsed.get_ref<const std::string&>();
        if (!f.keys.insert(key).second) {
          for (std::size_t i = 1; i < stack.size(); ++i)
            duplicate += "/" + stack[i].name;
          duplicate = "\"" + key + "\" appears twice in " + (duplicate.empty() ? "/" : duplicate);
        } else {
          f.last_key = key;
        }
        break;
      }
      case json::parse_event_t::value:
        if (!stack.empty() && !stack.back().object) ++stack.back().items;
        break;
    }
    return true;
  };
  try {
    spec.doc = json::parse(text, callback);
  } catch (const json::parse_error& e) {
    // e.byte is one past the offending character.
    throw GraphError(file, line_column(text, e.byte == 0 ? 0 : e.byte - 1),
                     "malformed JSON: " + parse_reason(e.what()));
  } catch (const json::exception& e) {  // e.g. a number too large for a double
    throw GraphError(file, "", "malformed JSON: " + parse_reason(e.what()));
  }
  if (!duplicate.empty())
    throw GraphError(file, "",
                     "the key " + duplicate + " (block ids and parameter names must be unique)");
  if (!spec.doc.is_object())
    throw GraphError(file, "/",
                     "a graph must be a JSON object, got " + std::string(spec.doc.type_name()));
  return spec;
}

GraphSpec load_graph(const std::filesystem::path& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec))
    throw GraphError(path.string(), "", "is a directory, expected a graph file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw GraphError(path.string(), "", "cannot open the graph file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return parse_graph(ss.str(), path.string());
}

void apply_override(GraphSpec& spec, const std::string& assignment, const Registry* registry) {
  const std::string where = "--set " + assignment;
  auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw GraphError("", where, "expected KEY=VALUE, e.g. delay.delay=0.3");
  std::string key = assignment.substr(0, eq);
  std::string text = assignment.substr(eq + 1);
  auto dot = key.find('.');
  if (dot == std::string::npos || dot == 0 || dot + 1 == key.size())
    throw GraphError("", where,
                     "KEY must be <block id>.<param> or simulation.<key>, got '" + key + "'");
  json value;
  try {
    value = json::parse(text);
  } catch (const json::parse_error&) {
    value = text;  // a bare word is taken as a string: --set sink.path=run.csv
  }
  std::string head = key.substr(0, dot), tail = key.substr(dot + 1);
  if (head == "simulation") {
    static const std::vector<std::string> keys = {"t_start", "t_end", "dt", "solver"};
    if (std::find(keys.begin(), keys.end(), tail) == keys.end())
      throw GraphError("", where,
                       "no simulation key '" + tail + "' (known: " + join(keys) + ")" +
                           did_you_mean(tail, keys));
    spec.doc["simulation"][tail] = value;
    return;
  }
  json& blocks = spec.doc["blocks"];
  if (!blocks.is_object() || !blocks.contains(head)) {
    std::vector<std::string> ids;
    if (blocks.is_object())
      for (const auto& [id, b] : blocks.items())
        ids.push_back(id);
    throw GraphError("", where,
                     "no block '" + head + "' in " + spec.file + " (blocks: " + join(ids) + ")" +
                         did_you_mean(head, ids));
  }
  json& block = blocks[head];
  if (registry && block.is_object() && block.contains("type") && block["type"].is_string()) {
    if (const BlockType* type = registry->find(block["type"].get<std::string>())) {
      std::vector<std::string> names;
      for (const auto& p : type->params)
        names.push_back(p.name);
      if (std::find(names.begin(), names.end(), tail) == names.end())
        throw GraphError("", where,
                         "block '" + head + "' (" + type->name + ") has no parameter '" + tail +
                             "' (parameters: " + join(names) + ")" + did_you_mean(tail, names));
    }
  }
  block["params"][tail] = value;
}

}  // namespace blockflow
