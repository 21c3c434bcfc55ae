// The blockflow command line: a thin layer over the library API.
// Exit status: 0 success, 1 failure while running, 2 bad input or usage.
#include <atomic>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>

#include <CLI/CLI.hpp>

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/diagram.hpp"
#include "blockflow/plugins.hpp"

namespace bf = blockflow;

namespace {

constexpr int kExitRunFailed = 1;
constexpr int kExitBadInput = 2;

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) {
  g_stop.store(true);
}

struct GraphOptions {
  std::string graph;
  std::vector<std::string> sets;
};

void add_graph_options(CLI::App* cmd, GraphOptions& g) {
  cmd->add_option("graph", g.graph, "graph file (JSON, format blockflow-graph/1)")->required();
  cmd->add_option("--set", g.sets,
                  "override a parameter: <block>.<param>=<json> or simulation.<key>=<json>")
      ->type_name("KEY=JSON");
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

void print_blocks(const bf::Registry& registry, bool markdown) {
  for (const auto& [name, t] : registry.types()) {
    if (markdown) {
      std::cout << "## `" << name << "`\n\n" << t.doc << "\n\n";
      if (t.origin != "built-in") std::cout << "From plugin `" << t.origin << "`.\n\n";
      std::cout << "| kind | name | width / default | description |\n|---|---|---|---|\n";
      for (const auto& p : t.inputs)
        std::cout << "| input | `" << p.name << "` | " << p.width << " | " << p.doc << " |\n";
      for (const auto& p : t.outputs)
        std::cout << "| output | `" << p.name << "` | " << p.width << " | " << p.doc << " |\n";
      for (const auto& p : t.params)
        std::cout << "| param | `" << p.name << "` | "
                  << (p.default_value.is_null() ? (p.optional ? "optional" : "required")
                                                : "`" + p.default_value.dump() + "`")
                  << " | " << p.doc << " |\n";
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
    std::cout << (markdown ? "- not loaded: `" : "not loaded: ") << file << (markdown ? "`" : "")
              << ": " << reason << "\n";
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

/// Prints every metrics report as a table.
void print_reports(const std::vector<std::pair<std::string, bf::json>>& reports) {
  for (const auto& [id, r] : reports) {
    if (r.value("type", "") != "metrics") continue;
    std::size_t we = 9, wr = 9;
    for (const auto& e : r["elements"]) {
      we = std::max(we, e["estimate"].get<std::string>().size() + 2);
      wr = std::max(wr, e["reference"].get<std::string>().size() + 2);
    }
    std::cout << "metrics '" << id << "': t in [" << r["t_from"].dump() << ", "
              << (r["t_to"].is_string() ? "end" : r["t_to"].dump()) << "], " << r["samples"]
              << " samples\n  " << fixed_width("estimate", we) << fixed_width("reference", wr)
              << fixed_width("max|error|", 12) << fixed_width("rmse", 12) << "bias\n";
    for (const auto& e : r["elements"])
      std::cout << "  " << fixed_width(e["estimate"], we) << fixed_width(e["reference"], wr)
                << fixed_width(number_text(e["max_abs_error"]), 12)
                << fixed_width(number_text(e["rmse"]), 12) << number_text(e["bias"]) << "\n";
  }
}

/// Writes every report to <out>/metrics.json (nothing when there are none).
std::filesystem::path write_reports(const std::filesystem::path& out,
                                    const std::vector<std::pair<std::string, bf::json>>& reports) {
  if (reports.empty()) return {};
  bf::json all = bf::json::object();
  for (const auto& [id, r] : reports)
    all[id] = r;
  const auto path = out / "metrics.json";
  const auto tmp = out / "metrics.json.partial";
  {
    std::ofstream f(tmp);
    f << all.dump(2) << "\n";
    if (!f.flush()) throw bf::RunError("cannot write '" + tmp.string() + "'");
  }
  std::filesystem::rename(tmp, path);
  return path;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"blockflow: run JSON block diagrams (format blockflow-graph/1)"};
  app.require_subcommand(1);

  GraphOptions run_g, validate_g;
  std::string out_dir;
  bool quiet = false, allow_outside = false;
  double max_buffer_mb = 1024;
  CLI::App* run = app.add_subcommand("run", "build, validate and simulate a graph");
  add_graph_options(run, run_g);
  run->add_option("--out", out_dir, "output folder (default: out/<graph name>)");
  run->add_flag("--quiet,-q", quiet, "print nothing but errors");
  run->add_flag("--allow-outside-paths", allow_outside,
                "let sinks write outside the output folder");
  run->add_option("--max-buffer-mb", max_buffer_mb,
                  "refuse a block that would allocate more than this (MiB)")
      ->check(CLI::PositiveNumber);

  CLI::App* validate = app.add_subcommand("validate", "check a graph without running it");
  add_graph_options(validate, validate_g);

  bool markdown = false;
  CLI::App* blocks = app.add_subcommand("blocks", "list every block type: ports, parameters, docs");
  blocks->add_flag("--markdown", markdown, "print the list as Markdown (docs/blocks.md)");

  std::vector<std::string> plugin_dirs;
  for (CLI::App* cmd : {run, validate, blocks})
    cmd->add_option("--plugin-path", plugin_dirs,
                    "also load plugins from DIR (repeatable; before BLOCKFLOW_PLUGIN_PATH and "
                    "the installed plugins)")
        ->type_name("DIR");

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kExitBadInput;
  }

  bf::Registry registry;
  bf::register_builtin_blocks(registry);
  bf::load_plugins(registry, {plugin_dirs.begin(), plugin_dirs.end()});

  try {
    if (*blocks) {
      print_blocks(registry, markdown);
      return 0;
    }
    if (*validate) {
      bf::GraphSpec spec = load(validate_g, registry);
      auto d = bf::Diagram::build(spec, registry, {.output_dir = "."});
      std::cout << validate_g.graph << ": ok (" << d->num_blocks() << " blocks, " << d->num_states()
                << " states, " << d->info().steps << " steps of " << d->solver_name() << ")\n";
      return 0;
    }
    // run
    bf::GraphSpec spec = load(run_g, registry);
    if (out_dir.empty()) out_dir = "out/" + std::filesystem::path(run_g.graph).stem().string();
    bf::BuildOptions build{.output_dir = out_dir,
                           .max_buffer_bytes = static_cast<std::size_t>(max_buffer_mb * 1048576.0),
                           .allow_outside_paths = allow_outside};
    auto d = bf::Diagram::build(spec, registry, build);
    std::error_code ec;
    std::filesystem::create_directories(out_dir, ec);
    if (ec) {
      std::cerr << "blockflow: cannot create output folder '" << out_dir << "': " << ec.message()
                << "\n";
      return kExitRunFailed;
    }
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    bf::RunSummary s = d->run({.stop = &g_stop});
    if (s.status == bf::RunStatus::kCompleted)
      if (auto m = write_reports(out_dir, s.reports); !m.empty()) s.output_files.push_back(m);
    if (!quiet) {
      std::cout << run_g.graph << ": " << s.steps << " steps of " << d->solver_name()
                << " to t = " << s.t_final << " in " << s.wall_seconds << " s\n";
      print_reports(s.reports);
      for (const auto& f : s.output_files)
        std::cout << "wrote " << f.string() << "\n";
    }
    if (s.status == bf::RunStatus::kInterrupted) {
      std::cerr << "blockflow: interrupted at t = " << s.t_final
                << "; outputs so far are in the .partial files\n";
      return kExitRunFailed;
    }
    return 0;
  } catch (const bf::GraphError& e) {
    std::cerr << e.what() << "\n";
    return kExitBadInput;
  } catch (const bf::RunError& e) {
    std::cerr << "blockflow: " << e.what() << "\n";
    return kExitRunFailed;
  } catch (const std::exception& e) {
    std::cerr << "blockflow: " << e.what() << "\n";
    return kExitRunFailed;
  }
}
