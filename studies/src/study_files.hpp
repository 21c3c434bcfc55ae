// The files a study writes in its output folder: each whole file written beside its place and
// renamed into it, the files of rows that grow as runs finish, and the records read back.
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

/// Writes `text` to `<dir>/<name>.partial` and renames it to `<dir>/<name>`. @throws RunError.
std::filesystem::path write_file(const std::filesystem::path& dir, const std::string& name,
                                 const std::string& text);

/// The JSON of `file` when it is a regular file of JSON (not followed through a link, never
/// waited for as a FIFO would be, at most 256 MiB), else null.
json read_record(const std::filesystem::path& file);

/// A file of rows: runs.csv.partial, a row appended as each run finishes, whole rows at a time;
/// or (buffered) runs.csv and summary.csv as they grow, written 64 KiB at a time, since only a
/// complete study renames them into place.
class RowLog {
 public:
  /// A new file that starts with `first`: the header.
  /// @throws RunError.
  RowLog(const std::filesystem::path& file, const std::string& first, bool buffered = false);
  /// `fd`, open for appending (O_APPEND), whose rows go on after those it holds.
  RowLog(const std::filesystem::path& file, FileDescriptor fd)
      : file_(file), fd_(std::move(fd)), buffered_(false) {}
  /// @throws RunError.
  void append(const std::string& row);
  /// Writes what the buffer holds. @throws RunError.
  void close();

 private:
  static constexpr std::size_t kBufferBytes = std::size_t{1} << 16;
  void write(const std::string& text);

  std::filesystem::path file_;
  FileDescriptor fd_;
  bool buffered_;
  std::string buffer_;
};

}  // namespace blockflow::study
