// Diagram::build: the single point where a graph document becomes a runnable diagram. Every
// check on user input happens here, once; the stepping loop then trusts its data.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <map>

#include <boost/graph/adjacency_list.hpp>
#include <boost/graph/strong_components.hpp>
#include <boost/graph/topological_sort.hpp>

#include "block_arena.hpp"
#include "blockflow/diagram.hpp"
#include "blockflow/solver.hpp"

namespace blockflow {

namespace {

struct Endpoint {
  std::size_t block = 0;
  std::size_t port = 0;
};

struct Connection {
  Endpoint from, to;
  std::size_t index = 0;  // position in /connections
};

void check_keys(const std::string& file, const std::string& where, const json& obj,
                const std::vector<std::string>& allowed) {
  for (const auto& [k, v] : obj.items())
    if (std::find(allowed.begin(), allowed.end(), k) == allowed.end())
      throw GraphError(
          file, where + "/" + json_pointer_token(k),
          "unknown key '" + k + "' (expected: " + join(allowed) + ")" + did_you_mean(k, allowed));
}

}  // namespace

/// Builds a Diagram step by step; a friend of Diagram.
class DiagramAssembler {
 public:
  DiagramAssembler(const GraphSpec& spec, const Registry& registry, const BuildOptions& options)
      : spec_(spec), file_(spec.file), registry_(registry), options_(options) {}

  std::unique_ptr<Diagram> build() {
    d_.reset(new Diagram());
    d_->arena_ = std::make_unique<BlockArena>();
    const json& doc = spec_.doc;
    if (!doc.is_object()) fail("", "a graph must be a JSON object");
    check_keys(
        file_, "", doc,
        {"$schema", "format", "description", "simulation", "blocks", "connections", "plots"});
    if (!doc.contains("format"))
      fail("/format", std::string("is required: \"format\": \"") + kGraphFormat + "\"");
    if (doc["format"] != kGraphFormat)
      fail("/format", std::string("must be \"") + kGraphFormat + "\", got " + doc["format"].dump());
    if (doc.contains("description") && !doc["description"].is_string())
      fail("/description", "must be a string");
    read_simulation();
    read_blocks();
    read_connections();
    for (const auto& [name, who] : options_.reserved_outputs)  // claimed first: the caller's
      claim(options_.output_dir / name, who);
    read_plots();
    check_drivers();
    resolve_widths();
    charge_signals();
    configure_blocks();
    check_step_stability();
    check_inputs_are_not_written();
    check_outputs_can_be_written();
    check_plot_sources();
    schedule();
    describe_connections();
    layout();
    return std::move(d_);
  }

 private:
  [[noreturn]] void fail(const std::string& where, const std::string& message) const {
    throw GraphError(file_, where, message);
  }

  double sim_number(const json& sim, const char* key, const json& fallback) {
    if (sim.contains(key) && sim[key].is_null())
      fail(std::string("/simulation/") + key,
           fallback.is_null() ? "must be a number, got null"
                              : "must be a number, got null (leave it out for " +
                                    Params::show(fallback.get<double>()) + ")");
    const json& v = sim.contains(key) ? sim[key] : fallback;
    if (v.is_null()) fail("/simulation", std::string("\"") + key + "\" is required");
    if (!v.is_number())
      fail(std::string("/simulation/") + key, "must be a number, got " + v.dump());
    double x = v.get<double>();
    if (!std::isfinite(x)) fail(std::string("/simulation/") + key, "must be finite");
    return x;
  }

