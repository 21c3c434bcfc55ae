// The columns of a study's runs.csv and summary.csv, and the text of their rows: a run's row as
// it is written, and read back for --resume.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "blockflow/study.hpp"
#include "run_index.hpp"

namespace blockflow::study {

class RowSchema {
 public:
  explicit RowSchema(const StudySpec& study) : study_(study), index_(study) {}

  /// runs.csv's header: run, point, replicate, the varied keys, the key minimised over, the
  /// seed keys, status, steps, rejected_steps, evaluations, error_estimate, the metrics, error.
  std::string header() const;
  /// runs.csv's row of a run.
  std::string row(const RunResult& r) const;
  /// The result that a row of runs.csv (without its line break) records, or nullopt for a row
  /// that is not one (runs are run again when their row does not read back the same). Its
  /// `over` is left null: the caller knows the value its plan tried.
  std::optional<RunResult> parse_row(const std::string& line) const;

  /// summary.csv's header.
  std::string summary_header() const;
  /// summary.csv's row of a point (with minimize, of one value tried at a point).
  std::string summary_row(const PointSummary& p) const;

 private:
  const StudySpec& study_;
  const RunIndex index_;
};

}  // namespace blockflow::study
