// Studies: many runs of one graph, over a grid of parameter values and Monte Carlo replicates,
// with the metrics of every run and their statistics per point (docs/study-format.md).
//
//   Registry registry = ...;                       // built-ins and plugins, loaded once
//   StudySpec study = load_study("s.json", registry);  // every key checked before any run
//   StudyResult r = run_study(study, registry, {.jobs = 2, .out_dir = "out/s"});
//
// The graph is parsed once; each run is its own Diagram built from it with the run's overrides,
// on a pool of threads. A run's numbers depend only on the study and the run's index (its
// seeds are derived from both), never on the number of threads or the order runs finish in, so
// runs.csv and summary.csv are byte-identical however the study ran.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "blockflow/diagram.hpp"

namespace blockflow::study {

inline constexpr const char* kStudyFormat = "blockflow-study/1";

/// One varied dimension: a grid key (one key), or a zip group (keys whose values vary together).
struct Axis {
  std::vector<std::string> keys;          ///< "<block>.<param>" or "simulation.<key>"
  std::vector<std::string> pointers;      ///< each key's JSON pointer in the study file
  std::vector<std::vector<json>> values;  ///< values[i][k]: key k's value at step i
  std::size_t size() const { return values.size(); }
};

/// An override of one run: a key and its JSON value.
using Override = std::pair<std::string, json>;

/// Tuning: at each point, a 1-D bounded minimisation (Brent's method) of a metric's mean over
/// the replicates, over one more key.
struct Minimize {
  std::string metric;  ///< one of StudySpec::metric_columns
  std::size_t metric_index = 0;
  std::string key;        ///< the key minimised over
  double lo = 0, hi = 0;  ///< its bounds, hi - lo finite
  bool log = false;       ///< search in log10 of the key
  /// The key is an integer parameter (its block refuses a value with a fraction): the search
  /// tries the integers of [lo, hi] only.
  bool integer = false;
  double tol = 0.01;  ///< the argument's tolerance, a fraction of the (log) interval
  std::size_t max_evaluations = 100;
};

/// A figure drawn after the study: the mean of a metric against a varied key, with its 95%
/// interval as error bars, one line per value of another key.
struct StudyPlot {
  std::string x, y, series;  ///< keys and a metric column; series "" for one line
  bool log_x = false, log_y = false;
  std::string out;      ///< .png or .svg, in the study's output folder
  std::string title;    ///< "" : y against x
  std::string pointer;  ///< "/plots/<i>", for messages
};

/// A parsed and checked study file.
struct StudySpec {
  std::string file;        ///< the study file, for messages
  std::string name;        ///< its stem: out/<name>/ by default
  json doc;                ///< the study file as written
  GraphSpec graph;         ///< the graph, parsed once, with the study's `set` applied
  std::string graph_path;  ///< `graph` as written in the study
  std::vector<Axis> axes;  ///< the grid's keys in the file's order, then the zip groups
  std::int64_t replicates = 1;
  std::uint64_t seed = 0;
  std::vector<std::string> seeds;  ///< the keys that get a per-run seed
  bool keep_outputs = false;
  /// The blocks that record (sinks): left out of every run unless keep_outputs.
  std::vector<std::string> sinks;
  /// One column per metric, "<metrics id>.<estimate column>.<statistic>", in the graph's order.
  std::vector<std::string> metric_columns;
  std::optional<Minimize> minimize;
  std::vector<StudyPlot> plots;

