// One process's part of a study (study_process.hpp).
#include "study_process.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <system_error>
#include <thread>

#include "rank_messages.hpp"
#include "tuning.hpp"

namespace blockflow::study {
namespace {

/// Metric m of the runs of `group` that completed with a finite value.
std::vector<double> completed_values(const std::vector<RunResult>& group, std::size_t m) {
  std::vector<double> v;
  for (const RunResult& r : group)
    if (r.status == "ok" && std::isfinite(r.metrics[m])) v.push_back(r.metrics[m]);
  return v;
}

}  // namespace

StudyProcess::StudyProcess(const StudySpec& s, const Registry& registry, const StudyOptions& o)
    : study_(s),
      options_(o),
      index_(s),
      maker_(s, registry, o),
      rows_(s),
      worker_(o.distribution && o.distribution->rank() != 0),
      replicates_([this](const Plan& plan, RunResult& r) { return make_or_keep(plan, r); },
                  stopped_),
      results_(s, rows_),
      progress_{.total = s.minimize ? index_.progress_total() : index_.runs()},
      runs_by_rank_(o.distribution ? static_cast<std::size_t>(o.distribution->ranks()) : 1) {}

StudyResult StudyProcess::run(std::chrono::steady_clock::time_point t0, const json& identity) {
  t0_ = t0;
  const std::size_t cores = options_.jobs ? options_.jobs : std::thread::hardware_concurrency();
  // A tuning point's replicates run on several threads: up to one thread a run.
  const std::size_t tasks = index_.tasks();
  jobs_ = std::max<std::size_t>(
      1, std::min<std::size_t>(cores, study_.minimize ? tasks * index_.replicates() : tasks));
  const std::size_t ranks =
      options_.distribution ? static_cast<std::size_t>(options_.distribution->ranks()) : 1;
  if (worker_) {
    tasks_ = &remote_.emplace(*options_.distribution, earlier_, stopped_);
  } else {
    tasks_ = &local_.emplace(tasks, 256 + 64 * jobs_ * ranks, stopped_, options_.stop);
  }
  std::vector<std::thread> threads;
  // Rank 0 of a distribution serves the other ranks from this thread; otherwise this thread
  // works too.
  const bool serving = options_.distribution && !worker_ && options_.distribution->ranks() > 1;
  // The threads wait until the files are open: a thread that cannot be started, or a file that
  // cannot be opened, ends the study before any run, and no file is left behind.
  auto stop_threads = [&] {
    {
      const std::lock_guard lock(mutex_);
      stopped_ = true;
      go_ = true;
    }
    go_cv_.notify_all();
    for (std::thread& t : threads)
      t.join();
  };
  try {
    for (std::size_t j = serving ? 0 : 1; j < jobs_; ++j)
      threads.emplace_back([this] {
        if (wait_to_go()) work();
      });
  } catch (const std::system_error& e) {
    const std::size_t started = threads.size() + (serving ? 0 : 1);
    stop_threads();
    throw RunError("cannot start the study's " + std::to_string(jobs_) + " threads (" +
                   std::to_string(started) + " could be): " + e.what() + "; ask for fewer with " +
                   std::string(kJobsOption));
  }
  try {
    if (!worker_) {
      // runs.csv.partial (new, or with --resume the earlier one), and runs.csv and summary.csv
      // as they grow.
      log_.emplace(open_runs_log(study_, options_, rows_.header(), identity, earlier_));
      results_.open(options_.out_dir);
    }
  } catch (...) {
    stop_threads();
    throw;
  }
  {
    const std::lock_guard lock(mutex_);
    go_ = true;
  }
  go_cv_.notify_all();
  if (serving) {
    options_.distribution->serve(
        [this](int from, const std::string& message) { return answer(from, message); });
  } else {
    work();
  }
  for (std::thread& t : threads)
    t.join();
  if (worker_) remote_->send_finished();
  if (failure_) std::rethrow_exception(failure_);

  StudyResult result;
  result.worker = worker_;
  result.done = progress_.done;
  result.failed = progress_.failed;
  result.first_failure = first_failure_;
  result.resumed = resumed_;
  result.runs_by_rank = runs_by_rank_;
  result.interrupted = results_.written() != tasks;
  if (worker_) return result;
  result.files = results_.finish(!result.interrupted);
  if (result.interrupted) return result;
  result.points = std::move(results_.points());
  result.minima = results_.minima();
  return result;
}

bool StudyProcess::wait_to_go() {
  std::unique_lock lock(mutex_);
  go_cv_.wait(lock, [&] { return go_; });
  return !stopped_;
}

void StudyProcess::work() {
  bool tasks_left = true;
  while (!stopped_) {
    if (replicates_.help_once()) continue;
    if (tasks_left) {
      if (study_.minimize) replicates_.begin_search();
      if (const std::optional<std::size_t> task = tasks_->next()) {
        do_task(*task);
        continue;
      }
      if (study_.minimize) replicates_.end_search();
      tasks_left = false;
    }
    if (!study_.minimize || !replicates_.wait_for_batch()) return;
  }
}

void StudyProcess::do_task(std::size_t task) {
  if (study_.minimize) return search_point(task);
  const RunIndex::Place at = index_.place(task);
  RunResult r;
  make_or_keep({.run = task, .point = at.point, .replicate = at.replicate}, r);
}

void StudyProcess::search_point(std::size_t point) {
  const Minimize& z = *study_.minimize;
  std::size_t evaluations = 0;
  bool complete = true;  // no run of the search was stopped
  // The metric's mean over the replicates at `value`: the largest double where no run
  // completed with a value, and without runs once the study stops.
  auto mean = [&](const json& value) {
    if (!complete) return std::numeric_limits<double>::max();
    const std::size_t e = evaluations++;  // < max_evaluations: the searches stop there
    std::vector<Plan> plans;
    for (std::size_t r = 0; r < index_.replicates(); ++r)
      plans.push_back({.run = index_.run({.point = point, .evaluation = e, .replicate = r}),
                       .point = point,
                       .replicate = r,
                       .over = value});
    const auto [results, ok] = replicates_.run_batch(std::move(plans));
    complete = ok;
    const std::vector<double> v = completed_values(results, z.metric_index);
    if (!complete || v.empty()) return std::numeric_limits<double>::max();
    return statistics(v).mean;
  };
  const Found found = z.integer ? integer_search(z, [&](std::int64_t n) { return mean(json(n)); })
                                : brent_search(z, [&](double x) { return mean(json(x)); });
  replicates_.end_search();
  if (!complete) return;
  // Reaching max_evaluations is a result, the best value found, marked not converged; where
  // no value tried had a completed run there is none.
  const bool none = found.minimum == std::numeric_limits<double>::max();
  record_minimum({.point = point,
                  .argmin = none ? kRunNaN : found.argmin,
                  .minimum = none ? kRunNaN : found.minimum,
                  .evaluations = evaluations,
                  .converged = found.converged});
}

bool StudyProcess::make_or_keep(const Plan& plan, RunResult& r) {
  std::optional<RunResult> kept = kept_result(earlier_.hand_out(plan.run), plan, rows_);
  const bool reused = kept.has_value();
  if (kept) r = std::move(*kept);
  if (!reused && (stopped_ || (options_.stop && options_.stop->load()) || !maker_.make(plan, r))) {
    stopped_ = true;
    if (local_) local_->wake();  // the threads that wait for room: nothing comes
    return false;
  }
  return record(r, reused);
}

bool StudyProcess::record(RunResult r, bool reused, int rank) {
  if (worker_) {
    const bool go = remote_->send_result(r, reused);
    const std::lock_guard lock(mutex_);
    ++progress_.done;
    progress_.failed += r.status != "ok";
    if (!go) stopped_ = true;
    return !stopped_;
  }
  const std::string row = reused ? std::string() : rows_.row(r);
  const std::lock_guard lock(mutex_);
  try {
    if (!reused) log_->append(row);  // a kept row is in the file already
  } catch (...) {
    fail(std::current_exception());
  }
  resumed_ += reused;
  if (!reused) ++runs_by_rank_[static_cast<std::size_t>(rank)];
  ++progress_.done;
  progress_.failed += r.status != "ok";
  progress_.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  if (r.status != "ok" && (!first_failure_ || r.run < first_failure_->run)) first_failure_ = r;
  results_.add(std::move(r));
  if (options_.progress) options_.progress(progress_);
  try {
    results_.write_done();
  } catch (...) {
    fail(std::current_exception());
  }
  local_->written_up_to(results_.written());
  if (options_.stop && options_.stop->load()) stopped_ = true;
  return !stopped_;
}

void StudyProcess::record_minimum(const MinimizeResult& m) {
  if (worker_) return remote_->send_minimum(m);
  const std::lock_guard lock(mutex_);
  results_.add_minimum(m);
  try {
    results_.write_done();
  } catch (...) {
    fail(std::current_exception());
  }
  local_->written_up_to(results_.written());
}

std::pair<std::string, bool> StudyProcess::answer(int from, const std::string& message) {
  const json m = json::parse(message);
  if (m.contains("want")) {
    bool retry = false;
    const std::optional<std::size_t> task = local_->next_for_rank(retry);
    if (retry) return {json{{"task", nullptr}, {"retry", true}}.dump(), true};
    json earlier = json::array();
    if (task) {  // the rows of its runs that --resume may keep go with it
      const auto [first, last] = index_.runs_of(*task);
      earlier = earlier_.hand_out(first, last);
    }
    return {json{{"task", task ? json(*task) : json(nullptr)}, {"earlier", earlier}}.dump(), true};
  }
  if (m.contains("result")) {
    const bool go = record(result_from_json(m.at("result")), m.at("reused").get<bool>(), from);
    return {json{{"go", go}}.dump(), true};
  }
  if (m.contains("minimum")) {
    record_minimum(minimum_from_json(m.at("minimum")));
    return {"{}", true};
  }
  // "finished": that rank's threads are done.
  return {"{}", ++finished_ < options_.distribution->ranks() - 1};
}

void StudyProcess::fail(std::exception_ptr e) {
  if (!failure_) failure_ = std::move(e);
  stopped_ = true;
}

}  // namespace blockflow::study
