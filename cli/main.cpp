// The blockflow command line: an application over runtime/, blocks/ and plugins/ (it registers
// the built-in blocks and loads the plugins), a thin layer over the library API.
// Exit status: 0 success, 1 failure while running, 2 bad input or usage.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <optional>

#include <CLI/CLI.hpp>

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/diagram.hpp"
#include "blockflow/plugins.hpp"
#include "blockflow/study.hpp"
#include "commands.hpp"

namespace bf = blockflow;

namespace {

constexpr int kExitRunFailed = 1;
constexpr int kExitBadInput = 2;

/// Refuses an empty argument ("" for a file or folder), which would otherwise mean a default.
const CLI::Validator kNonEmpty(
    [](const std::string& s) { return s.empty() ? std::string("must not be empty") : ""; }, "",
    "non-empty");

struct GraphOptions {
  std::string graph;
  std::vector<std::string> sets;
};

void add_graph_options(CLI::App* cmd, GraphOptions& g) {
  cmd->add_option("graph", g.graph, "graph file (JSON, format blockflow-graph/1)")
      ->required()
      ->check(kNonEmpty);
  cmd->add_option("--set", g.sets,
                  "override a parameter: <block>.<param>=<json> or simulation.<key>=<json>")
      ->type_name("KEY=JSON")
      ->allow_extra_args(false);  // one value each, so `run --set k=v g.json` leaves the graph
}

/// What `run` writes in the output folder besides the graph's sinks and plots.
const std::vector<std::pair<std::string, std::string>> kReservedOutputs = {
    {"metrics.json", "the run's metrics report"},
    {"metrics.json.partial", "the run's metrics report"},
    {".blockflow.lock", "the run's lock on its output folder"}};

/// Where and how much a build may write and allocate: `run` and `validate` take the same, so
/// validate builds the graph as run would (run alone then checks for gnuplot where the graph
/// has plots, and the output folder).
struct BuildFlags {
  std::string out_dir;
  bool allow_outside = false;
  double max_buffer_mb = 1024;
};

void add_build_options(CLI::App* cmd, BuildFlags& b) {
  cmd->add_option("--out", b.out_dir, "output folder (default: out/<graph name>)")
      ->check(kNonEmpty);
  cmd->add_flag("--allow-outside-paths", b.allow_outside,
                "let sinks write outside the output folder");
  cmd->add_option("--max-buffer-mb", b.max_buffer_mb,
                  "the most the run's buffers may take, all blocks together (MiB)")
      ->check(CLI::Validator(
          [](const std::string& s) -> std::string {
            // strtod: "+5", and 1e999 as infinity (no limit).
            char* end = nullptr;
            const double v = std::strtod(s.c_str(), &end);
            if (s.empty() || end != s.c_str() + s.size())
              return "must be a number of MiB, got '" + s + "'";
            if (!(v > 0)) return "must be > 0 MiB, got " + s;  // NaN too
            return "";
          },
          "MIB", "positive number"));
}

/// The build options of `b` for `graph`; fills in the default output folder.
bf::BuildOptions build_options(BuildFlags& b, const std::string& graph) {
  if (b.out_dir.empty()) {
    // out/<stem>, unless the stem would name a folder that is not below out/ ("..." -> "..").
    const std::filesystem::path file = std::filesystem::path(graph).filename();
    std::string name = file.stem().string();
    if (name.empty() || name == "." || name == "..") name = file.string();
    b.out_dir = "out/" + name;
  }
  // Any limit from 2^64 bytes on is no limit (and would not convert to size_t).
  const double bytes = b.max_buffer_mb * 1048576.0;
  return {.output_dir = b.out_dir,
          .max_buffer_bytes = bytes < 0x1p64 ? static_cast<std::size_t>(bytes) : SIZE_MAX,
          .allow_outside_paths = b.allow_outside,
          .reserved_outputs = kReservedOutputs};
}

bf::GraphSpec load(const GraphOptions& g, const bf::Registry& registry) {
  bf::GraphSpec spec = bf::load_graph(g.graph);
  for (const auto& s : g.sets)
    bf::apply_override(spec, s, &registry);
  return spec;
}

std::string width_text(const std::string& w) {
  return w.empty() ? "" : " [" + w + "]";
}

/// `s` as Markdown text: `&`, `<` and `>` as entities (a `<id>` would be read as an HTML tag)
/// and `|` as `\|` (it would end a table cell).
std::string md_text(const std::string& s) {
  std::string out;
  for (const char c : s)
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '|':
        out += "\\|";
        break;
      default:
        out += c;
    }
  return out;
}

