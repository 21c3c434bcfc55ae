// The files a study writes in its output folder (study_files.hpp).
#include "study_files.hpp"

#include "blockflow/output_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace blockflow::study {

namespace fs = std::filesystem;

fs::path write_file(const fs::path& dir, const std::string& name, const std::string& text) {
  OutputFile out(dir / name, {.buffer_bytes = 0});
  out.write(text);
  return out.commit();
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

RowLog::RowLog(const fs::path& file, const std::string& first) : file_(file) {
  fs::remove(file);
  fd_ = create_new_file(file, O_APPEND);
  append(first);
}

void RowLog::append(const std::string& row) {
  // One write of whole rows: O_APPEND places them after every earlier row, never inside one.
  if (::write(fd_.get(), row.data(), row.size()) != static_cast<ssize_t>(row.size()))
    throw RunError("cannot write '" + file_.string() + "': " + std::strerror(errno));
}

}  // namespace blockflow::study
