// A run's output folder: its lock, its default name and the metrics.json beside the sinks.
#include "blockflow/app/output_folder.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>

#include "blockflow/error.hpp"
#include "blockflow/output_file.hpp"
#include "blockflow/text.hpp"

namespace blockflow::app {

const std::vector<std::pair<std::string, std::string>>& run_reserved_outputs() {
  static const std::vector<std::pair<std::string, std::string>> outputs = {
      {"metrics.json", "the run's metrics report"},
      {"metrics.json.partial", "the run's metrics report"},
      {".blockflow.lock", "the run's lock on its output folder"}};
  return outputs;
}

std::size_t max_buffer_bytes(double mb) {
  const double bytes = mb * 1048576.0;
  return bytes < 0x1p64 ? static_cast<std::size_t>(bytes) : SIZE_MAX;
}

std::filesystem::path default_output_dir(const std::string& graph) {
  const std::filesystem::path file = std::filesystem::path(graph).filename();
  std::string name = file.stem().string();
  if (name.empty() || name == "." || name == "..") name = file.string();
  return "out/" + name;
}

OutputLock::OutputLock(const std::filesystem::path& dir) {
  if (std::error_code ec; !std::filesystem::create_directories(dir, ec) && ec)
    throw RunError("cannot create output folder '" + dir.string() + "': " + ec.message());
  const auto file = dir / ".blockflow.lock";
  fd_ = FileDescriptor(::open(file.c_str(), O_RDWR | O_CREAT | O_NOFOLLOW | O_CLOEXEC, 0644));
  if (!fd_)
    throw RunError("cannot lock the output folder '" + dir.string() + "': cannot open '" +
                   file.string() + "': " + std::strerror(errno));
  if (::flock(fd_.get(), LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    char text[32] = {};
    const ssize_t n = ::pread(fd_.get(), text, sizeof text - 1, 0);
    std::string pid(text, n > 0 ? static_cast<std::size_t>(n) : 0);
    pid.erase(std::find_if(pid.begin(), pid.end(), [](char c) { return c < '0' || c > '9'; }),
              pid.end());
    if (err == EWOULDBLOCK)
      throw GraphError("", "",
                       "the output folder '" + dir.string() +
                           "' is in use by another blockflow run" +
                           (pid.empty() ? std::string() : " (pid " + pid + ")") +
                           "; wait for it or choose another " + std::string(kOutDirOption));
    throw RunError("cannot lock the output folder '" + dir.string() + "': " + std::strerror(err));
  }
  const std::string pid = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd_.get(), 0) != 0 || ::pwrite(fd_.get(), pid.data(), pid.size(), 0) < 0) {
    // the lock holds without the pid; a refused run then names no pid
  }
}

std::string dump_for_output(const json& j) {
  return j.dump(2, ' ', false, json::error_handler_t::replace);
}

// An earlier run's report, whole or partial, would not describe the data beside it.
std::filesystem::path write_reports(const std::filesystem::path& out,
                                    const std::vector<std::pair<std::string, json>>& reports,
                                    bool completed) {
  const auto path = out / "metrics.json";
  const auto tmp = out / "metrics.json.partial";
  std::error_code ec;
  std::filesystem::remove(path, ec);
  std::filesystem::remove(tmp, ec);
  if (reports.empty()) return {};
  nlohmann::ordered_json all = nlohmann::ordered_json::object();  // in the reports' order
  for (const auto& [id, r] : reports)
    all[id] = r;
  OutputFile file(path);  // metrics.json.partial until it is complete
  file.write(all.dump(2) + "\n");
  if (!completed) {
    file.keep_partial();
    return file.partial();
  }
  return file.commit();
}

}  // namespace blockflow::app
