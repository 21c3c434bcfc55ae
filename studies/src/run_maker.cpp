// One run of a study from its plan (run_maker.hpp).
#include "run_maker.hpp"

#include <chrono>
#include <filesystem>
#include <string_view>

namespace blockflow::study {
namespace {

namespace fs = std::filesystem;

/// The keys a run sets, in the order it sets them (RunMaker::keys_).
std::vector<std::string> run_keys(const StudySpec& s) {
  std::vector<std::string> keys = s.varied_keys();
  if (s.minimize) keys.push_back(s.minimize->key);
  keys.insert(keys.end(), s.seeds.begin(), s.seeds.end());
  return keys;
}

}  // namespace

RunMaker::RunMaker(const StudySpec& s, const Registry& registry, const StudyOptions& o)
    : study_(s),
      registry_(registry),
      options_(o),
      index_(s),
      graph_(s.run_graph()),
      keys_(graph_, run_keys(s), registry) {
  for (std::size_t m = 0; m < s.metric_columns.size(); ++m)
    metric_index_.emplace(s.metric_columns[m], m);
}

bool RunMaker::make(const Plan& plan, RunResult& r) const {
  const auto t0 = std::chrono::steady_clock::now();
  r = RunResult{.run = plan.run,
                .point = plan.point,
                .replicate = plan.replicate,
                .over = plan.over,
                .metrics = std::vector<double>(study_.metric_columns.size(), kRunNaN)};
  try {
    GraphSpec g = graph_;
    std::size_t k = 0;
    for (const auto& [key, value] : study_.point(plan.point))
      keys_.set(g, k++, value);
    if (study_.minimize) keys_.set(g, k++, plan.over);
    const std::size_t seed_run = index_.seed_run(plan.point, plan.replicate);
    for (std::size_t seed = 0; seed < study_.seeds.size(); ++seed)
      keys_.set(g, k++, json(study_.run_seed(seed_run, seed)));
    BuildOptions build{.output_dir = options_.out_dir,
                       .max_buffer_bytes = options_.max_buffer_bytes,
                       .allow_outside_paths = options_.allow_outside_paths};
    if (study_.keep_outputs) {
      build.output_dir = options_.out_dir / "runs" / std::to_string(plan.run);
      fs::create_directories(build.output_dir);
      // The sinks' paths are checked inside their folder; the folder itself must be where it
      // is spelled (check_outputs saw runs/ itself).
      if (fs::is_symlink(build.output_dir))
        throw RunError("'" + build.output_dir.string() +
                       "' is a symbolic link: the run's files would go elsewhere");
    }
    const auto d = Diagram::build(g, registry_, build);
    const RunSummary summary = d->run({.stop = options_.stop});
    if (summary.status == RunStatus::kInterrupted) return false;
    r.status = "ok";
    r.steps = summary.steps;
    r.rejected = summary.accuracy.rejected;
    r.evaluations = summary.accuracy.evaluations;
    r.error_estimate = summary.accuracy.error_estimate;
    for (const auto& [id, report] : summary.reports)
      for_each_metric(id, report, [&](const std::string& column, const json& v) {
        if (const auto at = metric_index_.find(column); at != metric_index_.end() && v.is_number())
          r.metrics[at->second] = v.get<double>();
      });
  } catch (const RunError& e) {
    if (options_.stop && options_.stop->load()) return false;
    r.status = std::string_view(e.what()).starts_with("diverged") ? "diverged" : "failed";
    r.error = e.what();
  } catch (const std::exception& e) {  // a combination of values the graph refuses
    r.status = "failed";
    r.error = e.what();
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return true;
}

}  // namespace blockflow::study
