// Shared fixtures for the tests: building diagrams from JSON text, temporary folders, and
// running the real blockflow executable.
#pragma once

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/diagram.hpp"
#include "blockflow/plugins.hpp"

namespace blockflow::test {

/// A registry with the built-in blocks.
inline const Registry& builtins() {
  static const Registry r = [] {
    Registry reg;
    register_builtin_blocks(reg);
    return reg;
  }();
  return r;
}

/// A registry with the built-in blocks and `extra`, a block type of a test.
inline Registry builtins_and(BlockType extra) {
  Registry reg;
  register_builtin_blocks(reg);
  reg.add(std::move(extra));
  return reg;
}

/// Built-ins plus the project's own plugins, found the way the CLI finds them.
inline const Registry& with_plugins() {
  static const Registry r = [] {
    Registry reg;
    register_builtin_blocks(reg);
    load_plugins(reg);
    return reg;
  }();
  return r;
}

/// A fresh, empty folder under the system temp folder, removed at destruction.
class TempDir {
 public:
  TempDir() {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() /
            ("blockflow-test-" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& s) const { return path_ / s; }

 private:
  std::filesystem::path path_;
};

/// Builds a diagram from a graph document.
inline std::unique_ptr<Diagram> build(const json& doc, const BuildOptions& opts = {},
                                      const Registry& reg = builtins()) {
  return Diagram::build(GraphSpec{doc, "test.json"}, reg, opts);
}

/// what() of the RunError that d.run() throws ("" and a test failure when it throws none).
inline std::string run_error_of(Diagram& d) {
  try {
    d.run();
  } catch (const RunError& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a RunError";
  return "";
}

/// A graph document with the given simulation, blocks and connections.
inline json graph(json simulation, json blocks, json connections) {
  return json{{"format", kGraphFormat},
              {"simulation", std::move(simulation)},
              {"blocks", std::move(blocks)},
              {"connections", std::move(connections)}};
}

inline std::string read_file(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline void write_file(const std::filesystem::path& p, const std::string& text) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

struct CommandResult {
  int status = -1;
  std::string out, err;
};

/// Debian's Python, where setup-deps installs python3-jsonschema and python3-numpy.
inline constexpr const char* kPython = "/usr/bin/python3";

/// Runs a shell command line, capturing its output.
inline CommandResult run_command(const std::string& command) {
  TempDir tmp;
  const auto out = tmp / "stdout", err = tmp / "stderr";
  const std::string cmd = command + " >" + out.string() + " 2>" + err.string() + " </dev/null";
  const int raw = std::system(cmd.c_str());
  CommandResult r;
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  r.out = read_file(out);
  r.err = read_file(err);
  return r;
}

/// Runs the real blockflow executable with `args` (a shell-quoted string), capturing output.
inline CommandResult run_cli(const std::string& args, const std::string& env = "") {
  return run_command(env + " " + BLOCKFLOW_EXE + " " + args);
}

inline std::filesystem::path source_dir() {
  return BLOCKFLOW_SOURCE_DIR;
}

}  // namespace blockflow::test
