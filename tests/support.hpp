// Shared fixtures for the tests: building diagrams from JSON text, temporary folders, running the
// real blockflow executable; and for the tests of single blocks, small graphs into a memory_sink,
// catching the GraphError of a bad graph, reading recordings and CSV files back, and fitting the
// phasor of a steady-state sine; starting the executable without a shell, and holding a run
// mid-way with the "hold" fixture plugin.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <chrono>
#include <complex>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/capabilities.hpp"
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

/// Starts the real blockflow executable with `args`, without a shell, its standard output and
/// error into the files `out` and `err`; returns its pid (wait_for it).
inline pid_t spawn_cli(const std::vector<std::string>& args,
                       const std::filesystem::path& out = "/dev/null",
                       const std::filesystem::path& err = "/dev/null") {
  std::vector<std::string> argv_s = {BLOCKFLOW_EXE};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_s)
    argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = -1;
  EXPECT_EQ(posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}

/// Waits for the child `pid` to end: its exit status, or -1 (and a test failure) when a signal
/// ended it.
inline int wait_for(pid_t pid) {
  int status = 0;
  if (::waitpid(pid, &status, 0) != pid) {
    ADD_FAILURE() << "waitpid(" << pid << ") failed";
    return -1;
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  ADD_FAILURE() << "pid " << pid << " was killed by signal " << WTERMSIG(status);
  return -1;
}

/// Whether the child `pid` has ended (it is not reaped: wait_for still gives its status).
inline bool has_ended(pid_t pid) {
  siginfo_t info{};
  return ::waitid(P_PID, static_cast<id_t>(pid), &info, WEXITED | WNOHANG | WNOWAIT) != 0 ||
         info.si_pid == pid;
}

/// Sends `sig` to the child `pid` and waits until a thread of it has taken the signal (it is
/// no longer pending in /proc/<pid>/status), so that the handler has run before the test goes
/// on: a run released at once might otherwise finish before a thread of a study saw the stop.
/// False, with a test failure, when it cannot be sent or is still pending after 5 minutes.
inline bool send_signal(pid_t pid, int sig) {
  if (::kill(pid, sig) != 0) {
    ADD_FAILURE() << "kill(" << pid << ", " << sig << ") failed";
    return false;
  }
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  const std::string status = "/proc/" + std::to_string(pid) + "/status";
  for (;;) {
    std::ifstream in(status);
    unsigned long long pending = 0;
    for (std::string line; std::getline(in, line);)
      if (line.rfind("ShdPnd:", 0) == 0) pending = std::stoull(line.substr(7), nullptr, 16);
    if (!in.eof() || !(pending >> (sig - 1) & 1)) return true;  // taken, or the process is gone
    if (std::chrono::steady_clock::now() > give_up) {
      ADD_FAILURE() << "signal " << sig << " still pending in pid " << pid << " after 5 minutes";
      return false;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

/// Runs held mid-way by the "hold" fixture plugin (tests/fixtures/hold.cpp), through two files
/// in a folder of its own: put block(at) into the graph, load plugin_dir() (--plugin-path,
/// plugin_path=, load_plugin), start the run, wait() until it holds at simulated time `at`, do
/// what is being tested (send_signal, another process), release(). The destructor releases too, so
/// that a test that fails half-way leaves no run waiting.
class Hold {
 public:
  Hold() = default;
  Hold(const Hold&) = delete;
  Hold& operator=(const Hold&) = delete;
  ~Hold() { release(); }

  static std::filesystem::path plugin_dir() { return BLOCKFLOW_FIXTURE_PLUGIN_DIR; }
  /// A "hold" block holding the run at the first major step with t >= at.
  json block(double at) const {
    return {{"type", "hold"},
            {"params",
             {{"at", at}, {"signal", signal().string()}, {"release", release_file().string()}}}};
  }
  /// The file each held run appends a line to, and the one whose existence releases them.
  std::filesystem::path signal() const { return dir_ / "holding"; }
  std::filesystem::path release_file() const { return dir_ / "release"; }
  /// How many runs have held so far.
  std::size_t held() const {
    const std::string text = read_file(signal());
    return static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n'));
  }
  /// Waits until `runs` runs hold: true then; false, with a test failure, when `ended()` says
  /// that what runs them has ended first. The wait is for that event; its 5 minutes are a safety
  /// net against a broken test, never what a test measures.
  bool wait(std::size_t runs, const std::function<bool()>& ended) const {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::minutes(5);
    while (held() < runs) {
      if (ended && ended()) {
        ADD_FAILURE() << "the run ended before " << runs << " run(s) held";
        return false;
      }
      if (std::chrono::steady_clock::now() > give_up) {
        ADD_FAILURE() << "no " << runs << " run(s) held in 5 minutes";
        return false;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return true;
  }
  /// The same for runs in the child process `pid` (if given).
  bool wait(std::size_t runs = 1, pid_t pid = 0) const {
    return wait(runs, [pid] { return pid > 0 && has_ended(pid); });
  }
  /// Lets every held run go on, and any later one pass its hold at once.
  void release() const { std::ofstream(release_file()).flush(); }

 private:
  TempDir dir_;
};

inline std::filesystem::path source_dir() {
  return BLOCKFLOW_SOURCE_DIR;
}

/// The GraphError that f throws; a failure (and an empty error) when it throws none or another.
template <class F>
GraphError graph_error_of(F&& f) {
  try {
    f();
  } catch (const GraphError& e) {
    return e;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected a GraphError, got: " << e.what();
    return GraphError("", "", "");
  }
  ADD_FAILURE() << "expected a GraphError, nothing was thrown";
  return GraphError("", "", "");
}

/// The GraphError that building `doc` (as "test.json") throws (a test failure when it throws none).
inline GraphError error_of(const json& doc, const Registry& reg = builtins(),
                           const BuildOptions& opts = {}) {
  return graph_error_of([&] { build(doc, opts, reg); });
}

/// Expects the error's pointer to be `pointer` and its message to contain `part`.
inline void expect_error(const GraphError& e, const std::string& pointer, const std::string& part) {
  EXPECT_EQ(e.pointer(), pointer) << e.what();
  EXPECT_NE(e.message().find(part), std::string::npos)
      << "'" << e.message() << "' does not contain '" << part << "'";
}

/// Runs `blocks` + a memory_sink "sink" whose inputs are fed by `probes` ({port name, source
/// "<block>.<port>"}) and returns the diagram (the recording is d->recording("sink")).
inline std::unique_ptr<Diagram> run_probe(
    json simulation, json blocks, json connections,
    const std::vector<std::pair<std::string, std::string>>& probes,
    const Registry& reg = builtins(), const BuildOptions& opts = {}) {
  json names = json::array();
  for (const auto& [name, from] : probes) {
    names.push_back(name);
    connections.push_back({{"from", from}, {"to", "sink." + name}});
  }
  blocks["sink"] = {{"type", "memory_sink"}, {"params", {{"inputs", names}}}};
  auto d =
      build(graph(std::move(simulation), std::move(blocks), std::move(connections)), opts, reg);
  d->run();
  return d;
}

/// Complex amplitude A of column `col` over t >= t_from, by least squares on
/// x(t) = Re(A) sin(omega t) + Im(A) cos(omega t), i.e. x = Im(A e^{j omega t}).
inline std::complex<double> fit_phasor(const Recording& rec, std::size_t col, double omega,
                                       double t_from) {
  Eigen::Matrix2d M = Eigen::Matrix2d::Zero();
  Eigen::Vector2d b = Eigen::Vector2d::Zero();
  for (std::size_t r = 0; r < rec.rows(); ++r) {
    const double t = rec.at(r, 0);
    if (t < t_from) continue;
    const Eigen::Vector2d phi(std::sin(omega * t), std::cos(omega * t));
    M += phi * phi.transpose();
    b += phi * rec.at(r, col);
  }
  const Eigen::Vector2d ab = M.ldlt().solve(b);
  return {ab(0), ab(1)};
}

/// A simulation from 0 to t_end in steps of dt.
inline json sim(double t_end, double dt, const char* solver = "rk4") {
  return {{"t_start", 0.0}, {"t_end", t_end}, {"dt", dt}, {"solver", solver}};
}

/// A memory_sink block recording `inputs` at every `every`-th step.
inline json memory_sink(std::vector<std::string> inputs, int every = 1) {
  return {{"type", "memory_sink"}, {"params", {{"inputs", inputs}, {"every", every}}}};
}

/// One recorded column by name.
inline std::vector<double> column(const Recording& r, const std::string& name) {
  const std::size_t c = r.column(name);
  std::vector<double> v(r.rows());
  for (std::size_t i = 0; i < r.rows(); ++i)
    v[i] = r.at(i, c);
  return v;
}

/// Column names of a width-w signal driven by `source` ("<block>.<port>").
inline std::vector<std::string> names_of(const std::string& source, int w) {
  if (w == 1) return {source};
  std::vector<std::string> out;
  for (int i = 0; i < w; ++i)
    out.push_back(source + "[" + std::to_string(i) + "]");
  return out;
}

/// Whether `text` contains `part`, saying what it holds when it does not.
inline testing::AssertionResult contains(const std::string& text, const std::string& part) {
  if (text.find(part) != std::string::npos) return testing::AssertionSuccess();
  return testing::AssertionFailure() << "'" << text << "' does not contain '" << part << "'";
}

/// what() of the blockflow::Error that f throws ("" and a failure when it throws none).
template <class F>
std::string what_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a blockflow::Error";
  return "";
}

/// The numbers of a CSV file's rows (after its header), parsed back exactly.
inline std::vector<double> csv_numbers(const std::string& text) {
  std::vector<double> v;
  const char* p = text.data() + text.find('\n') + 1;
  const char* end = text.data() + text.size();
  while (p < end) {
    double x = 0;
    const auto [next, ec] = std::from_chars(p, end, x);
    if (ec != std::errc()) {
      ADD_FAILURE() << "not a number at byte " << (p - text.data());
      break;
    }
    v.push_back(x);
    p = next + 1;  // past ',' or '\n'
  }
  return v;
}

/// sine -> csv_sink "p.csv" in `dir`, t in [0, 1], 100 steps.
inline std::unique_ptr<Diagram> sine_into_csv(const TempDir& dir) {
  return build(graph(sim(1, 0.01),
                     {{"s", {{"type", "sine"}}},
                      {"csv", {{"type", "csv_sink"}, {"params", {{"path", "p.csv"}}}}}},
                     {{{"from", "s.y"}, {"to", "csv.u"}}}),
               {.output_dir = dir.path()});
}

}  // namespace blockflow::test
