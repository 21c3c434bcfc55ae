// The files a study writes in its output folder: each whole file written as its .partial and
// renamed into place (blockflow/output_file.hpp), the log of rows that grows as runs finish, and
// the records read back.
#pragma once

#include <filesystem>
#include <string>

#include "blockflow/diagram.hpp"
#include "blockflow/file_descriptor.hpp"

namespace blockflow::study {

/// The runs as they finished, kept across interruptions for --resume, and the record of which
/// study they are of.
inline constexpr const char* kPartial = "runs.csv.partial";
inline constexpr const char* kPartialRecord = "runs.csv.partial.json";

/// Writes `text` to `<dir>/<name>.partial` and renames it to `<dir>/<name>` (an OutputFile).
/// @throws RunError.
std::filesystem::path write_file(const std::filesystem::path& dir, const std::string& name,
                                 const std::string& text);

/// The JSON of `file` when it is a regular file of JSON (not followed through a link, never
/// waited for as a FIFO would be, at most 256 MiB), else null.
json read_record(const std::filesystem::path& file);

/// The log of rows runs.csv.partial: a row appended as each run finishes, whole rows at a time
/// (one write each, O_APPEND), so that --resume finds every finished run after an interruption.
/// It is never renamed: a complete study writes runs.csv in run order and removes it.
class RowLog {
 public:
  /// A new file (create_new_file, whatever was at its name removed first) that starts with
  /// `first`: the header. @throws RunError.
  RowLog(const std::filesystem::path& file, const std::string& first);
  /// `fd`, open for appending (O_APPEND), whose rows go on after those it holds.
  RowLog(const std::filesystem::path& file, FileDescriptor fd) : file_(file), fd_(std::move(fd)) {}
  /// @throws RunError.
  void append(const std::string& row);

 private:
  std::filesystem::path file_;
  FileDescriptor fd_;
};

}  // namespace blockflow::study