  void read_simulation() {
    const json& doc = spec_.doc;
    if (!doc.contains("simulation"))
      fail("/simulation", "is required: {\"t_end\": ..., \"dt\": ...}");
    const json& sim = doc["simulation"];
    if (!sim.is_object()) fail("/simulation", "must be an object");
    check_keys(file_, "/simulation", sim, {"t_start", "t_end", "dt", "solver"});
    BuildInfo& info = d_->info_;
    info.t_start = sim_number(sim, "t_start", 0.0);
    info.t_end = sim_number(sim, "t_end", nullptr);
    info.dt = sim_number(sim, "dt", nullptr);
    if (!(info.t_end > info.t_start))
      fail("/simulation/t_end", "must be > t_start (" + Params::show(info.t_start) + "), got " +
                                    Params::show(info.t_end));
    const double span = info.t_end - info.t_start;
    if (!(info.dt > 0)) fail("/simulation/dt", "must be > 0, got " + Params::show(info.dt));
    if (info.dt > span)
      fail("/simulation/dt",
           "must be <= t_end - t_start (" + Params::show(span) + "), got " + Params::show(info.dt));
    const double n = std::round(span / info.dt);
    if (n > 1e12) fail("/simulation/dt", "would need " + Params::show(n) + " steps (limit 1e12)");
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
    if (std::abs(n * info.dt - span) > 1e-9 * span)
      fail("/simulation/dt", "t_end - t_start (" + Params::show(span) +
                                 ") must be a whole number of steps of dt (" +
                                 Params::show(info.dt) + ")");
    info.steps = static_cast<std::int64_t>(n);
    info.output_dir = options_.output_dir;
    info.input_dir =
        options_.input_dir ? *options_.input_dir : std::filesystem::path(file_).parent_path();
    if (info.input_dir.empty()) info.input_dir = ".";
    info.max_buffer_bytes = options_.max_buffer_bytes;
    d_->budget_ = MemoryBudget(options_.max_buffer_bytes);
    info.budget = &d_->budget_;
    info.allow_outside_paths = options_.allow_outside_paths;
    std::string solver = "rk4";
    if (sim.contains("solver")) {
      if (!sim["solver"].is_string()) fail("/simulation/solver", "must be a string");
      solver = sim["solver"].get<std::string>();
    }
    try {
      d_->solver_ = make_solver(solver);
    } catch (const Error& e) {
      fail("/simulation/solver", e.what());
    }
    d_->solver_name_ = solver;
  }

  /// Whether `s` holds white space, a control character or an invisible code point, ASCII or
  /// not (is_invisible: the soft hyphen, U+200B, the joiners, the bidirectional controls, U+061C,
  /// U+3164, the tags U+E0000-U+E0FFF, ...): what a reader of a CSV header or an error message
  /// would not see, so that "a" and "a<U+061C>" would be two columns that look the same.
  static bool has_blank(std::string_view s) {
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

  void read_blocks() {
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
                          "; if it comes from a plugin, the plugin may be missing: `blockflow "
                          "blocks --plugin-path DIR` lists what loads";
        if (!registry_.failed_plugins().empty())
          msg += "; plugins that failed to load: " +
                 std::to_string(registry_.failed_plugins().size()) + " (see `blockflow blocks`)";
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
      Params params(std::move(merged), file_, where + "/params", &d_->info_);
      BlockPtr block;
      try {
        BlockArena::Scope in_diagram(*d_->arena_);  // blocks in the order of the graph's ids
        block = type->factory(params);
      } catch (const GraphError&) {
        throw;
      } catch (const std::exception& e) {
        fail(where, "block type '" + type_name + "' (" + type->origin +
                        ") failed to construct: " + e.what());
      } catch (...) {  // a plugin's `throw 42;`
        fail(where, "block type '" + type_name + "' (" + type->origin +
                        ") failed to construct: it threw something that is not a std::exception");
      }
      if (!block)
        fail(where, "block type '" + type_name + "' (" + type->origin + ") made no block");
      Diagram::Node node;
      node.id = id;
      node.type = type_name;
      node.origin = type->origin;
      node.block = std::move(block);
      nodes_.push_back(std::move(node));
      index_[id] = nodes_.size() - 1;
      drivers_.emplace_back(nodes_.back().block->input_ports().size());
    }
  }

