// The blockflow CLI's commands beyond run/validate/blocks, one file each:
//   plot.cpp      `blockflow plot RUN.csv --out FIG.png|svg` and the graphs' "plots" (gnuplot)
//   dot.cpp       `blockflow dot GRAPH`: the diagram as Graphviz DOT (Boost.Graph write_graphviz)
//   schema.cpp    `blockflow blocks --schema`: the JSON Schema of graph format v1; --json
//   progress.cpp  the progress bar of `blockflow run` on a terminal, and the --json summary
//   study.cpp     `blockflow study STUDY`, on threads and across MPI ranks
//   serve.cpp     `blockflow serve`: the workbench, an HTTP server for the page under web/
//   run.cpp       `blockflow run` and `blockflow validate`, for every front end
//   common.cpp    what they share: the output folder's lock, the stop flag, metrics.json,
//                 JSON for stdout
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <iosfwd>
#include <memory>
#include <string>
#include <vector>

#include "blockflow/diagram.hpp"
#include "blockflow/file_descriptor.hpp"
#include "blockflow/study.hpp"

namespace blockflow::cli {

// ---- common.cpp -------------------------------------------------------------------------------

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

/// What `blockflow run` writes in its output folder besides the graph's sinks and plots
/// (BuildOptions::reserved_outputs): metrics.json and the lock.
const std::vector<std::pair<std::string, std::string>>& run_reserved_outputs();

/// The output folder of a run of `graph` without --out: out/<stem>, unless the stem would name
/// a folder that is not below out/ ("..." -> "..").
std::filesystem::path default_output_dir(const std::string& graph);
/// --max-buffer-mb as bytes: any limit from 2^64 bytes on is no limit (and would not convert to
/// size_t).
std::size_t max_buffer_bytes(double mb);

/// The flag that SIGINT and SIGTERM set from now on, for RunOptions::stop and StudyOptions::stop.
std::atomic<bool>& stop_on_signals();

/// Writes every report to <out>/metrics.json (nothing when there are none); after a run that
/// did not complete, to metrics.json.partial, like the sinks' files. An earlier run's report,
/// whole or partial, is removed either way. Returns the file written, or "" for none.
/// @throws RunError when it cannot be written.
std::filesystem::path write_reports(const std::filesystem::path& out,
                                    const std::vector<std::pair<std::string, json>>& reports,
                                    bool completed);

/// JSON for stdout. A path from the command line may hold bytes that are not UTF-8, which
/// nlohmann refuses to dump: they become U+FFFD instead of a crash.
std::string dump_for_output(const json& j);

// ---- study.cpp --------------------------------------------------------------------------------

struct StudyArgs {
  std::string file, out;
  std::size_t jobs = 0;
  double buffer_mb = 1024;
  bool allow_outside = false, resume = false, quiet = false, json = false;
};

/// `blockflow study`: the exit status. Started by mpirun (or srun) as several ranks, it joins
/// MPI and spreads the runs over them; only rank 0 writes and prints.
int study_command(const StudyArgs& args, const Registry& registry, int& argc, char**& argv);

/// A study run on this machine as `blockflow study --json` runs it, for the other front ends
/// (`blockflow serve`): the constructor reads and checks it and locks its output folder, run()
/// runs it once.
class StudyJob {
 public:
  /// @throws GraphError for a bad study, RunError when the folder cannot be locked.
  StudyJob(StudyArgs args, const Registry& registry);
  ~StudyJob();
  const study::StudySpec& spec() const { return *spec_; }
  const std::filesystem::path& out_dir() const { return out_; }
  /// Runs it: the summary `blockflow study --json` prints, with "out" (the folder) and, when a
  /// figure could not be drawn, status "plot_failed" and the error.
  json run(const std::atomic<bool>* stop, std::function<void(const study::Progress&)> progress);

