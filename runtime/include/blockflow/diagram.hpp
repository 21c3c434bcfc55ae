// From a graph (a JSON file or a DiagramBuilder) to a runnable Diagram.
//
//   GraphSpec spec = load_graph("g.json");     // parse, check the top-level shape
//   apply_override(spec, "delay.delay=0.3");   // optional --set
//   auto d = Diagram::build(spec, registry, {.output_dir = "out"});  // every check happens here
//   RunSummary s = d->run();
//
// Diagram::build is the single validation point: block types and parameters, ports, drivers,
// widths and algebraic loops are all checked there; after it, the stepping loop trusts its data.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "blockflow/solver.hpp"

namespace blockflow {

inline constexpr const char* kGraphFormat = "blockflow-graph/1";

/// The keys a graph's "simulation" object may hold (docs/graph-format.md).
inline const std::vector<std::string>& simulation_keys() {
  static const std::vector<std::string> keys = {"t_start", "t_end", "dt",      "solver",
                                                "rtol",    "atol",  "max_step"};
  return keys;
}

/// A parsed graph document and the file it came from (for error messages).
struct GraphSpec {
  json doc;
  std::string file;
  /// The block ids in the order the document writes them (json objects keep theirs sorted):
  /// the order of the run's reports. Empty for a document not parsed from text: ids sorted.
  std::vector<std::string> block_order;
};

/// Parses a graph file. @throws GraphError (with line and column for malformed JSON).
GraphSpec load_graph(const std::filesystem::path& path);
/// The most a graph or study file may hold: 64 MiB (a graph of 10 000 blocks is about 2 MiB).
inline constexpr std::uintmax_t kMaxDocumentBytes = std::uintmax_t{64} << 20;
/// The text of a document the user names (a graph or study file; `kind` says which, for the
/// errors): a regular file of at most kMaxDocumentBytes, read without waiting (a FIFO or a
/// device is refused, not read). @throws GraphError for an empty name, a directory, a file that
/// is not regular, too large, or cannot be read.
std::string read_document(const std::filesystem::path& path, const std::string& kind);
/// Parses graph text; `file` names it in errors.
GraphSpec parse_graph(const std::string& text, const std::string& file);
/// Applies "<block>.<param>=<json>" or "simulation.<key>=<json>" (a value that is not JSON is
/// taken as a string). With a registry, an unknown parameter name is refused here.
/// @throws GraphError.
void apply_override(GraphSpec& spec, const std::string& assignment,
                    const Registry* registry = nullptr);
/// Where apply_override puts `key`'s value in the graph document ("/blocks/<id>/params/<p>",
/// "/simulation/<key>"), with the same checks, writing nothing. @throws GraphError.
json::json_pointer override_pointer(const GraphSpec& spec, const std::string& key,
                                    const Registry* registry = nullptr);

struct BuildOptions {
  std::filesystem::path output_dir = ".";
  /// Folder that relative source paths (csv_source) resolve against; by default the folder of
  /// the graph file.
  std::optional<std::filesystem::path> input_dir;
  /// The most the run may take for what grows with the graph, every block's buffers, the
  /// signals and the states together (MemoryBudget; the CLI's --max-buffer-mb).
  std::size_t max_buffer_bytes = std::size_t{1} << 30;
  bool allow_outside_paths = false;
  /// Every sink keeps its rows in memory (recording()) and writes no file (BuildInfo::in_memory).
  bool in_memory = false;
  /// Files the caller writes itself in output_dir (name -> who, for messages), which no sink or
  /// plot may write, e.g. {"metrics.json", "the run's metrics report"}.
  std::vector<std::pair<std::string, std::string>> reserved_outputs;
};

struct RunOptions {
  /// Polled once per major step; when it becomes true the run stops as interrupted.
  const std::atomic<bool>* stop = nullptr;
  /// Called about every `progress_every` major steps with (t, fraction done).
  std::function<void(double, double)> progress;
  std::int64_t progress_every = 0;
  /// Fixed step: estimate the run's error by step doubling (RunSummary::accuracy), some 200
  /// steps of a run taken again as two halves: at most 3% more evaluations, 0.25% on a run of
  /// 160 000 steps. Off, the
  /// run makes exactly the calls of its evaluation plan (the tests of the plan count them).
  bool estimate_error = true;
};

struct RunSummary {
  RunStatus status = RunStatus::kCompleted;
  std::int64_t steps = 0;  ///< major steps taken (accepted solver steps)
  double t_final = 0;
  double wall_seconds = 0;
  std::vector<std::filesystem::path> output_files;
  /// (block id, Reporter::summary()) of every block that reports one, in the graph's order (that
  /// in which its "blocks" object is written, GraphSpec::block_order).
  std::vector<std::pair<std::string, json>> reports;
  /// What the solver did and how accurate it says the run is.
  SolverReport accuracy;
  /// One line when the accuracy estimate of a fixed-step run is over kAccuracyWarning (naming
  /// the block, the state and a step or solver that would do); empty otherwise.
  std::string accuracy_warning;
};

/// The report as JSON: {"solver", "variable_step", "steps", "rejected_steps", "evaluations",
/// "jacobians", "error_estimate", "error_kind", "worst_block", "worst_state", and "rtol",
/// "atol" (variable step) or "suggested_dt" (a fixed step over the warning threshold)}.
json accuracy_json(const SolverReport& r);
/// One line for people: "rk45 (rtol 1e-08, atol 1e-10): 812 steps, 9 rejected, 5748
/// evaluations; achieved 0.41 of the tolerance (worst: block 'diff' state 3)".
std::string accuracy_line(const SolverReport& r);

/// One entry of the graph's optional top-level "plots" array, as checked by the builder: a figure
/// to render from a sink's CSV file after a completed run (by the CLI; the library draws nothing).
struct PlotSpec {
  std::string csv;                   ///< a sink's file, relative to the output folder
  std::string out;                   ///< the figure, .png or .svg, relative to the output folder
  std::vector<std::string> columns;  ///< columns (or column groups) to draw; empty: all
  std::string title;                 ///< empty: the CSV file's name
  std::string pointer;               ///< "/plots/<i>", for messages
  std::string sink;                  ///< the id of the block that writes csv
};

/// A connection as the builder resolved it, for pictures and tools (not used while stepping).
struct ConnectionInfo {
  std::string from_block, from_port, to_block, to_port;
  int width = 0;            ///< resolved width of the signal
  bool feedthrough = true;  ///< the input feeds straight through to its block's outputs
  std::size_t index = 0;    ///< position in /connections
};

class Solver;
class BlockArena;
class EvaluationPlan;
class Timetable;
class StageSystem;
class VariableStepSolver;

class Diagram {
 public:
  /// Builds and validates. @throws GraphError naming the file and JSON location.
  static std::unique_ptr<Diagram> build(const GraphSpec& spec, const Registry& registry,
                                        const BuildOptions& options = {});
  ~Diagram();
  Diagram(const Diagram&) = delete;
  Diagram& operator=(const Diagram&) = delete;

