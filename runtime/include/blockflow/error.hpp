// Error types of blockflow. Bad user input (graph files, parameters, command lines) raises
// GraphError; a fault while a diagram runs raises RunError. The CLI maps them to exit status 2
// and 1. Internal invariants use BLOCKFLOW_ASSERT (debug builds only).
#pragma once

#include <cassert>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>

#include "blockflow/text.hpp"  // printable_line, and the text helpers that messages use

#define BLOCKFLOW_ASSERT(cond) assert(cond)

namespace blockflow {

/// Root of blockflow's exceptions. what() is one printable line (printable_line).
class Error : public std::runtime_error {
 public:
  explicit Error(std::string_view what) : std::runtime_error(printable_line(what)) {}
};

/// Bad input: a graph, a parameter or an option. what() is one line:
/// "<file>: <json pointer>: <message>", the parts that are known.
class GraphError : public Error {
 public:
  GraphError(std::string file, std::string pointer, std::string message)
      : Error(compose(file, pointer, message)),
        file_(std::move(file)),
        pointer_(std::move(pointer)),
        message_(std::move(message)) {}

  const std::string& file() const { return file_; }
  const std::string& pointer() const { return pointer_; }
  const std::string& message() const { return message_; }

 private:
  static std::string compose(const std::string& file, const std::string& pointer,
                             const std::string& message) {
    std::string s;
    if (!file.empty()) s += file + ": ";
    if (!pointer.empty()) s += pointer + ": ";
    s += message;
    return s;
  }
  std::string file_, pointer_, message_;
};

/// A fault while running: divergence, a block that throws, an output that cannot be written.
/// The diagram's own errors say which block failed and when (block() "" and time() NaN when
/// no block is to blame, as for a file that cannot be written).
class RunError : public Error {
 public:
  explicit RunError(std::string_view what, std::string block = {},
                    double time = std::numeric_limits<double>::quiet_NaN())
      : Error(what), block_(std::move(block)), time_(time) {}

  const std::string& block() const { return block_; }
  double time() const { return time_; }

 private:
  std::string block_;
  double time_;
};

/// Inside a catch block: the text of the exception being handled, what() of a std::exception,
/// else a phrase that says it was something else (a plugin's `throw 42;`).
inline std::string what_was_thrown() {
  try {
    throw;
  } catch (const std::exception& e) {
    return e.what();
  } catch (...) {
    return "it threw something that is not a std::exception";
  }
}

}  // namespace blockflow