  Endpoint endpoint(const json& conn, const char* key, std::size_t ci, bool input) {
    const std::string where = "/connections/" + std::to_string(ci) + "/" + key;
    if (!conn.contains(key)) fail(where, std::string("is required: \"<block id>.<port>\""));
    if (!conn[key].is_string())
      fail(where, "must be a string \"<block id>.<port>\", got " + conn[key].dump());
    const std::string s = conn[key].get<std::string>();
    auto dot = s.rfind('.');
    if (dot == std::string::npos || dot == 0 || dot + 1 == s.size())
      fail(where, "must be \"<block id>.<port>\", got \"" + s + "\"");
    const std::string id = s.substr(0, dot), port = s.substr(dot + 1);
    auto it = index_.find(id);
    if (it == index_.end()) {
      std::vector<std::string> ids;
      for (const auto& n : nodes_)
        ids.push_back(n.id);
      fail(where, "no block '" + id + "'" + did_you_mean(id, ids) + " (blocks: " + join(ids) + ")");
    }
    const Block& b = *nodes_[it->second].block;
    const auto& ports = input ? b.input_ports() : b.output_ports();
    std::vector<std::string> names;
    for (std::size_t i = 0; i < ports.size(); ++i) {
      if (ports[i].name == port) return {it->second, i};
      names.push_back(ports[i].name);
    }
    const std::string kind = input ? "input" : "output";
    fail(where, "block '" + id + "' (" + nodes_[it->second].type + ") has no " + kind + " port '" +
                    port + "'" + did_you_mean(port, names) + " (" + kind +
                    "s: " + (names.empty() ? "none" : join(names)) + ")");
  }

  void read_connections() {
    const json& doc = spec_.doc;
    if (!doc.contains("connections")) return;
    const json& conns = doc["connections"];
    if (!conns.is_array()) fail("/connections", "must be an array of {\"from\": ..., \"to\": ...}");
    for (std::size_t ci = 0; ci < conns.size(); ++ci) {
      const json& c = conns[ci];
      const std::string where = "/connections/" + std::to_string(ci);
      if (!c.is_object()) fail(where, "must be an object {\"from\": ..., \"to\": ...}");
      check_keys(file_, where, c, {"from", "to"});
      Connection conn{endpoint(c, "from", ci, false), endpoint(c, "to", ci, true), ci};
      auto& slot = drivers_[conn.to.block][conn.to.port];
      if (slot) {
        const Connection& first = connections_[*slot];
        fail(where + "/to", "input '" + port_name(conn.to, true) + "' already has a driver: '" +
                                port_name(first.from, false) + "' (/connections/" +
                                std::to_string(first.index) + "); an input has exactly one driver");
      }
      slot = connections_.size();
      connections_.push_back(conn);
    }
  }

  /// A plot's file `key`, under the rules of a sink's path (Params::path_inside), as written.
  std::string relative_file(const json& plot, const std::string& key, const std::string& where) {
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
  void read_plots() {
    const json& doc = spec_.doc;
    if (!doc.contains("plots")) return;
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
      if (!p.contains("csv")) fail(where, "\"csv\" is required: the file a csv_sink writes");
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
        if (const std::string other = claim(options_.output_dir / file, where + "/out");
            !other.empty())
          fail(where + "/out", "'" + file + "' is also written by " + other);
      d_->plots_.push_back(std::move(plot));
    }
  }

  /// The resolved connections, kept on the diagram for `blockflow dot` and other tools. Runs
  /// before layout() moves the nodes into the diagram.
  void describe_connections() {
    for (const Connection& c : connections_) {
      const Block& from = *nodes_[c.from.block].block;
      const Block& to = *nodes_[c.to.block].block;
      d_->connections_.push_back({.from_block = nodes_[c.from.block].id,
                                  .from_port = from.output_ports()[c.from.port].name,
                                  .to_block = nodes_[c.to.block].id,
                                  .to_port = to.input_ports()[c.to.port].name,
                                  .width = out_w_[c.from.block][c.from.port],
                                  .feedthrough = to.input_ports()[c.to.port].feedthrough,
                                  .index = c.index});
    }
  }

  std::string port_name(Endpoint e, bool input) const {
    const Block& b = *nodes_[e.block].block;
    return nodes_[e.block].id + "." +
           (input ? b.input_ports()[e.port].name : b.output_ports()[e.port].name);
  }

