// --resume: the rows of an earlier runs.csv.partial that a study keeps, the log of runs it
// appends to, and a study found complete before.
#pragma once

#include <algorithm>
#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "blockflow/file_descriptor.hpp"
#include "blockflow/study.hpp"
#include "row_schema.hpp"
#include "run_maker.hpp"
#include "study_files.hpp"

namespace blockflow::study {

/// The rows of an earlier runs.csv.partial that --resume may keep, by run index. On rank 0 (or
/// alone) an index of the file, whose rows are read again when their run comes: 16 bytes a row
/// in memory, not the row. On another rank, the few rows that rank 0 sent with its tasks. Safe
/// from several threads once open.
class EarlierRows {
 public:
  /// Indexes the rows of `fd` (runs.csv.partial, `file` in messages), a regular file open for
  /// reading and appending, whose first line must be `header`; a row cut short at its end (a
  /// kill in the middle of a write) is cut off, so that the rows appended after it are whole.
  /// @throws GraphError for a file of another study, RunError when it cannot be read.
  void open(FileDescriptor fd, const std::filesystem::path& file, const std::string& header);
  /// True when the file held no whole header line (empty, or cut short in it).
  bool header_missing() const { return header_missing_; }
  /// A row that rank 0 sent (its line break included).
  void add(std::string row) {
    const std::lock_guard lock(mutex_);
    if (const auto run = run_of(row)) rows_.emplace(*run, std::move(row));
  }
  /// The rows of `run` (each with its line break), handed out once: none when there is none,
  /// or when they were handed out before.
  std::vector<std::string> hand_out(std::size_t run) {
    const std::lock_guard lock(mutex_);
    std::vector<std::string> rows;
    for (auto [it, end] = rows_.equal_range(run); it != end; it = rows_.erase(it))
      rows.push_back(std::move(it->second));
    for (auto it = first_of(run); it != index_.end() && it->run == run; ++it)
      if (it->offset != kHandedOut) rows.push_back(read_at(*it));
    return rows;
  }
  /// The rows of the file of runs [first, last), each handed out once: those that go to another
  /// rank with the task of those runs.
  std::vector<std::string> hand_out(std::size_t first, std::size_t last) {
    const std::lock_guard lock(mutex_);
    std::vector<std::string> rows;
    for (auto it = first_of(first); it != index_.end() && it->run < last; ++it)
      if (it->offset != kHandedOut) rows.push_back(read_at(*it));
    return rows;
  }

 private:
  struct At {
    std::size_t run;
    std::uint64_t offset;
  };
  static constexpr std::uint64_t kHandedOut = ~std::uint64_t{0};
  static constexpr std::size_t kLongestRow = std::size_t{1} << 20;
  GraphError other_study() const {
    return GraphError(file_.string(), "",
                      "is not from this study (its columns differ): remove it, or run without "
                      "--resume");
  }
  std::vector<At>::iterator first_of(std::size_t run) {
    return std::lower_bound(index_.begin(), index_.end(), run,
                            [](const At& a, std::size_t r) { return a.run < r; });
  }
  /// The row `at` points to (with its line break), marked handed out.
  std::string read_at(At& at);
  /// The run index that starts a row, or nullopt for a line that is no row.
  static std::optional<std::size_t> run_of(const std::string& line);

  FileDescriptor fd_;
  std::filesystem::path file_;
  bool header_missing_ = false;
  std::vector<At> index_;
  std::multimap<std::size_t, std::string> rows_;
  std::mutex mutex_;  // add() and hand_out() come from several threads
};

/// runs.csv.partial, the log of the runs as they finish: with --resume the earlier one, its rows
/// indexed into `earlier` and appended to in place (so that they are never lost whatever ends
/// this study); else a new one, beside the record of `identity`. @throws GraphError for an
/// earlier one that is anything but a regular file, or of another study (its record says what
/// changed); RunError when it cannot be read or written.
RowLog open_runs_log(const StudySpec& study, const StudyOptions& options, const std::string& header,
                     const json& identity, EarlierRows& earlier);

/// The result that an earlier row of `plan`'s run records, to keep: where the row is the run's
/// (its point and replicate those of the run's number, and so its values and seeds) and this
/// study writes exactly the same row for it. Any other, or one cut short by a kill, is run
/// again: nullopt.
std::optional<RunResult> kept_result(const std::vector<std::string>& rows, const Plan& plan,
                                     const RowSchema& schema);

/// --resume of a study that completed (runs.csv, and no runs.csv.partial beside it): what its
/// folder holds, after checking that study.json is of the same study; nullopt when it did not
/// complete. @throws GraphError for a study.json of another study.
std::optional<StudyResult> completed_before(const StudySpec& study, const StudyOptions& options,
                                            const json& identity);

}  // namespace blockflow::study
