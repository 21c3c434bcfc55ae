// Output files written whole or marked partial (blockflow/output_file.hpp).
#include "blockflow/output_file.hpp"

#include <cerrno>
#include <cstring>
#include <system_error>

#include <fcntl.h>
#include <unistd.h>

#include "blockflow/error.hpp"

namespace blockflow {

namespace fs = std::filesystem;

FileDescriptor create_new_file(const fs::path& file, int flags) {
  FileDescriptor fd(
      ::open(file.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC | flags, 0644));
  if (!fd) throw RunError("cannot create '" + file.string() + "': " + std::strerror(errno));
  return fd;
}

OutputFile::OutputFile(fs::path path, Options options)
    : path_(std::move(path)),
      partial_(std::move(options.partial)),
      buffer_bytes_(options.buffer_bytes) {
  if (partial_.empty()) {
    partial_ = path_;
    partial_ += ".partial";
  }
  std::error_code ec;
  if (options.remove_earlier) fs::remove(path_, ec);
  // What is at the .partial's name goes: an earlier run's partial file, or a link that would
  // have this write whatever it points to. A link made after this is refused by O_NOFOLLOW.
  fs::remove(partial_, ec);
  fd_ = create_new_file(partial_);
}

OutputFile& OutputFile::operator=(OutputFile&& o) noexcept {
  if (this != &o) {
    close();
    path_ = std::move(o.path_);
    partial_ = std::move(o.partial_);
    fd_ = std::move(o.fd_);
    buffer_bytes_ = o.buffer_bytes_;
    buffer_ = std::move(o.buffer_);
  }
  return *this;
}

OutputFile::~OutputFile() {
  close();
}

std::string OutputFile::write_error(int error) const {
  return "cannot write '" + partial_.string() + "': " + std::strerror(error);
}

void OutputFile::write(std::string_view bytes) {
  if (buffer_.size() + bytes.size() <= buffer_bytes_) {
    buffer_.append(bytes);
    return;
  }
  if (const Written w = write_now(bytes); w.error != 0) throw RunError(write_error(w.error));
}

void OutputFile::flush() {
  if (const Written w = write_now({}); w.error != 0) throw RunError(write_error(w.error));
}

OutputFile::Written OutputFile::write_now(std::string_view bytes) noexcept {
  if (!fd_) return {.bytes = 0, .error = EBADF};
  // The buffer first, then `bytes`: each to the end, as write(2) may take part of it at a time.
  const auto put = [&](std::string_view text, std::size_t& done) {
    while (done < text.size()) {
      const ssize_t n = ::write(fd_.get(), text.data() + done, text.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) return n < 0 ? errno : EIO;
      done += static_cast<std::size_t>(n);
    }
    return 0;
  };
  std::size_t buffered = 0;
  const int error = put(buffer_, buffered);
  buffer_.erase(0, buffered);
  if (error != 0) return {.bytes = 0, .error = error};
  Written w;
  w.error = put(bytes, w.bytes);
  return w;
}

int OutputFile::close() noexcept {
  if (!fd_) return 0;
  const int error = write_now({}).error;
  buffer_.clear();
  const int closing = fd_.close();  // some file systems report a failed write only here
  return error != 0 ? error : closing;
}

const fs::path& OutputFile::commit() {
  if (const int error = close(); error != 0) throw RunError(write_error(error));
  std::error_code ec;
  fs::rename(partial_, path_, ec);
  if (ec) throw RunError("cannot move '" + partial_.string() + "' into place: " + ec.message());
  return path_;
}

void OutputFile::keep_partial() {
  if (const int error = close(); error != 0) throw RunError(write_error(error));
}

void OutputFile::discard() noexcept {
  if (!fd_ && partial_.empty()) return;
  buffer_.clear();
  fd_.close();
  std::error_code ec;
  fs::remove(partial_, ec);
}

}  // namespace blockflow