  void check_drivers() {
    for (std::size_t b = 0; b < nodes_.size(); ++b)
      for (std::size_t p = 0; p < drivers_[b].size(); ++p)
        if (!drivers_[b][p])
          fail("/connections",
               "input '" + port_name({b, p}, true) +
                   "' has no driver; add {\"from\": \"<block>.<port>\", \"to\": \"" +
                   port_name({b, p}, true) + "\"}");
  }

  void resolve_widths() {
    const std::size_t n = nodes_.size();
    in_w_.resize(n);
    out_w_.resize(n);
    for (std::size_t b = 0; b < n; ++b) {
      const Block& blk = *nodes_[b].block;
      for (const auto& p : blk.input_ports())
        in_w_[b].push_back(p.width);
      for (const auto& p : blk.output_ports())
        out_w_[b].push_back(p.width);
    }
    // Fixpoint by worklist: an inherited input takes its driver's width as soon as that is known,
    // and a block is asked again to fill its outputs only when one of its inputs changed, so a
    // long chain resolves in linear time.
    std::vector<std::vector<std::size_t>> fanout(n);  // connections by driving block
    for (std::size_t i = 0; i < connections_.size(); ++i)
      fanout[connections_[i].from.block].push_back(i);
    std::vector<std::size_t> work;
    std::vector<char> queued(n, 0);
    auto feed = [&](const Connection& c) {
      int& in = in_w_[c.to.block][c.to.port];
      const int out = out_w_[c.from.block][c.from.port];
      if (in != kInherit || out <= 0 ||
          nodes_[c.to.block].block->input_ports()[c.to.port].width != kInherit)
        return;
      in = out;
      if (!queued[c.to.block]) {
        queued[c.to.block] = 1;
        work.push_back(c.to.block);
      }
    };
    for (std::size_t b = 0; b < n; ++b) {
      queued[b] = 1;
      work.push_back(b);
    }
    for (const Connection& c : connections_)
      feed(c);
    std::vector<int> before;
    while (!work.empty()) {
      const std::size_t b = work.back();
      work.pop_back();
      queued[b] = 0;
      before = out_w_[b];
      try {
        nodes_[b].block->propagate_widths(in_w_[b], out_w_[b]);
      } catch (const std::exception& e) {  // a width beyond int (a mux of very wide inputs)
        fail("/blocks/" + json_pointer_token(nodes_[b].id), e.what());
      }
      for (std::size_t i : fanout[b])
        if (before[connections_[i].from.port] != out_w_[b][connections_[i].from.port])
          feed(connections_[i]);
    }
    for (std::size_t b = 0; b < n; ++b)
      for (std::size_t p = 0; p < out_w_[b].size(); ++p)
        if (out_w_[b][p] <= 0)
          fail("/blocks/" + json_pointer_token(nodes_[b].id),
               "cannot infer the width of output '" + port_name({b, p}, false) +
                   "': nothing upstream fixes it (give a source or an initial value a width)");
    for (const Connection& c : connections_) {
      const int in = in_w_[c.to.block][c.to.port];
      const int out = out_w_[c.from.block][c.from.port];
      if (in != out)
        fail("/connections/" + std::to_string(c.index),
             "output '" + port_name(c.from, false) + "' (width " + std::to_string(out) +
                 ") cannot drive input '" + port_name(c.to, true) + "' (width " +
                 std::to_string(in) + ")");
    }
  }

  /// Records that `who` (a block when `block`) writes `file`; returns who wrote it first, or ""
  /// when it was free.
  std::string claim(const std::filesystem::path& file, const std::string& who,
                    const std::optional<std::string>& block = std::nullopt) {
    const auto [it, inserted] =
        outputs_.emplace(file_identity(file), Writer{who, block.has_value(), block.value_or("")});
    return inserted ? std::string() : it->second.who;
  }
  /// One name for every spelling of a file: absolute, with ".", ".." and the symbolic links of
  /// its existing folders resolved (out/a.csv, ./out/a.csv and /abs/out/a.csv are one file).
  static std::filesystem::path file_identity(const std::filesystem::path& file) {
    std::error_code ec;
    auto p = std::filesystem::weakly_canonical(std::filesystem::absolute(file, ec), ec);
    return ec ? file.lexically_normal() : p;
  }

