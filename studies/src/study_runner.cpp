// Running a study: a pool of threads takes runs by index, each builds its own Diagram from the
// graph parsed once, and the results go to runs.csv, summary.csv and study.json.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <system_error>
#include <thread>
#include <unordered_map>

#include <boost/math/tools/minima.hpp>

#include "blockflow/file_descriptor.hpp"
#include "blockflow/study.hpp"
#include "csv.hpp"
#include "rank_messages.hpp"
#include "resume.hpp"
#include "row_schema.hpp"
#include "run_index.hpp"
#include "run_maker.hpp"
#include "study_files.hpp"
#include "study_report.hpp"
#include "tuning.hpp"

namespace blockflow::study {
namespace {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// Adds replicate `r` to `p`, the summary of its point (with minimize, of one value tried at a
/// point) as it grows: its moments per metric, over the runs that completed with a finite value.
void add_replicate(PointSummary& p, std::vector<Moments>& moments, const RunResult& r,
                   std::size_t metrics) {
  if (moments.empty()) {
    p = PointSummary{.point = r.point, .over = r.over};
    moments.assign(metrics, Moments{});
  }
  if (r.status != "ok") return;
  ++p.n;
  for (std::size_t m = 0; m < moments.size(); ++m)
    if (std::isfinite(r.metrics[m])) moments[m].add(r.metrics[m]);
}

/// Metric m of the runs of `group` that completed with a finite value.
std::vector<double> completed_values(const std::vector<RunResult>& group, std::size_t m) {
  std::vector<double> v;
  for (const RunResult& r : group)
    if (r.status == "ok" && std::isfinite(r.metrics[m])) v.push_back(r.metrics[m]);
  return v;
}

/// One execution of a study, in this process: the tasks (a run of a grid study, a point of a
/// tuning study) taken by a pool of threads. Alone, or as rank 0 of a distribution, it hands
/// out the tasks and records every result (runs.csv.partial, the progress); as another rank it
/// takes its tasks from rank 0 and sends each result there as it finishes.
class Execution {
 public:
  Execution(const StudySpec& s, const Registry& registry, const StudyOptions& o)
      : s_(s),
        o_(o),
        index_(s),
        maker_(s, registry, o),
        rows_(s),
        reps_(index_.replicates()),
        tasks_(index_.tasks()),
        worker_(o.distribution && o.distribution->rank() != 0),
        minima_(s.minimize ? s.points() : 0),
        progress_{.total = s.minimize ? index_.progress_total() : index_.runs()},
        runs_by_rank_(o.distribution ? static_cast<std::size_t>(o.distribution->ranks()) : 1) {}

  /// Runs the study; `identity` (on rank 0, or alone) is what runs.csv.partial's record holds.
  StudyResult run(std::chrono::steady_clock::time_point t0, const json& identity) {
    t0_ = t0;
    const std::size_t cores = o_.jobs ? o_.jobs : std::thread::hardware_concurrency();
    // A tuning point's replicates run on several threads: up to one thread a run.
    jobs_ = std::max<std::size_t>(
        1, std::min<std::size_t>(cores, s_.minimize ? tasks_ * reps_ : tasks_));
    const std::size_t ranks =
        o_.distribution ? static_cast<std::size_t>(o_.distribution->ranks()) : 1;
    window_ = 256 + 64 * jobs_ * ranks;
    std::vector<std::thread> threads;
    // Rank 0 of a distribution serves the other ranks from this thread; otherwise this thread
    // works too.
    const bool serving = o_.distribution && !worker_ && o_.distribution->ranks() > 1;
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
                     std::to_string(started) + " could be): " + e.what() +
                     "; ask for fewer with --jobs");
    }
    try {
      if (!worker_) open_files(identity);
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
      o_.distribution->serve(
          [this](int from, const std::string& message) { return answer(from, message); });
    } else {
      work();
    }
    for (std::thread& t : threads)
      t.join();
    if (worker_) o_.distribution->ask(json{{"finished", true}}.dump());
    if (failure_) std::rethrow_exception(failure_);

