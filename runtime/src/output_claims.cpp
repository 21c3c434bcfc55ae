#include "output_claims.hpp"

#include <algorithm>

namespace blockflow::assembly {

std::string OutputClaims::claim(const std::filesystem::path& file, const std::string& who,
                                const std::optional<std::string>& block) {
  const auto [it, inserted] =
      outputs_.emplace(file_identity(file), Writer{who, block.has_value(), block.value_or("")});
  return inserted ? std::string() : it->second.who;
}

std::filesystem::path OutputClaims::file_identity(const std::filesystem::path& file) {
  std::error_code ec;
  auto p = std::filesystem::weakly_canonical(std::filesystem::absolute(file, ec), ec);
  return ec ? file.lexically_normal() : p;
}

void OutputClaims::check_inputs_are_not_written() const {
  // The graph file is read before the run, but a sink that replaced it would lose the graph.
  if (std::error_code ec; std::filesystem::is_regular_file(file_, ec))
    for (const auto& [file, writer] : outputs_)
      if (file == file_identity(file_))
        fail(writer.block                  ? "/blocks/" + json_pointer_token(writer.id)
             : writer.who.starts_with('/') ? writer.who
                                           : "",
             "'" + file_ + "' is the graph's own file, and " + writer.who + " would replace it");
  for (const Input& in : inputs_)
    if (const auto it = outputs_.find(in.identity); it != outputs_.end())
      fail("/blocks/" + json_pointer_token(in.block) + "/params/" + json_pointer_token(in.param),
           "'" + in.file.string() + "' is written by " + it->second.who +
               " in this run, which would replace the data it reads");
}

void OutputClaims::check_outputs_can_be_written() const {
  namespace fs = std::filesystem;
  // A diagram that writes nothing (a study's run without its sinks) has nothing to check, and
  // is spared the paths' resolution, a dozen system calls a build.
  if (outputs_.empty()) return;
  std::error_code ec;
  const fs::path& out = options_.output_dir;
  if (fs::exists(out, ec) && !fs::is_directory(out, ec))
    throw GraphError("", "", "the output folder '" + out.string() + "' is a file");
  if (!options_.allow_outside_paths) {
    // out/<graph name> by default, or what --out says: spelled inside the working folder, it
    // may lead elsewhere through a link (one committed with the graphs, say).
    const fs::path cwd = fs::weakly_canonical(fs::current_path(ec), ec);
    const fs::path spelled = (cwd / out).lexically_normal();
    const fs::path real = fs::weakly_canonical(spelled, ec);
    const auto inside = [&](const fs::path& p) {
      return std::mismatch(cwd.begin(), cwd.end(), p.begin(), p.end()).first == cwd.end();
    };
    if (!ec && inside(spelled) && !inside(real))
      throw GraphError("", "",
                       "the output folder '" + out.string() +
                           "' leads through a symbolic link to '" + real.string() +
                           "', outside the working folder (" + std::string(kOutsidePathsOption) +
                           " permits it)");
  }
  for (const auto& [file, writer] : outputs_) {
    const std::string where = writer.block ? "/blocks/" + json_pointer_token(writer.id)
                              : writer.who.starts_with('/') ? writer.who
                                                            : "";
    if (fs::is_directory(file, ec))
      fail(where, "'" + file.string() + "' is a folder, so " + writer.who +
                      " cannot write its file there");
    for (fs::path p = file.parent_path(); !p.empty() && p != p.parent_path(); p = p.parent_path()) {
      if (!fs::exists(p, ec)) continue;
      if (!fs::is_directory(p, ec))
        fail(where, "'" + p.string() + "' is a file, so " + writer.who + " cannot write '" +
                        file.string() + "' below it");
      break;
    }
  }
}

void OutputClaims::check_plot_sources(
    std::vector<PlotSpec>& plots,
    const std::function<FileFormat(const std::string&)>& format_of) const {
  for (PlotSpec& plot : plots) {
    const auto it = outputs_.find(file_identity(options_.output_dir / plot.csv));
    if (it != outputs_.end() && it->second.block) {
      if (format_of(it->second.id) != FileFormat::kCsv)
        fail(plot.pointer + "/csv", "'" + plot.csv + "' is written by " + it->second.who +
                                        ", which does not write CSV: a plot draws a CSV file");
      plot.sink = it->second.id;
      continue;
    }
    const auto out_dir = file_identity(options_.output_dir);
    std::vector<std::string> written;
    for (const auto& [file, writer] : outputs_)
      if (writer.block && file.extension() != ".partial")
        written.push_back(file.lexically_relative(out_dir).generic_string());
    fail(plot.pointer + "/csv", "'" + plot.csv +
                                    "' is not a file that a sink of this graph writes" +
                                    (written.empty() ? std::string(" (no sink writes a file)")
                                                     : " (sinks write: " + join(written) + ")") +
                                    did_you_mean(plot.csv, written));
  }
}

}  // namespace blockflow::assembly
