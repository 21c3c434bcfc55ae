// The files a study writes in its output folder (study_files.hpp).
#include "study_files.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace blockflow::study {

namespace fs = std::filesystem;

fs::path write_file(const fs::path& dir, const std::string& name, const std::string& text) {
  const fs::path file = dir / name, tmp = dir / (name + ".partial");
  fs::remove(tmp);
  FileDescriptor fd(
      ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0644));
  if (!fd) throw RunError("cannot write '" + tmp.string() + "': " + std::strerror(errno));
  for (std::size_t done = 0; done < text.size();) {
    const ssize_t n = ::write(fd.get(), text.data() + done, text.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw RunError("cannot write '" + tmp.string() + "': " + std::strerror(errno));
    }
    done += static_cast<std::size_t>(n);
  }
  fd = FileDescriptor();
  fs::rename(tmp, file);
  return file;
}

json read_record(const fs::path& file) {
  const FileDescriptor fd(::open(file.c_str(), O_RDONLY | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC));
  struct stat st {};
  if (!fd || ::fstat(fd.get(), &st) != 0 || !S_ISREG(st.st_mode) || st.st_size > (1 << 28))
    return nullptr;
  std::string text(static_cast<std::size_t>(st.st_size), '\0');
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n =
        ::pread(fd.get(), text.data() + done, text.size() - done, static_cast<off_t>(done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    done += static_cast<std::size_t>(n);
  }
  text.resize(done);
  return json::parse(text, nullptr, false);  // discarded (not an object) when it is not JSON
}

RowLog::RowLog(const fs::path& file, const std::string& first, bool buffered)
    : file_(file), buffered_(buffered) {
  fs::remove(file);
  fd_ = FileDescriptor(
      ::open(file.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_APPEND | O_NOFOLLOW | O_CLOEXEC, 0644));
  if (!fd_) throw RunError("cannot write '" + file.string() + "': " + std::strerror(errno));
  append(first);
}

void RowLog::append(const std::string& row) {
  if (!buffered_) return write(row);
  buffer_ += row;
  if (buffer_.size() >= kBufferBytes) close();
}

void RowLog::close() {
  write(buffer_);
  buffer_.clear();
}

void RowLog::write(const std::string& text) {
  // One write of whole rows: O_APPEND places them after every earlier row, never inside one.
  if (::write(fd_.get(), text.data(), text.size()) != static_cast<ssize_t>(text.size()))
    throw RunError("cannot write '" + file_.string() + "': " + std::strerror(errno));
}

}  // namespace blockflow::study
