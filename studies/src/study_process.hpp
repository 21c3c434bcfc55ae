// One process's part of a study: its tasks (a run of a grid study, a point of a tuning study)
// taken by a pool of threads. Alone, or as rank 0 of a distribution, it hands out the tasks
// (LocalTasks) and records every result: runs.csv.partial, the progress, runs.csv and
// summary.csv in run order (OrderedResults). As another rank it takes its tasks from rank 0
// (RankTasks) and sends each result there as it finishes.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <exception>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "blockflow/study.hpp"
#include "ordered_results.hpp"
#include "replicate_pool.hpp"
#include "resume.hpp"
#include "row_schema.hpp"
#include "run_index.hpp"
#include "run_maker.hpp"
#include "study_files.hpp"
#include "task_source.hpp"

namespace blockflow::study {

class StudyProcess {
 public:
  StudyProcess(const StudySpec& study, const Registry& registry, const StudyOptions& options);

  /// Runs this process's part of the study; `identity` (on rank 0, or alone) is what
  /// runs.csv.partial's record holds. @throws RunError when the threads cannot start or a file
  /// cannot be written; GraphError for a runs.csv.partial that --resume cannot read.
  StudyResult run(std::chrono::steady_clock::time_point t0, const json& identity);

  /// study.json's seconds of each run, and its failed runs, in run order.
  const std::vector<double>& run_seconds() const { return results_.run_seconds(); }
  const json& failures() const { return results_.failures(); }
  /// The threads it ran on.
  std::size_t jobs() const { return jobs_; }

 private:
  /// A thread of the pool waits here until the files are open; false when the study ended
  /// before it began.
  bool wait_to_go();
  /// A thread of the pool: tasks until none is left, helping with the searches' batches first.
  void work();
  /// Task `task`: a grid study's run, or a tuning study's point.
  void do_task(std::size_t task);
  /// A tuning study's point: the search over the key, each value tried being the mean of the
  /// metric over a batch of replicates (ReplicatePool).
  void search_point(std::size_t point);
  /// Makes the run of `plan` (or keeps its row of an earlier study) and records it; false when
  /// the study stopped.
  bool make_or_keep(const Plan& plan, RunResult& r);
  /// Records a result: rank 0 logs it, counts it and reports progress; another rank sends it to
  /// rank 0. False when the study is to stop.
  bool record(RunResult r, bool reused, int rank = 0);
  /// Records what a point's search found.
  void record_minimum(const MinimizeResult& m);
  /// Rank 0's answer to a message of another rank, and whether to go on serving.
  std::pair<std::string, bool> answer(int from, const std::string& message);
  /// Under the lock: a failure that stops the study (the first one is what run() throws).
  void fail(std::exception_ptr e);

  const StudySpec& study_;
  const StudyOptions& options_;
  const RunIndex index_;
  const RunMaker maker_;
  const RowSchema rows_;
  const bool worker_;  // a rank of a distribution other than 0
  std::chrono::steady_clock::time_point t0_;
  std::size_t jobs_ = 1;
  std::atomic<bool> stopped_{false};
  EarlierRows earlier_;  // --resume's rows (thread-safe)
  ReplicatePool replicates_;
  std::optional<LocalTasks> local_;  // alone or rank 0
  std::optional<RankTasks> remote_;  // the other ranks
  TaskSource* tasks_ = nullptr;      // one of the two
  int finished_ = 0;                 // other ranks done (rank 0's serving thread only)
  std::mutex mutex_;                 // guards what follows
  bool go_ = false;                  // the files are open: the threads may start
  std::condition_variable go_cv_;    // ... it changed
  std::optional<RowLog> log_;        // runs.csv.partial (rank 0, or alone)
  OrderedResults results_;           // runs.csv and summary.csv (rank 0, or alone)
  Progress progress_;
  std::optional<RunResult> first_failure_;
  std::size_t resumed_ = 0;
  std::vector<std::size_t> runs_by_rank_;  // runs made (not kept from before) by each rank
  std::exception_ptr failure_;
};

}  // namespace blockflow::study