 private:
  StudyArgs args_;
  const Registry& registry_;
  std::filesystem::path out_;
  std::unique_ptr<study::StudySpec> spec_;
  std::unique_ptr<OutputLock> lock_;
};

// ---- serve.cpp --------------------------------------------------------------------------------

struct ServeArgs {
  int port = 0;       ///< 0: a free port
  std::string root;   ///< "": the working folder
  bool open = false;  ///< open the URL in a browser (xdg-open)
  double max_buffer_mb = 1024;
  std::filesystem::path web_dir;  ///< the page's files (index.html, assets/); "": none
};

/// `blockflow serve`: the workbench's HTTP server on 127.0.0.1 until SIGINT or SIGTERM, which
/// stop its runs (their partial outputs stay); the exit status.
int serve_command(const ServeArgs& args, const Registry& registry);

// ---- plot.cpp ---------------------------------------------------------------------------------

struct PlotRequest {
  std::filesystem::path csv;         ///< a CSV written by csv_sink: "t" first, then the signals
  std::filesystem::path out;         ///< .png or .svg
  std::vector<std::string> columns;  ///< names ("diff.stage2[0]") or groups ("diff.stage2")
  std::string title;                 ///< empty: the CSV file's name
  /// Where a bad column is reported: file and JSON pointer of a graph's plot entry, if any.
  std::string graph_file, pointer;
};

/// Renders one figure with gnuplot: one panel per signal index (width-1 columns in panel 0).
/// The figure is written to "<out>.partial" and renamed when gnuplot succeeded.
/// @throws GraphError for a bad CSV or an unknown column, RunError when gnuplot fails.
void render_plot(const PlotRequest& request);

/// The gnuplot executable ($BLOCKFLOW_GNUPLOT, else "gnuplot" on PATH); "" when there is none.
std::string find_gnuplot();
/// Why find_gnuplot() finds none, for messages: not installed, or $BLOCKFLOW_GNUPLOT names no
/// executable file.
std::string why_no_gnuplot();

/// Checks, before the run, that every column the graph's "plots" name is one their sinks record,
/// and that each figure has no more panels than one image holds.
/// @throws GraphError.
void check_graph_plots(const Diagram& d, const std::string& graph,
                       const std::filesystem::path& out_dir);

/// Draws the graph's "plots" after a completed run into `out_dir`; returns the files written.
std::vector<std::filesystem::path> render_graph_plots(const Diagram& d, const std::string& graph,
                                                      const std::filesystem::path& out_dir);

/// Draws the figures of a completed study (its "plots") into `out_dir`; returns the files.
std::vector<std::filesystem::path> render_study_plots(const study::StudySpec& spec,
                                                      const study::StudyResult& result,
                                                      const std::filesystem::path& out_dir);

/// Draws `body` (a gnuplot script without its terminal) into `out` (.png or .svg): into a
/// .partial made by blockflow, renamed when gnuplot succeeded. @throws RunError.
void draw_figure(const std::filesystem::path& out, const std::string& body, int width, int height);

// ---- dot.cpp ----------------------------------------------------------------------------------

/// Writes the diagram as Graphviz DOT: one node per block (id, type, the parameters the graph
/// sets), one edge per connection (port names and width).
void write_dot(std::ostream& out, const Diagram& d, const GraphSpec& spec);

// ---- schema.cpp -------------------------------------------------------------------------------

/// A message of the lower layers with the options they name (text.hpp's k...Option) given as
/// this program's flags: "(`max_buffer_bytes`)" -> "(--max-buffer-mb)".
std::string cli_text(std::string text);

/// A parameter's doc with its declared type and limits: "time constant, s; number > 0".
std::string described(const ParamSpec& p);

/// The JSON Schema of a declared parameter's value (empty for ParamType::kAny).
json param_schema(const ParamSpec& p);

/// The JSON Schema (draft-07) of graph format v1, with every registered type's parameters.
json graph_schema(const Registry& registry);

/// `blockflow blocks --json`: every block type (name, origin, doc, ports, parameters with their
/// defaults) in name order, and the plugins that were not loaded with the reason.
json blocks_json(const Registry& registry);

// ---- progress.cpp -----------------------------------------------------------------------------

/// True when stderr is a terminal.
bool stderr_is_terminal();

/// Redraws the one-line progress of `blockflow study` on stderr: runs done of all, failed,
/// runs/s and time left.
void print_study_progress(const study::Progress& p);

/// A one-line progress bar on a terminal: percent, simulated time, steps/s, time left.
/// Silent for the first 0.3 s; redraws at most 5 times a second; clears itself when done.
class ProgressBar {
 public:
  ProgressBar(std::FILE* out, const BuildInfo& info);
  ~ProgressBar() { clear(); }
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  /// RunOptions::progress: simulated time t and the fraction of steps done.
  void update(double t, double fraction);
  /// Erases the bar (if drawn).
  void clear();
  /// How often Diagram::run should call update(), in major steps.
  static std::int64_t every(const BuildInfo& info);

