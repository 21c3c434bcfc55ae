// What a study writes in its output folder, and the checks of that folder before any run
// (blockflow/study.hpp's study_outputs and check_outputs).
#include <system_error>

#include "blockflow/study.hpp"
#include "study_files.hpp"

namespace blockflow::study {

namespace fs = std::filesystem;

const std::vector<std::pair<std::string, std::string>>& study_outputs() {
  static const std::vector<std::pair<std::string, std::string>> outputs = [] {
    std::vector<std::pair<std::string, std::string>> o;
    for (const char* name : {"runs.csv", "summary.csv", "minimize.csv", "study.json"}) {
      o.emplace_back(name, std::string("the study's ") + name);
      o.emplace_back(std::string(name) + ".partial", std::string("the study's ") + name);
    }
    o.emplace_back("runs.csv.sorted.partial", "the study's runs.csv");
    o.emplace_back(kPartialRecord, "the study's record of runs.csv.partial");
    o.emplace_back(".blockflow.lock", "the study's lock on its output folder");
    return o;
  }();
  return outputs;
}

void check_outputs(const StudySpec& s, const Registry& registry, const StudyOptions& o) {
  std::vector<std::pair<std::string, std::string>> reserved = study_outputs();
  for (const StudyPlot& p : s.plots) {
    reserved.emplace_back(p.out, "the study's figure " + p.pointer);
    reserved.emplace_back(p.out + ".partial", "the study's figure " + p.pointer);
  }
  // The study file is one of the study's inputs, as the graph is (which the build checks).
  for (const auto& [name, who] : reserved)
    if (std::error_code ec; fs::equivalent(s.file, o.out_dir / name, ec))
      throw GraphError(s.file, "",
                       "is the study's own file, and " + who +
                           " would replace it: choose another " + std::string(kOutDirOption));
  // `blockflow run`'s checks of its output folder, for the study's own files: the build claims
  // them, as run's claims metrics.json, and refuses what would make writing them fail.
  BuildOptions build{.output_dir = o.out_dir,
                     .max_buffer_bytes = o.max_buffer_bytes,
                     .allow_outside_paths = o.allow_outside_paths,
                     .reserved_outputs = reserved};
  Diagram::build(s.graph_without_sinks(), registry, build);
  if (!s.keep_outputs) return;
  // Each run's sinks write in runs/<run>/, which must be inside the output folder: runs/ a
  // folder of its own, not a link to another one.
  const fs::path runs = o.out_dir / "runs";
  std::error_code ec;
  if (fs::is_symlink(runs, ec) || (fs::exists(runs, ec) && !fs::is_directory(runs, ec)))
    throw GraphError(s.file, "/keep_outputs",
                     "'" + runs.string() +
                         "' must be a folder of the output folder (it is a link or a file): "
                         "remove it, or choose another " +
                         std::string(kOutDirOption));
  build.output_dir = runs / "0";
  build.reserved_outputs.clear();
  Diagram::build(s.run_graph(), registry, build);
}

}  // namespace blockflow::study