/// `s` as a code span in a table cell: GFM reads `\|` as `|` even there, and nothing else.
std::string md_code(const std::string& s) {
  std::string out;
  for (const char c : s)
    out += c == '|' ? std::string("\\|") : std::string(1, c);
  return "`" + out + "`";
}

void print_blocks(const bf::Registry& registry, bool markdown) {
  if (markdown)
    std::cout << "# Block types\n\nEvery block type of this build: its ports, parameters and "
                 "defaults.\nGenerated by `blockflow blocks --markdown`; do not edit by hand "
                 "(`scripts/update-docs` rewrites it).\n\n";
  for (const auto& [name, t] : registry.types()) {
    if (markdown) {
      std::cout << "## `" << name << "`\n\n" << md_text(t.doc) << "\n\n";
      if (t.origin != "built-in") std::cout << "From plugin `" << t.origin << "`.\n\n";
      std::cout << "| kind | name | width / default | description |\n|---|---|---|---|\n";
      for (const auto& p : t.inputs)
        std::cout << "| input | " << md_code(p.name) << " | " << md_text(p.width) << " | "
                  << md_text(p.doc) << " |\n";
      for (const auto& p : t.outputs)
        std::cout << "| output | " << md_code(p.name) << " | " << md_text(p.width) << " | "
                  << md_text(p.doc) << " |\n";
      for (const auto& p : t.params)
        std::cout << "| param | " << md_code(p.name) << " | "
                  << (p.default_value.is_null() ? (p.optional ? "optional" : "required")
                                                : md_code(p.default_value.dump()))
                  << " | " << md_text(p.doc) << " |\n";
      std::cout << "\n";
      continue;
    }
    std::cout << name << "  (" << t.origin << ")\n    " << t.doc << "\n";
    for (const auto& p : t.inputs)
      std::cout << "    in   " << p.name << width_text(p.width) << ": " << p.doc << "\n";
    for (const auto& p : t.outputs)
      std::cout << "    out  " << p.name << width_text(p.width) << ": " << p.doc << "\n";
    for (const auto& p : t.params)
      std::cout << "    param " << p.name << " = "
                << (p.default_value.is_null() ? (p.optional ? "(optional)" : "(required)")
                                              : p.default_value.dump())
                << ": " << p.doc << "\n";
  }
  for (const auto& [file, reason] : registry.failed_plugins())
    std::cout << (markdown ? "- not loaded: " + md_code(file) + ": " + md_text(reason)
                           : "not loaded: " + file + ": " + reason)
              << "\n";
}

std::string fixed_width(const std::string& s, std::size_t w) {
  return s.size() >= w ? s + " " : s + std::string(w - s.size(), ' ');
}

std::string number_text(const bf::json& v) {
  if (!v.is_number()) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3e", v.get<double>());
  return buf;
}

/// Prints every metrics report as a table (with a lag column when the block computes lags).
void print_reports(const std::vector<std::pair<std::string, bf::json>>& reports) {
  for (const auto& [id, r] : reports) {
    if (r.value("type", "") != "metrics") continue;
    const bool lag = r.contains("max_lag") && !r["max_lag"].is_null();
    // Every column is two wider than its widest text, the header's included, so that
    // fixed_width never has to add its one space to a text as wide as the column.
    std::size_t we = std::string("estimate").size() + 2, wr = std::string("reference").size() + 2;
    for (const auto& e : r["elements"]) {
      we = std::max(we, e["estimate"].get<std::string>().size() + 2);
      wr = std::max(wr, e["reference"].get<std::string>().size() + 2);
    }
    std::cout << "metrics '" << id << "': t in [" << r["t_from"].dump() << ", "
              << (r["t_to"].is_string() ? "end" : r["t_to"].dump()) << "], " << r["samples"]
              << " samples\n  " << fixed_width("estimate", we) << fixed_width("reference", wr)
              << fixed_width("max|error|", 12) << fixed_width("rmse", 12)
              << (lag ? fixed_width("bias", 12) + "lag" : "bias") << "\n";
    for (const auto& e : r["elements"])
      std::cout << "  " << fixed_width(e["estimate"], we) << fixed_width(e["reference"], wr)
                << fixed_width(number_text(e["max_abs_error"]), 12)
                << fixed_width(number_text(e["rmse"]), 12)
                << (lag ? fixed_width(number_text(e["bias"]), 12) +
                              number_text(e.value("lag", bf::json()))
                        : number_text(e["bias"]))
                << "\n";
  }
}