 private:
  std::FILE* out_;
  BuildInfo info_;
  std::chrono::steady_clock::time_point start_, last_;
  bool drawn_ = false;
};

/// Everything `blockflow run --json` prints: status, steps, times, files, metrics reports.
struct RunRecord {
  std::string graph, status = "completed", error;
  const Diagram* diagram = nullptr;
  const RunSummary* summary = nullptr;
  std::filesystem::path out_dir;
  std::vector<std::filesystem::path> plots;
  double build_seconds = 0, run_seconds = 0, plot_seconds = 0;
};
json run_record_json(const RunRecord& r);

// ---- run.cpp ----------------------------------------------------------------------------------

/// Where and how much a build may write and allocate: `run` and `validate` take the same, so
/// validate builds the graph as run would.
struct BuildFlags {
  std::string out_dir;  ///< "": out/<graph name> (default_output_dir)
  bool allow_outside = false;
  double max_buffer_mb = 1024;
};

/// The build options of `b` for the graph file `graph`; fills in the default output folder.
BuildOptions build_options(BuildFlags& b, const std::string& graph);

/// `spec` with every `--set KEY=JSON` of `sets` applied. @throws GraphError.
void apply_sets(GraphSpec& spec, const std::vector<std::string>& sets, const Registry& registry);

/// `blockflow validate`: builds the graph as `run` with these flags would, and checks its
/// plots. @throws GraphError.
std::unique_ptr<Diagram> validate_graph(const GraphSpec& spec, const Registry& registry,
                                        BuildFlags& flags, const std::string& graph);
/// The line `blockflow validate` prints for a graph that is accepted, without its newline.
std::string validate_line(const std::string& graph, const Diagram& d);

/// One `blockflow run`: made ready by the constructor (built, its plots checked, its output
/// folder made and locked), then run() once. Every front end (the CLI, `blockflow serve`) runs
/// graphs through it.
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
  const GraphSpec& spec() const { return spec_; }
  const std::filesystem::path& out_dir() const { return record_.out_dir; }

  /// Runs the diagram, writes metrics.json and draws the plots. A failed plot does not throw:
  /// the record says "plot_failed" and plot_status() gives the exit status (2 or 1).
  /// @throws RunError when the run fails (the reports are then cleared).
  const RunRecord& run(const RunOptions& options);
  const RunRecord& record() const { return record_; }
  int plot_status() const { return plot_status_; }
  /// Lets go of the output folder's lock (held from the constructor on): another run may then
  /// write the folder.
  void unlock() { lock_.reset(); }

 private:
  GraphSpec spec_;
  std::unique_ptr<Diagram> diagram_;
  std::unique_ptr<OutputLock> lock_;
  RunSummary summary_;
  RunRecord record_;
  bool draw_ = false;
  int plot_status_ = 0;
};

}  // namespace blockflow::cli
