// Whole-system figures: loading a 10 000-block graph, loading the plugins, the cost of CSV output,
// and the peak RSS of `blockflow run` against the run length.

#include <fstream>
#include <tuple>

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/plugins.hpp"
#include "support.hpp"

namespace blockflow::bench {

json gain_chain(int n, double t_end, double dt);  // bench_scaling.cpp

namespace {

constexpr double kDt = 0.000125;

/// The paper's diagram (two-step, n = 4) with a sink on five scalar signals: the measurement and
/// the four stage-2 estimates. `sink` is the sink block.
json paper_with_sink(double t_end, json sink) {
  return graph(
      t_end, kDt,
      {{"source", {{"type", "sine"}}},
       {"delay", {{"type", "transport_delay"}, {"params", {{"delay", 0.5}}}}},
       {"diff",
        {{"type", "two_step_differentiator"},
         {"params", {{"order", 4}, {"R", {{"R0", 100}, {"p", 7}, {"t_max", 1}}}, {"delta", 0.5}}}}},
       {"sink", std::move(sink)}},
      json::array({{{"from", "source.y"}, {"to", "delay.u"}},
                   {{"from", "delay.y"}, {"to", "diff.u"}},
                   {{"from", "delay.y"}, {"to", "sink.measured"}},
                   {{"from", "diff.stage2"}, {"to", "sink.estimate"}}}));
}

json file_sink(const std::string& type, const std::string& path, std::int64_t every) {
  return {{"type", type},
          {"params", {{"path", path}, {"every", every}, {"inputs", {"measured", "estimate"}}}}};
}

void load_benchmarks() {
  const int n = 10000;
  const std::string text = gain_chain(n, 1, 1e-3).dump();
  register_benchmark("load/parse_graph 10000 blocks", [text](benchmark::State& state) {
    for (auto _ : state) {
      GraphSpec spec = parse_graph(text, "chain.json");
      benchmark::DoNotOptimize(spec.doc);
    }
  })->Unit(benchmark::kMillisecond);
  register_benchmark("load/parse_graph+build 10000 blocks", [text](benchmark::State& state) {
    for (auto _ : state) {
      GraphSpec spec = parse_graph(text, "chain.json");
      auto d = Diagram::build(spec, registry());
      benchmark::DoNotOptimize(d.get());
    }
  })->Unit(benchmark::kMillisecond);
  add_row({.name = "load/parse_graph 10000 blocks", .figure = Figure::kMs, .unit = "ms"});
  add_row({.name = "load/parse_graph+build 10000 blocks",
           .figure = Figure::kMs,
           .unit = "ms",
           .target = "< 100 ms",
           .met = [](double ms, double) { return ms < 100; },
           .note = "load, validate, schedule"});

  register_benchmark("load/load_plugins", [](benchmark::State& state) {
    for (auto _ : state) {
      Registry r;
      register_builtin_blocks(r);
      load_plugins(r);
      if (!r.failed_plugins().empty()) state.SkipWithError("a plugin failed to load");
      benchmark::DoNotOptimize(r.types().size());
    }
  })->Unit(benchmark::kMillisecond);
  add_row({.name = "load/load_plugins",
           .figure = Figure::kMs,
           .unit = "ms",
           .note = "both plugins, fresh registry"});

  // The suggestion for a misspelt id among thousands of long ones (tests/test_untrusted_input.cpp
  // checks the answer): the edit distance's band within its bound; the full tables took 14 s.
  const int ids = options().smoke ? 50 : 5000;
  std::vector<std::string> long_ids;
  for (int k = 0; k < ids; ++k)
    long_ids.push_back(std::string(2000, 'b') + std::to_string(k));
  const std::string typo = std::string(2000, 'b') + "x" + std::to_string(ids - 1);
  const std::string match =
      "load/closest_match, " + std::to_string(ids) + " ids of 2000 characters";
  register_benchmark(match, [long_ids, typo](benchmark::State& state) {
    for (auto _ : state)
      benchmark::DoNotOptimize(closest_match(typo, long_ids));
  })->Unit(benchmark::kMillisecond);
  add_row({.name = match,
           .figure = Figure::kMs,
           .unit = "ms",
           .target = "< 1000 ms",
           .met = [](double ms, double) { return ms < 1000; }});

  // `blockflow dot` on chains of gains (tests/test_untrusted_input.cpp checks its output): a
  // linear type lookup per block made it quadratic, over 20 s for 100 000 blocks; 4 times the
  // blocks now take about 4 times as long.
  const int small = options().smoke ? 250 : 5000;
  std::string baseline;
  for (const int blocks : {small, 4 * small}) {
    const std::string name = "load/blockflow dot, a chain of " + std::to_string(blocks) + " blocks";
    const auto file = scratch_dir() / ("dot" + std::to_string(blocks) + ".json");
    std::ofstream(file) << gain_chain(blocks, 1, 0.1).dump();
    benchmark::RegisterBenchmark(name.c_str(),
                                 [file](benchmark::State& state) {
                                   const std::string dot =
                                       std::string(BLOCKFLOW_EXE) + " dot '" + file.string() +
                                       "' --out '" + scratch_dir().string() + "/dot' >/dev/null";
                                   for (auto _ : state)
                                     run_child({"/bin/sh", "-c", dot});
                                 })
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
    add_row({.name = name,
             .baseline = baseline,
             .clock = Clock::kWall,
             .figure = Figure::kMs,
             .unit = "ms",
             .target = baseline.empty() ? "" : "ratio <= 8 (16 were it quadratic)",
             .met = baseline.empty() ? nullptr
                                     : std::function<bool(double, double)>(
                                           [](double, double ratio) { return ratio <= 8; })});
    baseline = name;
  }
}

void output_benchmarks() {
  const double t_end = options().smoke ? 0.75 : 20;
  const double steps = t_end / kDt;
  register_benchmark("output/null sink", [t_end](benchmark::State& state) {
    json sink = null_sink({"measured", "estimate"});
    auto d = build(paper_with_sink(t_end, sink));
    run_loop(state, *d);
  })->Unit(benchmark::kMillisecond);
  register_benchmark("output/csv every=10, 5 signals", [t_end](benchmark::State& state) {
    auto d = build(paper_with_sink(t_end, file_sink("csv_sink", "output_bench.csv", 10)));
    run_loop(state, *d);
  })->Unit(benchmark::kMillisecond);
  register_benchmark("output/npy every=10, 5 signals", [t_end](benchmark::State& state) {
    auto d = build(paper_with_sink(t_end, file_sink("npy_sink", "output_bench.npy", 10)));
    run_loop(state, *d);
  })->Unit(benchmark::kMillisecond);
  // The target is on the work (CPU of the process, all threads); the wall-clock rows add the
  // time the process waits, for the file system to take the writes among others.
  add_row({.name = "output/null sink", .work = steps, .unit = "ns/step"});
  add_row({.name = "output/csv every=10, 5 signals",
           .baseline = "output/null sink",
           .work = steps,
           .unit = "ns/step",
           .target = "ratio < 1.20",
           .met = [](double, double ratio) { return ratio < 1.2; }});
  add_row({.name = "output/npy every=10, 5 signals",
           .baseline = "output/null sink",
           .work = steps,
           .unit = "ns/step"});
  add_row({.name = "output/null sink",
           .label = "output/null sink, wall clock",
           .clock = Clock::kWall,
           .work = steps,
           .unit = "ns/step"});
  add_row({.name = "output/csv every=10, 5 signals",
           .label = "output/csv every=10, 5 signals, wall clock",
           .baseline = "output/null sink, wall clock",
           .clock = Clock::kWall,
           .work = steps,
           .unit = "ns/step"});
}

/// Runs `blockflow run` on `doc` in a child process; its peak RSS in MiB.
double child_peak_rss_mib(const json& doc, const std::string& name) {
  const auto dir = scratch_dir() / name;
  std::filesystem::create_directories(dir);
  const auto file = dir / "graph.json";
  std::ofstream(file) << doc.dump();
  const double rss =
      run_child({BLOCKFLOW_EXE, "run", file.string(), "--out", (dir / "out").string(), "-q"},
                /*peak_rss=*/true);
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return rss;
}

void memory_benchmarks() {
  const std::int64_t short_run = options().smoke ? 10000 : 1000000;
  for (std::int64_t steps : {short_run, 10 * short_run}) {
    const std::string name = "memory/blockflow run " + std::to_string(steps) + " steps";
    register_benchmark(name,
                       [steps](benchmark::State& state) {
                         const json doc =
                             paper_with_sink(static_cast<double>(steps) * kDt,
                                             file_sink("csv_sink", "memory_bench.csv", 100));
                         double rss = 0;
                         for (auto _ : state) {
                           try {
                             rss = child_peak_rss_mib(doc, "memory" + std::to_string(steps));
                           } catch (const std::exception& e) {
                             state.SkipWithError(e.what());
                             return;
                           }
                         }
                         state.counters["peak_rss_mib"] = rss;
                       })
        ->Unit(benchmark::kMillisecond)
        ->Iterations(1);
    const bool longer = steps != short_run;
    add_row({.name = name + "/iterations:1",
             .baseline = longer ? "memory/blockflow run " + std::to_string(short_run) +
                                      " steps/iterations:1"
                                : "",
             .figure = Figure::kCounter,
             .counter = "peak_rss_mib",
             .unit = "MiB peak RSS",
             .target = longer ? "ratio <= 1.05 (no growth)" : "",
             .met = longer ? std::function<bool(double, double)>(
                                 [](double, double ratio) { return ratio <= 1.05; })
                           : nullptr,
             .note = "csv_sink every=100"});
  }
}

}  // namespace

/// The paper's section 4.2 diagram under each solver at the cheapest setting of
/// docs/graph-format.md's table that brings stage 2's v and v' within 1e-8 of the reference
/// (scripts/solver-table measures the errors): rk4 at dt = 1e-4 (1.1e-9, 6.3e-9; the paper's
/// 1.25e-4 gives 1.5e-8 in v'), rk45 at rtol 1e-9 (1.8e-9, 1.0e-8), bdf at rtol 1e-10 (9.1e-10,
/// 5.2e-9; the same at dt = 1e-3). The target is the issue's: the best variable-step solver at 1/3
/// of rk4's time or less (and 1/5 of its evaluations: the `evaluations` counter).
void solver_benchmarks() {
  const double t_end = options().smoke ? 0.75 : 20;
  auto doc = [t_end](const char* solver, double rtol, double dt) {
    json sink = null_sink({"measured", "estimate"});
    if (rtol > 0) sink["params"] = {{"period", t_end}, {"inputs", {"measured", "estimate"}}};
    json g = paper_with_sink(t_end, sink);
    g["simulation"]["solver"] = solver;
    g["simulation"]["dt"] = dt;
    if (rtol > 0) g["simulation"]["rtol"] = g["simulation"]["atol"] = rtol;
    return g;
  };
  // A variable-step run's dt is its delay history's resolution: 1e-3 keeps the delay's cubic
  // interpolation of sin(t) within 1e-13, and bdf's errors as at 1.25e-4.
  const std::vector<std::tuple<std::string, const char*, double, double>> runs = {
      {"solver/paper 4.2 rk4 dt=1e-4", "rk4", 0, 1e-4},
      {"solver/paper 4.2 rk45 rtol=1e-9", "rk45", 1e-9, kDt},
      {"solver/paper 4.2 bdf rtol=1e-10 dt=1e-3", "bdf", 1e-10, 1e-3}};
  for (const auto& [name, solver, rtol, dt] : runs) {
    register_benchmark(name, [g = doc(solver, rtol, dt)](benchmark::State& state) {
      auto d = build(g);
      std::int64_t evaluations = 0;
      for (auto _ : state) {
        const RunSummary s = d->run();
        evaluations = s.accuracy.evaluations;
      }
      state.counters["evaluations"] = static_cast<double>(evaluations);
    })->Unit(benchmark::kMillisecond);
    const bool baseline = rtol == 0;
    add_row(
        {.name = name,
         .baseline = baseline ? "" : "solver/paper 4.2 rk4 dt=1e-4",
         .figure = Figure::kMs,
         .unit = "ms",
         .target = baseline ? "" : "ratio <= 0.33",
         .met = baseline ? nullptr : std::function<bool(double, double)>([](double, double ratio) {
           return ratio <= 0.33;
         })});
  }
}

void register_system_benchmarks() {
  load_benchmarks();
  output_benchmarks();
  memory_benchmarks();
  solver_benchmarks();
}

}  // namespace blockflow::bench
