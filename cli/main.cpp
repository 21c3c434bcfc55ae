// The blockflow command line's arguments: which command, with which options. The commands
// themselves are commands.cpp, study.cpp and serve.cpp, over the application layer (app/).
// Exit status: 0 success, 1 failure while running, 2 bad input or usage.
#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include <CLI/CLI.hpp>

#include "blockflow/app/registry_setup.hpp"
#include "commands.hpp"

namespace bf = blockflow;

namespace {

using bf::cli::kExitBadInput;

/// Refuses an empty argument ("" for a file or folder), which would otherwise mean a default.
const CLI::Validator kNonEmpty(
    [](const std::string& s) { return s.empty() ? std::string("must not be empty") : ""; }, "",
    "non-empty");

using bf::cli::cli_text;
using bf::cli::GraphArgs;

void add_graph_options(CLI::App* cmd, GraphArgs& g) {
  cmd->add_option("graph", g.graph, "graph file (JSON, format blockflow-graph/1)")
      ->required()
      ->check(kNonEmpty);
  cmd->add_option("--set", g.sets,
                  "override a parameter: <block>.<param>=<json> or simulation.<key>=<json>")
      ->type_name("KEY=JSON")
      ->allow_extra_args(false);  // one value each, so `run --set k=v g.json` leaves the graph
}

void add_build_options(CLI::App* cmd, bf::app::BuildFlags& b) {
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

/// Every command's options, as parsed.
struct Arguments {
  bf::cli::RunArgs run;
  GraphArgs validate_graph, dot_graph;
  bf::app::BuildFlags validate_build, dot_build;
  bool markdown = false, schema = false, list_json = false;
  std::string plot_csv, plot_out;
  bf::app::PlotRequest plot;
  bf::cli::StudyArgs study;
  bf::cli::ServeArgs serve;
  std::vector<std::string> plugin_dirs;
  bool no_plots = false;
};

/// The commands: run, validate, blocks, dot, plot, study, serve.
struct Commands {
  CLI::App *run, *validate, *blocks, *dot, *plot, *study, *serve;
};

Commands define_commands(CLI::App& app, Arguments& a) {
  Commands c{};
  c.run = app.add_subcommand("run", "build, validate and simulate a graph");
  add_graph_options(c.run, a.run.graph);
  add_build_options(c.run, a.run.build);
  c.run->add_flag("--quiet,-q", a.run.quiet, "print nothing but errors");
  c.run->add_flag("--json", a.run.json,
                  "print the run summary (status, steps, timings, files, metrics) as JSON on "
                  "stdout and nothing else there");
  c.run->add_flag("--no-plots", a.no_plots, "do not draw the graph's \"plots\"");

  c.validate = app.add_subcommand(
      "validate", "check a graph without running it, built as `run` with these options builds it");
  add_graph_options(c.validate, a.validate_graph);
  add_build_options(c.validate, a.validate_build);

  c.blocks = app.add_subcommand("blocks", "list every block type: ports, parameters, docs");
  c.blocks->add_flag("--markdown", a.markdown, "print the list as Markdown (docs/blocks.md)");
  c.blocks
      ->add_flag("--schema", a.schema,
                 "print the JSON Schema of the graph format with every type's parameters "
                 "(docs/schema/blockflow-graph-1.schema.json)")
      ->excludes("--markdown");
  c.blocks
      ->add_flag("--json", a.list_json,
                 "print the list as JSON: every type's ports, parameters, defaults and docs")
      ->excludes("--markdown", "--schema");

  c.dot = app.add_subcommand(
      "dot", "print the diagram as Graphviz DOT (blockflow dot g.json | dot -Tsvg -o g.svg)");
  add_graph_options(c.dot, a.dot_graph);
  add_build_options(c.dot, a.dot_build);  // the graph builds as run would build it

  c.plot = app.add_subcommand(
      "plot",
      "draw a run's CSV with gnuplot: one panel per signal index, width-1 signals in panel 0");
  c.plot->add_option("csv", a.plot_csv, "a CSV file written by csv_sink")
      ->required()
      ->check(kNonEmpty);
  c.plot->add_option("--out,-o", a.plot_out,
                     "the figure, FILE.png or FILE.svg (default: CSV name .png)");
  c.plot
      ->add_option("--columns", a.plot.columns,
                   "only these columns (diff.stage2[0]) or groups (diff.stage2); comma-separated")
      ->delimiter(',');
  c.plot->add_option("--title", a.plot.title, "the figure's title (default: the CSV's name)");

  bf::app::StudyRequest& s = a.study.request;
  c.study = app.add_subcommand(
      "study", "run a study: a graph over a grid of values and replicates (blockflow-study/1)");
  c.study->add_option("study", s.file, "study file (JSON, format blockflow-study/1)")
      ->required()
      ->check(kNonEmpty);
  c.study
      ->add_option("--jobs,-j", s.jobs,
                   "runs at once, one thread each, 1 to 65536 (default: the cores; under mpirun, "
                   "per rank)")
      ->check(CLI::Range(std::size_t{1}, std::size_t{65536}));
  c.study->add_option("--out", s.out, "output folder (default: out/<study name>)")
      ->check(kNonEmpty);
  c.study->add_option("--max-buffer-mb", s.buffer_mb, "the most each run's buffers may take (MiB)")
      ->check(CLI::PositiveNumber);
  c.study->add_flag("--allow-outside-paths", s.allow_outside,
                    "let the output folder and keep_outputs' sinks be outside the working folder");
  c.study->add_flag(
      "--resume", s.resume,
      "keep the finished runs of an interrupted study (runs.csv.partial), run the rest");
  c.study->add_flag("--quiet,-q", a.study.quiet, "print nothing but errors");
  c.study->add_flag("--json", a.study.json, "print the study's summary as JSON on stdout")
      ->excludes("--quiet");

  c.serve = app.add_subcommand(
      "serve", "the workbench: see, edit, run and compare diagrams in a browser (127.0.0.1 only)");
  c.serve->add_option("--port", a.serve.port, "the port (default: a free one)")
      ->check(CLI::Range(0, 65535));
  c.serve
      ->add_option("--root", a.serve.root,
                   "the folder whose files the page opens, saves and runs (default: this one)")
      ->check(kNonEmpty);
  c.serve->add_flag("--open", a.serve.open, "open the page in the browser (xdg-open)");
  c.serve
      ->add_option("--max-buffer-mb", a.serve.max_buffer_mb,
                   "the most each run's buffers may take (MiB)")
      ->check(CLI::PositiveNumber);

  for (CLI::App* cmd : {c.run, c.validate, c.blocks, c.dot, c.study, c.serve})
    cmd->add_option("--plugin-path", a.plugin_dirs,
                    "also load plugins from DIR (repeatable; before BLOCKFLOW_PLUGIN_PATH and "
                    "the installed plugins)")
        ->type_name("DIR")
        ->allow_extra_args(false);
  return c;
}

/// Parses the arguments; the exit status when there is nothing to run (help, version, an
/// error), else -1.
int parse(CLI::App& app, int argc, char** argv) {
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
    std::cerr << "blockflow: " << bf::printable_line(cli_text(e.what())) << " (see `" << command
              << " --help`)\n";
    return kExitBadInput;
  }
  return -1;
}

/// The built-in blocks and the plugins; nullptr after saying why not (a --plugin-path that
/// names no folder is a typo, not an empty folder).
std::unique_ptr<bf::Registry> load_blocks(const std::vector<std::string>& dirs) {
  for (const std::string& dir : dirs)
    if (const std::string why = bf::app::folder_problem(dir); !why.empty()) {
      std::cerr << "blockflow: --plugin-path " << dir << ": " << why << "\n";
      return nullptr;
    }
  auto registry = bf::app::load_registry({dirs.begin(), dirs.end()});
  for (const std::string& warning : bf::app::plugin_warnings(*registry))
    std::cerr << "blockflow: warning: " << warning << "\n";
  return registry;
}

}  // namespace

