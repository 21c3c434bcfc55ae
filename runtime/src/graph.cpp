// Reading graph files and applying --set overrides. Semantic checks live in the builder.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "blockflow/diagram.hpp"
#include "blockflow/file_descriptor.hpp"

namespace blockflow {

namespace {

/// How deep arrays and objects may nest in a graph file or a --set value: the shipped graphs
/// need 5 levels; a document nested 100 000 deep would exhaust the stack of whatever walks it.
constexpr std::size_t kMaxJsonDepth = 256;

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

/// Builds the document from nlohmann's SAX events, checking on the way that no object repeats a
/// key. JSON allows repeated keys and nlohmann keeps the last; in a graph a repeated block id or
/// parameter is a mistake. The document itself is the set of keys seen, so the check costs a
/// map lookup per key. (nlohmann's callback parser would also do, but it rescans every parent
/// object each time a child ends: quadratic in the number of blocks.)
class GraphSax {
 public:
  using string_t = json::string_t;
  using binary_t = json::binary_t;

  json root;
  std::string duplicate;       ///< "\"<key>\" appears twice in <pointer>", the first one found
  std::size_t error_byte = 0;  ///< where the offending token starts
  std::string error;           ///< nlohmann's message, empty when parsing succeeded
  int error_id = 0;            ///< nlohmann's exception id (406: a number out of range)
  std::string too_deep;        ///< the pointer of the first container nested beyond kMaxJsonDepth
  std::vector<std::string> block_order;  ///< the keys of the top-level "blocks", as written

  bool null() {
    put(nullptr);
    return true;
  }
  bool boolean(bool v) {
    put(v);
    return true;
  }
  bool number_integer(json::number_integer_t v) {
    put(v);
    return true;
  }
  bool number_unsigned(json::number_unsigned_t v) {
    put(v);
    return true;
  }
  bool number_float(json::number_float_t v, const string_t&) {
    put(v);
    return true;
  }
  bool string(string_t& v) {
    put(std::move(v));
    return true;
  }
  bool binary(binary_t& v) {
    put(json::binary(std::move(v)));
    return true;
  }
  bool start_object(std::size_t) { return open(json::object()); }
  bool start_array(std::size_t) { return open(json::array()); }
  bool end_object() { return close(); }
  bool end_array() { return close(); }
  bool key(string_t& k) {
    // One lookup: the member's slot is made here and filled by the value that follows.
    auto [it, inserted] = stack_.back().value->get_ref<json::object_t&>().try_emplace(std::move(k));
    if (!inserted && duplicate.empty()) {
      std::string where;
      for (std::size_t i = 1; i < stack_.size(); ++i)
        where += "/" + json_pointer_token(stack_[i].token);
      duplicate = "\"" + it->first + "\" appears twice in " + (where.empty() ? "/" : where);
    }
    key_ = &it->first;
    slot_ = &it->second;
    if (inserted && stack_.size() == 2 && stack_[1].token == "blocks") block_order.push_back(*key_);
    return true;
  }
  /// `byte` is one past the offending character; `token` is what was read of the value it ends.
  bool parse_error(std::size_t byte, const std::string& token,
                   const nlohmann::detail::exception& e) {
    // A number too large for a double (406) is pointed at where it starts, anything else at the
    // character that made it malformed.
    const std::size_t back = e.id == 406 ? std::max<std::size_t>(token.size(), 1) : 1;
    error_byte = byte - std::min(byte, back);
    error = e.what();
    error_id = e.id;
    return false;
  }

 private:
  struct Frame {
    json* value;
    std::string token;  // JSON pointer token of this container in its parent
  };

  /// Stores v as the next value of the innermost container (or as the root).
  template <class V>
  json* put(V&& v) {
    if (stack_.empty()) {
      root = json(std::forward<V>(v));
      return &root;
    }
    json& c = *stack_.back().value;
    if (c.is_object()) return &(*slot_ = json(std::forward<V>(v)));
    c.push_back(json(std::forward<V>(v)));
    return &c.back();
  }
  bool open(json empty) {
    std::string token;
    if (!stack_.empty())
      token =
          stack_.back().value->is_object() ? *key_ : std::to_string(stack_.back().value->size());
    if (stack_.size() == kMaxJsonDepth) {
      for (std::size_t i = 1; i < stack_.size(); ++i)
        too_deep += "/" + json_pointer_token(stack_[i].token);
      too_deep += "/" + json_pointer_token(token);
      return false;
    }
    json* v = put(std::move(empty));
    stack_.push_back({v, std::move(token)});
    return true;
  }
  bool close() {
    stack_.pop_back();
    return true;
  }