  /// A plot draws a file that a sink of this graph writes: any other would be found missing only
  /// after the run, or be an earlier run's file.
  void check_plot_sources() {
    for (PlotSpec& plot : d_->plots_) {
      const auto it = outputs_.find(file_identity(options_.output_dir / plot.csv));
      if (it != outputs_.end() && it->second.block) {
        plot.sink = it->second.id;
        continue;
      }
      const auto out_dir = file_identity(options_.output_dir);
      std::vector<std::string> written;
      for (const auto& [file, writer] : outputs_)
        if (writer.block && file.extension() != ".partial")
          written.push_back(file.lexically_relative(out_dir).generic_string());
      fail(plot.pointer + "/csv", "'" + plot.csv +
                                      "' is not a file that a sink of this graph writes" +
                                      (written.empty() ? std::string(" (no sink writes a file)")
                                                       : " (sinks write: " + join(written) + ")") +
                                      did_you_mean(plot.csv, written));
    }
  }

  /// Refuses a step at which the solver makes a decaying mode of a block grow (|R(lambda dt)| >
  /// 1 for Re lambda < 0, R the method's stability function): such a run diverges, or stays
  /// finite and wrong until it does. The message names the block whose modes need the smallest
  /// step, and that step, under which every block's modes decay.
  void check_step_stability() {
    const Solver& solver = *d_->solver_;
    const double dt = d_->info_.dt;
    const auto growth = [&](std::complex<double> lambda, double h) {
      return std::abs(solver.amplification(lambda * h).value_or(1.0));
    };
    struct Worst {
      const Diagram::Node* node = nullptr;
      std::complex<double> lambda;
      double stable = 0;  // the largest stable step for lambda
    } worst;
    for (const auto& node : nodes_)
      for (const auto lambda : node.block->eigenvalues()) {
        if (!std::isfinite(std::abs(lambda)))
          fail("/blocks/" + json_pointer_token(node.id),
               "has a mode whose eigenvalue is not a finite number (" +
                   Params::show(lambda.real()) + " 1/s): no step is small enough");
        // Decaying modes only; a real part within rounding of 0 (undamped oscillators, whose
        // computed roots scatter across the axis) is the model's, as is growth.
        if (!(lambda.real() < -1e-8 * std::abs(lambda))) continue;
        // A factor of 1 + 1e-9 a step is rounding at the edge of the stable region.
        if (!(growth(lambda, dt) > 1 + 1e-9)) continue;
        // Halve to a stable step (a fast mode may need many halvings), then bisect.
        double unstable = dt, stable = dt / 2;
        while (stable > 0 && growth(lambda, stable) > 1)
          unstable = stable, stable /= 2;
        for (int i = 0; i < 60; ++i) {
          const double h = 0.5 * (stable + unstable);
          (growth(lambda, h) <= 1 ? stable : unstable) = h;
        }
        if (!worst.node || stable < worst.stable) worst = {&node, lambda, stable};
      }
    if (!worst.node) return;
    if (!(worst.stable > 0))
      fail("/blocks/" + json_pointer_token(worst.node->id),
           "has a mode of eigenvalue " + Params::show(worst.lambda.real()) +
               " 1/s, too fast for any step a double can hold");
    const auto g3 = [](double v) {  // 3 significant digits
      char text[32];
      std::snprintf(text, sizeof text, "%.3g", v);
      return std::string(text);
    };
    const double digit = std::pow(10.0, std::floor(std::log10(worst.stable)) - 2);
    // Down to 3 digits: the bisection ends just below the bound.
    const double stable = std::floor(worst.stable * (1 + 1e-12) / digit) * digit;
    std::complex<double> lambda = worst.lambda;
    // Multiple roots come out of the eigenvalue solver split by about 1% (8-fold) and more.
    if (std::abs(lambda.imag()) < 1e-2 * std::abs(lambda)) lambda.imag(0);
    const std::string eigenvalue = lambda.imag() == 0
                                       ? g3(lambda.real())
                                       : g3(lambda.real()) + (lambda.imag() < 0 ? " - " : " + ") +
                                             g3(std::abs(lambda.imag())) + "i";
    fail("/blocks/" + json_pointer_token(worst.node->id),
         "has a mode of eigenvalue " + eigenvalue + " 1/s, which " + d_->solver_name_ +
             " at dt = " + Params::show(dt) + " makes grow " + g3(growth(worst.lambda, dt)) +
             "-fold a step instead of decay: the run would diverge. Take dt <= " + g3(stable) +
             ", or slower dynamics");
  }

