// The results of a study in run order, whatever order its runs finish in: runs.csv and
// summary.csv grow as the tasks before each are done, so that only the tasks finished out of
// order wait in memory (a few per thread), and the statistics of each point are made as its
// replicates are written.
#pragma once

#include <cstddef>
#include <filesystem>
#include <map>
#include <optional>
#include <vector>

#include "blockflow/output_file.hpp"
#include "blockflow/study.hpp"
#include "row_schema.hpp"
#include "run_index.hpp"
#include "study_files.hpp"

namespace blockflow::study {

class OrderedResults {
 public:
  /// Not thread-safe: the caller holds its lock around every call.
  OrderedResults(const StudySpec& study, const RowSchema& rows);

  /// Opens runs.csv.sorted.partial and summary.csv.partial in `out_dir`. @throws RunError.
  void open(const std::filesystem::path& out_dir);
  /// A run of a task: written by write_done() once every run of its task, and of the tasks
  /// before it, is in (and with tuning, what the task's search found).
  void add(RunResult r);
  /// What the search of a tuning study's point found.
  void add_minimum(const MinimizeResult& m);
  /// Writes the tasks that are done, in order, up to the first that is not: their runs in
  /// runs.csv, a row in summary.csv for each group of replicates. @throws RunError.
  void write_done();

  /// The first task whose results are not written.
  std::size_t written() const { return next_; }
  /// Every task's results written: renames runs.csv and summary.csv into place.
  /// Otherwise (the study stopped) removes them. @throws RunError.
  std::vector<std::filesystem::path> finish(bool complete);

  /// summary.csv's rows, study.json's seconds of each run and its failed runs, in run order;
  /// what each search found.
  std::vector<PointSummary>& points() { return points_; }
  const std::vector<double>& run_seconds() const { return seconds_; }
  const json& failures() const { return failures_; }
  std::vector<MinimizeResult> minima() const;

 private:
  const StudySpec& study_;
  const RowSchema& rows_;
  const RunIndex index_;
  OutputFile sorted_, summary_;                            // runs.csv and summary.csv as they grow
  std::map<std::size_t, std::vector<RunResult>> pending_;  // the runs of tasks not written, by task
  std::size_t next_ = 0;                                   // the first task not written
  std::vector<std::optional<MinimizeResult>> minima_;      // by point, with tuning
  PointSummary point_;                // the point being written, its replicates so far
  std::vector<Moments> moments_;      // ... their moments, per metric
  std::size_t in_point_ = 0;          // ... how many
  std::vector<PointSummary> points_;  // summary.csv's rows
  std::vector<double> seconds_;       // each written run's seconds
  json failures_ = json::array();     // the written runs that failed
};

}  // namespace blockflow::study
