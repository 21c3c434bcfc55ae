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

#include "blockflow/app/dot.hpp"
#include "blockflow/app/graph_run.hpp"
#include "blockflow/app/registry_setup.hpp"
#include "blockflow/app/study_job.hpp"
#include "blockflow/capabilities.hpp"
#include "blockflow/diagram.hpp"
#include "blockflow/plugin.hpp"
#include "blockflow/study.hpp"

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
      {kPluginPathOption, "plugin_path="},
      {kSetOption, "set"},
      {kOutDirOption, "out="},
      {kResumeOption, "resume="},
      {kJobsOption, "jobs="}};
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
    if (const std::string why = app::folder_problem(dir); !why.empty())
      throw GraphError("", "", "plugin_path " + dir.string() + ": " + why);
    dirs.push_back(dir);
  }
  return dirs;
}

const Registry& registry(const std::vector<fs::path>& dirs) {
  static std::mutex mutex;
  static std::map<std::vector<fs::path>, std::unique_ptr<Registry>> loaded;
  const std::lock_guard lock(mutex);
  auto& r = loaded[dirs];
  if (!r) r = app::load_registry(dirs);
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

/// The name a graph goes by for its default output folder: its file's, "graph" for a dict.
std::string graph_name(const GraphSpec& spec) {
  return spec.file == "<dict>" ? "graph" : spec.file;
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
app::BuildFlags build_flags(const std::optional<fs::path>& out, bool in_memory) {
  if (out) return {.out_dir = out->string()};
  return {.in_memory = in_memory};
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
    GraphSpec spec = graph_spec(graph, set, solver, reg);
    const std::string name = graph_name(spec);
    const app::BuildFlags flags = build_flags(path_arg(out), /*in_memory=*/true);
    std::optional<app::GraphRun> job;  // holds the output folder until the sinks' files are open
    const app::RunRecord* record = nullptr;
    {
      const InterruptScope signals;
      const py::gil_scoped_release unlocked;
      // As `blockflow run --no-plots` runs it (the figures are the CLI's).
      job.emplace(std::move(spec), reg, flags, name, /*plots=*/false, t0);
      record = &job->run({.stop = signals.stop()});
    }
    const std::shared_ptr<Diagram>& d = job->shared_diagram();
    const RunSummary& s = *record->summary;
    const bool interrupted = s.status == RunStatus::kInterrupted;
    const py::dict sink_data = job->in_memory() ? py::dict() : open_sink_files(*d);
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
               "build_seconds"_a = record->build_seconds, "metrics"_a = metrics, "sinks"_a = sinks,
               "sink_data"_a = sink_data, "sink_types"_a = sink_types, "files"_a = written,
               "out"_a = job->in_memory() ? py::none() : py::object(path_text(job->out_dir())),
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
    app::BuildFlags flags = build_flags(std::nullopt, /*in_memory=*/false);
    std::unique_ptr<Diagram> d;
    {
      const py::gil_scoped_release unlocked;
      d = app::validate_graph(spec, reg, flags, graph_name(spec));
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
    app::BuildFlags flags = build_flags(std::nullopt, /*in_memory=*/false);
    const py::gil_scoped_release unlocked;
    const auto d = Diagram::build(spec, reg, app::build_options(flags, graph_name(spec)));
    std::ostringstream dot_text;
    app::write_dot(dot_text, *d, spec);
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
    // As `blockflow study` runs it, without its figures (the CLI's).
    app::StudyRequest request{.file = given ? "<dict>" : path_arg(study_file)->string(),
                              .text = given ? json_text(study_file) : std::string(),
                              .out = path_arg(out)->string(),
                              .jobs = jobs.is_none() ? 0 : jobs.cast<std::size_t>(),
                              .resume = resume,
                              .plots = false};
    const fs::path dir = request.out;
    std::optional<app::StudyJob> job;
    std::optional<app::StudyOutcome> outcome;
    {
      const InterruptScope signals;
      request.stop = signals.stop();
      const py::gil_scoped_release unlocked;  // reading the study builds its graphs
      try {
        job.emplace(request, reg);
      } catch (const study::CheckInterrupted&) {
        // before any run: no file written
      }
      if (job) outcome = job->run();
    }
    if (!job) {
      hand_interrupt_to_python();  // KeyboardInterrupt in the main thread
      return py::dict("status"_a = "interrupted", "checked"_a = false, "done"_a = 0, "failed"_a = 0,
                      "resumed"_a = 0, "seconds"_a = 0.0, "files"_a = py::list(),
                      "out"_a = path_text(dir), "text_keys"_a = py::list());
    }
    const study::StudySpec& spec = job->spec();
    const study::StudyResult& r = outcome->result;
    // The varied keys that take a value other than a number: their columns are text.
    py::list text_keys;
    for (const study::Axis& a : spec.axes)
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
        "name"_a = spec.name, "runs"_a = spec.runs(), "points"_a = spec.points(), "done"_a = r.done,
        "failed"_a = r.failed, "resumed"_a = r.resumed, "seconds"_a = r.seconds, "files"_a = files,
        "out"_a = path_text(dir), "checked"_a = true, "text_keys"_a = text_keys,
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