  /// Runs from t_start to t_end. Can be called again: every run starts from the initial state.
  /// @throws RunError on divergence or a failing block (outputs are then marked partial).
  RunSummary run(const RunOptions& options = {});

  const BuildInfo& info() const { return info_; }
  const std::string& solver_name() const { return settings_.name; }
  const SolverSettings& solver_settings() const { return settings_; }
  /// Block ids in evaluation order.
  std::vector<std::string> schedule() const;
  std::size_t num_blocks() const { return nodes_.size(); }
  std::size_t num_states() const { return x_.size(); }
  std::size_t num_signals() const { return signals_.size(); }
  /// @throws Error for an unknown id.
  Block& block(const std::string& id);
  const Block& block(const std::string& id) const;
  const std::string& block_type(const std::string& id) const;
  /// The recording of a sink that keeps one (memory_sink; every sink when built in_memory).
  /// @throws Error otherwise.
  const Recording& recording(const std::string& id) const;
  /// Every connection with its resolved width, in the graph's order.
  const std::vector<ConnectionInfo>& connections() const { return connections_; }
  /// Runs of consecutive like blocks that a stage or major step evaluates in one call (make_block),
  /// summed over the evaluation plan's call lists.
  std::size_t num_batches() const;
  /// The graph's "plots" entries, checked for shape and paths.
  const std::vector<PlotSpec>& plots() const { return plots_; }

