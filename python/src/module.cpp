// blockflow._core: the engine for Python (the blockflow package in python/blockflow wraps it).
// A thin layer over the library API, as the CLI is: the same registry (built-in blocks and the
// plugins, loaded once per plugin path), the same build and run, the same errors. The GIL is
// released while a diagram builds and runs; SIGINT stops the runs under way, as it stops
// `blockflow run`, and then reaches Python as KeyboardInterrupt.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/capabilities.hpp"
#include "blockflow/diagram.hpp"
#include "blockflow/plugin.hpp"
#include "blockflow/plugins.hpp"
#include "blockflow/study.hpp"
#include "commands.hpp"

namespace py = pybind11;
namespace fs = std::filesystem;
using namespace pybind11::literals;

namespace blockflow::python {
namespace {

// ---- JSON <-> Python, through the json module (exact for every double) -----------------------

/// A value as JSON text, for the engine to parse as it parses a graph file or a --set value (its
/// errors are then the CLI's: a number beyond a double, too deep a nesting). The package has
/// checked the value (python/blockflow/__init__.py: _json).
std::string json_text(const py::handle& value) {
  // allow_nan=False: a NaN is no JSON value, and the graph format has none.
  return py::module_::import("json")
      .attr("dumps")(value, "allow_nan"_a = false)
      .cast<std::string>();
}

py::object from_json(const json& value) {
  return py::module_::import("json").attr("loads")(value.dump());
}

// ---- Errors: blockflow.GraphError (a ValueError) and blockflow.RunError, with attributes ------

/// Text for Python: a message may hold a path's bytes that are not UTF-8.
py::str text(const std::string& s) {
  return py::reinterpret_steal<py::str>(
      PyUnicode_DecodeUTF8(s.data(), static_cast<py::ssize_t>(s.size()), "replace"));
}

/// A path for Python, as os.fsdecode gives it: os.fsencode gives back its very bytes.
py::str path_text(const fs::path& p) {
  const std::string& s = p.native();
  const auto r = py::reinterpret_steal<py::str>(
      PyUnicode_DecodeFSDefaultAndSize(s.data(), static_cast<py::ssize_t>(s.size())));
  if (!r) throw py::error_already_set();
  return r;
}

[[noreturn]] void raise(const char* type, const py::tuple& args) {
  const py::object cls = py::module_::import("blockflow.errors").attr(type);
  PyErr_SetObject(cls.ptr(), cls(*args).ptr());
  throw py::error_already_set();
}

/// A lower layer's message with the options it names as this module's keywords (text.hpp).
std::string py_text(std::string message) {
  static constexpr std::pair<std::string_view, std::string_view> kKeywords[] = {
      {kPluginPathOption, "plugin_path="}, {kSetOption, "set"}};
  return rename_options(std::move(message), kKeywords);
}

/// Calls f() and turns blockflow's exceptions into the package's.
template <class F>
auto translating(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const GraphError& e) {
    raise("GraphError", py::make_tuple(text(py_text(e.what())), text(e.file()),
                                       text(py_text(e.pointer())), text(py_text(e.message()))));
  } catch (const RunError& e) {
    const py::object block = e.block().empty() ? py::object(py::none()) : text(e.block());
    raise("RunError", py::make_tuple(text(py_text(e.what())), block, e.time()));
  } catch (const Error& e) {
    raise("Error", py::make_tuple(text(py_text(e.what()))));
  } catch (const std::filesystem::filesystem_error& e) {  // a file of the outputs
    raise("RunError", py::make_tuple(text(e.what()), py::none(), py::none()));
  }
}

// ---- SIGINT while the engine runs -------------------------------------------------------------

/// The stop flags of the runs and studies under way, one slot each, which SIGINT sets: a run
/// started after a Ctrl-C is not stopped by it. Lock-free, for the signal handler.
constexpr std::size_t kSlots = 256;
std::array<std::atomic<std::atomic<bool>*>, kSlots> g_stops{};
std::atomic<bool> g_overflow{false};  // the flag of the calls beyond kSlots at once
/// A SIGINT that Python has not been told of yet: handed over once, by the first call to end.
std::atomic<bool> g_for_python{false};
std::mutex g_signal_mutex;
int g_active = 0;  // calls under way (under g_signal_mutex)
struct sigaction g_python_handler;

extern "C" void on_sigint(int) {
  for (auto& slot : g_stops)
    if (std::atomic<bool>* stop = slot.load()) stop->store(true);
  g_overflow.store(true);
  g_for_python.store(true);
}

/// While it lives, SIGINT stops this call's run or study (stop()) instead of reaching Python's
/// handler, which has no chance to run until the GIL comes back. When the last scope ends,
/// Python's handler is back.
class InterruptScope {
 public:
  InterruptScope() {
    for (std::size_t i = 0; i < kSlots && slot_ == kSlots; ++i) {
      std::atomic<bool>* none = nullptr;
      if (g_stops[i].compare_exchange_strong(none, &stop_)) slot_ = i;
    }
    const std::lock_guard lock(g_signal_mutex);
    if (g_active++ != 0) return;
    g_overflow.store(false);
    g_for_python.store(false);
    struct sigaction ours = {};
    ours.sa_handler = on_sigint;
    sigemptyset(&ours.sa_mask);
    sigaction(SIGINT, &ours, &g_python_handler);
  }
  ~InterruptScope() {
    if (slot_ < kSlots) g_stops[slot_].store(nullptr);
    const std::lock_guard lock(g_signal_mutex);
    if (--g_active == 0) sigaction(SIGINT, &g_python_handler, nullptr);
  }
  InterruptScope(const InterruptScope&) = delete;
  InterruptScope& operator=(const InterruptScope&) = delete;