int main(int argc, char** argv) {
  // A write beyond a file-size limit (ulimit -f) fails with EFBIG, reported as any failed
  // write, instead of killing the process without a word.
  std::signal(SIGXFSZ, SIG_IGN);
  CLI::App app{"blockflow: run JSON block diagrams (format blockflow-graph/1)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "blockflow " BLOCKFLOW_VERSION);
  Arguments a;
  const Commands c = define_commands(app, a);
  if (const int status = parse(app, argc, argv); status >= 0) return status;
  const auto registry = load_blocks(a.plugin_dirs);
  if (!registry) return kExitBadInput;
  a.run.plots = !a.no_plots;

  namespace cli = bf::cli;
  if (*c.blocks)
    return cli::blocks_command(a.schema      ? cli::BlocksFormat::kSchema
                               : a.list_json ? cli::BlocksFormat::kJson
                               : a.markdown  ? cli::BlocksFormat::kMarkdown
                                             : cli::BlocksFormat::kText,
                               *registry);
  if (*c.plot) {
    a.plot.csv = a.plot_csv;
    a.plot.out = a.plot_out.empty() ? std::filesystem::path(a.plot_csv).replace_extension(".png")
                                    : std::filesystem::path(a.plot_out);
    return cli::plot_command(a.plot);
  }
  if (*c.dot) return cli::dot_command(a.dot_graph, a.dot_build, *registry);
  if (*c.study) return cli::study_command(a.study, *registry, argc, argv);
  if (*c.serve) {
    // The page's files, where the build and the install put them beside bin/.
    std::error_code ec;
    const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
    if (!ec) a.serve.web_dir = exe.parent_path().parent_path() / BLOCKFLOW_WEB_SUBDIR;
    return cli::serve_command(a.serve, *registry);
  }
  if (*c.validate) return cli::validate_command(a.validate_graph, a.validate_build, *registry);
  return cli::run_command(a.run, *registry);
}