  /// The graph as every run starts from it: without the sinks, unless keep_outputs.
  GraphSpec run_graph() const;
  /// The graph without its sinks, whatever keep_outputs says.
  GraphSpec graph_without_sinks() const;
  std::size_t points() const;
  /// The runs of a grid study; with `minimize`, the most it may take (every point using
  /// max_evaluations): run (p max_evaluations + e) replicates + r is replicate r of
  /// evaluation e at point p.
  std::size_t runs() const;
  /// The varied keys, in the order of runs.csv's columns.
  std::vector<std::string> varied_keys() const;
  /// The overrides of point `p` (0 <= p < points()), one per varied key; the last axis varies
  /// fastest.
  std::vector<Override> point(std::size_t p) const;
  /// The seed that run `run` gives seed key `k`: in [0, 2^53), a function of `seed`, `run` and
  /// `k` alone.
  std::uint64_t run_seed(std::size_t run, std::size_t k) const;
};

class Distribution;

struct Progress {
  std::size_t done = 0, failed = 0, total = 0;
  double seconds = 0;  ///< since the study started
};

struct StudyOptions {
  std::size_t jobs = 0;           ///< threads; 0: one per core
  std::filesystem::path out_dir;  ///< where runs.csv, summary.csv, study.json go
  std::size_t max_buffer_bytes = std::size_t{1} << 30;  ///< each run's budget (--max-buffer-mb)
  bool allow_outside_paths = false;         ///< let keep_outputs' sinks write outside their folders
  bool resume = false;                      ///< keep the runs of runs.csv.partial, run the rest
  const std::atomic<bool>* stop = nullptr;  ///< polled by every run; true: stop the study
  std::function<void(const Progress&)> progress;  ///< after each run, from the finishing thread
  /// Several processes (MPI): rank 0 writes the files, the others only run (nullptr: this
  /// process alone).
  Distribution* distribution = nullptr;
};

/// What parse_study throws when its `stop` flag is set during the check: nothing is wrong with
/// the study, the caller asked to stop (Ctrl-C).
class CheckInterrupted : public std::runtime_error {
 public:
  CheckInterrupted() : std::runtime_error("the study's check was interrupted") {}
};

/// Reads and checks a study file: its shape, and every key and value against the graph (each
/// value of each axis is built into the graph once, within options.max_buffer_bytes, writing
/// nothing), before any run. With options.out_dir, also what the study would write there, by
/// the checks of `blockflow run`'s output folder (check_outputs). options.stop, when given, is
/// polled before each build of the check. The study file and its graph are read by
/// read_document: regular files of at most kMaxDocumentBytes.
/// @throws GraphError naming the study file and the JSON pointer of what is wrong.
/// @throws CheckInterrupted once `*options.stop` is true.
StudySpec load_study(const std::filesystem::path& path, const Registry& registry,
                     const StudyOptions& options = {});
/// The same from the study's text; `file` names it and relative graph paths resolve against
/// its folder.
StudySpec parse_study(const std::string& text, const std::string& file, const Registry& registry,
                      const StudyOptions& options = {});

/// The files a study writes in its output folder (name -> what it is), besides the figures of
/// its plots and, with keep_outputs, the folder runs/.
const std::vector<std::pair<std::string, std::string>>& study_outputs();

/// What a study writes in options.out_dir, checked as `blockflow run` checks its output folder
/// (Diagram::build with the study's files as reserved outputs): a folder that is a file, or that
/// a symbolic link takes out of the working folder (unless allow_outside_paths); a folder where
/// one of its files goes; the graph or the study file among its files; with keep_outputs, a
/// runs/ that is not a folder of its own, and the sinks' files in runs/<run>/.
/// @throws GraphError.
void check_outputs(const StudySpec& study, const Registry& registry, const StudyOptions& options);

/// What makes a study the same study, for --resume and for the ranks of a distribution: the
/// study as normalised (what changes no run left out: description, plots), the graph as parsed,
/// the SHA-1 of every plugin file whose block types the graph uses, and blockflow's version.
json study_identity(const StudySpec& study, const Registry& registry);
/// Refuses `now`, the identity of `study`, unless it is `was`, that of `other` (a phrase: "the
/// study of 'out/runs.csv.partial'"), with one line naming the first thing that differs (its
/// JSON pointer in the study file) and then `fix`. @throws GraphError.
void check_same_study(const StudySpec& study, const json& was, const json& now,
                      const std::string& other, const std::string& fix);

/// Calls f(column, value) for every statistic of a metrics block's report (Reporter::summary(),
/// a RunSummary report): column "<id>.<estimate column>.<statistic>", as runs.csv names it.
/// Reports of other blocks have none.
void for_each_metric(const std::string& id, const json& report,
                     const std::function<void(const std::string& column, const json& value)>& f);

/// What happened to one run.
inline constexpr double kRunNaN = std::numeric_limits<double>::quiet_NaN();

struct RunResult {
  std::size_t run = 0;
  std::size_t point = 0, replicate = 0;
  json over;                        ///< with minimize: the value of the key minimised over
  std::string status;               ///< "ok", "failed" or "diverged"
  std::int64_t steps = 0;           ///< major steps taken
  std::int64_t rejected = 0;        ///< steps the error control refused (variable step)
  std::int64_t evaluations = 0;     ///< derivative evaluations of the diagram
  double error_estimate = kRunNaN;  ///< SolverReport::error_estimate; NaN for a failed run
  std::vector<double> metrics;      ///< one per StudySpec::metric_columns; NaN where none
  std::string error;                ///< why, when not ok
  double seconds = 0;               ///< build and run, wall clock (study.json only)
};

/// The statistics of one metric at one point, over its replicates' finite values.
struct Statistics {
  std::size_t n = 0;
  double mean = 0, std = 0, ci95_low = 0, ci95_high = 0;  ///< std and the interval need n >= 2
};
/// The moments of values added one at a time, in constant memory: their sum, and the sums of
/// their differences from the first one and of those squared (no cancellation of large sums).
/// The sums are kept in units of `scale`, a power of two about the largest |value| added, so
/// that no finite values overflow them (40 values of 5.8e306 have the mean 5.8e306); scaling by
/// a power of two is exact, so they are the plain sums to the last bit where those neither
/// overflow nor fall below the smallest normal double.
struct Moments {
  std::size_t n = 0;
  double scale = 1;                ///< a power of two, at least half the largest |value|
  double shift = 0;                ///< the first value
  double sum = 0, d1 = 0, d2 = 0;  ///< in units of scale (d2 of its square)
  double lo = 0, hi = 0;           ///< the smallest and the largest value
  /// @pre v is finite.
  void add(double v);
  /// Mean, sample standard deviation and the Student t 95% interval of the mean.
  Statistics statistics() const;
};
/// The same of `values`.
Statistics statistics(const std::vector<double>& values);

/// How a study's runs are spread over processes (MPI ranks, mpi_distribution()): rank 0 hands
/// out the work, keeps runs.csv.partial and writes the files; every other rank takes tasks from
/// it, runs them on its own threads and sends each result back as it finishes. The messages are
/// the runner's (JSON text); a Distribution only carries them.
class Distribution {
 public:
  virtual ~Distribution() = default;
  virtual int rank() const = 0;
  virtual int ranks() const = 0;
  /// The reply to one message from rank `from`, and whether to go on serving.
  using Handler = std::function<std::pair<std::string, bool>(int from, const std::string& message)>;
  /// Rank 0: answers the other ranks' messages, one at a time, until `handler` says to stop.
  virtual void serve(const Handler& handler) = 0;
  /// The other ranks: sends `message` to rank 0 and waits for its reply. Safe from several
  /// threads (they take turns).
  virtual std::string ask(const std::string& message) = 0;
  /// Every rank calls it once, together (a collective): rank 0's `text`.
  virtual std::string broadcast(const std::string& text) = 0;
  /// Every rank calls it once, together (a collective): the lowest rank for which `failed` is
  /// true, or -1 when it is false on every rank. So that one rank, not each, says why a study
  /// cannot start.
  virtual int first_failed(bool failed) = 0;
  /// Ends every rank with exit status `code`: for a failure of one rank that the others would
  /// wait for forever.
  [[noreturn]] virtual void abort(int code) = 0;
};

/// Whether a launcher (mpirun, srun) started this process as one of several ranks.
bool launched_by_mpi();
/// Joins MPI (MPI_Init_thread; MPI_Finalize when the result is destroyed): the distribution over
/// MPI_COMM_WORLD, or nullptr when it has one rank. @throws Error when blockflow was built
/// without MPI.
std::unique_ptr<Distribution> mpi_distribution(int* argc, char*** argv);

/// One line of a study plot: (x, mean, ci95 low, ci95 high) by x, and its legend. Points whose
/// metric has no value are left out; with fewer than two values the interval is the mean.
struct PlotLine {
  std::string label;
  std::vector<std::array<double, 4>> points;
};

/// The result of the minimisation at one point: the best value tried. Not converged when the
/// search used max_evaluations before it met its tolerance: the best point found then.
struct MinimizeResult {
  std::size_t point = 0;
  double argmin = 0, minimum = 0;  ///< minimum NaN when no value tried had a completed run
  std::size_t evaluations = 0;
  bool converged = true;
};

/// One row of summary.csv: a point (with minimize, a value tried at a point) and the statistics
/// of each metric over its replicates.
struct PointSummary {
  std::size_t point = 0;
  json over;                        ///< with minimize: the value tried
  std::size_t n = 0;                ///< replicates that completed
  std::vector<Statistics> metrics;  ///< one per StudySpec::metric_columns
};

/// What a study did. The runs themselves are in runs.csv, written in run order as they are done:
/// memory does not grow with the number of runs (only the per-point statistics are held).
struct StudyResult {
  std::size_t done = 0;                    ///< runs finished (made, or kept from before)
  std::vector<PointSummary> points;        ///< summary.csv's rows, when complete
  std::vector<MinimizeResult> minima;      ///< with minimize: one per point
  std::size_t failed = 0;                  ///< runs not ok
  std::optional<RunResult> first_failure;  ///< the failed run of the lowest index
  bool interrupted = false;  ///< stopped before every run was done (files left .partial)
  /// --resume found the study complete (runs.csv, and study.json of the same study): nothing
  /// was run or written; done, failed and files are those of the folder.
  bool complete_before = false;
  std::size_t resumed = 0;  ///< runs taken from an earlier runs.csv.partial
  double seconds = 0;
  std::vector<std::filesystem::path> files;  ///< written, complete
  /// On a rank other than 0 of a distribution: only the runs made here, and no files.
  bool worker = false;
  /// On rank 0 (or alone): the runs each rank made, those kept from before left out.
  std::vector<std::size_t> runs_by_rank;
};

/// Runs every run of `study` not done yet and writes runs.csv, summary.csv and study.json into
/// options.out_dir (each as .partial until complete, runs.csv.partial row by row as runs
/// finish). @throws GraphError for a runs.csv.partial that --resume cannot read, RunError when
/// a file cannot be written.
StudyResult run_study(const StudySpec& study, const Registry& registry,
                      const StudyOptions& options = {});

/// The lines of `plot` from a completed study's runs.
std::vector<PlotLine> plot_lines(const StudySpec& study, const StudyResult& result,
                                 const StudyPlot& plot);

}  // namespace blockflow::study
