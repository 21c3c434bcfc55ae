// An output file written whole or marked partial: it is made as `<path>.partial`, never through
// what was at that name, and renamed to `<path>` only when it is complete. Sinks, studies and
// figures write every file they make through it, so that nothing stale or half-written ever
// stands under a complete file's name.
//
//   OutputFile out("out/run.csv");  // out/run.csv.partial, new
//   out.write("t,a\n");             // buffered; a failure is a RunError naming the .partial
//   out.commit();                   // out/run.csv; without it the .partial stays
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>

#include "blockflow/file_descriptor.hpp"

namespace blockflow {

/// Makes `file` for writing, new: O_CREAT | O_EXCL | O_NOFOLLOW (and `flags`, e.g. O_APPEND),
/// mode 0644, so that a file, or a symbolic link, already at its name makes it fail instead of
/// being truncated or followed. @throws RunError "cannot create '<file>': <reason>".
FileDescriptor create_new_file(const std::filesystem::path& file, int flags = 0);

/// A file written as its .partial and moved into place by commit(). Whatever is left at the
/// .partial's name (an earlier run's partial file, a link) is removed first, and the file made
/// with create_new_file, so a link planted in between makes it fail instead of being followed.
/// Without commit() (a run that stopped, failed or was killed) the file stays as the .partial.
class OutputFile {
 public:
  struct Options {
    /// The name written until commit(); empty: `<path>.partial`.
    std::filesystem::path partial;
    /// Removes a complete file at `path` now rather than when commit() replaces it, so that
    /// while the file is written only its .partial is there and nothing stale looks complete.
    bool remove_earlier = false;
    /// Bytes write() gathers before they go to the file; 0: each write() goes at once.
    std::size_t buffer_bytes = std::size_t{1} << 16;
  };

  OutputFile() = default;  // no file
  /// Creates the .partial of `path`. @throws RunError.
  explicit OutputFile(std::filesystem::path path) : OutputFile(std::move(path), Options()) {}
  OutputFile(std::filesystem::path path, Options options);
  OutputFile(const OutputFile&) = delete;
  OutputFile& operator=(const OutputFile&) = delete;
  OutputFile(OutputFile&& o) noexcept = default;
  OutputFile& operator=(OutputFile&& o) noexcept;
  /// Writes what is buffered, errors ignored, and closes the file, which stays as the .partial.
  ~OutputFile();

  explicit operator bool() const { return static_cast<bool>(fd_); }
  /// The complete file's name, and the name it has until commit().
  const std::filesystem::path& path() const { return path_; }
  const std::filesystem::path& partial() const { return partial_; }
  /// The open file, for another writer (a program drawing into it, a count written in place).
  int fd() const { return fd_.get(); }

  /// Appends `bytes`, through the buffer. @throws RunError "cannot write '<partial>': <reason>".
  void write(std::string_view bytes);
  /// Writes what the buffer holds. @throws RunError.
  void flush();
  /// Writes `bytes` now, after what the buffer holds, without throwing: what reached the file
  /// and the errno of a failure (0 when all of it did). For a writer with a buffer of its own
  /// that must know how much of a failed write is on disk.
  struct Written {
    std::size_t bytes = 0;
    int error = 0;
  };
  Written write_now(std::string_view bytes) noexcept;

  /// Writes what is buffered, closes the file (some file systems report a failed write only
  /// then) and renames it into place; returns path(). @throws RunError, the file left as the
  /// .partial: "cannot write '<partial>': ..." or "cannot move '<partial>' into place: ...".
  const std::filesystem::path& commit();
  /// Writes what is buffered and closes the file, which stays as the .partial: the output of a
  /// run that did not complete. @throws RunError when a write or the close fails.
  void keep_partial();
  /// Closes the file and removes it: an output not worth keeping (a figure that was not drawn).
  void discard() noexcept;

  /// The message of a failed write: "cannot write '<partial>': <strerror(error)>".
  std::string write_error(int error) const;

 private:
  /// The errno of a failed write or close, or 0; the file is closed either way.
  int close() noexcept;

  std::filesystem::path path_, partial_;
  FileDescriptor fd_;
  std::size_t buffer_bytes_ = 0;
  std::string buffer_;
};

}  // namespace blockflow
