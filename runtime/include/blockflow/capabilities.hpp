// What a block can do besides stepping, each an interface of its own that a block type
// implements next to Block and the runtime asks for (capability<Sink>(block)): recording rows,
// reporting a result, being a linear filter, knowing its own modes. Block itself is the stepping
// interface only; the runtime knows no block family, only these capabilities.
//
//   class Lowpass : public Block, public LinearFilter, public KnownModes { ... };
#pragma once

#include <complex>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "blockflow/block.hpp"

namespace blockflow {

/// What a sink's file holds, for the tools that read it back (plots, the workbench).
enum class FileFormat {
  kNone,  ///< it writes no file
  kCsv,   ///< blockflow/csv.hpp's dialect: a header of the column names, then rows of numbers
  kNpy,   ///< NumPy .npy (version 1.0 or 2.0): a record of float64 fields per row
};

/// A block that records rows of t and its inputs (the sinks).
class Sink {
 public:
  virtual ~Sink();
  /// The columns it records, "t" first (after configure).
  virtual std::vector<std::string> recorded_columns() const = 0;
  /// Rows recorded in memory (a diagram built in_memory, a memory_sink), or nullptr.
  virtual const Recording* recording() const { return nullptr; }
  /// Files it wrote in the last run, for the run summary: the complete file, or the .partial of
  /// a run that did not complete.
  virtual std::vector<std::filesystem::path> output_files() const { return {}; }
  /// What its files hold (those of output_files(), and the one it claims at configure).
  virtual FileFormat file_format() const { return FileFormat::kNone; }
};

/// A block with a result to report after the run (metrics, an estimator's chosen gains).
class Reporter {
 public:
  virtual ~Reporter();
  /// The result as a JSON object; null when there is nothing to report for this run.
  virtual nlohmann::json summary() const = 0;
};

/// A linear time-invariant single-input filter, applied elementwise: what a differentiator
/// compensates the delay of (eqs. 17-18).
class LinearFilter {
 public:
  virtual ~LinearFilter();
  /// Low-frequency group delay, s: -d arg H(j omega)/d omega at omega -> 0.
  virtual double group_delay() const = 0;
  /// The steady-state response y/u at s = j omega (rad/s).
  virtual std::complex<double> frequency_response(double omega) const = 0;
};

/// A block that knows the eigenvalues of its own linear dynamics (valid after configure): the
/// builder refuses a step at which the solver would make a decaying mode grow.
class KnownModes {
 public:
  virtual ~KnownModes();
  /// Eigenvalues, 1/s; for dynamics that change over the run (a gain schedule) the fastest.
  virtual std::vector<std::complex<double>> eigenvalues() const = 0;
};

/// `block` as a C (Sink, Reporter, LinearFilter, KnownModes), or nullptr when it is not one.
template <class C>
const C* capability(const Block& block) {
  return dynamic_cast<const C*>(&block);
}

/// The eigenvalues a block knows of its dynamics (KnownModes), or none.
inline std::vector<std::complex<double>> eigenvalues_of(const Block& block) {
  const auto* modes = capability<KnownModes>(block);
  return modes ? modes->eigenvalues() : std::vector<std::complex<double>>{};
}

/// The result a block reports (a Reporter's summary()), or null.
inline nlohmann::json report_of(const Block& block) {
  const auto* reporter = capability<Reporter>(block);
  return reporter ? reporter->summary() : nlohmann::json();
}

/// The rows a block keeps in memory (a Sink's recording()), or nullptr.
inline const Recording* recording_of(const Block& block) {
  const auto* sink = capability<Sink>(block);
  return sink ? sink->recording() : nullptr;
}

/// What the files of a sink hold; kNone for a block that writes none.
inline FileFormat file_format_of(const Block& block) {
  const auto* sink = capability<Sink>(block);
  return sink ? sink->file_format() : FileFormat::kNone;
}

/// The columns a sink records, or none for a block that is not a sink.
inline std::vector<std::string> recorded_columns_of(const Block& block) {
  const auto* sink = capability<Sink>(block);
  return sink ? sink->recorded_columns() : std::vector<std::string>{};
}

}  // namespace blockflow