  /// Nothing the run writes is a file that a block reads (Configuration::reads_file), whichever
  /// of the two was configured first.
  void check_inputs_are_not_written() {
    // The graph file is read before the run, but a sink that replaced it would lose the graph.
    if (std::error_code ec; std::filesystem::is_regular_file(spec_.file, ec))
      for (const auto& [file, writer] : outputs_)
        if (file == file_identity(spec_.file))
          fail(writer.block                  ? "/blocks/" + json_pointer_token(writer.id)
               : writer.who.starts_with('/') ? writer.who
                                             : "",
               "'" + spec_.file + "' is the graph's own file, and " + writer.who +
                   " would replace it");
    for (const Input& in : inputs_)
      if (const auto it = outputs_.find(in.identity); it != outputs_.end())
        fail("/blocks/" + json_pointer_token(nodes_[in.block].id) + "/params/" +
                 json_pointer_token(in.param),
             "'" + in.file.string() + "' is written by " + it->second.who +
                 " in this run, which would replace the data it reads");
  }

  /// What would make the run fail only when it writes: an output folder that is a file or that
  /// a link takes out of the working folder, a folder where a file is to go, a file where a
  /// folder is to be made.
  void check_outputs_can_be_written() {
    namespace fs = std::filesystem;
    std::error_code ec;
    const fs::path& out = options_.output_dir;
    if (fs::exists(out, ec) && !fs::is_directory(out, ec))
      throw GraphError("", "", "the output folder '" + out.string() + "' is a file");
    if (!options_.allow_outside_paths) {
      // out/<graph name> by default, or what --out says: spelled inside the working folder, it
      // may lead elsewhere through a link (one committed with the graphs, say).
      const fs::path cwd = fs::weakly_canonical(fs::current_path(ec), ec);
      const fs::path spelled = (cwd / out).lexically_normal();
      const fs::path real = fs::weakly_canonical(spelled, ec);
      const auto inside = [&](const fs::path& p) {
        return std::mismatch(cwd.begin(), cwd.end(), p.begin(), p.end()).first == cwd.end();
      };
      if (!ec && inside(spelled) && !inside(real))
        throw GraphError("", "",
                         "the output folder '" + out.string() +
                             "' leads through a symbolic link to '" + real.string() +
                             "', outside the working folder (--allow-outside-paths permits it)");
    }
    for (const auto& [file, writer] : outputs_) {
      const std::string where = writer.block ? "/blocks/" + json_pointer_token(writer.id)
                                : writer.who.starts_with('/') ? writer.who
                                                              : "";
      if (fs::is_directory(file, ec))
        fail(where, "'" + file.string() + "' is a folder, so " + writer.who +
                        " cannot write its file there");
      for (fs::path p = file.parent_path(); !p.empty() && p != p.parent_path();
           p = p.parent_path()) {
        if (!fs::exists(p, ec)) continue;
        if (!fs::is_directory(p, ec))
          fail(where, "'" + p.string() + "' is a file, so " + writer.who + " cannot write '" +
                          file.string() + "' below it");
        break;
      }
    }
  }

  /// Charges the signals (every output port) to the run's budget before the blocks are
  /// configured: what a block allocates per element of its signals is then bounded too.
  void charge_signals() {
    double nsig = 0;
    for (const auto& widths : out_w_)
      for (int w : widths)
        nsig += w;
    const double bytes = 8.0 * nsig;
    if (const std::string why = d_->budget_.refusal(bytes); !why.empty())
      fail("/blocks", "the diagram's signals would need " + mebibytes(bytes) + ", " + why);
    d_->budget_.charge(bytes);
  }