  std::vector<Frame> stack_;
  // The innermost object's member that the next value fills (std::map nodes do not move).
  const std::string* key_ = nullptr;
  json* slot_ = nullptr;
};

/// Where the nesting of a container nested too deep starts, from its pointer: up to the run of
/// one token that repeats to the end ("/format/0/0/.../0" -> "/format/0"), and at most 16 levels.
std::string nesting_start(const std::string& pointer) {
  std::vector<std::string> tokens;
  for (std::size_t at = 0; at < pointer.size();) {
    const std::size_t next = pointer.find('/', at + 1);
    tokens.push_back(pointer.substr(at, next - at));
    at = next == std::string::npos ? pointer.size() : next;
  }
  while (tokens.size() > 1 && tokens.back() == tokens[tokens.size() - 2])
    tokens.pop_back();
  std::string start;
  for (std::size_t i = 0; i < tokens.size() && i < 16; ++i)
    start += tokens[i];
  return tokens.size() > 16 ? start + "/..." : start;
}

std::string too_deep_message() {
  return "nested deeper than " + std::to_string(kMaxJsonDepth) + " arrays and objects";
}

}  // namespace

GraphSpec parse_graph(const std::string& text, const std::string& file) {
  GraphSpec spec;
  spec.file = file;
  // nlohmann's lexer takes a NUL byte for the end of the input and would ignore what follows:
  // the document is the whole file.
  if (const auto nul = text.find('\0'); nul != std::string::npos)
    throw GraphError(file, line_column(text, nul),
                     "a NUL byte: a graph file is JSON text, every byte of it");
  GraphSax sax;
  if (!json::sax_parse(text, &sax)) {
    if (!sax.too_deep.empty())
      throw GraphError(file, nesting_start(sax.too_deep), "the JSON is " + too_deep_message());
    throw GraphError(file, line_column(text, sax.error_byte),
                     "malformed JSON: " + parse_reason(sax.error));
  }
  if (!sax.duplicate.empty())
    throw GraphError(
        file, "", "the key " + sax.duplicate + " (block ids and parameter names must be unique)");
  spec.doc = std::move(sax.root);
  spec.block_order = std::move(sax.block_order);
  if (!spec.doc.is_object())
    throw GraphError(file, "/",
                     "a graph must be a JSON object, got " + std::string(spec.doc.type_name()));
  return spec;
}

std::string read_document(const std::filesystem::path& path, const std::string& kind) {
  if (path.empty()) throw GraphError("", "", "the " + kind + " file's name is empty");
  const std::string file = path.string();
  // Non-blocking, so that a FIFO is refused, not waited for; the type and size from the open
  // file itself, so that nothing can be swapped in between the check and the read.
  const FileDescriptor fd(::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC));
  if (!fd) {
    const int err = errno;
    throw GraphError(file, "", "cannot open the " + kind + " file: " + std::strerror(err));
  }
  struct stat st {};
  if (::fstat(fd.get(), &st) != 0) {
    const int err = errno;
    throw GraphError(file, "", "cannot read the " + kind + " file: " + std::strerror(err));
  }
  if (S_ISDIR(st.st_mode))
    throw GraphError(file, "", "is a directory, expected a " + kind + " file");
  if (!S_ISREG(st.st_mode))
    throw GraphError(
        file, "",
        "is not a regular file (a FIFO, a device or a socket), expected a " + kind + " file");
  const auto too_large = [&] {
    return GraphError(file, "",
                      "the " + kind + " file is larger than " +
                          std::to_string(kMaxDocumentBytes >> 20) + " MiB, the most a " + kind +
                          " file may hold");
  };
  if (static_cast<std::uintmax_t>(st.st_size) > kMaxDocumentBytes) throw too_large();
  // Read to the end, whatever the size said: a file that grows past the limit meanwhile is
  // refused too.
  std::string text(static_cast<std::size_t>(st.st_size), '\0');
  std::size_t got = 0;
  for (;;) {
    if (got == text.size()) {
      if (text.size() > kMaxDocumentBytes) throw too_large();
      text.resize(std::min<std::size_t>(std::max<std::size_t>(2 * text.size(), 4096),
                                        kMaxDocumentBytes + 1));
    }
    const ssize_t n = ::read(fd.get(), text.data() + got, text.size() - got);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      throw GraphError(file, "", "cannot read the " + kind + " file: " + std::strerror(err));
    }
    if (n == 0) break;
    got += static_cast<std::size_t>(n);
  }
  text.resize(got);
  return text;
}

GraphSpec load_graph(const std::filesystem::path& path) {
  return parse_graph(read_document(path, "graph"), path.string());
}