 private:
  struct Node {
    std::string id, type, origin;
    BlockPtr block;
    std::vector<ConstVec> in;
    std::vector<Vec> out;
    std::size_t x_offset = 0, nx = 0;
  };
  friend class DiagramAssembler;
  Diagram();

  std::size_t index_of(const std::string& id) const;
  /// Derives the evaluation plan and the clock of the periodic updates from the nodes (the
  /// end of the build). @throws GraphError naming a block whose sample times a fixed-step run
  /// cannot hit.
  void plan(const std::string& file);
  /// The steps of a fixed-step or a variable-step run, from the major step at t_start on;
  /// `k` counts the steps taken, `t` is the time reached.
  void run_fixed(const RunOptions& options, RunSummary& summary, std::int64_t& k, double& t,
                 double& failing_t);
  void run_variable(const RunOptions& options, RunSummary& summary, std::int64_t& k, double& t,
                    double& failing_t);
  /// Fixed step: the step from t just taken (from check_.before) again as two half steps, into
  /// the estimate of the local errors.
  void check_step(StageSystem& system, double t, double h);
  /// The block and index in it of state i of the diagram.
  std::pair<const Node*, std::size_t> state_owner(std::size_t i) const;
  /// Fills summary.accuracy (and the warning) from the solver's counts and estimates.
  void report_accuracy(RunSummary& summary) const;
  /// Throws RunError naming the first non-finite state or output (the slow path, out of line).
  [[noreturn, gnu::cold, gnu::noinline]] void report_non_finite(double t) const;

  BuildInfo info_;
  MemoryBudget budget_{0};  // the run's buffers, charged by the build; info_.budget points here
  std::vector<ConnectionInfo> connections_;  // described by the builder; never read by run()
  std::vector<PlotSpec> plots_;
  SolverSettings settings_;
  std::unique_ptr<Solver> solver_;                // fixed step
  std::unique_ptr<VariableStepSolver> variable_;  // variable step
  std::unique_ptr<Timetable> timetable_;          // the periodic updates' clock
  double max_step_ = HUGE_VAL;  // the settings' and the blocks' (Block::max_step) least
  /// Fixed step: the step-doubling estimate of the local errors (diagram.cpp), per state.
  struct ErrorCheck {
    std::int64_t every = 0;  // steps between checks
    // Per state: local (the largest estimate so far, relative to the state's size then, at
    // least 1), floor (the rounding it is known to, kRoundingFloor times
    // Block::state_scale().rounding), memory (s).
    std::vector<double> before, half, local, floor, memory;
    std::int64_t checks = 0;
  } check_;
  std::unique_ptr<BlockArena> arena_;                        // the blocks' storage; outlives nodes_
  std::vector<Node> nodes_;                                  // in evaluation order
  std::vector<double> signals_;                              // every output port, contiguous
  std::vector<double> x_;                                    // every continuous state, contiguous
  std::unordered_map<std::string, std::size_t> node_index_;  // id -> its place in nodes_
  std::vector<std::size_t> graph_order_;  // nodes_ in the graph's order (GraphSpec::block_order)
  /// Which calls the stepping loop makes where (runtime/src/evaluation_plan.hpp).
  std::unique_ptr<EvaluationPlan> plan_;
};

}  // namespace blockflow