    StudyResult result;
    result.worker = worker_;
    result.done = progress_.done;
    result.failed = progress_.failed;
    result.first_failure = first_failure_;
    result.resumed = resumed_;
    result.runs_by_rank = runs_by_rank_;
    result.interrupted = next_flush_ != tasks_;
    if (worker_) return result;
    if (!result.interrupted) {
      sorted_->close();
      summary_->close();
    }
    sorted_.reset();
    summary_.reset();
    if (result.interrupted) {  // runs.csv.partial keeps every finished run; these go
      fs::remove(o_.out_dir / "runs.csv.sorted.partial");
      fs::remove(o_.out_dir / "summary.csv.partial");
      return result;
    }
    result.points = std::move(points_);
    for (const auto& m : minima_)
      result.minima.push_back(*m);
    // runs.csv goes beside the log of the runs as they finished, which stays until study.json
    // is written too (run_study).
    fs::rename(o_.out_dir / "runs.csv.sorted.partial", o_.out_dir / "runs.csv");
    fs::rename(o_.out_dir / "summary.csv.partial", o_.out_dir / "summary.csv");
    result.files = {o_.out_dir / "runs.csv", o_.out_dir / "summary.csv"};
    return result;
  }

  /// study.json's seconds of each run, and its failed runs, in run order.
  const std::vector<double>& run_seconds() const { return seconds_; }
  const json& failures() const { return failures_; }

  std::size_t jobs() const { return jobs_; }

 private:
  /// runs.csv.partial (new, or with --resume the earlier one), and runs.csv and summary.csv as
  /// they grow.
  void open_files(const json& identity) {
    const std::string header = rows_.header();
    log_.emplace(open_runs_log(s_, o_, header, identity, earlier_));
    // runs.csv and summary.csv grow in run order as the runs before each are done, so that
    // what is held in memory does not grow with the number of runs.
    sorted_.emplace(o_.out_dir / "runs.csv.sorted.partial", header, true);
    summary_.emplace(o_.out_dir / "summary.csv.partial", rows_.summary_header(), true);
  }

  /// A thread of the pool waits here until the files are open; false when the study ended
  /// before it began.
  bool wait_to_go() {
    std::unique_lock lock(mutex_);
    go_cv_.wait(lock, [&] { return go_; });
    return !stopped_;
  }