namespace {

/// Where `key` ("<block>.<param>" or "simulation.<key>") goes in `spec`'s document, checked
/// against the document and the registry; the parameter's declaration when the registry knows
/// the block's type. `where` names the override in messages.
json::json_pointer resolve_key(const GraphSpec& spec, const std::string& key,
                               const std::string& where, const Registry* registry,
                               const ParamSpec** param) {
  const auto dot = key.find('.');
  if (dot == std::string::npos || dot == 0 || dot + 1 == key.size())
    throw GraphError("", where,
                     "KEY must be <block id>.<param> or simulation.<key>, got '" + key + "'");
  const std::string head = key.substr(0, dot), tail = key.substr(dot + 1);
  if (head == "simulation") {
    const std::vector<std::string>& keys = simulation_keys();
    if (std::find(keys.begin(), keys.end(), tail) == keys.end())
      throw GraphError("", where,
                       "no simulation key '" + tail + "' (known: " + join(keys) + ")" +
                           did_you_mean(tail, keys));
    if (spec.doc.contains("simulation") && !spec.doc["simulation"].is_null() &&
        !spec.doc["simulation"].is_object())
      throw GraphError(spec.file, "/simulation", "must be an object");
    return json::json_pointer("/simulation") / tail;
  }
  if (!spec.doc.contains("blocks") || !spec.doc["blocks"].is_object())
    throw GraphError(spec.file, "/blocks",
                     spec.doc.contains("blocks") ? "must be an object of block id -> block"
                                                 : "is required: an object of block id -> block");
  const json& blocks = spec.doc["blocks"];
  if (!blocks.contains(head)) {
    std::vector<std::string> ids;
    for (const auto& [id, b] : blocks.items())
      ids.push_back(id);
    throw GraphError("", where,
                     "no block '" + head + "' in " + spec.file + " (blocks: " + join(ids) + ")" +
                         did_you_mean(head, ids));
  }
  const json& block = blocks[head];
  // The builder's own messages for what cannot take a parameter, here before the assignment.
  const std::string at = "/blocks/" + json_pointer_token(head);
  if (!block.is_object())
    throw GraphError(spec.file, at, "must be an object {\"type\": ..., \"params\": ...}");
  if (block.contains("params") && !block["params"].is_object())
    throw GraphError(spec.file, at + "/params", "must be an object");
  if (registry && block.contains("type") && block["type"].is_string())
    if (const BlockType* type = registry->find(block["type"].get<std::string>())) {
      std::vector<std::string> names;
      for (const auto& p : type->params)
        names.push_back(p.name);
      const auto it = std::find(names.begin(), names.end(), tail);
      if (it == names.end())
        throw GraphError("", where,
                         "block '" + head + "' (" + type->name + ") has no parameter '" + tail +
                             "' (parameters: " + join(names) + ")" + did_you_mean(tail, names));
      *param = &type->params[static_cast<std::size_t>(it - names.begin())];
    }
  return json::json_pointer("/blocks") / head / "params" / tail;
}

}  // namespace

json::json_pointer override_pointer(const GraphSpec& spec, const std::string& key,
                                    const Registry* registry) {
  const ParamSpec* param = nullptr;
  return resolve_key(spec, key, std::string(kSetOption) + " " + key, registry, &param);
}

void apply_override(GraphSpec& spec, const std::string& assignment, const Registry* registry) {
  const std::string where = std::string(kSetOption) + " " + assignment;
  auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw GraphError("", where, "expected KEY=VALUE, e.g. delay.delay=0.3");
  const std::string key = assignment.substr(0, eq);
  const std::string text = assignment.substr(eq + 1);
  if (const auto dot = key.find('.'); dot == std::string::npos || dot == 0 || dot + 1 == key.size())
    throw GraphError("", where,
                     "KEY must be <block id>.<param> or simulation.<key>, got '" + key + "'");
  // Parsed as graph files are: a repeated key or a number beyond a double is refused. Text that
  // is not JSON is taken as a string (a bare word: --set sink.path=run.csv).
  json value;
  GraphSax sax;
  const bool parsed = json::sax_parse(text, &sax);
  if (!sax.too_deep.empty())
    throw GraphError("", where + " at " + nesting_start(sax.too_deep),
                     "the value is " + too_deep_message());
  if (parsed) {
    if (!sax.duplicate.empty())
      throw GraphError("", where, "the key " + sax.duplicate + " (keys must be unique)");
    value = std::move(sax.root);
  } else if (sax.error_id == 406) {
    throw GraphError("", where, "a number is out of range: " + parse_reason(sax.error));
  } else {
    value = text;
  }
  const ParamSpec* param = nullptr;
  const json::json_pointer target = resolve_key(spec, key, where, registry, &param);
  // Text that opens an array or an object but is not JSON was meant as one, unless the
  // parameter takes a string ("[run1].csv").
  const auto first = text.find_first_not_of(" \t");
  const bool broken_json =
      value.is_string() && first != std::string::npos && (text[first] == '[' || text[first] == '{');
  if (broken_json && param && !param->default_value.is_null() && !param->default_value.is_string())
    throw GraphError("", where, "the value is not valid JSON: " + parse_reason(sax.error));
  spec.doc[target] = std::move(value);
}

}  // namespace blockflow
