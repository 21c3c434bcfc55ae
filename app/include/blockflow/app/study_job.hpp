// A study as every front end runs it: read and checked, its output folder locked, run on
// threads (and, started by mpirun, over several ranks), its figures drawn, its summary made.
// `blockflow study`, `blockflow serve` and blockflow.study() are this class with their own
// words around it.
#pragma once

#include <atomic>
#include <cstddef>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "blockflow/app/output_folder.hpp"
#include "blockflow/study.hpp"

namespace blockflow::app {

struct StudyRequest {
  std::string file;  ///< the study file, or the name its text goes by in messages ("<dict>")
  /// The study's text, when it comes from no file ("": read `file`).
  std::string text;
  std::string out;       ///< the output folder; "": out/<study name>
  std::size_t jobs = 0;  ///< runs at once on this machine (this rank); 0: one a core
  double buffer_mb = 1024;
  bool allow_outside = false, resume = false;
  bool plots = true;  ///< draw the study's figures ("plots") when it completes
  /// Stops the check of the study and its runs (study::CheckInterrupted from the constructor).
  const std::atomic<bool>* stop = nullptr;
};

/// A study that another rank could not read or ready: that rank reports why, and its abort of
/// the MPI job ends this one. A front end ends without a word of its own.
struct FailedOnAnotherRank {};

/// What a study's run gave: its result, the figures drawn, and why the figures could not be
/// drawn ("" when they were; in the lower layers' words).
struct StudyOutcome {
  study::StudyResult result;
  std::vector<std::filesystem::path> figures;
  std::string plot_error;
};

class StudyJob {
 public:
  /// Reads and checks the study (on every rank under MPI, which must all read the same study,
  /// graph and plugins) and, on rank 0, checks that its figures can be drawn and locks its
  /// output folder. @throws GraphError for a bad study, RunError when the folder cannot be
  /// locked, FailedOnAnotherRank.
  StudyJob(StudyRequest request, const Registry& registry, study::Distribution* mpi = nullptr);
  ~StudyJob();

  const study::StudySpec& spec() const { return *spec_; }
  const StudyRequest& request() const { return request_; }
  const std::filesystem::path& out_dir() const { return out_; }
  /// Rank 0 (or no MPI): the rank that writes the files and reports.
  bool writes() const { return !mpi_ || mpi_->rank() == 0; }

  /// Runs it once. @throws RunError when its files cannot be written.
  StudyOutcome run(std::function<void(const study::Progress&)> progress = nullptr);

  /// The outcome as `blockflow study --json` prints it: status, counts, files, and the summary
  /// (summary.csv's rows, minimize.csv's).
  json outcome_json(const StudyOutcome& outcome) const;

 private:
  StudyRequest request_;
  const Registry& registry_;
  study::Distribution* mpi_;
  std::filesystem::path out_;
  std::unique_ptr<study::StudySpec> spec_;
  std::unique_ptr<OutputLock> lock_;
};

}  // namespace blockflow::app
