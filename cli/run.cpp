// `blockflow run` and `blockflow validate` as functions, so that every front end (the command
// line, `blockflow serve`) builds, checks and runs a graph the same way and says the same words.
#include <system_error>

#include "blockflow/params.hpp"
#include "commands.hpp"

namespace blockflow::cli {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

BuildOptions build_options(BuildFlags& b, const std::string& graph) {
  if (b.out_dir.empty()) b.out_dir = default_output_dir(graph).string();
  return {.output_dir = b.out_dir,
          .max_buffer_bytes = max_buffer_bytes(b.max_buffer_mb),
          .allow_outside_paths = b.allow_outside,
          .reserved_outputs = run_reserved_outputs()};
}

void apply_sets(GraphSpec& spec, const std::vector<std::string>& sets, const Registry& registry) {
  for (const auto& s : sets)
    apply_override(spec, s, &registry);
}

std::unique_ptr<Diagram> validate_graph(const GraphSpec& spec, const Registry& registry,
                                        BuildFlags& flags, const std::string& graph) {
  auto d = Diagram::build(spec, registry, build_options(flags, graph));
  check_graph_plots(*d, spec.file, flags.out_dir);
  return d;
}

std::string validate_line(const std::string& graph, const Diagram& d) {
  return graph + ": ok (" + std::to_string(d.num_blocks()) + " blocks, " +
         std::to_string(d.num_states()) + " states, " + std::to_string(d.info().steps) +
         " steps of " + d.solver_name() + ")";
}

GraphRun::GraphRun(GraphSpec spec, const Registry& registry, BuildFlags flags, std::string graph,
                   bool plots, std::chrono::steady_clock::time_point started)
    : spec_(std::move(spec)) {
  const BuildOptions build = build_options(flags, graph);
  diagram_ = Diagram::build(spec_, registry, build);
  record_ = {.graph = std::move(graph), .diagram = diagram_.get(), .out_dir = flags.out_dir};
  record_.build_seconds = seconds_since(started);
  draw_ = plots && !diagram_->plots().empty();
  if (draw_) check_graph_plots(*diagram_, spec_.file, flags.out_dir);
  if (draw_ && find_gnuplot().empty())
    throw RunError("the graph declares " + std::to_string(diagram_->plots().size()) +
                   " plots, but " + why_no_gnuplot() + "; --no-plots runs without them");
  std::error_code ec;
  std::filesystem::create_directories(flags.out_dir, ec);
  if (ec) throw RunError("cannot create output folder '" + flags.out_dir + "': " + ec.message());
  // before anything in the folder is removed or written
  lock_ = std::make_unique<OutputLock>(flags.out_dir);
}

GraphRun::~GraphRun() = default;

const RunRecord& GraphRun::run(const RunOptions& options) {
  const auto t_run = std::chrono::steady_clock::now();
  try {
    summary_ = diagram_->run(options);
  } catch (const RunError&) {
    write_reports(record_.out_dir, {}, /*completed=*/false);  // no earlier run's metrics beside
    throw;                                                    // the .partial files
  }
  record_.run_seconds = seconds_since(t_run);
  record_.summary = &summary_;
  RunSummary& s = summary_;
  if (s.status != RunStatus::kFailed)
    if (auto m = write_reports(record_.out_dir, s.reports, s.status == RunStatus::kCompleted);
        !m.empty())
      s.output_files.push_back(m);
  // The graph's figures; a failure is reported after the run's own summary.
  std::string plot_error;
  if (draw_ && s.status == RunStatus::kCompleted) {
    const auto t_plot = std::chrono::steady_clock::now();
    try {
      record_.plots = render_graph_plots(*diagram_, spec_.file, record_.out_dir);
    } catch (const GraphError& e) {
      plot_error = cli_text(e.what());
      plot_status_ = 2;
    } catch (const std::exception& e) {
      plot_error = "blockflow: " + printable_line(cli_text(e.what()));
      plot_status_ = 1;
    }
    record_.plot_seconds = seconds_since(t_plot);
  }
  if (s.status == RunStatus::kInterrupted) record_.status = "interrupted";
  if (plot_status_) {
    record_.status = "plot_failed";
    record_.error = plot_error;
  }
  return record_;
}

}  // namespace blockflow::cli
