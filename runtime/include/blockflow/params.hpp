// Typed, checked access to a block's parameters. The builder has already merged the declared
// defaults and rejected unknown keys; accessors check types and ranges and throw GraphError naming
// the parameter's JSON location, e.g. "graph.json: /blocks/delay/params/delay: must be > 0, got
// -1".
#pragma once

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include <nlohmann/json.hpp>

#include "blockflow/error.hpp"

namespace blockflow {

using json = nlohmann::json;

struct BuildInfo;

class Params {
 public:
  Params(json values, std::string file, std::string pointer, const BuildInfo* build = nullptr)
      : values_(std::move(values)),
        file_(std::move(file)),
        pointer_(std::move(pointer)),
        build_(build) {}

  /// The run's time grid and folders, for blocks that need them at construction (csv_source
  /// reads its file's header to learn its width); nullptr outside Diagram::build.
  const BuildInfo* build() const { return build_; }

  bool has(const std::string& key) const {
    return values_.contains(key) && !values_[key].is_null();
  }
  const json& raw(const std::string& key) const {
    if (!values_.contains(key)) fail(key, "is required");
    return values_[key];
  }
  const json& values() const { return values_; }

  /// A finite number.
  double number(const std::string& key) const { return to_number(key, raw(key)); }
  double positive(const std::string& key) const {
    double v = number(key);
    if (!(v > 0)) fail(key, "must be > 0, got " + show(v));
    return v;
  }
  double non_negative(const std::string& key) const {
    double v = number(key);
    if (!(v >= 0)) fail(key, "must be >= 0, got " + show(v));
    return v;
  }
  /// An integer in [lo, hi].
  std::int64_t integer(const std::string& key, std::int64_t lo, std::int64_t hi) const {
    const json& j = raw(key);
    double v = to_number(key, j);
    if (v != std::floor(v)) fail(key, "must be an integer, got " + j.dump());
    if (v < static_cast<double>(lo) || v > static_cast<double>(hi))
      fail(key,
           "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + j.dump());
    return static_cast<std::int64_t>(v);
  }
  /// An integer, where its declaration (ParamSpec) gave its limits and the build checked them.
  std::int64_t integer(const std::string& key) const {
    return integer(key, -(std::int64_t{1} << 53), std::int64_t{1} << 53);
  }
  /// A count (an integer >= 0 by its declaration), as a size.
  std::size_t count(const std::string& key) const {
    return static_cast<std::size_t>(integer(key, 0, std::int64_t{1} << 53));
  }
  /// A number or an array of numbers (a vector parameter; a number is a vector of length 1).
  std::vector<double> numbers(const std::string& key) const {
    const json& j = raw(key);
    std::vector<double> out;
    if (j.is_array()) {
      if (j.empty()) fail(key, "must not be an empty array");
      for (std::size_t i = 0; i < j.size(); ++i)
        out.push_back(to_number(key, j[i], i));
    } else {
      out.push_back(to_number(key, j));
    }
    return out;
  }
  std::string string(const std::string& key) const {
    const json& j = raw(key);
    if (!j.is_string()) fail(key, "must be a string, got " + j.dump());
    return j.get<std::string>();
  }
  /// Whether string parameter `key` is `value` (a choice that the declaration checked).
  bool is(const std::string& key, std::string_view value) const { return string(key) == value; }
  /// One of `choices`.
  std::string choice(const std::string& key, const std::vector<std::string>& choices) const {
    std::string s = string(key);
    for (const auto& c : choices)
      if (c == s) return s;
    fail(key, "must be one of " + join(choices) + ", got '" + s + "'" + did_you_mean(s, choices));
  }
  std::vector<std::string> strings(const std::string& key) const {
    const json& j = raw(key);
    if (!j.is_array()) fail(key, "must be an array of strings, got " + j.dump());
    std::vector<std::string> out;
    for (std::size_t i = 0; i < j.size(); ++i) {
      if (!j[i].is_string())
        fail_at(key + "/" + std::to_string(i), "must be a string, got " + j[i].dump());
      out.push_back(j[i].get<std::string>());
    }
    return out;
  }
  bool boolean(const std::string& key) const {
    const json& j = raw(key);
    if (!j.is_boolean()) fail(key, "must be true or false, got " + j.dump());
    return j.get<bool>();
  }

  /// Throws GraphError at this parameter's location.
  [[noreturn]] void fail(const std::string& key, const std::string& message) const {
    fail_at(key, message);
  }
  /// Throws GraphError at `sub`, a path below this block's params ("k/2").
  [[noreturn]] void fail_at(const std::string& sub, const std::string& message) const {
    throw GraphError(file_, pointer_ + "/" + sub, message);
  }
  /// Fails at element `i` of parameter `key` when the graph gives an array there ("k/2"), at
  /// the parameter when it gives one number for every element.
  [[noreturn]] void fail_element(const std::string& key, std::size_t i,
                                 const std::string& message) const {
    if (raw(key).is_array()) fail_at(key + "/" + std::to_string(i), message);
    fail(key, message);
  }
  const std::string& file() const { return file_; }
  const std::string& pointer() const { return pointer_; }

  /// The file named by string parameter `key`, resolved against `base`. Unless `allow_outside`,
  /// an absolute path, one with a ".." component and one that a symbolic link among its folders
  /// takes out of `base` are refused: a graph file may not read or write outside the run's
  /// folders. A path that names a folder ("sub/", ".", or an existing folder) is refused too, and
  /// so is a NUL character, which the operating system would take as the end of the name.
  /// @throws GraphError.
  /// `base_name` describes `base` in messages ("the output folder").
  std::filesystem::path path_inside(const std::string& key, const std::filesystem::path& base,
                                    bool allow_outside, const std::string& base_name) const {
    namespace fs = std::filesystem;
    const std::string s = string(key);
    if (s.empty()) fail(key, "must not be empty");
    if (s.find('\0') != std::string::npos)
      fail(key, "must not contain a NUL character (\\u0000), which would end the file's name");
    const fs::path rel(s);
    if (!rel.has_filename() || rel.filename() == "." || rel.filename() == "..")
      fail(key, "must name a file, got the folder '" + s + "'");
    const fs::path file = base / rel;
    std::error_code ec;
    if (fs::is_directory(file, ec))
      fail(key, "'" + file.string() + "' is a folder, expected a file");
    if (allow_outside) return file;
    const std::string permit = "' (" + std::string(kOutsidePathsOption) + " permits it)";
    if (rel.is_absolute()) fail(key, "must be relative to " + base_name + ", got '" + s + permit);
    for (const auto& part : rel)
      if (part == "..") fail(key, "must stay inside " + base_name + ", got '" + s + permit);
    // Spelled inside, it may still lead outside through a link among its existing folders.
    fs::path root = fs::weakly_canonical(fs::absolute(base, ec), ec);
    if (!root.has_filename()) root = root.parent_path();  // "out/" -> "out"
    const fs::path real = ec ? fs::path() : fs::weakly_canonical(fs::absolute(file, ec), ec);
    if (!ec) {
      if (std::mismatch(root.begin(), root.end(), real.begin(), real.end()).first != root.end())
        fail(key, "must stay inside " + base_name + ", but '" + s +
                      "' leads through a symbolic link to '" + real.string() + permit);
    }
    return file;
  }

  /// Shortest round-trip text of a number: "-1", "0.3", "1e-05", "NaN", "Inf".
  static std::string show(double v) {
    if (!std::isfinite(v)) return std::isnan(v) ? "NaN" : (v > 0 ? "Inf" : "-Inf");
    char buf[32];
    auto r = std::to_chars(buf, buf + sizeof buf, v);
    return std::string(buf, r.ptr);
  }

 private:
  double to_number(const std::string& key, const json& j, std::size_t index = npos) const {
    std::string where = index == npos ? key : key + "/" + std::to_string(index);
    if (!j.is_number()) fail_at(where, "must be a number, got " + j.dump());
    double v = j.get<double>();
    if (!std::isfinite(v)) fail_at(where, "must be finite, got " + j.dump());
    return v;
  }
  static constexpr std::size_t npos = std::numeric_limits<std::size_t>::max();

  json values_;
  std::string file_, pointer_;
  const BuildInfo* build_ = nullptr;
};

}  // namespace blockflow
