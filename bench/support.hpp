// What the benchmarks share: the registry, graph helpers, the options of this run, and the table
// of results (benchmark, figure, ratio to its baseline, target) that main() prints at the end.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "blockflow/diagram.hpp"

namespace blockflow::bench {

struct Options {
  bool smoke = false;  ///< every benchmark once, at tiny sizes (the CTest smoke test)
};
const Options& options();

/// Built-in blocks plus the project's plugins.
const Registry& registry();

/// A temporary folder for sink output, removed at exit.
const std::filesystem::path& scratch_dir();

/// Runs `args` (an executable and its arguments) as a child process and waits for it.
/// @throws Error unless it exits 0. With `peak_rss`, returns its peak RSS in MiB as GNU time
/// measures it (/usr/bin/time, Debian's `time`): the rusage of a child of this process would
/// count the pages fork() shared with it before exec, tens of MiB of this benchmark's own.
double run_child(const std::vector<std::string>& args, bool peak_rss = false);

inline json graph(double t_end, double dt, json blocks, json connections) {
  return json{{"format", kGraphFormat},
              {"simulation", {{"t_start", 0}, {"t_end", t_end}, {"dt", dt}, {"solver", "rk4"}}},
              {"blocks", std::move(blocks)},
              {"connections", std::move(connections)}};
}

/// A sink that records nothing: memory_sink keeps only the row at t_start.
inline json null_sink(const std::vector<std::string>& inputs) {
  return {{"type", "memory_sink"},
          {"params", {{"every", std::int64_t{1} << 40}, {"inputs", inputs}}}};
}

inline std::unique_ptr<Diagram> build(const json& doc) {
  return Diagram::build(GraphSpec{doc, "bench.json"}, registry(),
                        {.output_dir = scratch_dir(), .input_dir = scratch_dir()});
}

/// Runs `d` once per iteration and reports steps/s.
inline void run_loop(benchmark::State& state, Diagram& d) {
  for (auto _ : state) {
    RunSummary s = d.run();
    benchmark::DoNotOptimize(s.steps);
  }
  state.SetItemsProcessed(state.iterations() * d.info().steps);
}

/// How a benchmark's figure is derived and judged in the table.
enum class Figure {
  kNsPerStep,       ///< time per iteration / work
  kNsPerBlockStep,  ///< time per iteration / work (work = steps * blocks)
  kMs,              ///< time per iteration, ms
  kCounter,         ///< the user counter `counter`
};

/// Which time a figure is made of.
enum class Clock {
  kCpu,   ///< CPU time of the whole process (all its threads): the work done
  kWall,  ///< wall-clock time: how long the run takes (work on other cores overlaps)
};

struct Row {
  std::string name;      ///< benchmark name
  std::string label;     ///< the row's name in the table, when not `name`
  std::string baseline;  ///< row (label or name) whose figure is the ratio's denominator
  Clock clock = Clock::kCpu;
  Figure figure = Figure::kNsPerStep;
  double work = 1;      ///< steps (x blocks) per iteration
  std::string counter;  ///< for kCounter
  std::string unit;     ///< shown after the figure
  std::string target;   ///< text of the target, "" none
  /// Judges (figure, ratio); ratio is NaN without a baseline.
  std::function<bool(double, double)> met;
  std::string note;
};

/// Prefix of errors that mean "this block type needs a parameter preset", not a failure.
inline constexpr const char* kHarnessError = "no harness for this type: ";

/// Adds a row to the final table (in registration order).
void add_row(Row row);

/// Registers a benchmark (Google Benchmark's RegisterBenchmark) whose CPU time counts every
/// thread of the process, so that work a block hands to a thread of its own is not left out.
template <class F>
benchmark::internal::Benchmark* register_benchmark(const std::string& name, F&& f) {
  return benchmark::RegisterBenchmark(name.c_str(), std::forward<F>(f))->MeasureProcessCPUTime();
}

// Registration of each group (they read options()).
void register_block_benchmarks();
void register_paper_benchmarks();
void register_scaling_benchmarks();
void register_system_benchmarks();
void register_study_benchmarks();

}  // namespace blockflow::bench
