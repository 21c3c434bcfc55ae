// What makes a study the same study, for --resume and for the ranks of a distribution
// (blockflow/study.hpp's study_identity and check_same_study).
#include <fstream>
#include <sstream>

#include <boost/uuid/detail/sha1.hpp>

#include "blockflow/study.hpp"

namespace blockflow::study {
namespace {

/// The SHA-1 of `bytes`, in hex.
std::string sha1_hex(const std::string& bytes) {
  boost::uuids::detail::sha1 h;
  h.process_bytes(bytes.data(), bytes.size());
  boost::uuids::detail::sha1::digest_type digest;
  h.get_digest(digest);
  std::string out;
  for (const auto word : digest)  // five 32-bit words (Boost 1.74), or 20 bytes (later ones)
    for (int b = static_cast<int>(sizeof word) - 1; b >= 0; --b) {
      const unsigned byte = (static_cast<unsigned>(word) >> (8 * b)) & 0xffu;
      out += "0123456789abcdef"[byte >> 4];
      out += "0123456789abcdef"[byte & 0xfu];
    }
  return out;
}

constexpr const char* kIdentityFormat = "blockflow-study-identity/1";

/// A value in a message: its JSON, shortened.
std::string shown(const json& v) {
  const std::string text = v.dump(-1, ' ', false, json::error_handler_t::replace);
  return text.size() > 60 ? text.substr(0, 57) + "..." : text;
}

}  // namespace

json study_identity(const StudySpec& s, const Registry& registry) {
  json study = s.doc;
  for (const char* key : {"$schema", "description", "graph", "plots"})
    study.erase(key);
  json plugins = json::object();
  const json blocks = s.graph.doc.value("blocks", json::object());
  for (const auto& [id, block] : blocks.items()) {
    if (!block.is_object() || !block.contains("type") || !block["type"].is_string()) continue;
    const std::string type = block["type"].get<std::string>();
    const BlockType* t = registry.find(type);
    if (!t || t->origin == "built-in" || plugins.contains(type)) continue;
    std::ifstream in(t->origin, std::ios::binary);
    std::ostringstream bytes;
    bytes << in.rdbuf();
    plugins[type] = in ? sha1_hex(bytes.str()) : "unreadable";
  }
  // The keys in the order written, which s.doc (sorted) has lost: the order of the axes maps a
  // run index to its point, the order of the blocks gives runs.csv its columns.
  json axes = json::array();
  for (const Axis& a : s.axes)
    axes.push_back(a.keys);
  return {{"format", kIdentityFormat},
          {"blockflow", BLOCKFLOW_VERSION},
          {"study", study},
          {"axes", axes},
          {"graph", sha1_hex(s.graph.doc.dump() + json(s.graph.block_order).dump())},
          {"plugins", plugins}};
}

void check_same_study(const StudySpec& s, const json& was, const json& now,
                      const std::string& other, const std::string& fix) {
  if (!was.is_object() || was.value("format", "") != kIdentityFormat)
    throw GraphError(s.file, "", other + " recorded no identity: " + fix);
  if (was.value("study", json()) != now["study"]) {
    const json patch = json::diff(was.value("study", json::object()), now["study"]);
    std::string at = patch.empty() ? "" : patch[0].value("path", "");
    if (at.ends_with("/-")) at.resize(at.size() - 2);  // an element added to a list: the list
    auto value = [&](const json& doc) {
      try {
        return shown(doc.at(json::json_pointer(at)));
      } catch (const json::exception&) {
        return std::string("none");
      }
    };
    throw GraphError(s.file, at,
                     "is " + value(now["study"]) + ", but " + other + " has " +
                         value(was.value("study", json::object())) + ": " + fix);
  }
  if (was.value("axes", json()) != now["axes"])
    throw GraphError(s.file, "",
                     "its keys are written in another order than in " + other +
                         " (the order sets which run is which point): " + fix);
  if (was.value("graph", "") != now["graph"])
    throw GraphError(s.file, "/graph",
                     "'" + s.graph_path + "' differs from the graph of " + other + ": " + fix);
  const json plugins_was = was.value("plugins", json::object()),
             plugins_now = now.value("plugins", json::object());
  for (const json* one : {&plugins_now, &plugins_was})
    for (const auto& [type, hash] : one->items())
      if (plugins_was.value(type, json()) != plugins_now.value(type, json()))
        throw GraphError(s.file, "/graph",
                         "the plugin of block type '" + type + "' differs from the one of " +
                             other + ": " + fix);
  if (was.value("blockflow", "") != now["blockflow"])
    throw GraphError(s.file, "",
                     "blockflow " + now["blockflow"].get<std::string>() + " differs from " +
                         was.value("blockflow", std::string("?")) + ", which made " + other + ": " +
                         fix);
}

}  // namespace blockflow::study
