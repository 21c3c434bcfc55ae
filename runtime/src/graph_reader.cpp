#include "graph_reader.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>

#include "block_arena.hpp"
#include "output_claims.hpp"

namespace blockflow::assembly {

namespace {

void check_keys(const std::string& file, const std::string& where, const json& obj,
                const std::vector<std::string>& allowed) {
  for (const auto& [k, v] : obj.items())
    if (std::find(allowed.begin(), allowed.end(), k) == allowed.end())
      throw GraphError(
          file, where + "/" + json_pointer_token(k),
          "unknown key '" + k + "' (expected: " + join(allowed) + ")" + did_you_mean(k, allowed));
}

}  // namespace

std::string Wiring::port_name(Endpoint e, bool input) const {
  const Block& b = *nodes[e.block].block;
  return nodes[e.block].id + "." +
         (input ? b.input_ports()[e.port].name : b.output_ports()[e.port].name);
}

void GraphReader::read_document() const {
  const json& doc = spec_.doc;
  if (!doc.is_object()) fail("", "a graph must be a JSON object");
  check_keys(file_, "", doc,
             {"$schema", "format", "description", "simulation", "blocks", "connections", "plots",
              "layout"});
  if (!doc.contains("format"))
    fail("/format", std::string("is required: \"format\": \"") + kGraphFormat + "\"");
  if (doc["format"] != kGraphFormat)
    fail("/format", std::string("must be \"") + kGraphFormat + "\", got " + doc["format"].dump());
  if (doc.contains("description") && !doc["description"].is_string())
    fail("/description", "must be a string");
  // Where editors (`blockflow serve`) draw each block; the run never reads it.
  if (doc.contains("layout")) {
    const json& layout = doc["layout"];
    if (!layout.is_object()) fail("/layout", "must be an object: block id -> [x, y]");
    for (const auto& [id, xy] : layout.items())
      if (!xy.is_array() || xy.size() != 2 || !xy[0].is_number() || !xy[1].is_number())
        fail("/layout/" + json_pointer_token(id), "must be [x, y], two numbers");
  }
}

double GraphReader::sim_number(const json& sim, const char* key, const json& fallback) const {
  if (sim.contains(key) && sim[key].is_null())
    fail(std::string("/simulation/") + key, fallback.is_null()
                                                ? "must be a number, got null"
                                                : "must be a number, got null (leave it out for " +
                                                      Params::show(fallback.get<double>()) + ")");
  const json& v = sim.contains(key) ? sim[key] : fallback;
  if (v.is_null()) fail("/simulation", std::string("\"") + key + "\" is required");
  if (!v.is_number()) fail(std::string("/simulation/") + key, "must be a number, got " + v.dump());
  double x = v.get<double>();
  if (!std::isfinite(x)) fail(std::string("/simulation/") + key, "must be finite");
  return x;
}

GraphReader::Simulation GraphReader::read_simulation(BuildInfo& info) const {
  const json& doc = spec_.doc;
  if (!doc.contains("simulation"))
    fail("/simulation", "is required: {\"t_end\": ..., \"dt\": ...}");
  const json& sim = doc["simulation"];
  if (!sim.is_object()) fail("/simulation", "must be an object");
  check_keys(file_, "/simulation", sim, simulation_keys());
  Simulation chosen;
  SolverSettings& s = chosen.settings;
  if (sim.contains("solver")) {
    if (!sim["solver"].is_string()) fail("/simulation/solver", "must be a string");
    s.name = sim["solver"].get<std::string>();
    const std::vector<std::string> names = solver_names();
    if (std::find(names.begin(), names.end(), s.name) == names.end())
      fail("/simulation/solver", "unknown solver '" + s.name + "' (known: " + join(names) + ")" +
                                     did_you_mean(s.name, names));
  }
  const bool variable = is_variable_step(s.name);
  info.variable_step = variable;
  info.t_start = sim_number(sim, "t_start", 0.0);
  info.t_end = sim_number(sim, "t_end", nullptr);
  if (!(info.t_end > info.t_start))
    fail("/simulation/t_end",
         "must be > t_start (" + Params::show(info.t_start) + "), got " + Params::show(info.t_end));
  const double span = info.t_end - info.t_start;
  // The tolerances belong to the variable-step solvers; a fixed step has none to meet.
  for (const char* key : {"rtol", "atol", "max_step"})
    if (sim.contains(key) && !variable)
      fail(std::string("/simulation/") + key,
           "is a tolerance of the variable-step solvers (rk45, bdf); " + s.name +
               " takes fixed steps of dt");
  if (variable) {
    s.rtol = sim_number(sim, "rtol", s.rtol);
    s.atol = sim_number(sim, "atol", s.atol);
    if (!(s.rtol > 0)) fail("/simulation/rtol", "must be > 0, got " + Params::show(s.rtol));
    if (!(s.rtol >= 1e-14))
      fail("/simulation/rtol",
           "must be >= 1e-14 (near the precision of a double), got " + Params::show(s.rtol));
    if (!(s.atol > 0)) fail("/simulation/atol", "must be > 0, got " + Params::show(s.atol));
    if (sim.contains("max_step")) {
      s.max_step = sim_number(sim, "max_step", nullptr);
      if (!(s.max_step > 0))
        fail("/simulation/max_step", "must be > 0, got " + Params::show(s.max_step));
    }
  }
  // dt: the fixed step, or a variable-step run's first step (and what sizes delay histories).
  if (variable && !sim.contains("dt")) {
    info.dt = std::min(span / 1000, s.max_step);
  } else {
    info.dt = sim_number(sim, "dt", nullptr);
  }
  if (!(info.dt > 0)) fail("/simulation/dt", "must be > 0, got " + Params::show(info.dt));
  if (info.dt > span)
    fail("/simulation/dt",
         "must be <= t_end - t_start (" + Params::show(span) + "), got " + Params::show(info.dt));
  const double n = std::round(span / info.dt);
  if (!variable && n > 1e12)
    fail("/simulation/dt", "would need " + Params::show(n) + " steps (limit 1e12)");
  // t_k = t_start + k dt must move at every step, so dt must exceed the spacing of doubles
  // near the largest |t| by far: below 2^10 of those, a step's time would be off by more than
  // a thousandth of a step (and at 1, steps would repeat a time).
  const double t_max = std::max(std::abs(info.t_start), std::abs(info.t_end));
  const double resolution = std::nextafter(t_max, HUGE_VAL) - t_max;
  if (info.dt < 0x1p10 * resolution)
    fail("/simulation/dt", "is too small for times near " + Params::show(t_max) +
                               ": doubles there are " + Params::show(resolution) +
                               " apart, so the steps' times would not be exact; got " +
                               Params::show(info.dt));
  if (!variable && std::abs(n * info.dt - span) > 1e-9 * span)
    fail("/simulation/dt", "t_end - t_start (" + Params::show(span) +
                               ") must be a whole number of steps of dt (" + Params::show(info.dt) +
                               ")");
  info.steps = variable ? 0 : static_cast<std::int64_t>(n);
  info.output_dir = options_.output_dir;
  info.input_dir =
      options_.input_dir ? *options_.input_dir : std::filesystem::path(file_).parent_path();
  if (info.input_dir.empty()) info.input_dir = ".";
  info.max_buffer_bytes = options_.max_buffer_bytes;
  info.allow_outside_paths = options_.allow_outside_paths;
  info.in_memory = options_.in_memory;
  if (!variable) chosen.solver = make_solver(s.name);
  return chosen;
}

/// Whether `s` holds white space, a control character or an invisible code point, ASCII or
/// not (is_invisible: the soft hyphen, U+200B, the joiners, the bidirectional controls, U+061C,
/// U+3164, the tags U+E0000-U+E0FFF, ...): what a reader of a CSV header or an error message
/// would not see, so that "a" and "a<U+061C>" would be two columns that look the same.
bool GraphReader::has_blank(std::string_view s) {
  for (std::size_t i = 0; i < s.size();) {
    const auto c = static_cast<unsigned char>(s[i]);
    if (c < 0x80) {
      if (c <= 0x20 || c == 0x7f) return true;
      ++i;
      continue;
    }
    const std::size_t n = utf8_sequence(s.substr(i));
    if (n == 0) return true;
    const std::uint32_t cp = utf8_code_point(s.substr(i), n);
    if (is_invisible(cp) || cp == 0xa0 || cp == 0x1680 || (cp >= 0x2000 && cp <= 0x200a) ||
        cp == 0x202f || cp == 0x205f || cp == 0x3000)
      return true;
    i += n;
  }
  return false;
}

void GraphReader::read_blocks(Wiring& w, BlockArena& arena, const BuildInfo& info) const {
  const json& doc = spec_.doc;
  if (!doc.contains("blocks")) fail("/blocks", "is required: an object of block id -> block");
  const json& blocks = doc["blocks"];
  if (!blocks.is_object() || blocks.empty())
    fail("/blocks", "must be a non-empty object of block id -> {\"type\": ..., \"params\": ...}");
  for (const auto& [id, entry] : blocks.items()) {
    const std::string where = "/blocks/" + json_pointer_token(id);
    // '.' separates block and port, ',' CSV columns; quotes, backslashes and backquotes would
    // have to survive CSV headers, DOT and gnuplot scripts.
    if (id.empty() || id.find_first_of(".=,\"\\`") != std::string::npos || has_blank(id))
      fail(where, "block id '" + id +
                      "' must be non-empty and contain no '.', '=', ',', '\"', '\\', '`', "
                      "white space, control or invisible characters");
    if (!entry.is_object()) fail(where, "must be an object {\"type\": ..., \"params\": ...}");
    check_keys(file_, where, entry, {"type", "params", "description"});
    if (!entry.contains("type"))
      fail(where + "/type", "is required: a block type name (see `blockflow blocks`)");
    if (!entry["type"].is_string())
      fail(where + "/type",
           "must be a block type name (see `blockflow blocks`), got " + entry["type"].dump());
    const std::string type_name = entry["type"].get<std::string>();
    const BlockType* type = registry_.find(type_name);
    if (auto refused = registry_.refused_types().find(type_name);
        !type && refused != registry_.refused_types().end()) {
      const auto why = registry_.failed_plugins().find(refused->second);
      fail(where + "/type",
           "block type '" + type_name + "' is offered by the plugin " + refused->second +
               ", which was not loaded" +
               (why == registry_.failed_plugins().end() ? std::string() : ": " + why->second));
    }
    if (!type) {
      std::string msg = "unknown block type '" + type_name + "'" +
                        did_you_mean(type_name, registry_.names()) +
                        "; known: " + join(registry_.names()) +
                        "; if it comes from a plugin, the plugin may be missing from the plugin "
                        "path (" +
                        std::string(kPluginPathOption) + ")";
      if (!registry_.failed_plugins().empty())
        msg +=
            "; plugins that failed to load: " + std::to_string(registry_.failed_plugins().size()) +
            " (see `blockflow blocks`)";
      fail(where + "/type", msg);
    }
    json given = entry.contains("params") ? entry["params"] : json::object();
    if (!given.is_object()) fail(where + "/params", "must be an object");
    json merged = json::object();
    std::vector<std::string> known;
    for (const ParamSpec& p : type->params)
      known.push_back(p.name);
    for (const auto& [k, v] : given.items())
      if (std::find(known.begin(), known.end(), k) == known.end())
        fail(where + "/params/" + json_pointer_token(k),
             "unknown parameter '" + k + "' for " + type_name +
                 (known.empty() ? " (it takes none)" : " (parameters: " + join(known) + ")") +
                 did_you_mean(k, known));
    for (const ParamSpec& p : type->params) {
      if (given.contains(p.name))
        merged[p.name] = given[p.name];
      else if (!p.default_value.is_null())
        merged[p.name] = p.default_value;
      else if (p.optional)
        continue;
      else
        fail(where + "/params",
             "parameter '" + p.name + "' of " + type_name + " is required (" + p.doc + ")");
    }
    Params params(std::move(merged), file_, where + "/params", &info);
    BlockPtr block;
    try {
      BlockArena::Scope in_diagram(arena);  // blocks in the order of the graph's ids
      block = type->make(params);
    } catch (const GraphError&) {
      throw;
    } catch (...) {  // a plugin's `throw 42;` too
      fail(where, "block type '" + type_name + "' (" + type->origin +
                      ") failed to construct: " + what_was_thrown());
    }
    if (!block) fail(where, "block type '" + type_name + "' (" + type->origin + ") made no block");
    DiagramAssembler::Node node;
    node.id = id;
    node.type = type_name;
    node.origin = type->origin;
    node.block = std::move(block);
    w.nodes.push_back(std::move(node));
    w.index[id] = w.nodes.size() - 1;
    w.drivers.emplace_back(w.nodes.back().block->input_ports().size());
  }
}

Endpoint GraphReader::endpoint(const Wiring& w, const json& conn, const char* key, std::size_t ci,
                               bool input) const {
  const std::string where = "/connections/" + std::to_string(ci) + "/" + key;
  if (!conn.contains(key)) fail(where, std::string("is required: \"<block id>.<port>\""));
  if (!conn[key].is_string())
    fail(where, "must be a string \"<block id>.<port>\", got " + conn[key].dump());
  const std::string s = conn[key].get<std::string>();
  auto dot = s.rfind('.');
  if (dot == std::string::npos || dot == 0 || dot + 1 == s.size())
    fail(where, "must be \"<block id>.<port>\", got \"" + s + "\"");
  const std::string id = s.substr(0, dot), port = s.substr(dot + 1);
  auto it = w.index.find(id);
  if (it == w.index.end()) {
    std::vector<std::string> ids;
    for (const auto& n : w.nodes)
      ids.push_back(n.id);
    fail(where, "no block '" + id + "'" + did_you_mean(id, ids) + " (blocks: " + join(ids) + ")");
  }
  const Block& b = *w.nodes[it->second].block;
  const auto& ports = input ? b.input_ports() : b.output_ports();
  std::vector<std::string> names;
  for (std::size_t i = 0; i < ports.size(); ++i) {
    if (ports[i].name == port) return {it->second, i};
    names.push_back(ports[i].name);
  }
  const std::string kind = input ? "input" : "output";
  fail(where, "block '" + id + "' (" + w.nodes[it->second].type + ") has no " + kind + " port '" +
                  port + "'" + did_you_mean(port, names) + " (" + kind +
                  "s: " + (names.empty() ? "none" : join(names)) + ")");
}

void GraphReader::read_connections(Wiring& w) const {
  const json& doc = spec_.doc;
  if (!doc.contains("connections")) return;
  const json& conns = doc["connections"];
  if (!conns.is_array()) fail("/connections", "must be an array of {\"from\": ..., \"to\": ...}");
  for (std::size_t ci = 0; ci < conns.size(); ++ci) {
    const json& c = conns[ci];
    const std::string where = "/connections/" + std::to_string(ci);
    if (!c.is_object()) fail(where, "must be an object {\"from\": ..., \"to\": ...}");
    check_keys(file_, where, c, {"from", "to"});
    Connection conn{endpoint(w, c, "from", ci, false), endpoint(w, c, "to", ci, true), ci};
    auto& slot = w.drivers[conn.to.block][conn.to.port];
    if (slot) {
      const Connection& first = w.connections[*slot];
      fail(where + "/to", "input '" + w.port_name(conn.to, true) + "' already has a driver: '" +
                              w.port_name(first.from, false) + "' (/connections/" +
                              std::to_string(first.index) + "); an input has exactly one driver");
    }
    slot = w.connections.size();
    w.connections.push_back(conn);
  }
}

/// A plot's file `key`, under the rules of a sink's path (Params::path_inside), as written.
std::string GraphReader::relative_file(const json& plot, const std::string& key,
                                       const std::string& where) const {
  const json& v = plot[key];
  if (!v.is_string() || v.get<std::string>().empty())
    fail(where + "/" + key,
         "must be a non-empty file name relative to the output folder, got " + v.dump());
  Params(plot, file_, where)
      .path_inside(key, options_.output_dir, options_.allow_outside_paths, "the output folder");
  return v.get<std::string>();
}

/// The optional "plots": [{"csv", "out", "columns"?, "title"?}]: their shape and paths here;
/// the CLI checks their columns against their sinks' before the run and draws them after it.
std::vector<PlotSpec> GraphReader::read_plots(OutputClaims& claims) const {
  const json& doc = spec_.doc;
  std::vector<PlotSpec> out;
  if (!doc.contains("plots")) return out;
  const json& plots = doc["plots"];
  if (!plots.is_array())
    fail("/plots", "must be an array of {\"csv\": ..., \"out\": ..., \"columns\": [...]}");
  for (std::size_t i = 0; i < plots.size(); ++i) {
    const std::string where = "/plots/" + std::to_string(i);
    const json& p = plots[i];
    if (!p.is_object())
      fail(where, "must be an object {\"csv\": \"<sink file>\", \"out\": \"<file.png|svg>\"}");
    check_keys(file_, where, p, {"csv", "out", "columns", "title"});
    PlotSpec plot;
    plot.pointer = where;
    if (!p.contains("csv")) fail(where, "\"csv\" is required: the CSV file a sink writes");
    plot.csv = relative_file(p, "csv", where);
    if (!p.contains("out"))
      fail(where, "\"out\" is required: the figure, <name>.png or <name>.svg");
    plot.out = relative_file(p, "out", where);
    const std::string ext = std::filesystem::path(plot.out).extension().string();
    if (ext != ".png" && ext != ".svg")
      fail(where + "/out", "must end in .png or .svg, got '" + plot.out + "'");
    if (p.contains("columns")) {
      const json& cols = p["columns"];
      if (!cols.is_array() || cols.empty())
        fail(where + "/columns", "must be a non-empty array of column names, got " + cols.dump());
      for (std::size_t c = 0; c < cols.size(); ++c) {
        if (!cols[c].is_string() || cols[c].get<std::string>().empty())
          fail(where + "/columns/" + std::to_string(c),
               "must be a column name such as \"diff.stage2[0]\" or \"diff.stage2\", got " +
                   cols[c].dump());
        plot.columns.push_back(cols[c].get<std::string>());
      }
    }
    if (p.contains("title")) {
      if (!p["title"].is_string()) fail(where + "/title", "must be a string");
      plot.title = p["title"].get<std::string>();
    }
    // The figure, and the .partial file gnuplot draws it into before it is moved into place.
    for (const std::string& file : {plot.out, plot.out + ".partial"})
      if (const std::string other = claims.claim(options_.output_dir / file, where + "/out");
          !other.empty())
        fail(where + "/out", "'" + file + "' is also written by " + other);
    out.push_back(std::move(plot));
  }
  return out;
}

void GraphReader::check_drivers(const Wiring& w) const {
  for (std::size_t b = 0; b < w.nodes.size(); ++b)
    for (std::size_t p = 0; p < w.drivers[b].size(); ++p)
      if (!w.drivers[b][p])
        fail("/connections", "input '" + w.port_name({b, p}, true) +
                                 "' has no driver; add {\"from\": \"<block>.<port>\", \"to\": \"" +
                                 w.port_name({b, p}, true) + "\"}");
}

}  // namespace blockflow::assembly
