// blockflow_bench: the whole suite in one executable. Google Benchmark's flags work as usual;
// ours:
//   --smoke            every benchmark once at tiny sizes (CTest's bench_smoke)
//   --rounds=K         run the whole suite K times, one round after another, and take each
//                      benchmark's fastest round (default 1)
//   --table=FILE       also write the markdown table to FILE
// After the runs it prints one markdown table: benchmark, figure, ratio to its baseline, target.
// Figures derive from the process's CPU time per iteration (the machine is shared; see
// bench/README.md), or from wall-clock time where a row says so. With rounds, a figure is the
// fastest round's: noise on a shared machine only ever adds time, and whole rounds interleave
// every benchmark with its baseline, so one slow spell does not skew a ratio.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <random>
#include <sstream>

#include <sys/wait.h>
#include <unistd.h>

#include <atomic>

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/plugins.hpp"
#include "support.hpp"

namespace blockflow::bench {
namespace {

Options g_options;
std::vector<Row> g_rows;

struct Result {
  double seconds_per_iteration = 0;          // CPU, all threads; the fastest round
  double wall_seconds_per_iteration = 0;     // the fastest round
  double slowest_seconds_per_iteration = 0;  // CPU, the slowest round
  double slowest_wall_seconds_per_iteration = 0;
  int rounds = 0;
  std::map<std::string, double> counters;  // the largest value over the rounds
  bool error = false;
  std::string error_message;
};

class CollectingReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.run_type != Run::RT_Iteration) continue;
      // The table names a benchmark as it was registered, without Google Benchmark's suffixes.
      std::string name = r.benchmark_name();
      for (const char* suffix : {"/real_time", "/process_time"})
        if (name.ends_with(suffix)) name.resize(name.size() - std::strlen(suffix));
      Result& res = results[name];
      if (r.error_occurred) {
        // A round that failed reports no time: it marks the row, and a real failure's message
        // wins over the harness's "cannot drive this block" note.
        if (!res.error || res.error_message.rfind(kHarnessError, 0) == 0)
          res.error_message = r.error_message;
        res.error = true;
        continue;
      }
      // CPU time: on a shared machine, time spent descheduled is not the benchmark's.
      const double n = r.iterations > 0 ? static_cast<double>(r.iterations) : 0;
      const double cpu = n > 0 ? r.cpu_accumulated_time / n : 0;
      const double wall = n > 0 ? r.real_accumulated_time / n : 0;
      const bool first = res.rounds++ == 0;
      res.seconds_per_iteration = first ? cpu : std::min(res.seconds_per_iteration, cpu);
      res.wall_seconds_per_iteration =
          first ? wall : std::min(res.wall_seconds_per_iteration, wall);
      res.slowest_seconds_per_iteration = std::max(res.slowest_seconds_per_iteration, cpu);
      res.slowest_wall_seconds_per_iteration =
          std::max(res.slowest_wall_seconds_per_iteration, wall);
      for (const auto& [k, c] : r.counters)
        res.counters[k] = first ? c.value : std::max(res.counters[k], c.value);
    }
    ConsoleReporter::ReportRuns(runs);
  }
  std::map<std::string, Result> results;
};

std::string format(double v) {
  char buf[64];
  if (!std::isfinite(v)) return "-";
  const double a = std::abs(v);
  std::snprintf(buf, sizeof buf,
                a >= 100  ? "%.0f"
                : a >= 10 ? "%.1f"
                : a >= 1  ? "%.2f"
                          : "%.3g",
                v);
  return buf;
}

std::optional<double> figure_of(const Row& row, const std::map<std::string, Result>& results) {
  auto it = results.find(row.name);
  if (it == results.end() || it->second.error) return std::nullopt;
  const Result& r = it->second;
  const double seconds =
      row.clock == Clock::kWall ? r.wall_seconds_per_iteration : r.seconds_per_iteration;
  switch (row.figure) {
    case Figure::kNsPerStep:
    case Figure::kNsPerBlockStep:
      return seconds / row.work * 1e9;
    case Figure::kMs:
      return seconds * 1e3;
    case Figure::kCounter: {
      auto c = r.counters.find(row.counter);
      if (c == r.counters.end()) return std::nullopt;
      return c->second;
    }
  }
  return std::nullopt;
}

std::string table(const std::map<std::string, Result>& results) {
  auto key = [](const Row& r) { return r.label.empty() ? r.name : r.label; };
  std::map<std::string, const Row*> by_name;
  for (const Row& r : g_rows)
    by_name[key(r)] = &r;
  std::ostringstream out;
  // spread: the slowest round's CPU time over the fastest's, how noisy the figure was.
  out << "| benchmark | figure | baseline | ratio | target | met | spread |\n";
  out << "|---|---:|---|---:|---|---|---:|\n";
  for (const Row& row : g_rows) {
    auto fig = figure_of(row, results);
    if (!fig) {
      auto it = results.find(row.name);
      if (it == results.end()) continue;  // filtered out
      out << "| " << key(row) << " | error: " << it->second.error_message << " | | | | | |\n";
      continue;
    }
    double ratio = std::nan("");
    if (!row.baseline.empty()) {
      auto b = by_name.find(row.baseline);
      if (b != by_name.end())
        if (auto bf = figure_of(*b->second, results); bf && *bf != 0) ratio = *fig / *bf;
    }
    std::string met;
    if (row.met) met = row.met(*fig, ratio) ? "yes" : "**no**";
    const Result& r = results.at(row.name);
    std::string spread;
    const bool wall = row.clock == Clock::kWall;
    const double fastest = wall ? r.wall_seconds_per_iteration : r.seconds_per_iteration;
    const double slowest =
        wall ? r.slowest_wall_seconds_per_iteration : r.slowest_seconds_per_iteration;
    if (r.rounds > 1 && row.figure != Figure::kCounter && fastest > 0)
      spread = format(slowest / fastest) + "x";
    out << "| " << key(row) << (row.note.empty() ? "" : " (" + row.note + ")") << " | "
        << format(*fig) << " " << row.unit << " | " << row.baseline << " | "
        << (std::isfinite(ratio) ? format(ratio) + "x" : "") << " | " << row.target << " | " << met
        << " | " << spread << " |\n";
  }
  return out.str();
}

}  // namespace