/// `run --json` when the run could not start or failed: status and the error, nothing else.
void print_json_failure(const std::string& graph, const std::string& status,
                        const std::string& error) {
  std::cout << bf::cli::dump_for_output(
                   bf::json{{"graph", graph}, {"status", status}, {"error", error}})
            << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  // A write beyond a file-size limit (ulimit -f) fails with EFBIG, reported as any failed
  // write, instead of killing the process without a word.
  std::signal(SIGXFSZ, SIG_IGN);
  CLI::App app{"blockflow: run JSON block diagrams (format blockflow-graph/1)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "blockflow " BLOCKFLOW_VERSION);

  GraphOptions run_g, validate_g;
  BuildFlags run_b, validate_b;
  bool quiet = false, json_out = false, no_plots = false;
  CLI::App* run = app.add_subcommand("run", "build, validate and simulate a graph");
  add_graph_options(run, run_g);
  add_build_options(run, run_b);
  run->add_flag("--quiet,-q", quiet, "print nothing but errors");
  run->add_flag("--json", json_out,
                "print the run summary (status, steps, timings, files, metrics) as JSON on stdout "
                "and nothing else there");
  run->add_flag("--no-plots", no_plots, "do not draw the graph's \"plots\"");

  CLI::App* validate = app.add_subcommand(
      "validate", "check a graph without running it, built as `run` with these options builds it");
  add_graph_options(validate, validate_g);
  add_build_options(validate, validate_b);

  bool markdown = false, schema = false;
  CLI::App* blocks = app.add_subcommand("blocks", "list every block type: ports, parameters, docs");
  blocks->add_flag("--markdown", markdown, "print the list as Markdown (docs/blocks.md)");
  blocks
      ->add_flag("--schema", schema,
                 "print the JSON Schema of the graph format with every type's parameters "
                 "(docs/schema/blockflow-graph-1.schema.json)")
      ->excludes("--markdown");

  GraphOptions dot_g;
  CLI::App* dot = app.add_subcommand(
      "dot", "print the diagram as Graphviz DOT (blockflow dot g.json | dot -Tsvg -o g.svg)");
  BuildFlags dot_b;
  add_graph_options(dot, dot_g);
  add_build_options(dot, dot_b);  // the graph builds as run would build it

  std::string plot_csv, plot_out;
  bf::cli::PlotRequest plot_req;
  CLI::App* plot = app.add_subcommand(
      "plot",
      "draw a run's CSV with gnuplot: one panel per signal index, width-1 signals in panel 0");
  plot->add_option("csv", plot_csv, "a CSV file written by csv_sink")->required()->check(kNonEmpty);
  plot->add_option("--out,-o", plot_out,
                   "the figure, FILE.png or FILE.svg (default: CSV name .png)");
  plot->add_option("--columns", plot_req.columns,
                   "only these columns (diff.stage2[0]) or groups (diff.stage2); comma-separated")
      ->delimiter(',');
  plot->add_option("--title", plot_req.title, "the figure's title (default: the CSV's name)");

  bf::cli::StudyArgs study_args;
  CLI::App* study = app.add_subcommand(
      "study", "run a study: a graph over a grid of values and replicates (blockflow-study/1)");
  study->add_option("study", study_args.file, "study file (JSON, format blockflow-study/1)")
      ->required()
      ->check(kNonEmpty);
  study
      ->add_option("--jobs,-j", study_args.jobs,
                   "runs at once, one thread each (default: the cores; under mpirun, per rank)")
      ->check(CLI::PositiveNumber);
  study->add_option("--out", study_args.out, "output folder (default: out/<study name>)")
      ->check(kNonEmpty);
  study
      ->add_option("--max-buffer-mb", study_args.buffer_mb,
                   "the most each run's buffers may take (MiB)")
      ->check(CLI::PositiveNumber);
  study->add_flag(
      "--resume", study_args.resume,
      "keep the finished runs of an interrupted study (runs.csv.partial), run the rest");
  study->add_flag("--quiet,-q", study_args.quiet, "print nothing but errors");
  study->add_flag("--json", study_args.json, "print the study's summary as JSON on stdout")
      ->excludes("--quiet");

  std::vector<std::string> plugin_dirs;
  for (CLI::App* cmd : {run, validate, blocks, dot, study})
    cmd->add_option("--plugin-path", plugin_dirs,
                    "also load plugins from DIR (repeatable; before BLOCKFLOW_PLUGIN_PATH and "
                    "the installed plugins)")
        ->type_name("DIR")
        ->allow_extra_args(false);

  // A first word that names no command: CLI11 would only ask for a subcommand.
  if (argc > 1 && argv[1][0] != '-') {
    std::vector<std::string> commands;
    for (const CLI::App* sub : app.get_subcommands({}))
      commands.push_back(sub->get_name());
    if (std::find(commands.begin(), commands.end(), argv[1]) == commands.end()) {
      std::cerr << "blockflow: unknown command '" << argv[1]
                << "' (commands: " << bf::join(commands) << ")"
                << bf::did_you_mean(argv[1], commands) << "\n";
      return kExitBadInput;
    }
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // One line, as every error: CLI11's own adds a second ("Run with --help ...").
    std::string command = "blockflow";
    for (const CLI::App* sub : app.get_subcommands())
      command += " " + sub->get_name();
    std::cerr << "blockflow: " << bf::printable_line(e.what()) << " (see `" << command
              << " --help`)\n";
    return kExitBadInput;
  }

  // A folder named on the command line that is not there is a typo, not an empty folder.
  for (const std::string& dir : plugin_dirs)
    if (std::error_code ec; !std::filesystem::is_directory(dir, ec)) {
      std::cerr << "blockflow: --plugin-path " << dir << ": "
                << (std::filesystem::exists(dir, ec) ? "not a folder" : "no such folder") << "\n";
      return kExitBadInput;
    }
  // A PATH-like variable may name folders that are not there; say so, and go on.
  for (const auto& dir : bf::plugin_path_from_environment())
    if (std::error_code ec; !std::filesystem::is_directory(dir, ec))
      std::cerr << "blockflow: warning: BLOCKFLOW_PLUGIN_PATH names " << dir.string() << ": "
                << (std::filesystem::exists(dir, ec) ? "not a folder" : "no such folder") << "\n";
  bf::Registry registry;
  bf::register_builtin_blocks(registry);
  bf::load_plugins(registry, {plugin_dirs.begin(), plugin_dirs.end()});
  // A refused folder or file (one that others could have written) is a warning on every
  // command; a broken plugin file only shows in `blocks` and in the error for a type it would
  // have provided.
  for (const std::string& where : registry.untrusted_plugins()) {
    const std::string& reason = registry.failed_plugins().at(where);
    if (std::filesystem::is_directory(where))
      std::cerr << "blockflow: warning: plugin folder " << where << " not used: " << reason << "\n";
    else
      std::cerr << "blockflow: warning: plugin not loaded: " << where << ": " << reason << "\n";
  }

  try {
    if (*blocks) {
      if (schema)
        std::cout << bf::cli::graph_schema(registry).dump(2) << "\n";
      else
        print_blocks(registry, markdown);
      return 0;
    }
    if (*plot) {
      plot_req.csv = plot_csv;
      plot_req.out = plot_out.empty() ? std::filesystem::path(plot_csv).replace_extension(".png")
                                      : std::filesystem::path(plot_out);
      bf::cli::render_plot(plot_req);
      std::cout << "wrote " << plot_req.out.string() << "\n";
      return 0;
    }
    if (*dot) {
      bf::GraphSpec spec = load(dot_g, registry);
      auto d = bf::Diagram::build(spec, registry, build_options(dot_b, dot_g.graph));
      bf::cli::write_dot(std::cout, *d, spec);
      return 0;
    }
    if (*study) return bf::cli::study_command(study_args, registry, argc, argv);
    if (*validate) {
      bf::GraphSpec spec = load(validate_g, registry);
      auto d = bf::Diagram::build(spec, registry, build_options(validate_b, validate_g.graph));
      bf::cli::check_graph_plots(*d, spec.file, validate_b.out_dir);
      std::cout << validate_g.graph << ": ok (" << d->num_blocks() << " blocks, " << d->num_states()
                << " states, " << d->info().steps << " steps of " << d->solver_name() << ")\n";
      return 0;
    }
    // run
    const auto t0 = std::chrono::steady_clock::now();
    auto since = [](std::chrono::steady_clock::time_point a) {
      return std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
    };
    bf::GraphSpec spec = load(run_g, registry);
    const bf::BuildOptions build = build_options(run_b, run_g.graph);
    const std::string& out_dir = run_b.out_dir;
    auto d = bf::Diagram::build(spec, registry, build);
    bf::cli::RunRecord record{.graph = run_g.graph, .diagram = d.get(), .out_dir = out_dir};
    record.build_seconds = since(t0);
    const bool draw = !d->plots().empty() && !no_plots;
    if (draw) bf::cli::check_graph_plots(*d, spec.file, out_dir);
    if (draw && bf::cli::find_gnuplot().empty())
      throw bf::RunError("the graph declares " + std::to_string(d->plots().size()) +
                         " plots, but " + bf::cli::why_no_gnuplot() +
                         "; --no-plots runs without them");
    std::error_code ec;
    std::filesystem::create_directories(out_dir, ec);
    if (ec) {
      std::cerr << "blockflow: cannot create output folder '" << out_dir << "': " << ec.message()
                << "\n";
      if (json_out) print_json_failure(run_g.graph, "failed", "cannot create output folder");
      return kExitRunFailed;
    }
    const bf::cli::OutputLock lock(out_dir);  // before anything in the folder is removed or written
    bf::RunOptions run_options{.stop = &bf::cli::stop_on_signals()};
    std::optional<bf::cli::ProgressBar> bar;
    if (!quiet && bf::cli::stderr_is_terminal()) {
      bar.emplace(stderr, d->info());
      run_options.progress = [&bar](double t, double f) { bar->update(t, f); };
      run_options.progress_every = bf::cli::ProgressBar::every(d->info());
    }
    const auto t_run = std::chrono::steady_clock::now();
    bf::RunSummary s;
    try {
      s = d->run(run_options);
    } catch (const bf::RunError&) {
      bf::cli::write_reports(out_dir, {},
                             /*completed=*/false);  // no earlier run's metrics beside .partial
      throw;
    }
    record.run_seconds = since(t_run);
    bar.reset();
    record.summary = &s;
    if (s.status != bf::RunStatus::kFailed)
      if (auto m =
              bf::cli::write_reports(out_dir, s.reports, s.status == bf::RunStatus::kCompleted);
          !m.empty())
        s.output_files.push_back(m);
    // The graph's figures; a failure is reported after the run's own summary.
    std::string plot_error;
    int plot_status = 0;
    if (draw && s.status == bf::RunStatus::kCompleted) {
      const auto t_plot = std::chrono::steady_clock::now();
      try {
        record.plots = bf::cli::render_graph_plots(*d, spec.file, out_dir);
      } catch (const bf::GraphError& e) {
        plot_error = e.what();
        plot_status = kExitBadInput;
      } catch (const std::exception& e) {
        plot_error = "blockflow: " + bf::printable_line(e.what());
        plot_status = kExitRunFailed;
      }
      record.plot_seconds = since(t_plot);
    }
    if (s.status == bf::RunStatus::kInterrupted) record.status = "interrupted";
    if (plot_status) {
      record.status = "plot_failed";
      record.error = plot_error;
    }
    if (json_out) {
      std::cout << bf::cli::dump_for_output(bf::cli::run_record_json(record)) << "\n";
    } else if (!quiet) {
      std::cout << run_g.graph << ": " << s.steps << " steps of " << d->solver_name()
                << " to t = " << bf::Params::show(s.t_final) << " in " << s.wall_seconds << " s\n";
      if (s.status == bf::RunStatus::kInterrupted && !s.reports.empty())
        std::cout << "interrupted: the metrics below cover t <= " << bf::Params::show(s.t_final)
                  << " only\n";
      print_reports(s.reports);
      for (const auto& f : s.output_files)
        std::cout << "wrote " << f.string() << "\n";
      for (const auto& f : record.plots)
        std::cout << "wrote " << f.string() << "\n";
    }
    if (plot_status) {
      std::cerr << plot_error << "\n";
      return plot_status;
    }
    if (s.status == bf::RunStatus::kInterrupted) {
      std::cerr << "blockflow: interrupted at t = " << bf::Params::show(s.t_final)
                << "; outputs so far are in the .partial files\n";
      return kExitRunFailed;
    }
    return 0;
  } catch (const bf::GraphError& e) {
    std::cerr << e.what() << "\n";
    if (json_out) print_json_failure(run_g.graph, "invalid", e.what());
    return kExitBadInput;
  } catch (const bf::RunError& e) {
    std::cerr << "blockflow: " << e.what() << "\n";
    if (json_out) print_json_failure(run_g.graph, "failed", e.what());
    return kExitRunFailed;
  } catch (const std::exception& e) {  // not blockflow's own: its text is not checked
    std::cerr << "blockflow: " << bf::printable_line(e.what()) << "\n";
    if (json_out) print_json_failure(run_g.graph, "failed", bf::printable_line(e.what()));
    return kExitRunFailed;
  }
}