  /// The next task, or nullopt when there is none left or the study stops.
  std::optional<std::size_t> take() {
    if (worker_) {
      // Counted as a search before it is one, so that no thread of this rank takes the lack of
      // searches for the end while this one is asking.
      if (s_.minimize) {
        const std::lock_guard lock(mutex_);
        ++searches_;
      }
      json reply;
      for (;;) {  // rank 0's window of unflushed tasks may be full: ask again shortly
        reply = json::parse(o_.distribution->ask(json{{"want", true}}.dump()));
        if (!reply.value("retry", false) || stopped_) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
      const std::lock_guard lock(mutex_);
      if (reply.at("task").is_null()) {
        searches_ -= s_.minimize.has_value();
        batch_work_.notify_all();
        return std::nullopt;
      }
      for (const json& line : reply.at("earlier"))
        earlier_.add(line.get<std::string>());
      return reply.at("task").get<std::size_t>();
    }
    // Memory stays flat: no task is handed out further than window_ ahead of the first one not
    // flushed (a thread descheduled in the middle of a run would otherwise let the others pile
    // up results behind it).
    std::unique_lock lock(mutex_);
    while (!(stopped_ || next_ < next_flush_ + window_ || next_ >= tasks_ ||
             (o_.stop && o_.stop->load())))
      room_.wait_for(lock, std::chrono::milliseconds(50));  // a signal's stop is polled too
    if (stopped_ || (o_.stop && o_.stop->load())) return std::nullopt;
    if (next_ >= tasks_) return std::nullopt;
    searches_ += s_.minimize.has_value();
    return next_++;
  }

  /// take() for another rank, from rank 0's serving thread, which must not wait: nullopt and
  /// `retry` when the window is full.
  std::optional<std::size_t> take_for_rank(bool& retry) {
    const std::lock_guard lock(mutex_);
    retry = false;
    if (stopped_ || (o_.stop && o_.stop->load()) || next_ >= tasks_) return std::nullopt;
    if (next_ >= next_flush_ + window_) {
      retry = true;
      return std::nullopt;
    }
    return next_++;
  }

  /// The runs of task i: [first, last) of run indices.
  std::pair<std::size_t, std::size_t> runs_of(std::size_t task) const {
    return index_.runs_of(task);
  }

  /// Rank 0's answer to a message of another rank.
  std::pair<std::string, bool> answer(int from, const std::string& message) {
    const json m = json::parse(message);
    if (m.contains("want")) {
      bool retry = false;
      const std::optional<std::size_t> task = take_for_rank(retry);
      if (retry) return {json{{"task", nullptr}, {"retry", true}}.dump(), true};
      json earlier = json::array();
      if (task) {  // the rows of its runs that --resume may keep go with it
        const auto [first, last] = runs_of(*task);
        const std::lock_guard lock(mutex_);
        earlier = earlier_.hand_out(first, last);
      }
      return {json{{"task", task ? json(*task) : json(nullptr)}, {"earlier", earlier}}.dump(),
              true};
    }
    if (m.contains("result")) {
      const bool go = record(result_from_json(m.at("result")), m.at("reused").get<bool>(), from);
      return {json{{"go", go}}.dump(), true};
    }
    if (m.contains("minimum")) {
      const json& z = m.at("minimum");
      minimum({.point = z.at("point"),
               .argmin = z.at("argmin").is_number() ? z.at("argmin").get<double>() : kNaN,
               .minimum = z.at("minimum").is_number() ? z.at("minimum").get<double>() : kNaN,
               .evaluations = z.at("evaluations"),
               .converged = z.at("converged")});
      return {"{}", true};
    }
    // "finished": that rank's threads are done.
    return {"{}", ++finished_ < o_.distribution->ranks() - 1};
  }

  /// Records a result: rank 0 logs it, counts it and reports progress; another rank sends it to
  /// rank 0. False when the study is to stop.
  bool record(RunResult r, bool reused, int rank = 0) {
    if (worker_) {
      const json reply = json::parse(
          o_.distribution->ask(json{{"result", result_json(r)}, {"reused", reused}}.dump()));
      const std::lock_guard lock(mutex_);
      ++progress_.done;
      progress_.failed += r.status != "ok";
      if (!reply.at("go").get<bool>()) stopped_ = true;
      return !stopped_;
    }
    const std::string row = reused ? std::string() : rows_.row(r);
    const std::lock_guard lock(mutex_);
    try {
      if (!reused) log_->append(row);  // a kept row is in the file already
    } catch (...) {
      if (!failure_) failure_ = std::current_exception();
      stopped_ = true;
    }
    resumed_ += reused;
    if (!reused) ++runs_by_rank_[static_cast<std::size_t>(rank)];
    ++progress_.done;
    progress_.failed += r.status != "ok";
    progress_.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
    if (r.status != "ok" && (!first_failure_ || r.run < first_failure_->run)) first_failure_ = r;
    pending_[task_of(r.run)].push_back(std::move(r));
    if (o_.progress) o_.progress(progress_);
    flush();
    if (o_.stop && o_.stop->load()) stopped_ = true;
    return !stopped_;
  }

  void minimum(const MinimizeResult& m) {
    if (worker_)
      o_.distribution->ask(json{{"minimum",
                                 {{"point", m.point},
                                  {"argmin", m.argmin},
                                  {"minimum", m.minimum},
                                  {"evaluations", m.evaluations},
                                  {"converged", m.converged}}}}
                               .dump());
    const std::lock_guard lock(mutex_);
    minima_[m.point] = m;
    if (!worker_) flush();
  }

  std::size_t task_of(std::size_t run) const { return index_.task_of(run); }

  /// Writes the rows of the tasks that are done, in order, up to the first that is not (under
  /// the lock, on rank 0): their runs in runs.csv, a row in summary.csv for each group of
  /// replicates. Only the tasks finished out of order wait here, a few per thread.
  void flush() {
    try {
      while (!pending_.empty() && pending_.begin()->first == next_flush_ &&
             (!s_.minimize || minima_[next_flush_])) {
        std::vector<RunResult> runs = std::move(pending_.begin()->second);
        pending_.erase(pending_.begin());
        std::sort(runs.begin(), runs.end(),
                  [](const RunResult& a, const RunResult& b) { return a.run < b.run; });
        for (RunResult& r : runs) {
          sorted_->append(rows_.row(r));
          seconds_.push_back(r.seconds);
          if (r.status != "ok")
            failures_.push_back({{"run", r.run}, {"status", r.status}, {"error", r.error}});
          add_replicate(point_, moments_, r, s_.metric_columns.size());
          if (++in_point_ == reps_) {  // a point's replicates (or a value tried) complete
            for (const Moments& m : moments_)
              point_.metrics.push_back(m.statistics());
            summary_->append(rows_.summary_row(point_));
            points_.push_back(std::move(point_));
            moments_.clear();
            in_point_ = 0;
          }
        }
        ++next_flush_;
      }
    } catch (...) {
      if (!failure_) failure_ = std::current_exception();
      stopped_ = true;
    }
    room_.notify_all();
  }

  /// Runs `plan` (or takes its row of an earlier study) and records it; false when stopped.
  bool one(const Plan& plan, RunResult& r) {
    std::vector<std::string> rows;
    {
      const std::lock_guard lock(mutex_);
      rows = earlier_.hand_out(plan.run);
    }
    std::optional<RunResult> kept = kept_result(rows, plan, rows_);
    const bool reused = kept.has_value();
    if (kept) r = std::move(*kept);
    if (!reused && (stopped_ || (o_.stop && o_.stop->load()) || !maker_.make(plan, r))) {
      const std::lock_guard lock(mutex_);
      stopped_ = true;
      room_.notify_all();  // the threads that wait for room: nothing comes
      return false;
    }
    return record(r, reused);
  }

  /// The replicates of one value that a tuning point's search tries: run by the search's thread
  /// and by every thread that has no task of its own, so that a study of fewer points than
  /// threads still takes every core.
  struct Batch {
    std::vector<Plan> plans;
    std::vector<RunResult> results;
    std::size_t next = 0, finished = 0;  // handed out, done (under mutex_)
    bool complete = true;                // no run of it was stopped
  };

  /// Runs run `i` of batch `b`, which the caller took under the lock.
  void run_of_batch(Batch& b, std::size_t i) {
    const bool ok = one(b.plans[i], b.results[i]);
    const std::lock_guard lock(mutex_);
    b.complete = b.complete && ok;
    if (++b.finished == b.plans.size()) batch_done_.notify_all();
  }

  /// Under the lock: the next run of `b` to hand out; the batch leaves batches_ with its last.
  std::size_t claim(Batch& b) {
    const std::size_t i = b.next++;
    if (b.next == b.plans.size()) std::erase(batches_, &b);
    return i;
  }

  /// Takes the next run of some batch and runs it; false when there is none to take.
  bool help() {
    std::unique_lock lock(mutex_);
    if (batches_.empty()) return false;
    Batch& b = *batches_.front();
    const std::size_t i = claim(b);
    lock.unlock();
    run_of_batch(b, i);
    return true;
  }

  /// Runs batch `b`, with whichever threads are free, and waits until every run of it is done.
  void run_batch(Batch& b) {
    {
      const std::lock_guard lock(mutex_);
      batches_.push_back(&b);
    }
    batch_work_.notify_all();
    std::unique_lock lock(mutex_);
    while (b.next < b.plans.size()) {
      const std::size_t i = claim(b);
      lock.unlock();
      run_of_batch(b, i);
      lock.lock();
    }
    batch_done_.wait(lock, [&] { return b.finished == b.plans.size(); });
  }

  /// A thread without a task of its own: waits for a batch to help with; false once no search
  /// is under way (nothing more will come) or the study stops.
  bool wait_for_batch() {
    std::unique_lock lock(mutex_);
    batch_work_.wait_for(lock, std::chrono::milliseconds(50),
                         [&] { return !batches_.empty() || searches_ == 0 || stopped_; });
    return !stopped_ && (!batches_.empty() || searches_ > 0);
  }

  /// A thread of the pool: tasks until none is left, helping with the searches' batches
  /// first. A grid study's task is one run; a tuning study's is a point: Brent's method over
  /// the key, each value tried being the mean of the metric over the replicates.
  void work() {
    bool tasks_left = true;
    while (!stopped_) {
      if (help()) continue;
      if (tasks_left) {
        if (const std::optional<std::size_t> task = take()) {
          perform(*task);
          continue;
        }
        tasks_left = false;
      }
      if (!s_.minimize || !wait_for_batch()) return;
    }
  }

  void perform(std::size_t i) {
    if (!s_.minimize) {
      RunResult r;
      const RunIndex::Place at = index_.place(i);
      one({.run = i, .point = at.point, .replicate = at.replicate}, r);
      return;
    }
    const Minimize& z = *s_.minimize;
    std::size_t evaluations = 0;
    bool complete = true;  // no run of the search was stopped
    // The metric's mean over the replicates at `value`: the largest double where no run
    // completed with a value, and without runs once the study stops.
    auto mean = [&](const json& value) {
      if (!complete) return std::numeric_limits<double>::max();
      const std::size_t e = evaluations++;  // < max_evaluations: the searches stop there
      Batch batch{.results = std::vector<RunResult>(reps_)};
      for (std::size_t r = 0; r < reps_; ++r)
        batch.plans.push_back({.run = index_.run({.point = i, .evaluation = e, .replicate = r}),
                               .point = i,
                               .replicate = r,
                               .over = value});
      run_batch(batch);
      complete = batch.complete;
      const std::vector<double> v = completed_values(batch.results, z.metric_index);
      if (!complete || v.empty()) return std::numeric_limits<double>::max();
      return statistics(v).mean;
    };
    const Found found = z.integer ? integer_search(z, [&](std::int64_t n) { return mean(json(n)); })
                                  : brent_search(z, [&](double x) { return mean(json(x)); });
    {
      const std::lock_guard lock(mutex_);
      --searches_;
    }
    batch_work_.notify_all();  // the threads that wait for batches: maybe none will come
    if (!complete) return;
    // Reaching max_evaluations is a result, the best value found, marked not converged; where
    // no value tried had a completed run there is none.
    const bool none = found.minimum == std::numeric_limits<double>::max();
    minimum({.point = i,
             .argmin = none ? kNaN : found.argmin,
             .minimum = none ? kNaN : found.minimum,
             .evaluations = evaluations,
             .converged = found.converged});
  }

  const StudySpec& s_;
  const StudyOptions& o_;
  const RunIndex index_;
  const RunMaker maker_;
  const RowSchema rows_;
  const std::size_t reps_, tasks_;
  const bool worker_;
  std::chrono::steady_clock::time_point t0_;
  std::size_t jobs_ = 1;
  std::optional<RowLog> log_;     // rank 0 (or alone) only
  std::size_t next_ = 0;          // the next task to hand out (under the lock)
  std::size_t window_ = 0;        // how far ahead of next_flush_ tasks are handed out
  std::condition_variable room_;  // the window has room again, or the study stops
  std::atomic<bool> stopped_{false};
  bool go_ = false;                // the files are open: the threads may start (under the lock)
  std::condition_variable go_cv_;  // ... it changed
  int finished_ = 0;               // other ranks done (rank 0)
  std::mutex mutex_;               // guards what follows
  EarlierRows earlier_;
  std::deque<Batch*> batches_;  // the searches' batches with runs not yet handed out
  std::size_t searches_ = 0;    // tuning points taken and not yet searched
  std::condition_variable batch_done_, batch_work_;
  std::optional<RowLog> sorted_, summary_;  // runs.csv and summary.csv as they grow (rank 0)
  std::map<std::size_t, std::vector<RunResult>> pending_;  // the runs of tasks not flushed, by task
  std::size_t next_flush_ = 0;                             // the first task not flushed
  PointSummary point_;                // the point being flushed, its replicates so far
  std::vector<Moments> moments_;      // ... their moments, per metric
  std::size_t in_point_ = 0;          // ... how many
  std::vector<PointSummary> points_;  // summary.csv's rows
  std::vector<double> seconds_;       // each flushed run's seconds
  json failures_ = json::array();     // the flushed runs that failed
  std::optional<RunResult> first_failure_;
  std::vector<std::optional<MinimizeResult>> minima_;
  Progress progress_;
  std::size_t resumed_ = 0;
  std::vector<std::size_t> runs_by_rank_;  // runs made (not kept from before) by each rank
  std::exception_ptr failure_;
};

}  // namespace

