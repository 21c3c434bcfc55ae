// Per block type: steps/s of a tiny diagram around one block, for every type in the registry
// (built-ins and plugins), so a new block type is covered without touching this file.
//
//   src (sine, or a constant for a fixed-width input) -> block -> integrator per output -> null
//   sink
//
// The integrators give the diagram continuous states, so the block is evaluated the way the
// runtime drives it: at every major step and at the four RK4 stages. The baseline, "harness", is
// the same diagram without the block (src -> integrator -> null sink).
#include <cmath>
#include <fstream>

#include "support.hpp"

namespace blockflow::bench {
namespace {

/// Values for required parameters that have no default (the registry cannot give them).
json required_value(const std::string& type, const std::string& param) {
  if (type == "transport_delay" && param == "delay") return 0.01;
  if (type == "two_step_differentiator" && param == "delta") return 0.5;
  if (type == "constant" && param == "value") return 1.0;
  if (type == "select" && param == "indices") return 0;
  if (type == "csv_source" && param == "path") {
    const auto file = scratch_dir() / "bench_source.csv";
    if (!std::filesystem::exists(file)) {
      std::ofstream out(file);
      out << "t,v\n";
      for (int i = 0; i <= 1000; ++i)
        out << i * 0.1 << "," << std::sin(i * 0.1) << "\n";
    }
    return file.filename().string();  // sources read relative to the graph's folder
  }
  return 1.0;  // a guess for a new type; the table says so if it is refused
}

/// Optional parameters a type needs in some combination (the registry cannot tell).
json preset(const std::string& type) {
  if (type == "chirp") return {{"f0", 1}, {"f1", 10}};
  return json::object();
}

/// The diagram around one block of type `type` with parameters `given` (merged over defaults).
json harness(const BlockType& type, const json& given, double t_end) {
  json merged = preset(type.name);
  for (const ParamSpec& p : type.params) {
    if (merged.contains(p.name) && !given.contains(p.name)) continue;
    if (given.contains(p.name))
      merged[p.name] = given[p.name];
    else if (!p.default_value.is_null())
      merged[p.name] = p.default_value;
    else if (!p.optional)
      merged[p.name] = required_value(type.name, p.name);
  }
  if (type.name == "csv_sink") merged["path"] = "bench_csv_sink.csv";
  if (type.name == "npy_sink") merged["path"] = "bench_npy_sink.npy";
  // A probe instance tells the ports (their names can depend on the parameters).
  BuildInfo folders;
  folders.output_dir = folders.input_dir = scratch_dir();
  BlockPtr probe = type.make(Params(merged, "bench", "/blocks/dut/params", &folders));
  json blocks = {{"dut", {{"type", type.name}, {"params", merged}}},
                 {"src", {{"type", "sine"}, {"params", {{"omega", 3}}}}},
                 {"src_int", {{"type", "integrator"}}}};
  json conns = json::array();
  std::vector<std::string> sink_inputs = {"base"};
  conns.push_back({{"from", "src.y"}, {"to", "src_int.u"}});
  conns.push_back({{"from", "src_int.y"}, {"to", "sink.base"}});
  const auto& ins = probe->input_ports();
  for (std::size_t i = 0; i < ins.size(); ++i) {
    std::string from = "src.y";
    if (ins[i].width > 1) {
      const std::string id = "src" + std::to_string(i);
      blocks[id] = {{"type", "constant"},
                    {"params", {{"value", json(std::vector<double>(ins[i].width, 0.5))}}}};
      from = id + ".y";
    }
    conns.push_back({{"from", from}, {"to", "dut." + ins[i].name}});
  }
  const auto& outs = probe->output_ports();
  for (std::size_t j = 0; j < outs.size(); ++j) {
    const std::string id = "int" + std::to_string(j), port = "o" + std::to_string(j);
    blocks[id] = {{"type", "integrator"}};
    conns.push_back({{"from", "dut." + outs[j].name}, {"to", id + ".u"}});
    conns.push_back({{"from", id + ".y"}, {"to", "sink." + port}});
    sink_inputs.push_back(port);
  }
  blocks["sink"] = null_sink(sink_inputs);
  return graph(t_end, 1e-3, blocks, conns);
}

json baseline_harness(double t_end) {
  return graph(t_end, 1e-3,
               {{"src", {{"type", "sine"}, {"params", {{"omega", 3}}}}},
                {"src_int", {{"type", "integrator"}}},
                {"sink", null_sink({"base"})}},
               json::array({{{"from", "src.y"}, {"to", "src_int.u"}},
                            {{"from", "src_int.y"}, {"to", "sink.base"}}}));
}

/// `own`: a built-in type, which the harness must be able to run (a failure otherwise).
void add(const std::string& name, std::function<json()> make, double steps, bool own = true) {
  register_benchmark(name, [make, own](benchmark::State& state) {
    std::unique_ptr<Diagram> d;
    try {
      d = build(make());
    } catch (const std::exception& e) {
      // A plugin type whose parameters the harness cannot guess: reported, not a failure.
      state.SkipWithError(
          ((own ? "the harness no longer runs this type: " : kHarnessError) + std::string(e.what()))
              .c_str());
      return;
    }
    run_loop(state, *d);
  })->Unit(benchmark::kMicrosecond);
  add_row({.name = name,
           .baseline = name == "block/harness" ? "" : "block/harness",
           .figure = Figure::kNsPerStep,
           .work = steps,
           .unit = "ns/step"});
}

}  // namespace

void register_block_benchmarks() {
  const double t_end = options().smoke ? 0.2 : 20;  // dt = 1e-3
  const double steps = t_end / 1e-3;
  add(
      "block/harness", [t_end] { return baseline_harness(t_end); }, steps);
  struct Variant {
    std::string type, label;
    json params;
  };
  std::vector<Variant> variants;
  for (const auto& [name, type] : registry().types())
    variants.push_back({name, "", json::object()});
  // Variants worth their own line: other code paths of the same type.
  variants.push_back({"sine", "derivatives=3", {{"derivatives", 3}}});
  variants.push_back({"transport_delay", "linear", {{"interpolation", "linear"}}});
  variants.push_back({"csv_sink", "every=10", {{"every", 10}}});
  variants.push_back({"npy_sink", "every=10", {{"every", 10}}});
  const json schedule = {{"R0", 100}, {"p", 7}, {"t_max", 1}};
  for (const char* t : {"high_gain_differentiator", "two_step_differentiator"})
    if (registry().find(t)) variants.push_back({t, "R=100t^7", {{"R", schedule}}});
  for (const Variant& v : variants) {
    const BlockType* type = registry().find(v.type);
    if (!type) continue;
    const std::string name = "block/" + v.type + (v.label.empty() ? "" : ":" + v.label);
    json params = v.params;
    add(
        name, [type, params, t_end] { return harness(*type, params, t_end); }, steps,
        type->origin == "built-in");
  }
}

}  // namespace blockflow::bench