const Options& options() {
  return g_options;
}

void add_row(Row row) {
  g_rows.push_back(std::move(row));
}

const Registry& registry() {
  static const Registry r = [] {
    Registry reg;
    register_builtin_blocks(reg);
    load_plugins(reg, {BLOCKFLOW_BENCH_PLUGIN_DIR});  // and the docs' leaky_integrator
    return reg;
  }();
  return r;
}

const std::filesystem::path& scratch_dir() {
  static const struct Dir {
    std::filesystem::path path;
    Dir() {
      std::random_device rd;
      path = std::filesystem::temp_directory_path() /
             ("blockflow-bench-" + std::to_string(rd()) + std::to_string(rd()));
      std::filesystem::create_directories(path);
    }
    ~Dir() {
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    }
  } dir;
  return dir.path;
}

double run_child(const std::vector<std::string>& args, bool peak_rss) {
  static std::atomic<int> reports{0};
  std::vector<std::string> command;
  std::filesystem::path report;
  if (peak_rss) {
    if (!std::filesystem::exists("/usr/bin/time"))
      throw Error("peak RSS needs GNU time, /usr/bin/time (Debian's `time`; scripts/setup-deps)");
    report = scratch_dir() / ("peak-rss-" + std::to_string(reports++));
    command = {"/usr/bin/time", "-f", "%M", "-o", report.string()};
  }
  command.insert(command.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& a : command)
    argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid < 0) throw Error("fork failed");
  if (pid == 0) {
    execv(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  if (waitpid(pid, &status, 0) != pid || !WIFEXITED(status) || WEXITSTATUS(status) != 0)
    throw Error(args[0] + " failed (status " + std::to_string(status) + ")");
  if (!peak_rss) return 0;
  double kib = 0;
  std::ifstream(report) >> kib;  // %M: the maximum resident set size, KiB
  return kib / 1024.0;
}

}  // namespace blockflow::bench

int main(int argc, char** argv) {
  namespace bb = blockflow::bench;
  std::string table_file;
  int rounds = 1;
  std::vector<char*> args;
  for (int i = 0; i < argc; ++i) {
    if (std::strcmp(argv[i], "--smoke") == 0) {
      bb::g_options.smoke = true;
    } else if (std::strncmp(argv[i], "--rounds=", 9) == 0) {
      char* end = nullptr;
      const long k = std::strtol(argv[i] + 9, &end, 10);
      if (end == argv[i] + 9 || *end != '\0' || k < 1 || k > 100) {
        std::cerr << "blockflow_bench: --rounds takes a number of rounds from 1 to 100, got '"
                  << (argv[i] + 9) << "'\n";
        return 2;
      }
      rounds = static_cast<int>(k);
    } else if (std::strncmp(argv[i], "--table=", 8) == 0) {
      table_file = argv[i] + 8;
    } else {
      args.push_back(argv[i]);
    }
  }
  for (const char* a : args)
    if (rounds > 1 && std::strncmp(a, "--benchmark_out=", 16) == 0) {
      std::cerr << "blockflow_bench: --benchmark_out would keep only the last of the " << rounds
                << " rounds; use --table=FILE, or --rounds=1\n";
      return 2;
    }
  int n = static_cast<int>(args.size());
  benchmark::Initialize(&n, args.data());
  if (benchmark::ReportUnrecognizedArguments(n, args.data())) return 1;
  try {
    bb::register_block_benchmarks();
    bb::register_paper_benchmarks();
    bb::register_scaling_benchmarks();
    bb::register_system_benchmarks();
    bb::register_study_benchmarks();
  } catch (const std::exception& e) {
    std::cerr << "blockflow_bench: setting up failed: " << e.what() << "\n";
    return 1;
  }
  bb::CollectingReporter reporter;
  for (int k = 0; k < rounds; ++k)
    benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  bool failed = false;
  for (const auto& [name, r] : reporter.results)
    if (r.error && r.error_message.rfind(bb::kHarnessError, 0) != 0) {
      std::cerr << "blockflow_bench: " << name << " failed: " << r.error_message << "\n";
      failed = true;
    }
  const std::string t = bb::table(reporter.results);
  std::cout << "\n" << t;
  if (!table_file.empty()) std::ofstream(table_file) << t;
  return failed ? 1 : 0;
}