  const std::atomic<bool>* stop() const { return slot_ < kSlots ? &stop_ : &g_overflow; }

 private:
  std::atomic<bool> stop_{false};
  std::size_t slot_ = kSlots;
};

/// After a run or study, with the GIL held: a SIGINT that came while the engine had it goes to
/// Python's handler, once however many calls it stopped. In the main thread the handler runs
/// now (KeyboardInterrupt, raised from the call); elsewhere it runs in the main thread's next
/// bytecode, and the call returns its partial result.
void hand_interrupt_to_python() {
  if (!g_for_python.exchange(false)) return;
  PyErr_SetInterrupt();
  if (PyErr_CheckSignals() != 0) throw py::error_already_set();
}

// ---- The registry: built-in blocks and plugins, once per plugin path --------------------------

/// A path argument: bytes (os.fsencode's, which the package gives: every byte of the name, as
/// the OS has it), a str or an os.PathLike.
fs::path to_path(const py::handle& p) {
  return fs::path(py::module_::import("os").attr("fsencode")(p).cast<std::string>());
}

/// plugin_path: None or a list of folders (the package makes one folder a list of one).
std::vector<fs::path> plugin_dirs(const py::object& plugin_path) {
  std::vector<fs::path> dirs;
  if (plugin_path.is_none()) return dirs;
  for (const py::handle p : plugin_path.cast<py::list>()) {
    const fs::path dir = to_path(p);
    if (std::error_code ec; !fs::is_directory(dir, ec))
      throw GraphError("", "",
                       "plugin_path " + dir.string() + ": " +
                           (fs::exists(dir, ec) ? "not a folder" : "no such folder"));
    dirs.push_back(dir);
  }
  return dirs;
}

const Registry& registry(const std::vector<fs::path>& dirs) {
  static std::mutex mutex;
  static std::map<std::vector<fs::path>, std::unique_ptr<Registry>> loaded;
  const std::lock_guard lock(mutex);
  auto& r = loaded[dirs];
  if (!r) {
    r = std::make_unique<Registry>();
    register_builtin_blocks(*r);
    load_plugins(*r, dirs);
  }
  return *r;
}

// ---- Graphs: a path or a dict, with overrides -------------------------------------------------

/// The graph a Python caller names: a path (str or os.PathLike) or a dict in the graph format,
/// with `set` ({key: value}, the keys and JSON values of --set) and `solver` applied.
GraphSpec graph_spec(const py::object& graph, const py::object& set, const py::object& solver,
                     const Registry& reg) {
  GraphSpec spec;
  if (py::isinstance<py::dict>(graph))
    spec = parse_graph(json_text(graph), "<dict>");
  else
    spec = load_graph(to_path(graph));
  // The package has checked that every key is a str without '=' and every value JSON.
  if (!set.is_none())
    for (const auto& [key, value] : set.cast<py::dict>())
      apply_override(spec, key.cast<std::string>() + "=" + json_text(value), &reg);
  if (!solver.is_none()) apply_override(spec, "simulation.solver=" + json_text(solver), &reg);
  return spec;
}

/// The CLI's default output folder for the graph; out/graph for a dict.
fs::path default_out(const GraphSpec& spec) {
  return cli::default_output_dir(spec.file == "<dict>" ? "graph" : spec.file);
}

// ---- Recordings as NumPy structured arrays, without a copy ------------------------------------

/// A recording as an array of records, one float64 field per column (named as csv_sink names
/// them; a name that comes again gets ":2", ":3"...). Its memory is the recording's own: the
/// array keeps the diagram alive.
py::array recording_array(const Recording& rec, const std::shared_ptr<Diagram>& owner) {
  py::list names, formats;
  std::map<std::string, int> seen;
  for (const std::string& c : rec.columns) {
    const int n = ++seen[c];
    names.append(n == 1 ? c : c + ":" + std::to_string(n));
    formats.append("<f8");
  }
  const py::dtype dtype = py::dtype::from_args(py::dict("names"_a = names, "formats"_a = formats));
  const auto rows = static_cast<py::ssize_t>(rec.rows());
  if (rows == 0) return py::array(dtype, std::vector<py::ssize_t>{0});
  auto* keep = new std::shared_ptr<Diagram>(owner);
  const py::capsule base(keep, [](void* p) { delete static_cast<std::shared_ptr<Diagram>*>(p); });
  return py::array(dtype, {rows}, {static_cast<py::ssize_t>(rec.columns.size() * sizeof(double))},
                   rec.data.data(), base);
}

// ---- The calls --------------------------------------------------------------------------------

/// How a call builds. With `out`, as `blockflow run --out DIR`. Without, a run writes nothing:
/// its sinks keep their rows in memory, and no file is claimed (`in_memory`); validate and dot
/// build as `blockflow validate` does, for out/<graph name>.
BuildOptions build_options(const GraphSpec& spec, const std::optional<fs::path>& out,
                           bool in_memory) {
  if (out) return {.output_dir = *out, .reserved_outputs = cli::run_reserved_outputs()};
  if (in_memory) return {.output_dir = default_out(spec), .in_memory = true};
  return {.output_dir = default_out(spec), .reserved_outputs = cli::run_reserved_outputs()};
}

/// A path argument, or nullopt for None.
std::optional<fs::path> path_arg(const py::object& p) {
  if (p.is_none()) return std::nullopt;
  return to_path(p);
}

/// Every file sink's file, open: {id: binary file object}, or the text of why it could not be
/// opened. Called while the run still holds its output folder, so each file is the run's own;
/// a later run into the folder writes a new file and renames it over this one, which this run's
/// Run then still reads (python/blockflow/__init__.py: _Sinks).
py::dict open_sink_files(const Diagram& d) {
  py::dict out;
  const py::object open = py::module_::import("io").attr("open");
  for (const std::string& id : d.schedule()) {
    const auto* sink = capability<Sink>(d.block(id));
    if (!sink || sink->recording()) continue;
    for (const fs::path& f : sink->output_files()) {
      try {
        out[py::str(id)] = open(py::bytes(f.native()), "rb");
      } catch (py::error_already_set& e) {
        out[py::str(id)] = text("cannot read '" + f.string() + "': " + e.what());
      }
    }
  }
  return out;
}

py::dict run(const py::object& graph, const py::object& set, const py::object& out,
             const py::object& plugin_path, const py::object& solver) {
  return translating([&] {
    const auto t0 = std::chrono::steady_clock::now();
    const Registry& reg = registry(plugin_dirs(plugin_path));
    const GraphSpec spec = graph_spec(graph, set, solver, reg);
    const BuildOptions options = build_options(spec, path_arg(out), /*in_memory=*/true);
    const bool files = !options.in_memory;
    std::shared_ptr<Diagram> d;
    std::optional<cli::OutputLock> lock;  // until the sinks' files are open
    RunSummary s;
    bool interrupted = false;
    double build_seconds = 0;
    {
      const InterruptScope signals;
      const py::gil_scoped_release unlocked;
      d = Diagram::build(spec, reg, options);
      build_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (files) lock.emplace(options.output_dir);
      try {
        s = d->run({.stop = signals.stop()});
      } catch (const RunError&) {
        if (files) cli::write_reports(options.output_dir, {}, false);
        throw;
      }
      interrupted = s.status == RunStatus::kInterrupted;
      if (files)
        if (auto m = cli::write_reports(options.output_dir, s.reports, !interrupted); !m.empty())
          s.output_files.push_back(m);
    }
    const py::dict sink_data = files ? open_sink_files(*d) : py::dict();
    py::dict metrics, sinks, sink_types;
    for (const auto& [id, report] : s.reports)
      metrics[py::str(id)] = from_json(report);
    for (const std::string& id : d->schedule()) {
      const auto* sink = capability<Sink>(d->block(id));
      if (!sink) continue;
      sink_types[py::str(id)] = d->block_type(id);
      if (const Recording* rec = sink->recording()) sinks[py::str(id)] = recording_array(*rec, d);
    }
    py::list written;
    for (const fs::path& f : s.output_files)
      written.append(path_text(f));
    py::dict r("status"_a = interrupted ? "interrupted" : "completed", "steps"_a = s.steps,
               "t_final"_a = s.t_final, "seconds"_a = s.wall_seconds,
               "build_seconds"_a = build_seconds, "metrics"_a = metrics, "sinks"_a = sinks,
               "sink_data"_a = sink_data, "sink_types"_a = sink_types, "files"_a = written,
               "out"_a = files ? py::object(path_text(options.output_dir)) : py::none(),
               "solver"_a = d->solver_name(), "accuracy"_a = from_json(accuracy_json(s.accuracy)),
               "warning"_a = s.accuracy_warning.empty() ? py::object(py::none())
                                                        : py::object(py::str(s.accuracy_warning)));
    hand_interrupt_to_python();
    return r;
  });
}

py::dict validate(const py::object& graph, const py::object& set, const py::object& plugin_path,
                  const py::object& solver) {
  return translating([&] {
    const Registry& reg = registry(plugin_dirs(plugin_path));
    const GraphSpec spec = graph_spec(graph, set, solver, reg);
    const BuildOptions options = build_options(spec, std::nullopt, /*in_memory=*/false);
    std::unique_ptr<Diagram> d;
    {
      const py::gil_scoped_release unlocked;
      d = Diagram::build(spec, reg, options);
    }
    return py::dict("blocks"_a = d->num_blocks(), "states"_a = d->num_states(),
                    "steps"_a = d->info().steps, "solver"_a = d->solver_name(),
                    "schedule"_a = d->schedule());
  });
}

std::string dot(const py::object& graph, const py::object& set, const py::object& plugin_path) {
  return translating([&] {
    const Registry& reg = registry(plugin_dirs(plugin_path));
    const GraphSpec spec = graph_spec(graph, set, py::none(), reg);
    const BuildOptions options = build_options(spec, std::nullopt, /*in_memory=*/false);
    const py::gil_scoped_release unlocked;
    const auto d = Diagram::build(spec, reg, options);
    std::ostringstream dot_text;
    cli::write_dot(dot_text, *d, spec);
    return dot_text.str();
  });
}

py::list blocks(const py::object& plugin_path) {
  return translating([&] {
    const Registry& reg = registry(plugin_dirs(plugin_path));
    auto ports = [](const std::vector<PortDecl>& decls) {
      py::list l;
      for (const PortDecl& p : decls)
        l.append(py::dict("name"_a = p.name, "width"_a = p.width, "doc"_a = p.doc,
                          "feedthrough"_a = p.feedthrough));
      return l;
    };
    py::list types;
    for (const auto& [name, t] : reg.types()) {
      py::list params;
      for (const ParamSpec& p : t.params)
        params.append(py::dict("name"_a = p.name, "default"_a = from_json(p.default_value),
                               "required"_a = p.default_value.is_null() && !p.optional,
                               "doc"_a = p.doc, "type"_a = p.type_text()));
      types.append(py::dict("name"_a = name, "origin"_a = t.origin, "doc"_a = t.doc,
                            "inputs"_a = ports(t.inputs), "outputs"_a = ports(t.outputs),
                            "params"_a = params));
    }
    return types;
  });
}

py::dict failed_plugins(const py::object& plugin_path) {
  return translating([&] {
    py::dict d;
    for (const auto& [file, reason] : registry(plugin_dirs(plugin_path)).failed_plugins())
      d[py::str(file)] = reason;
    return d;
  });
}

py::dict study(const py::object& study_file, const py::object& jobs, const py::object& out,
               bool resume, const py::object& plugin_path) {
  return translating([&] {
    const Registry& reg = registry(plugin_dirs(plugin_path));
    const bool given = py::isinstance<py::dict>(study_file);
    const std::string text = given ? json_text(study_file) : std::string();
    const fs::path file = given ? fs::path() : *path_arg(study_file);
    const fs::path dir = *path_arg(out);
    const std::size_t threads = jobs.is_none() ? 0 : jobs.cast<std::size_t>();
    std::optional<study::StudySpec> spec;
    study::StudyResult r;
    {
      const InterruptScope signals;
      const py::gil_scoped_release unlocked;  // reading the study builds its graphs
      try {
        // What the study writes in `out` is checked as `blockflow study` checks it.
        const study::StudyOptions checks{.out_dir = dir, .stop = signals.stop()};
        spec.emplace(given ? study::parse_study(text, "<dict>", reg, checks)
                           : study::load_study(file, reg, checks));
      } catch (const study::CheckInterrupted&) {
        r.interrupted = true;  // before any run: no file written
      }
      if (spec) {
        const cli::OutputLock lock(dir);
        r = study::run_study(
            *spec, reg,
            {.jobs = threads, .out_dir = dir, .resume = resume, .stop = signals.stop()});
      }
    }
    if (!spec) {
      hand_interrupt_to_python();  // KeyboardInterrupt in the main thread
      return py::dict("status"_a = "interrupted", "checked"_a = false, "done"_a = 0, "failed"_a = 0,
                      "resumed"_a = 0, "seconds"_a = 0.0, "files"_a = py::list(),
                      "out"_a = path_text(dir), "text_keys"_a = py::list());
    }
    // The varied keys that take a value other than a number: their columns are text.
    py::list text_keys;
    for (const study::Axis& a : spec->axes)
      for (std::size_t k = 0; k < a.keys.size(); ++k)
        if (std::any_of(a.values.begin(), a.values.end(),
                        [k](const std::vector<json>& v) { return !v[k].is_number(); }))
          text_keys.append(py::str(a.keys[k]));
    py::list files;
    for (const fs::path& f : r.files)
      files.append(path_text(f));
    py::dict d(
        "status"_a = r.interrupted ? "interrupted"
                     : r.failed    ? "failed"
                                   : "completed",
        "name"_a = spec->name, "runs"_a = spec->runs(), "points"_a = spec->points(),
        "done"_a = r.done, "failed"_a = r.failed, "resumed"_a = r.resumed, "seconds"_a = r.seconds,
        "files"_a = files, "out"_a = path_text(dir), "checked"_a = true, "text_keys"_a = text_keys,
        "first_failure"_a =
            r.first_failure
                ? py::object(py::str("run " + std::to_string(r.first_failure->run) + " " +
                                     r.first_failure->status + ": " + r.first_failure->error))
                : py::none());
    hand_interrupt_to_python();
    return d;
  });
}

}  // namespace
}  // namespace blockflow::python

PYBIND11_MODULE(_core, m) {
  namespace bp = blockflow::python;
  m.doc() = "The blockflow engine; use the blockflow package, which wraps it.";
  m.attr("__version__") = BLOCKFLOW_VERSION;
  m.attr("plugin_abi") = blockflow::kPluginAbiVersion;
  m.def("run", &bp::run, "graph"_a, "set"_a = py::none(), "out"_a = py::none(),
        "plugin_path"_a = py::none(), "solver"_a = py::none());
  m.def("validate", &bp::validate, "graph"_a, "set"_a = py::none(), "plugin_path"_a = py::none(),
        "solver"_a = py::none());
  m.def("dot", &bp::dot, "graph"_a, "set"_a = py::none(), "plugin_path"_a = py::none());
  m.def("blocks", &bp::blocks, "plugin_path"_a = py::none());
  m.def("failed_plugins", &bp::failed_plugins, "plugin_path"_a = py::none());
  m.def("study", &bp::study, "study"_a, "jobs"_a = py::none(), "out"_a, "resume"_a = false,
        "plugin_path"_a = py::none());
}
