// Studies (studies/): what a run costs inside a study against the same run of a prebuilt
// diagram, the runs/s of 2 threads against 1, and a study of 64 runs against 64 `blockflow run`
// processes, and the peak memory of `blockflow study` against its number of runs. The graph is
// the paper's section 4.2 diagram (graphs/paper/two_step_fig4-6.json, its csv_sink left out as a
// study leaves it out) at dt = 1e-3.

#include <fstream>

#include "blockflow/study.hpp"
#include "support.hpp"

namespace blockflow::bench {
namespace {

namespace fs = std::filesystem;

double t_end() {
  return options().smoke ? 0.6 : 20;
}
std::size_t runs_of_many() {
  return options().smoke ? 4 : 64;
}

/// A folder with the study: the paper graph at dt = 1e-3 and `t_end`, `runs` replicates.
fs::path write_study(const std::string& name, double end, std::size_t runs) {
  const fs::path dir = scratch_dir() / name;
  fs::create_directories(dir);
  const json study = {
      {"format", study::kStudyFormat},
      {"graph", (fs::path(BLOCKFLOW_SOURCE_DIR) / "graphs/paper/two_step_fig4-6.json").string()},
      {"set", {{"simulation.dt", 0.001}, {"simulation.t_end", end}, {"metrics.t_from", end / 2}}},
      {"replicates", runs}};
  std::ofstream(dir / "study.json") << study.dump();
  return dir / "study.json";
}

void run_overhead() {
  // A run of a study (its overrides, the build from the parsed graph, the run, its metrics
  // collected and its row written) against Diagram::run of the same graph built once. A study
  // also makes its files once (runs.csv, summary.csv, study.json, each written as .partial and
  // renamed): spread over 64 runs that is the per-run overhead alone; a study of one run shows
  // what the files cost.
  register_benchmark("study/paper run, prebuilt diagram", [](benchmark::State& state) {
    const study::StudySpec s = study::load_study(write_study("prebuilt", t_end(), 1), registry());
    auto d = Diagram::build(s.run_graph(), registry(), {.output_dir = scratch_dir()});
    run_loop(state, *d);
  })->Unit(benchmark::kMillisecond);
  const std::size_t many = runs_of_many();
  const double steps = t_end() / 0.001;
  add_row({.name = "study/paper run, prebuilt diagram", .work = steps, .unit = "ns/step"});
  for (const std::size_t runs : {many, std::size_t{1}}) {
    const std::string name = "study/paper run, a run of a " + std::to_string(runs) + "-run study";
    register_benchmark(name, [runs](benchmark::State& state) {
      const std::string dir = "runs" + std::to_string(runs);
      const study::StudySpec s = study::load_study(write_study(dir, t_end(), runs), registry());
      for (auto _ : state) {
        const study::StudyResult r =
            study::run_study(s, registry(), {.jobs = 1, .out_dir = scratch_dir() / dir / "out"});
        if (r.failed) state.SkipWithError("the run failed");
      }
    })->Unit(benchmark::kMillisecond);
    const bool target = runs == many;
    add_row({.name = name,
             .baseline = "study/paper run, prebuilt diagram",
             .work = static_cast<double>(runs) * steps,
             .unit = "ns/step",
             .target = target ? "ratio <= 1.05" : "",
             .met = target ? std::function<bool(double, double)>(
                                 [](double, double ratio) { return ratio <= 1.05; })
                           : nullptr});
  }
}

/// The rows of a study on 1 thread and on 2 (wall clock), the second with its target: at least
/// 1.8x the runs/s on this 2-core machine.
void add_thread_rows(const std::string& one, const std::string& two) {
  add_row({.name = one, .clock = Clock::kWall, .figure = Figure::kMs, .unit = "ms"});
  add_row({.name = two,
           .baseline = one,
           .clock = Clock::kWall,
           .figure = Figure::kMs,
           .unit = "ms",
           .target = "ratio <= 0.556 (>= 1.8x the runs/s)",
           .met = [](double, double ratio) { return ratio <= 1 / 1.8; }});
}

void many_runs() {
  // Shorter runs, so that 64 of them take a fraction of a second; wall clock, since the point is
  // how long the study takes.
  const double end = options().smoke ? 0.6 : 5;
  const std::size_t n = runs_of_many();
  for (const std::size_t jobs : {1, 2}) {
    const std::string name = "study/" + std::to_string(n) + " paper runs, " + std::to_string(jobs) +
                             (jobs == 1 ? " thread" : " threads");
    benchmark::RegisterBenchmark(
        name.c_str(),
        [=](benchmark::State& state) {
          const study::StudySpec s =
              study::load_study(write_study("many" + std::to_string(jobs), end, n), registry());
          for (auto _ : state)
            study::run_study(
                s, registry(),
                {.jobs = jobs, .out_dir = scratch_dir() / ("many" + std::to_string(jobs)) / "out"});
        })
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  const std::string processes = "study/" + std::to_string(n) + " blockflow run processes";
  benchmark::RegisterBenchmark(processes.c_str(),
                               [=](benchmark::State& state) {
                                 // The shell loop a study replaces: one process per run, each
                                 // loading the plugins, parsing the graph and writing its
                                 // metrics.json; the graph's csv_sink is left out as in the study.
                                 const study::StudySpec s = study::load_study(
                                     write_study("processes", end, 1), registry());
                                 const GraphSpec g = s.run_graph();
                                 const fs::path file = scratch_dir() / "processes" / "graph.json";
                                 std::ofstream(file) << g.doc.dump();
                                 for (auto _ : state)
                                   for (std::size_t i = 0; i < n; ++i)
                                     run_child({BLOCKFLOW_EXE, "run", file.string(), "-q", "--out",
                                                (scratch_dir() / "processes" / "out").string()});
                               })
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  const std::string one = "study/" + std::to_string(n) + " paper runs, 1 thread";
  const std::string two = "study/" + std::to_string(n) + " paper runs, 2 threads";
  add_thread_rows(one, two);
  add_row({.name = processes, .clock = Clock::kWall, .figure = Figure::kMs, .unit = "ms"});
  add_row({.name = two,
           .label = "study/" + std::to_string(n) + " paper runs, 2 threads, against processes",
           .baseline = processes,
           .clock = Clock::kWall,
           .figure = Figure::kMs,
           .unit = "ms",
           .target = "ratio <= 0.333 (>= 3x faster)",
           .met = [](double, double ratio) { return ratio <= 1 / 3.0; }});
}

void tuning() {
  // A tuning study of one point: Brent's method over R on the mean of 8 noise seeds of the noise
  // graph. Its search is a single task; the replicates of each value it tries run on the other
  // threads, so 2 threads must still take about half the time of 1.
  const double end = options().smoke ? 0.6 : 10;
  const std::size_t replicates = options().smoke ? 2 : 8;
  for (const std::size_t jobs : {1, 2}) {
    const std::string name = "study/tuning one point, " + std::to_string(replicates) +
                             " replicates a value, " + std::to_string(jobs) +
                             (jobs == 1 ? " thread" : " threads");
    benchmark::RegisterBenchmark(
        name.c_str(),
        [=](benchmark::State& state) {
          const fs::path dir = scratch_dir() / ("tuning" + std::to_string(jobs));
          fs::create_directories(dir);
          const json doc = {
              {"format", study::kStudyFormat},
              {"graph",
               (fs::path(BLOCKFLOW_SOURCE_DIR) / "graphs/paper/two_step_noise_fig7-10.json")
                   .string()},
              {"set",
               {{"simulation.dt", 0.001}, {"simulation.t_end", end}, {"metrics.t_from", end / 2}}},
              {"grid", {{"noise.sigma", {0.001}}}},
              {"minimize",
               {{"metric", "metrics.diff.stage2[1].rmse"},
                {"over", {{"diff.R", {3, 300}}}},
                {"scale", "log"},
                {"tol", 0.05}}},
              {"replicates", replicates},
              {"seeds", {"noise.seed"}}};
          std::ofstream(dir / "study.json") << doc.dump();
          const study::StudySpec s = study::load_study(dir / "study.json", registry());
          for (auto _ : state)
            if (study::run_study(s, registry(), {.jobs = jobs, .out_dir = dir / "out"}).failed)
              state.SkipWithError("a run failed");
        })
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  const std::string one =
      "study/tuning one point, " + std::to_string(replicates) + " replicates a value, 1 thread";
  const std::string two =
      "study/tuning one point, " + std::to_string(replicates) + " replicates a value, 2 threads";
  add_thread_rows(one, two);
}

void memory() {
  // `blockflow study` of many short runs (0.2 s of the paper graph, 200 steps) in a child
  // process: its peak RSS must not grow with the number of runs, since the runs' rows go to
  // runs.csv in run order as they are done and only per-point statistics are held.
  const std::size_t few = options().smoke ? 20 : 1000;
  for (const std::size_t runs : {few, 10 * few}) {
    const std::string name = "study/blockflow study of " + std::to_string(runs) + " runs";
    benchmark::RegisterBenchmark(
        name.c_str(),
        [=](benchmark::State& state) {
          const fs::path file = write_study("memory" + std::to_string(runs), 0.2, runs);
          double rss = 0;
          for (auto _ : state) {
            try {
              rss = run_child({BLOCKFLOW_EXE, "study", file.string(), "-q", "--jobs", "2", "--out",
                               (file.parent_path() / "out").string()},
                              /*peak_rss=*/true);
            } catch (const std::exception& e) {
              state.SkipWithError(e.what());
              return;
            }
          }
          state.counters["peak_rss_mib"] = rss;
        })
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime()
        ->Iterations(1);
    const bool more = runs != few;
    add_row(
        {.name = name + "/iterations:1",
         .baseline =
             more ? "study/blockflow study of " + std::to_string(few) + " runs/iterations:1" : "",
         .figure = Figure::kCounter,
         .counter = "peak_rss_mib",
         .unit = "MiB peak RSS",
         .target = more ? "ratio <= 1.05 (no growth)" : "",
         .met = more ? std::function<bool(double, double)>(
                           [](double, double ratio) { return ratio <= 1.05; })
                     : nullptr});
  }
}

}  // namespace

void register_study_benchmarks() {
  run_overhead();
  many_runs();
  tuning();
  memory();
}

}  // namespace blockflow::bench