  void configure_blocks() {
    for (std::size_t b = 0; b < nodes_.size(); ++b) {
      std::vector<std::string> sources;
      for (const auto& drv : drivers_[b])
        sources.push_back(port_name(connections_[*drv].from, false));
      Configuration c{in_w_[b],
                      out_w_[b],
                      sources,
                      &d_->info_,
                      [this](const std::string& id) -> const Block* {
                        auto it = index_.find(id);
                        return it == index_.end() ? nullptr : nodes_[it->second].block.get();
                      },
                      [this, b](const std::filesystem::path& file) {
                        return claim(file, "block '" + nodes_[b].id + "'", nodes_[b].id);
                      },
                      [this, b](std::size_t port) {
                        return "/connections/" +
                               std::to_string(connections_[*drivers_[b][port]].index);
                      },
                      [this, b](const std::filesystem::path& file, const std::string& param) {
                        inputs_.push_back({file_identity(file), file, b, param});
                      }};
      try {
        nodes_[b].block->configure(c);
      } catch (const GraphError&) {
        throw;
      } catch (const std::exception& e) {
        fail("/blocks/" + json_pointer_token(nodes_[b].id),
             "block '" + nodes_[b].id + "' (" + nodes_[b].type +
                 ") cannot be configured: " + e.what());
      } catch (...) {
        fail("/blocks/" + json_pointer_token(nodes_[b].id),
             "block '" + nodes_[b].id + "' (" + nodes_[b].type + ", " + nodes_[b].origin +
                 ") cannot be configured: it threw something that is not a std::exception");
      }
      // The runtime reads states in place of outputs declared as states: they must be there.
      const Block& block = *nodes_[b].block;
      for (std::size_t p = 0; p < out_w_[b].size(); ++p)
        if (const auto first = block.output_states(p);
            first && (*first >= block.num_states() ||
                      static_cast<std::size_t>(out_w_[b][p]) > block.num_states() - *first))
          throw Error("block type '" + nodes_[b].type + "' (block '" + nodes_[b].id +
                      "') declares its output '" + block.output_ports()[p].name + "' as states " +
                      std::to_string(*first) + ".." +
                      std::to_string(*first + static_cast<std::size_t>(out_w_[b][p]) - 1) +
                      " but has " + std::to_string(block.num_states()) + " states");
    }
  }

  void schedule() {
    using Graph = boost::adjacency_list<boost::vecS, boost::vecS, boost::directedS>;
    Graph g(nodes_.size());
    for (const Connection& c : connections_)
      if (nodes_[c.to.block].block->input_ports()[c.to.port].feedthrough)
        boost::add_edge(c.from.block, c.to.block, g);
    std::vector<std::size_t> reverse_order;
    try {
      boost::topological_sort(g, std::back_inserter(reverse_order));
    } catch (const boost::not_a_dag&) {
      std::vector<std::size_t> comp(nodes_.size());
      const std::size_t ncomp = boost::strong_components(
          g, boost::make_iterator_property_map(comp.begin(), boost::get(boost::vertex_index, g)));
      std::vector<std::vector<std::string>> members(ncomp);
      for (std::size_t b = 0; b < nodes_.size(); ++b)
        members[comp[b]].push_back(nodes_[b].id);
      std::vector<std::string> loops;
      for (std::size_t k = 0; k < ncomp; ++k) {
        bool self = members[k].size() == 1 &&
                    boost::edge(index_.at(members[k][0]), index_.at(members[k][0]), g).second;
        if (members[k].size() > 1 || self) loops.push_back(join(members[k]));
      }
      fail("/connections", "algebraic loop through blocks " + join(loops, "; and through ") +
                               ": each feeds its input straight to its output; break the loop "
                               "with an integrator or a transport_delay");
    }
    order_.assign(reverse_order.rbegin(), reverse_order.rend());
  }

