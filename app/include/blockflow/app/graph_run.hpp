// One run of a graph, as every front end makes it: built, its plots checked, its output folder
// made and locked, run, metrics.json written, its figures drawn. `blockflow run`, `blockflow
// serve` and the Python module's blockflow.run() are this class with their own words around it.
#pragma once

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "blockflow/app/output_folder.hpp"
#include "blockflow/diagram.hpp"

namespace blockflow::app {

/// Where and how much a build may write and allocate: a run and a validation take the same, so
/// a validation builds the graph as the run would.
struct BuildFlags {
  std::string out_dir;  ///< "": out/<graph name> (default_output_dir)
  bool allow_outside = false;
  double max_buffer_mb = 1024;
  /// Write nothing: the sinks keep their rows in memory, no folder is made, locked or claimed.
  bool in_memory = false;
};

/// The build options of `b` for the graph file `graph`; fills in the default output folder.
BuildOptions build_options(BuildFlags& b, const std::string& graph);

/// `spec` with every override `KEY=JSON` of `sets` applied. @throws GraphError.
void apply_sets(GraphSpec& spec, const std::vector<std::string>& sets, const Registry& registry);

/// Builds the graph as a run with these flags would, and checks its plots. @throws GraphError.
std::unique_ptr<Diagram> validate_graph(const GraphSpec& spec, const Registry& registry,
                                        BuildFlags& flags, const std::string& graph);
/// The line that says a graph is accepted ("g.json: ok (7 blocks, ...)"), without its newline.
std::string validate_line(const std::string& graph, const Diagram& d);

/// What a run did: status, steps, times, files, metrics reports.
struct RunRecord {
  std::string graph, status = "completed";
  /// Why the figures could not be drawn (status "plot_failed"), in the lower layers' words (the
  /// front end names the options); plot_status is then 2 for bad input, 1 for a failure.
  std::string error;
  int plot_status = 0;
  const Diagram* diagram = nullptr;
  const RunSummary* summary = nullptr;
  std::filesystem::path out_dir;
  std::vector<std::filesystem::path> plots;
  double build_seconds = 0, run_seconds = 0, plot_seconds = 0;
};
/// The record as `blockflow run --json` prints it.
json run_record_json(const RunRecord& r);

/// A metrics report's table, as `blockflow run` prints each: one line per estimate, with the
/// lag column when the block computes lags; "" for a report that is not a metrics block's.
std::string metrics_table(const std::string& id, const json& report);

class GraphRun {
 public:
  /// `started`: when the front end began on this run (the record's build_seconds count from
  /// it). `plots`: draw the graph's "plots" after a completed run.
  /// @throws GraphError for bad input, RunError when the output folder cannot be made or locked.
  GraphRun(GraphSpec spec, const Registry& registry, BuildFlags flags, std::string graph,
           bool plots,
           std::chrono::steady_clock::time_point started = std::chrono::steady_clock::now());
  ~GraphRun();

  const Diagram& diagram() const { return *diagram_; }
  /// The diagram, for a front end that hands its recordings out and must keep it alive.
  const std::shared_ptr<Diagram>& shared_diagram() const { return diagram_; }
  const GraphSpec& spec() const { return spec_; }
  const std::filesystem::path& out_dir() const { return record_.out_dir; }
  bool in_memory() const { return in_memory_; }

  /// Runs the diagram, writes metrics.json and draws the plots. A failed plot does not throw:
  /// the record says "plot_failed".
  /// @throws RunError when the run fails (the reports are then cleared).
  const RunRecord& run(const RunOptions& options);
  const RunRecord& record() const { return record_; }
  /// Lets go of the output folder's lock (held from the constructor on): another run may then
  /// write the folder.
  void unlock() { lock_.reset(); }

 private:
  GraphSpec spec_;
  std::shared_ptr<Diagram> diagram_;
  std::unique_ptr<OutputLock> lock_;
  RunSummary summary_;
  RunRecord record_;
  bool draw_ = false, in_memory_ = false;
};

}  // namespace blockflow::app
