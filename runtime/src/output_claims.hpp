// The files a run will write (sinks, plots, the caller's own) and those its blocks read, and the
// checks on them: one writer a file, no input replaced by an output, nothing in the way of a
// write, and plots that draw a file a sink of the graph writes.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "blockflow/capabilities.hpp"
#include "blockflow/diagram.hpp"

namespace blockflow::assembly {

class OutputClaims {
 public:
  OutputClaims(std::string graph_file, const BuildOptions& options)
      : file_(std::move(graph_file)), options_(options) {}

  /// Records that `who` (a block when `block`) writes `file`; returns who wrote it first, or ""
  /// when it was free.
  std::string claim(const std::filesystem::path& file, const std::string& who,
                    const std::optional<std::string>& block = std::nullopt);
  /// Records that block `block` reads `file`, named by its parameter `param`
  /// (Configuration::reads_file).
  void reads(const std::filesystem::path& file, const std::string& block,
             const std::string& param) {
    inputs_.push_back({file_identity(file), file, block, param});
  }

  /// Nothing the run writes is a file that a block reads (Configuration::reads_file), whichever
  /// of the two was configured first.
  void check_inputs_are_not_written() const;
  /// What would make the run fail only when it writes: an output folder that is a file or that
  /// a link takes out of the working folder, a folder where a file is to go, a file where a
  /// folder is to be made. Nothing, when nothing claims an output.
  void check_outputs_can_be_written() const;
  /// A plot draws a CSV file that a sink of this graph writes: any other would be found missing
  /// only after the run, or be an earlier run's file; the sink says what its file holds
  /// (`format_of` its id: Sink::file_format). Sets each plot's sink.
  void check_plot_sources(std::vector<PlotSpec>& plots,
                          const std::function<FileFormat(const std::string&)>& format_of) const;

  /// One name for every spelling of a file: absolute, with ".", ".." and the symbolic links of
  /// its existing folders resolved (out/a.csv, ./out/a.csv and /abs/out/a.csv are one file).
  static std::filesystem::path file_identity(const std::filesystem::path& file);

 private:
  [[noreturn]] void fail(const std::string& where, const std::string& message) const {
    throw GraphError(file_, where, message);
  }

  std::string file_;  // the graph's
  const BuildOptions& options_;
  /// Files that sinks, plots and the caller will write (lexically normal) -> who writes each.
  struct Writer {
    std::string who;     // for messages: "block 's1'", "/plots/0/out", ...
    bool block = false;  // a block of the graph (a sink), not a plot or the caller
    std::string id;      // the block's
  };
  std::map<std::filesystem::path, Writer> outputs_;  // by file_identity()
  struct Input {
    std::filesystem::path identity, file;  // file_identity(file), and as the block named it
    std::string block;                     // the reading block's id
    std::string param;
  };
  std::vector<Input> inputs_;  // files that blocks read (Configuration::reads_file)
};

}  // namespace blockflow::assembly