  void layout() {
    // Nodes move into evaluation order; signals and states are laid out in that order, so a
    // step walks memory forwards.
    std::vector<std::size_t> new_index(nodes_.size());
    for (std::size_t k = 0; k < order_.size(); ++k)
      new_index[order_[k]] = k;
    // Offsets first (outputs and states of each block, in evaluation order), so that the size is
    // checked before anything is allocated.
    std::vector<std::size_t> out_offset(nodes_.size()), x_offset(nodes_.size());
    std::size_t nsig = 0, nx = 0;
    for (std::size_t b : order_) {
      out_offset[b] = nsig;
      for (int w : out_w_[b])
        nsig += static_cast<std::size_t>(w);
      x_offset[b] = nx;
      nx += nodes_[b].block->num_states();
    }
    // The signals are charged before the blocks were configured (charge_signals).
    const double bytes = 8.0 * static_cast<double>(nx);
    if (const std::string why = d_->budget_.refusal(bytes, "the signals and the blocks");
        !why.empty())
      fail("/blocks", "the diagram's states would need " + mebibytes(bytes) + ", " + why);
    d_->budget_.charge(bytes);
    if (nx > UINT32_MAX || nodes_.size() > UINT32_MAX)  // the call records' 32-bit indices
      fail("/blocks", "the diagram has " + std::to_string(nodes_.size()) + " blocks and " +
                          std::to_string(nx) + " states; the limit is 4294967295 of each");
    d_->signals_.assign(nsig, 0.0);
    double* sig = d_->signals_.data();
    auto signal_of = [&](Endpoint e) {
      std::size_t off = out_offset[e.block];
      for (std::size_t p = 0; p < e.port; ++p)
        off += static_cast<std::size_t>(out_w_[e.block][p]);
      return sig + off;
    };
    for (std::size_t b : order_) {
      Diagram::Node& node = nodes_[b];
      std::size_t off = out_offset[b];
      for (int w : out_w_[b]) {
        node.out.emplace_back(sig + off, static_cast<std::size_t>(w));
        off += static_cast<std::size_t>(w);
      }
      for (std::size_t p = 0; p < drivers_[b].size(); ++p) {
        const Connection& c = connections_[*drivers_[b][p]];
        node.in.emplace_back(signal_of(c.from), static_cast<std::size_t>(in_w_[b][p]));
      }
      node.x_offset = x_offset[b];
      node.nx = node.block->num_states();
    }
    d_->x_.assign(nx, 0.0);
    for (std::size_t b : order_) {
      d_->node_index_.emplace(nodes_[b].id, d_->nodes_.size());
      d_->nodes_.push_back(std::move(nodes_[b]));
    }
    for (std::size_t k = 0; k < d_->nodes_.size(); ++k) {
      const Diagram::Node& node = d_->nodes_[k];
      if (!node.out.empty()) d_->output_nodes_.push_back(k);
      if (node.nx > 0) d_->state_nodes_.push_back(k);
      if (node.block->has_update()) d_->update_nodes_.push_back(k);
    }
  }

  const GraphSpec& spec_;
  std::string file_;
  const Registry& registry_;
  BuildOptions options_;
  std::unique_ptr<Diagram> d_;  // owns the blocks' arena: declared before nodes_, destroyed after
  std::vector<Diagram::Node> nodes_;
  std::map<std::string, std::size_t> index_;
  /// Files that sinks, plots and the caller will write (lexically normal) -> who writes each.
  struct Writer {
    std::string who;     // for messages: "block 's1'", "/plots/0/out", ...
    bool block = false;  // a block of the graph (a sink), not a plot or the caller
    std::string id;      // the block's
  };
  std::map<std::filesystem::path, Writer> outputs_;  // by file_identity()
  struct Input {
    std::filesystem::path identity, file;  // file_identity(file), and as the block named it
    std::size_t block = 0;
    std::string param;
  };
  std::vector<Input> inputs_;  // files that blocks read (Configuration::reads_file)
  std::vector<std::vector<std::optional<std::size_t>>> drivers_;  // per block, per input
  std::vector<Connection> connections_;
  std::vector<std::vector<int>> in_w_, out_w_;
  std::vector<std::size_t> order_;
};

std::unique_ptr<Diagram> Diagram::build(const GraphSpec& spec, const Registry& registry,
                                        const BuildOptions& options) {
  return DiagramAssembler(spec, registry, options).build();
}

}  // namespace blockflow
