// A graph's run and its validation as functions, so that every front end (the command line,
// `blockflow serve`, the Python module) builds, checks and runs a graph the same way.
#include "blockflow/app/graph_run.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <system_error>

#include "blockflow/app/plots.hpp"
#include "blockflow/params.hpp"

namespace blockflow::app {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

BuildOptions build_options(BuildFlags& b, const std::string& graph) {
  if (b.out_dir.empty()) b.out_dir = default_output_dir(graph).string();
  BuildOptions o{.output_dir = b.out_dir,
                 .max_buffer_bytes = max_buffer_bytes(b.max_buffer_mb),
                 .allow_outside_paths = b.allow_outside,
                 .in_memory = b.in_memory};
  if (!b.in_memory) o.reserved_outputs = run_reserved_outputs();
  return o;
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
    : spec_(std::move(spec)), in_memory_(flags.in_memory) {
  const BuildOptions build = build_options(flags, graph);
  diagram_ = Diagram::build(spec_, registry, build);
  record_ = {.graph = std::move(graph), .diagram = diagram_.get()};
  if (!in_memory_) record_.out_dir = flags.out_dir;
  record_.build_seconds = seconds_since(started);
  if (in_memory_) return;  // nothing written: no figures, no folder
  draw_ = plots && !diagram_->plots().empty();
  if (draw_) check_graph_plots(*diagram_, spec_.file, flags.out_dir);
  if (draw_ && find_gnuplot().empty())
    throw RunError("the graph declares " + std::to_string(diagram_->plots().size()) +
                   " plots, but " + why_no_gnuplot() + "; " + std::string(kNoPlotsOption) +
                   " runs without them");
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
    // no earlier run's metrics beside the .partial files
    if (!in_memory_) write_reports(record_.out_dir, {}, /*completed=*/false);
    throw;
  }
  record_.run_seconds = seconds_since(t_run);
  record_.summary = &summary_;
  RunSummary& s = summary_;
  if (s.status != RunStatus::kFailed && !in_memory_)
    if (auto m = write_reports(record_.out_dir, s.reports, s.status == RunStatus::kCompleted);
        !m.empty())
      s.output_files.push_back(m);
  // The graph's figures; a failure is reported after the run's own summary.
  if (draw_ && s.status == RunStatus::kCompleted) {
    const auto t_plot = std::chrono::steady_clock::now();
    try {
      record_.plots = render_graph_plots(*diagram_, spec_.file, record_.out_dir);
    } catch (const GraphError& e) {
      record_.error = e.what();
      record_.plot_status = 2;
    } catch (const std::exception& e) {
      record_.error = printable_line(e.what());
      record_.plot_status = 1;
    }
    record_.plot_seconds = seconds_since(t_plot);
  }
  if (s.status == RunStatus::kInterrupted) record_.status = "interrupted";
  if (record_.plot_status) record_.status = "plot_failed";
  return record_;
}

json run_record_json(const RunRecord& r) {
  json j = {{"graph", r.graph}, {"status", r.status}};
  if (!r.error.empty()) j["error"] = r.error;
  if (!r.out_dir.empty()) j["out_dir"] = r.out_dir.string();
  if (r.diagram) {
    const BuildInfo& b = r.diagram->info();
    j["solver"] = r.diagram->solver_name();
    j["simulation"] = {
        {"t_start", b.t_start}, {"t_end", b.t_end}, {"dt", b.dt}, {"steps", b.steps}};
    if (b.variable_step) {
      const SolverSettings& o = r.diagram->solver_settings();
      j["simulation"].erase("steps");
      j["simulation"]["rtol"] = o.rtol;
      j["simulation"]["atol"] = o.atol;
      if (std::isfinite(o.max_step)) j["simulation"]["max_step"] = o.max_step;
    }
    j["blocks"] = r.diagram->num_blocks();
    j["states"] = r.diagram->num_states();
  }
  json timings = {{"build_seconds", r.build_seconds}};
  if (r.summary) {
    const RunSummary& s = *r.summary;
    j["steps"] = s.steps;
    j["t_final"] = s.t_final;
    j["accuracy"] = accuracy_json(s.accuracy);
    if (!s.accuracy_warning.empty()) j["warnings"] = json::array({s.accuracy_warning});
    timings["run_seconds"] = r.run_seconds;
    timings["simulate_seconds"] = s.wall_seconds;
    timings["steps_per_second"] =
        s.wall_seconds > 0 ? json(static_cast<double>(s.steps) / s.wall_seconds) : json(nullptr);
    json files = json::array();
    for (const auto& f : s.output_files)
      files.push_back(f.string());
    for (const auto& f : r.plots)
      files.push_back(f.string());
    j["output_files"] = std::move(files);
    json reports = json::object();
    for (const auto& [id, rep] : s.reports)
      reports[id] = rep;
    j["reports"] = std::move(reports);
  }
  if (!r.plots.empty() || r.plot_seconds > 0) {
    json plots = json::array();
    for (const auto& f : r.plots)
      plots.push_back(f.string());
    j["plots"] = std::move(plots);
    timings["plot_seconds"] = r.plot_seconds;
  }
  j["timings"] = std::move(timings);
  return j;
}

namespace {

std::string fixed_width(const std::string& s, std::size_t w) {
  return s.size() >= w ? s + " " : s + std::string(w - s.size(), ' ');
}

std::string number_text(const json& v) {
  if (!v.is_number()) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3e", v.get<double>());
  return buf;
}

}  // namespace

std::string metrics_table(const std::string& id, const json& r) {
  if (r.value("type", "") != "metrics") return "";
  const bool lag = r.contains("max_lag") && !r["max_lag"].is_null();
  // Every column is two wider than its widest text, the header's included, so that
  // fixed_width never has to add its one space to a text as wide as the column.
  std::size_t we = std::string("estimate").size() + 2, wr = std::string("reference").size() + 2;
  for (const auto& e : r["elements"]) {
    we = std::max(we, e["estimate"].get<std::string>().size() + 2);
    wr = std::max(wr, e["reference"].get<std::string>().size() + 2);
  }
  std::string out = "metrics '" + id + "': t in [" + r["t_from"].dump() + ", " +
                    (r["t_to"].is_string() ? std::string("end") : r["t_to"].dump()) + "], " +
                    r["samples"].dump() + " samples\n  " + fixed_width("estimate", we) +
                    fixed_width("reference", wr) + fixed_width("max|error|", 12) +
                    fixed_width("rmse", 12) + (lag ? fixed_width("bias", 12) + "lag" : "bias") +
                    "\n";
  for (const auto& e : r["elements"])
    out += "  " + fixed_width(e["estimate"], we) + fixed_width(e["reference"], wr) +
           fixed_width(number_text(e["max_abs_error"]), 12) +
           fixed_width(number_text(e["rmse"]), 12) +
           (lag ? fixed_width(number_text(e["bias"]), 12) + number_text(e.value("lag", json()))
                : number_text(e["bias"])) +
           "\n";
  return out;
}

}  // namespace blockflow::app
