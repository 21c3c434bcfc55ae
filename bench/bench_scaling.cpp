// Scaling: chains of N simple blocks, ns per block per RK4 step (must stay flat as N grows).
//
//   gain:    sine -> N x gain -> integrator -> null sink
//            (the integrator gives the diagram a state, so the gains run at RK4 stages)
//   lowpass: sine -> N x lowpass (first order, one state each) -> null sink
//            (every block has a state: outputs and derivatives at every stage)
//   leaky:   the same chain of the plugin that docs/writing-a-plugin.md writes, a plain block
//            (dx/dt = -a x + u, y = x, a = 1/tau): compared with the lowpass of the same N
//   taylor_shift: sine with 3 derivatives -> mux (width 4) -> N x taylor_shift (delta +-0.01,
//            so the values stay put) -> integrator -> null sink: ns per output element per RK4
//            step (the block's y_i = sum_j delta^(j-i)/(j-i)! u_j, 4 elements)
#include <cmath>

#include "support.hpp"

namespace blockflow::bench {

/// The gain chain of `n` gains (ids sort in chain order).
json gain_chain(int n, double t_end, double dt) {
  json blocks = {
      {"src", {{"type", "sine"}}}, {"zint", {{"type", "integrator"}}}, {"zsink", null_sink({"u"})}};
  json conns = json::array();
  std::string prev = "src.y";
  char id[32];
  for (int i = 0; i < n; ++i) {
    std::snprintf(id, sizeof id, "g%05d", i);
    blocks[id] = {{"type", "gain"}, {"params", {{"k", 1.0 - 1e-6}}}};
    conns.push_back({{"from", prev}, {"to", std::string(id) + ".u"}});
    prev = std::string(id) + ".y";
  }
  conns.push_back({{"from", prev}, {"to", "zint.u"}});
  conns.push_back({{"from", "zint.y"}, {"to", "zsink.u"}});
  return graph(t_end, dt, blocks, conns);
}

namespace {

/// The chain of `n` first-order lowpass blocks, or of the docs' leaky integrators doing the same
/// work (ids sort in chain order).
json lowpass_chain(int n, double t_end, double dt, bool leaky = false) {
  json blocks = {{"src", {{"type", "sine"}}}, {"zsink", null_sink({"u"})}};
  json conns = json::array();
  std::string prev = "src.y";
  char id[32];
  for (int i = 0; i < n; ++i) {
    std::snprintf(id, sizeof id, "l%05d", i);
    blocks[id] = leaky ? json{{"type", "leaky_integrator"}, {"params", {{"a", 50}}}}
                       : json{{"type", "lowpass"}, {"params", {{"tau", 0.02}}}};
    conns.push_back({{"from", prev}, {"to", std::string(id) + ".u"}});
    prev = std::string(id) + ".y";
  }
  conns.push_back({{"from", prev}, {"to", "zsink.u"}});
  return graph(t_end, dt, blocks, conns);
}

void add(const std::string& family, int n) {
  const double dt = 1e-3;
  const bool gain = family == "gain", leaky = family == "leaky";
  const int blocks = gain ? n + 3 : n + 2;
  // About 2e6 block-steps per run (at least 20 steps); a handful in the smoke run.
  const auto steps = options().smoke ? 5 : std::max<std::int64_t>(20, 2000000 / blocks);
  const double t_end = static_cast<double>(steps) * dt;
  const std::string name = "scaling/" + family + " N=" + std::to_string(n);
  register_benchmark(name, [=](benchmark::State& state) {
    auto d = build(gain ? gain_chain(n, t_end, dt) : lowpass_chain(n, t_end, dt, leaky));
    if (static_cast<int>(d->num_blocks()) != blocks) state.SkipWithError("unexpected block count");
    run_loop(state, *d);
    state.counters["blocks"] = blocks;
  })->Unit(benchmark::kMillisecond);
  // The docs' plain block is compared with the built-in one doing the same work, at the same N;
  // the other chains with themselves at N = 10 (flat as N grows).
  const std::string lowpass_n = "scaling/lowpass N=" + std::to_string(n);
  std::function<bool(double, double)> met;
  if (leaky)
    met = [](double, double ratio) { return ratio <= 1.25; };
  else if (n >= 10)
    met = [n](double fig, double ratio) { return fig <= 10 && (n == 10 || ratio <= 1.25); };
  add_row({.name = name,
           .baseline = leaky     ? lowpass_n
                       : n == 10 ? ""
                                 : "scaling/" + family + " N=10",
           .figure = Figure::kNsPerBlockStep,
           .work = static_cast<double>(steps) * blocks,
           .unit = "ns/block/step",
           .target = leaky     ? "<= 1.25x the lowpass"
                     : n >= 10 ? "<= 10 ns; ratio to N=10 <= 1.25"
                               : "",
           .met = met,
           .note = (leaky ? "the docs' plugin, " : "") + std::to_string(blocks) + " blocks"});
}

/// The chain of `n` taylor_shift blocks on the sine's v, v', v'' and v'''.
json taylor_chain(int n, double t_end, double dt) {
  json blocks = {{"src", {{"type", "sine"}, {"params", {{"derivatives", 3}}}}},
                 {"mux", {{"type", "mux"}, {"params", {{"inputs", 2}}}}},
                 {"zint", {{"type", "integrator"}}},
                 {"zsink", null_sink({"u"})}};
  json conns =
      json::array({{{"from", "src.y"}, {"to", "mux.u0"}}, {{"from", "src.dy"}, {"to", "mux.u1"}}});
  std::string prev = "mux.y";
  char id[32];
  for (int i = 0; i < n; ++i) {
    std::snprintf(id, sizeof id, "t%05d", i);
    blocks[id] = {{"type", "taylor_shift"}, {"params", {{"delta", i % 2 ? -0.01 : 0.01}}}};
    conns.push_back({{"from", prev}, {"to", std::string(id) + ".u"}});
    prev = std::string(id) + ".y";
  }
  conns.push_back({{"from", prev}, {"to", "zint.u"}});
  conns.push_back({{"from", "zint.y"}, {"to", "zsink.u"}});
  return graph(t_end, dt, blocks, conns);
}

void add_taylor(int n) {
  const double dt = 1e-3;
  const int elements = 4 * n;
  const auto steps = options().smoke ? 5 : std::max<std::int64_t>(20, 2000000 / elements);
  const double t_end = static_cast<double>(steps) * dt;
  const std::string name = "scaling/taylor_shift N=" + std::to_string(n);
  register_benchmark(name, [=](benchmark::State& state) {
    auto d = build(taylor_chain(n, t_end, dt));
    run_loop(state, *d);
  })->Unit(benchmark::kMillisecond);
  add_row({.name = name,
           .figure = Figure::kNsPerBlockStep,
           .work = static_cast<double>(steps) * elements,
           .unit = "ns/element/step",
           // At N = 10 the sine, mux and integrator around the chain weigh in too.
           .target = n >= 1000 ? "<= 5 ns an output element" : "",
           .met = n >= 1000 ? std::function<bool(double, double)>(
                                  [](double fig, double) { return fig <= 5; })
                            : nullptr,
           .note = "4 estimates a block"});
}

}  // namespace

void register_scaling_benchmarks() {
  for (int n : {10, 1000})
    add_taylor(n);
  for (const char* family : {"gain", "lowpass"})
    for (int n : {1, 10, 100, 1000, 10000})
      add(family, n);
  for (int n : {10, 1000, 10000})
    add("leaky", n);
}

}  // namespace blockflow::bench
