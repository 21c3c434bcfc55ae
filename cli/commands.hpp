// The blockflow command line's commands over the application layer (app/, blockflow/app/*.hpp),
// which does the work every front end shares. What is here is the command line's own: its
// option names in messages, its exit statuses, the progress shown on a terminal, its printing.
//   main.cpp      the arguments: which command, with which options
//   commands.cpp  run, validate, blocks, dot, plot: what each prints
//   study.cpp     `blockflow study STUDY`, on threads and across MPI ranks
//   serve.cpp     `blockflow serve`: the workbench, an HTTP server for the page under web/
//   progress.cpp  the progress bars of `run` and `study` on a terminal
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>

#include "blockflow/app/graph_run.hpp"
#include "blockflow/app/plots.hpp"
#include "blockflow/app/study_job.hpp"
#include "blockflow/diagram.hpp"
#include "blockflow/study.hpp"

namespace blockflow::cli {

inline constexpr int kExitRunFailed = 1;
inline constexpr int kExitBadInput = 2;

/// A message of the lower layers with the options they name (text.hpp's k...Option) given as
/// this program's flags: "(`max_buffer_bytes`)" -> "(--max-buffer-mb)".
std::string cli_text(std::string text);

/// The line the program prints for an exception, as every command prints it: a GraphError's
/// own line (file: pointer: message), "blockflow: " and the text of any other.
std::string error_line(const std::exception& e);
/// The exit status for an exception: 2 for bad input (GraphError), 1 for any other.
int exit_status(const std::exception& e);

/// The flag that SIGINT and SIGTERM set from now on, for RunOptions::stop and StudyOptions::stop.
std::atomic<bool>& stop_on_signals();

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

/// A run's record as `blockflow run --json` prints it, its error in this program's words.
json record_json(const app::RunRecord& r);

// ---- commands.cpp ------------------------------------------------------------------------------

/// A graph and its overrides, as `run`, `validate` and `dot` take them.
struct GraphArgs {
  std::string graph;
  std::vector<std::string> sets;
};

struct RunArgs {
  GraphArgs graph;
  app::BuildFlags build;
  bool quiet = false, json = false, plots = true;
};

/// `blockflow run`, `validate`, `dot`, `blocks` and `plot`: each prints what it did (or the
/// error) and gives the exit status.
int run_command(RunArgs args, const Registry& registry);
int validate_command(GraphArgs graph, app::BuildFlags build, const Registry& registry);
int dot_command(GraphArgs graph, app::BuildFlags build, const Registry& registry);
enum class BlocksFormat { kText, kMarkdown, kSchema, kJson };
int blocks_command(BlocksFormat format, const Registry& registry);
int plot_command(app::PlotRequest request);

// ---- study.cpp ----------------------------------------------------------------------------------

struct StudyArgs {
  app::StudyRequest request;
  bool quiet = false, json = false;
};

/// `blockflow study`: the exit status. Started by mpirun (or srun) as several ranks, it joins
/// MPI and spreads the runs over them; only rank 0 writes and prints.
int study_command(StudyArgs args, const Registry& registry, int& argc, char**& argv);

// ---- serve.cpp ----------------------------------------------------------------------------------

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

}  // namespace blockflow::cli
