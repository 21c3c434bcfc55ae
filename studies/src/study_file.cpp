// Reading a study file (docs/study-format.md) and checking it against its graph before any run.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

#include "blockflow/capabilities.hpp"
#include "blockflow/study.hpp"
#include "study_reader.hpp"

namespace blockflow::study {
namespace {

/// The most runs a study may make (with minimize, the most it may take).
constexpr std::uint64_t kMaxRuns = 100000000;

/// A product of counts for messages, from the product `n` and the sum of the counts' log10s
/// (for a product past the largest double): exact up to 2^53, then to three digits
/// ("1.84e+19", "1e+384").
std::string count_text(double n, double log10_n) {
  if (n < 0x1p53) return std::to_string(static_cast<std::uint64_t>(n));
  char buf[48];
  if (std::isfinite(n)) {
    std::snprintf(buf, sizeof buf, "%.3g", n);
  } else {
    const double e = std::floor(log10_n);
    std::snprintf(buf, sizeof buf, "%.3ge+%.0f", std::pow(10.0, log10_n - e), e);
  }
  return buf;
}

/// Applies key = value to `spec`, the errors at `pointer` of the study file.
void apply(GraphSpec& spec, const std::string& key, const json& value, const Registry& registry,
           const std::string& file, const std::string& pointer) {
  try {
    apply_override(spec, key + "=" + value.dump(), &registry);
  } catch (const GraphError& e) {
    throw GraphError(file, pointer, "'" + key + "': " + e.message());
  }
}

/// How the checks before any run build: in memory (nothing written, no folder looked at but
/// the run's own, never a shared one such as /tmp, where anyone could put a folder in a file's
/// place), within the runs' budget.
BuildOptions checking(const std::string& name, const StudyOptions& o) {
  return {.output_dir =
              (o.out_dir.empty() ? std::filesystem::path("out") / name : o.out_dir) / "runs" / "0",
          .max_buffer_bytes = o.max_buffer_bytes,
          .allow_outside_paths = o.allow_outside_paths,
          .in_memory = true};
}

/// Builds `spec` to check it (a build writes nothing); an error names `pointer` of the study
/// file and what the graph said.
std::unique_ptr<Diagram> check_build(const GraphSpec& spec, const Registry& registry,
                                     const BuildOptions& build, const std::string& file,
                                     const std::string& pointer, const std::string& what) {
  try {
    return Diagram::build(spec, registry, build);
  } catch (const GraphError& e) {
    throw GraphError(file, pointer, what + ": " + e.what());
  }
}

/// Where in the study file a graph error at `at` was caused: "/set/<id>.<param>" when `at` is
/// that parameter ("/blocks/<id>/params/<param>...") and `set` fixes it, else "/set".
std::string set_pointer(const json& set, const std::string& at) {
  if (at.starts_with("/blocks/"))
    if (const auto params = at.find("/params/", 8); params != std::string::npos) {
      const std::string param = at.substr(params + 8, at.find('/', params + 8) - params - 8);
      const std::string key = at.substr(8, params - 8) + "." + param;
      if (set.contains(key)) return "/set/" + token(key);
    }
  return "/set";
}

/// The graph without the blocks that record (and their connections and plots).
GraphSpec without_sinks(GraphSpec g, const std::vector<std::string>& sinks) {
  if (sinks.empty()) return g;
  json& blocks = g.doc["blocks"];
  for (const std::string& id : sinks)
    blocks.erase(id);
  json kept = json::array();
  for (const json& c : g.doc.value("connections", json::array())) {
    const std::string to = c.value("to", "");
    const bool into_sink = std::any_of(sinks.begin(), sinks.end(), [&](const std::string& id) {
      return to.size() > id.size() && to.compare(0, id.size(), id) == 0 && to[id.size()] == '.';
    });
    if (!into_sink) kept.push_back(c);
  }
  g.doc["connections"] = std::move(kept);
  g.doc.erase("plots");
  return g;
}

/// Whether the key minimised over is an integer parameter: between bounds that its block takes,
/// it refuses a value with a fraction (Params::integer's "must be an integer"). `first` is the
/// graph at the study's first point.
bool integer_parameter(const GraphSpec& first, const Minimize& z, const Registry& registry,
                       const BuildOptions& build) {
  // A block that takes integers took the bounds: they are integers, and not so large that
  // every double near them is one.
  if (z.lo != std::floor(z.lo) || !(std::abs(z.lo) < 0x1p52) || !(std::abs(z.hi) < 0x1p52))
    return false;  // (and the integer search casts the bounds to integers)
  const double probe = z.lo + std::min(0.5, (z.hi - z.lo) / 2);
  GraphSpec g = first;
  try {
    apply_override(g, z.key + "=" + json(probe).dump(), &registry);
    Diagram::build(g, registry, build);
  } catch (const GraphError& e) {
    const std::string param = z.key.substr(z.key.find('.') + 1);
    return e.message().starts_with("must be an integer") &&
           e.pointer().ends_with("/" + token(param));
  }
  return false;
}

}  // namespace

void for_each_metric(const std::string& id, const json& report,
                     const std::function<void(const std::string&, const json&)>& f) {
  if (!report.is_object() || report.value("type", "") != "metrics") return;
  for (const json& e : report.value("elements", json::array()))
    for (const auto& [stat, v] : e.items())
      if (stat != "estimate" && stat != "reference")
        f(id + "." + e.value("estimate", "") + "." + stat, v);
}

GraphSpec StudySpec::run_graph() const {
  return keep_outputs ? graph : without_sinks(graph, sinks);
}

GraphSpec StudySpec::graph_without_sinks() const {
  return without_sinks(graph, sinks);
}

std::size_t StudySpec::points() const {
  std::size_t n = 1;
  for (const Axis& a : axes)
    n *= a.size();
  return n;
}

std::vector<std::string> StudySpec::varied_keys() const {
  std::vector<std::string> keys;
  for (const Axis& a : axes)
    keys.insert(keys.end(), a.keys.begin(), a.keys.end());
  return keys;
}

std::vector<Override> StudySpec::point(std::size_t p) const {
  std::vector<std::size_t> index(axes.size());
  for (std::size_t i = axes.size(); i-- > 0;) {
    index[i] = p % axes[i].size();
    p /= axes[i].size();
  }
  std::vector<Override> out;
  for (std::size_t i = 0; i < axes.size(); ++i)
    for (std::size_t k = 0; k < axes[i].keys.size(); ++k)
      out.emplace_back(axes[i].keys[k], axes[i].values[index[i]][k]);
  return out;
}

std::uint64_t StudySpec::run_seed(std::size_t run, std::size_t k) const {
  // splitmix64 (Steele, Lea, Flood 2014) of the seed, the run and the key, in turn: every input
  // bit reaches every output bit, so neighbouring runs get unrelated seeds.
  auto mix = [](std::uint64_t z) {
    z += 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  };
  return mix(mix(mix(seed) ^ run) ^ k) >> 11;
}

StudySpec parse_study(const std::string& text, const std::string& file, const Registry& registry,
                      const StudyOptions& options) {
  const Reader r(file);
  // Each build of the check below takes a while; an axis of many values, many of them.
  auto poll = [stop = options.stop] {
    if (stop && stop->load(std::memory_order_relaxed)) throw CheckInterrupted();
  };
  StudySpec s;
  s.file = file;
  const std::filesystem::path path(file);
  s.name = path.stem().string();
  if (s.name.empty() || s.name == "." || s.name == "..") s.name = path.filename().string();
  s.doc = parse_graph(text, file).doc;  // the graph files' JSON rules: depth, unique keys
  const json& d = s.doc;
  // The same document with its objects' keys in the order written (s.doc's are sorted): the
  // order of the grid's keys and of each zip group's is the order of runs.csv's columns.
  const nlohmann::ordered_json written = nlohmann::ordered_json::parse(text);
  auto keys_as_written = [&](const nlohmann::ordered_json& object) {
    std::vector<std::string> keys;
    for (const auto& [key, v] : object.items())
      keys.push_back(key);
    return keys;
  };
  static const std::vector<std::string> known = {
      "$schema",    "format", "description", "graph",        "set",      "grid", "zip",
      "replicates", "seeds",  "seed",        "keep_outputs", "minimize", "plots"};
  for (const auto& [key, v] : d.items())
    if (std::find(known.begin(), known.end(), key) == known.end())
      r.fail("/" + token(key),
             "unknown key '" + key + "' (known: " + join(known) + ")" + did_you_mean(key, known));
  if (!d.contains("format") || d["format"] != kStudyFormat)
    r.fail("/format", std::string("must be \"") + kStudyFormat + "\"");
  if (!d.contains("graph") || !d["graph"].is_string() || d["graph"].get<std::string>().empty())
    r.fail("/graph", "is required: the graph file, relative to the study file");
  s.graph_path = d["graph"].get<std::string>();
  const std::filesystem::path graph = path.parent_path() / s.graph_path;
  try {
    s.graph = load_graph(graph);
  } catch (const GraphError& e) {
    r.fail("/graph", std::string("cannot read the graph: ") + e.what());
  }

  if (d.contains("set")) {
    if (!d["set"].is_object()) r.fail("/set", "must be an object of key -> value");
    for (const auto& [key, v] : d["set"].items())
      apply(s.graph, key, v, registry, file, "/set/" + token(key));
  }
  std::set<std::string> varied;
  auto claim = [&](const std::string& key, const std::string& pointer) {
    if (!varied.insert(key).second) r.fail(pointer, "'" + key + "' is varied twice");
    if (d.contains("set") && d["set"].contains(key))
      r.fail(pointer, "'" + key + "' is also fixed in /set");
  };
  // The axes' shapes first: their values are made only once the runs they give are counted.
  std::vector<std::vector<List>> lists;    // per axis, per key
  std::vector<std::string> axis_pointers;  // "/grid/<key>", "/zip/<group>"
  if (d.contains("grid")) {
    if (!d["grid"].is_object()) r.fail("/grid", "must be an object of key -> list of values");
    for (const std::string& key : keys_as_written(written["grid"])) {
      const std::string at = "/grid/" + token(key);
      claim(key, at);
      s.axes.push_back({.keys = {key}, .pointers = {at}});
      lists.push_back({r.list(d["grid"][key], at)});
      axis_pointers.push_back(at);
    }
  }
  if (d.contains("zip")) {
    if (!d["zip"].is_array()) r.fail("/zip", "must be a list of objects of key -> list of values");
    for (std::size_t g = 0; g < d["zip"].size(); ++g) {
      const json& group = d["zip"][g];
      const std::string at = "/zip/" + std::to_string(g);
      if (!group.is_object() || group.empty())
        r.fail(at, "must be an object of key -> list of values, the lists of equal length");
      Axis a;
      std::vector<List> columns;
      for (const std::string& key : keys_as_written(written["zip"][g])) {
        const std::string key_at = at + "/" + token(key);
        claim(key, key_at);
        columns.push_back(r.list(group[key], key_at));
        if (columns.back().n != columns.front().n)
          r.fail(key_at, "has " + std::to_string(columns.back().n) + " values, but '" +
                             a.keys.front() + "' has " + std::to_string(columns.front().n) +
                             ": the lists of a zip group vary together");
        a.keys.push_back(key);
        a.pointers.push_back(key_at);
      }
      s.axes.push_back(std::move(a));
      lists.push_back(std::move(columns));
      axis_pointers.push_back(at);
    }
  }
  if (d.contains("replicates")) {
    const json& v = d["replicates"];
    if (!v.is_number_integer() || v.get<std::int64_t>() < 1 || v.get<std::int64_t>() > 1000000)
      r.fail("/replicates", "must be a whole number of runs per point, 1 to 1000000");
    s.replicates = v.get<std::int64_t>();
  }
  if (d.contains("seed")) {
    const json& v = d["seed"];
    if (!v.is_number_unsigned() || v.get<std::uint64_t>() >= (std::uint64_t{1} << 53))
      r.fail("/seed", "must be a whole number from 0 to 2^53 - 1");
    s.seed = v.get<std::uint64_t>();
  }
  if (d.contains("seeds")) {
    const json& v = d["seeds"];
    if (!v.is_array()) r.fail("/seeds", "must be a list of keys, e.g. [\"noise.seed\"]");
    for (std::size_t i = 0; i < v.size(); ++i) {
      const std::string at = "/seeds/" + std::to_string(i);
      if (!v[i].is_string()) r.fail(at, "must be a key such as \"noise.seed\"");
      claim(v[i].get<std::string>(), at);
      s.seeds.push_back(v[i].get<std::string>());
    }
  }
  if (d.contains("keep_outputs")) {
    if (!d["keep_outputs"].is_boolean()) r.fail("/keep_outputs", "must be true or false");
    s.keep_outputs = d["keep_outputs"].get<bool>();
  }
  if (d.contains("minimize")) s.minimize = read_minimize(r, d["minimize"], claim);
  // The runs, counted from the axes' sizes before any value is made: a product that would pass
  // the limit is refused where it passes it (64 keys of 2 values are 2^64 points, which a
  // 64-bit count would wrap to 0).
  {
    std::uint64_t runs = 1;
    double product = 1, log10_product = 0;  // for the message: what the count would be
    std::string past;                       // the pointer at which it passes the limit
    auto times = [&](std::uint64_t n, const std::string& at) {
      product *= static_cast<double>(n);
      log10_product += std::log10(static_cast<double>(n));
      if (past.empty() && runs > kMaxRuns / n) past = at;  // runs * n > kMaxRuns
      if (past.empty()) runs *= n;
    };
    for (std::size_t a = 0; a < s.axes.size(); ++a)
      times(lists[a].front().n, axis_pointers[a]);
    const double points = product, log10_points = log10_product;
    times(static_cast<std::uint64_t>(s.replicates), "/replicates");
    if (s.minimize) times(s.minimize->max_evaluations, "/minimize/max_evaluations");
    if (!past.empty())
      r.fail(past,
             "makes the study " + count_text(product, log10_product) + " runs (" +
                 count_text(points, log10_points) + " points x " + std::to_string(s.replicates) +
                 " replicates" +
                 (s.minimize ? " x " + std::to_string(s.minimize->max_evaluations) + " evaluations"
                             : std::string()) +
                 "), more than the limit of 10^8");
  }
  for (std::size_t a = 0; a < s.axes.size(); ++a) {
    std::vector<std::vector<json>> columns;
    for (const List& l : lists[a])
      columns.push_back(r.values(l));
    for (std::size_t i = 0; i < columns.front().size(); ++i) {
      std::vector<json> step;
      for (auto& c : columns)
        step.push_back(std::move(c[i]));
      s.axes[a].values.push_back(std::move(step));
    }
  }

  // Every key and value against the graph: the graph with `set`, then each axis value (the
  // other axes at their first), each seed key with a seed. A value that only fails together
  // with another axis's fails that run, which the study records and goes on.
  // A parameter of /set that the graph refuses is named by its key there.
  const BuildOptions build = checking(s.name, options);
  std::unique_ptr<Diagram> base;
  try {
    base = Diagram::build(s.graph, registry, build);
  } catch (const GraphError& e) {
    throw GraphError(file, d.contains("set") ? set_pointer(d["set"], e.pointer()) : "/graph",
                     std::string("the graph does not build: ") + e.what());
  }
  // The graph's blocks in its order (the order its file writes its "blocks" object in).
  std::vector<std::string> ids = s.graph.block_order;
  for (const auto& [id, b] : s.graph.doc["blocks"].items())
    if (std::find(ids.begin(), ids.end(), id) == ids.end()) ids.push_back(id);
  // The sinks, left out of the runs, and the metric columns, in the graph's order; a metrics
  // block that an axis configures differently adds its columns where it first has them.
  for (const std::string& id : ids)
    if (capability<Sink>(base->block(id))) s.sinks.push_back(id);
  auto add_columns = [&](const Diagram& dg) {
    for (const std::string& id : ids)
      for_each_metric(id, report_of(dg.block(id)), [&](const std::string& column, const json&) {
        if (std::find(s.metric_columns.begin(), s.metric_columns.end(), column) ==
            s.metric_columns.end())
          s.metric_columns.push_back(column);
      });
  };
  add_columns(*base);
  // A key of a block that the runs leave out would fail every run.
  if (!s.keep_outputs) {
    auto check_kept = [&](const std::string& key, const std::string& pointer) {
      const std::string id = key.substr(0, key.find('.'));
      if (std::find(s.sinks.begin(), s.sinks.end(), id) != s.sinks.end())
        r.fail(pointer, "'" + key + "' is a parameter of '" + id +
                            "', a block that records, which the study leaves out of its runs: "
                            "vary another key, or keep the sinks with \"keep_outputs\": true");
    };
    for (const Axis& a : s.axes)
      for (std::size_t k = 0; k < a.keys.size(); ++k)
        check_kept(a.keys[k], a.pointers[k]);
    for (std::size_t k = 0; k < s.seeds.size(); ++k)
      check_kept(s.seeds[k], "/seeds/" + std::to_string(k));
    if (s.minimize) check_kept(s.minimize->key, "/minimize/over/" + token(s.minimize->key));
  }
  // Where value i of key k is written: its element of a list, or the linspace/logspace.
  auto value_pointer = [&](const Axis& a, std::size_t k, std::size_t i) {
    const bool listed = d.at(json::json_pointer(a.pointers[k])).is_array();
    return listed ? a.pointers[k] + "/" + std::to_string(i) : a.pointers[k];
  };
  // The graph at the first point, each key checked where it is written.
  GraphSpec first = s.graph;
  for (const Axis& a : s.axes)
    for (std::size_t k = 0; k < a.keys.size(); ++k)
      apply(first, a.keys[k], a.values[0][k], registry, file, value_pointer(a, k, 0));
  for (const Axis& a : s.axes)
    for (std::size_t i = 0; i < a.size(); ++i) {
      poll();
      GraphSpec g = first;
      for (std::size_t k = 0; k < a.keys.size(); ++k)
        apply(g, a.keys[k], a.values[i][k], registry, file, value_pointer(a, k, i));
      add_columns(*check_build(g, registry, build, file, value_pointer(a, 0, i),
                               "with " + a.keys.front() + " = " + a.values[i].front().dump()));
    }
  if (s.minimize) {
    Minimize& z = *s.minimize;
    const std::string at = "/minimize/over/" + token(z.key);
    for (std::size_t b = 0; b < 2; ++b) {
      poll();
      GraphSpec g = first;
      const double v = b ? z.hi : z.lo;
      apply(g, z.key, json(v), registry, file, at + "/" + std::to_string(b));
      add_columns(*check_build(g, registry, build, file, at + "/" + std::to_string(b),
                               "with " + z.key + " = " + Params::show(v)));
    }
    poll();
    z.integer = integer_parameter(first, z, registry, build);
    const auto it = std::find(s.metric_columns.begin(), s.metric_columns.end(), z.metric);
    if (it == s.metric_columns.end())
      r.fail("/minimize/metric", "no metric '" + z.metric +
                                     "' (metrics: " + join(s.metric_columns) + ")" +
                                     did_you_mean(z.metric, s.metric_columns));
    z.metric_index = static_cast<std::size_t>(it - s.metric_columns.begin());
  }
  if (d.contains("plots")) s.plots = read_plots(r, d["plots"], s);
  for (std::size_t k = 0; k < s.seeds.size(); ++k) {
    poll();
    GraphSpec g = s.graph;
    const std::string at = "/seeds/" + std::to_string(k);
    apply(g, s.seeds[k], json(s.run_seed(0, k)), registry, file, at);
    check_build(g, registry, build, file, at, "with a seed");
  }
  if (!options.out_dir.empty()) check_outputs(s, registry, options);
  return s;
}

StudySpec load_study(const std::filesystem::path& path, const Registry& registry,
                     const StudyOptions& options) {
  return parse_study(read_document(path, "study"), path.string(), registry, options);
}

}  // namespace blockflow::study
