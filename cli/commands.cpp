// The command line's commands: each runs through the application layer (blockflow/app) and
// prints what it did in this program's words, or the one line that says why it could not.
#include "commands.hpp"

#include <csignal>
#include <iostream>
#include <optional>

#include "blockflow/app/block_docs.hpp"
#include "blockflow/app/dot.hpp"
#include "blockflow/text.hpp"

namespace blockflow::cli {
namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) {
  g_stop.store(true);
}

GraphSpec load(const GraphArgs& g, const Registry& registry) {
  GraphSpec spec = load_graph(g.graph);
  app::apply_sets(spec, g.sets, registry);
  return spec;
}

/// Runs `command`; an exception is printed as its one line and becomes the exit status.
template <class F>
int reporting(F&& command) {
  try {
    return command();
  } catch (const std::exception& e) {
    std::cerr << error_line(e) << "\n";
    return exit_status(e);
  }
}

}  // namespace

std::string cli_text(std::string text) {
  static constexpr std::pair<std::string_view, std::string_view> kFlags[] = {
      {kBufferLimitOption, "--max-buffer-mb"},
      {kOutsidePathsOption, "--allow-outside-paths"},
      {kPluginPathOption,
       "--plugin-path DIR; `blockflow blocks --plugin-path DIR` lists what loads"},
      {kSetOption, "--set"},
      {kResumeOption, "--resume"},
      {kOutDirOption, "--out"},
      {kJobsOption, "--jobs"},
      {kNoPlotsOption, "--no-plots"}};
  return rename_options(std::move(text), kFlags);
}

std::string error_line(const std::exception& e) {
  if (dynamic_cast<const GraphError*>(&e)) return cli_text(e.what());
  // blockflow's own text is one line already; any other's is not checked
  if (dynamic_cast<const Error*>(&e)) return "blockflow: " + cli_text(e.what());
  return "blockflow: " + printable_line(cli_text(e.what()));
}

int exit_status(const std::exception& e) {
  return dynamic_cast<const GraphError*>(&e) ? kExitBadInput : kExitRunFailed;
}

std::atomic<bool>& stop_on_signals() {
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  return g_stop;
}

json record_json(const app::RunRecord& r) {
  json j = app::run_record_json(r);
  if (r.plot_status)
    j["error"] = (r.plot_status == kExitBadInput ? "" : "blockflow: ") + cli_text(r.error);
  return j;
}

int run_command(RunArgs a, const Registry& registry) {
  try {
    const auto t0 = std::chrono::steady_clock::now();
    app::GraphRun job(load(a.graph, registry), registry, a.build, a.graph.graph, a.plots, t0);
    const Diagram& d = job.diagram();
    RunOptions run_options{.stop = &stop_on_signals()};
    std::optional<ProgressBar> bar;
    if (!a.quiet && stderr_is_terminal()) {
      bar.emplace(stderr, d.info());
      run_options.progress = [&bar](double t, double f) { bar->update(t, f); };
      run_options.progress_every = ProgressBar::every(d.info());
    }
    const app::RunRecord& record = job.run(run_options);
    bar.reset();
    const RunSummary& s = *record.summary;
    if (!s.accuracy_warning.empty()) std::cerr << "blockflow: " << s.accuracy_warning << "\n";
    if (a.json) {
      std::cout << app::dump_for_output(record_json(record)) << "\n";
    } else if (!a.quiet) {
      std::cout << a.graph.graph << ": " << s.steps << " steps of " << d.solver_name()
                << " to t = " << Params::show(s.t_final) << " in " << s.wall_seconds << " s\n";
      std::cout << "accuracy: " << accuracy_line(s.accuracy) << "\n";
      if (s.status == RunStatus::kInterrupted && !s.reports.empty())
        std::cout << "interrupted: the metrics below cover t <= " << Params::show(s.t_final)
                  << " only\n";
      for (const auto& [id, report] : s.reports)
        std::cout << app::metrics_table(id, report);
      for (const auto& f : s.output_files)
        std::cout << "wrote " << f.string() << "\n";
      for (const auto& f : record.plots)
        std::cout << "wrote " << f.string() << "\n";
    }
    if (record.plot_status) {
      std::cerr << record_json(record)["error"].get<std::string>() << "\n";
      return record.plot_status;
    }
    if (s.status == RunStatus::kInterrupted) {
      std::cerr << "blockflow: interrupted at t = " << Params::show(s.t_final)
                << "; outputs so far are in the .partial files\n";
      return kExitRunFailed;
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << error_line(e) << "\n";
    // `run --json` when the run could not start or failed: status and the error, nothing else.
    if (a.json)
      std::cout << app::dump_for_output(
                       {{"graph", a.graph.graph},
                        {"status", exit_status(e) == kExitBadInput ? "invalid" : "failed"},
                        {"error", printable_line(cli_text(e.what()))}})
                << "\n";
    return exit_status(e);
  }
}

int validate_command(GraphArgs graph, app::BuildFlags build, const Registry& registry) {
  return reporting([&] {
    const GraphSpec spec = load(graph, registry);
    const auto d = app::validate_graph(spec, registry, build, graph.graph);
    std::cout << app::validate_line(graph.graph, *d) << "\n";
    return 0;
  });
}

int dot_command(GraphArgs graph, app::BuildFlags build, const Registry& registry) {
  return reporting([&] {
    const GraphSpec spec = load(graph, registry);
    const auto d = Diagram::build(spec, registry, app::build_options(build, graph.graph));
    app::write_dot(std::cout, *d, spec);
    return 0;
  });
}

int blocks_command(BlocksFormat format, const Registry& registry) {
  return reporting([&] {
    switch (format) {
      case BlocksFormat::kSchema:
        std::cout << app::graph_schema(registry).dump(2) << "\n";
        break;
      case BlocksFormat::kJson:
        std::cout << app::dump_for_output(app::blocks_json(registry)) << "\n";
        break;
      case BlocksFormat::kMarkdown:
      case BlocksFormat::kText:
        std::cout << app::blocks_text(registry, format == BlocksFormat::kMarkdown);
    }
    return 0;
  });
}

int plot_command(app::PlotRequest request) {
  return reporting([&] {
    app::render_plot(request);
    std::cout << "wrote " << request.out.string() << "\n";
    return 0;
  });
}

}  // namespace blockflow::cli