StudyResult run_study(const StudySpec& s, const Registry& registry, const StudyOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  const bool worker = o.distribution && o.distribution->rank() != 0;
  json identity;
  if (!worker) {
    fs::create_directories(o.out_dir);
    identity = study_identity(s, registry);
    // No runs.csv.partial beside a runs.csv: the study completed, and is not made again.
    if (o.resume)
      if (std::optional<StudyResult> done = completed_before(s, o, identity)) {
        if (o.distribution && o.distribution->ranks() > 1) {  // the other ranks ask for work
          int finished = 0;
          o.distribution->serve([&](int, const std::string& message) {
            if (json::parse(message).contains("want"))
              return std::pair{json{{"task", nullptr}, {"earlier", json::array()}}.dump(), true};
            return std::pair{std::string("{}"), ++finished < o.distribution->ranks() - 1};
          });
        }
        return *done;
      }
  }
  Execution execution(s, registry, o);
  StudyResult result = execution.run(t0, identity);
  const std::size_t jobs = execution.jobs();
  if (worker) return result;  // rank 0 writes the files
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (result.interrupted) return result;  // runs.csv.partial keeps every finished run

  const json minimize =
      s.minimize ? write_minimize(s, result.minima, o.out_dir, result.files) : json(nullptr);
  result.files.push_back(write_report(s, o, result, identity, minimize, execution.failures(),
                                      execution.run_seconds(), jobs));
  // Every file is in place: only now do the finished runs' log and its record go.
  fs::remove(o.out_dir / kPartial);
  fs::remove(o.out_dir / kPartialRecord);
  return result;
}

}  // namespace blockflow::study
