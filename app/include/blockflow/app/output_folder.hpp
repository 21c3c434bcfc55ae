// A run's output folder, as every front end (the CLI, `blockflow serve`, the Python module)
// holds and fills it: the lock that keeps two runs out of one folder, the folder's default name,
// and the metrics.json written beside the sinks' files.
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "blockflow/file_descriptor.hpp"
#include "blockflow/params.hpp"

namespace blockflow::app {

/// Makes the folder `dir` if it is not there, and holds `<dir>/.blockflow.lock` locked (flock)
/// for as long as it lives, so that two runs never write one folder at once: each would remove
/// and rename the other's files. The file holds the holder's pid, for the message that refuses a
/// second run. @throws GraphError when another run holds it, RunError when the folder cannot be
/// made or the lock cannot be taken.
class OutputLock {
 public:
  explicit OutputLock(const std::filesystem::path& dir);

 private:
  FileDescriptor fd_;  // the lock goes with the descriptor; the file stays
};

/// What a run writes in its output folder besides the graph's sinks and plots
/// (BuildOptions::reserved_outputs): metrics.json and the lock.
const std::vector<std::pair<std::string, std::string>>& run_reserved_outputs();

/// The output folder of a run of `graph` given none: out/<stem>, unless the stem would name a
/// folder that is not below out/ ("..." -> "..").
std::filesystem::path default_output_dir(const std::string& graph);

/// A limit in MiB as bytes: any limit from 2^64 bytes on is no limit (and would not convert to
/// size_t).
std::size_t max_buffer_bytes(double mb);

/// Writes every report to <out>/metrics.json (nothing when there are none); after a run that
/// did not complete, to metrics.json.partial, like the sinks' files. An earlier run's report,
/// whole or partial, is removed either way. Returns the file written, or "" for none.
/// @throws RunError when it cannot be written.
std::filesystem::path write_reports(const std::filesystem::path& out,
                                    const std::vector<std::pair<std::string, json>>& reports,
                                    bool completed);

/// JSON for stdout or an HTTP body. A path may hold bytes that are not UTF-8, which nlohmann
/// refuses to dump: they become U+FFFD instead of a crash.
std::string dump_for_output(const json& j);

}  // namespace blockflow::app
