// The paper's section 4.2 diagram end to end through the runtime, against the hand-fused loop
// (fused.hpp): sine -> transport_delay (0.5 s) -> differentiator (R = 100 t^7 up to t = 1) -> a
// sink that records nothing; dt = 0.000125, t in [0, 20], RK4. Also the high-gain differentiator,
// n = 2 and n = 8, and odeint's runge_kutta4 against a hand-written RK4 over the same blocks.
#include <boost/numeric/odeint/stepper/runge_kutta4.hpp>

#include "blockflow/solver.hpp"
#include "fused.hpp"
#include "support.hpp"

namespace blockflow::bench {
namespace {

constexpr double kDt = 0.000125;

double t_end() {
  return options().smoke ? 0.75 : 20;
}
std::int64_t steps() {
  return static_cast<std::int64_t>(std::llround(t_end() / kDt));
}

/// The paper diagram; `record_last` makes the sink keep the first and the last row.
json paper_graph(const std::string& type, int n, bool record_last = false) {
  json diff = {{"order", n}, {"R", {{"R0", 100}, {"p", 7}, {"t_max", 1}}}};
  if (type == "two_step_differentiator") diff["delta"] = 0.5;
  const std::string out = type == "two_step_differentiator" ? "stage2" : "x";
  json sink = null_sink({"estimate"});
  if (record_last) sink["params"]["every"] = steps();
  return graph(t_end(), kDt,
               {{"source", {{"type", "sine"}}},
                {"delay", {{"type", "transport_delay"}, {"params", {{"delay", 0.5}}}}},
                {"diff", {{"type", type}, {"params", diff}}},
                {"sink", sink}},
               json::array({{{"from", "source.y"}, {"to", "delay.u"}},
                            {{"from", "delay.y"}, {"to", "diff.u"}},
                            {{"from", "diff." + out}, {"to", "sink.estimate"}}}));
}

FusedSetup fused_setup() {
  return {.dt = kDt, .steps = steps()};
}

/// Largest |runtime - fused| over the final estimates (the two must compute the same numbers).
template <int N, bool TwoStep>
double disagreement(const std::string& type) {
  auto d = build(paper_graph(type, N, true));
  d->run();
  const Recording& r = d->recording("sink");
  auto x = FusedPaper<N, TwoStep>(fused_setup()).run();
  const std::size_t off = TwoStep ? N : 0;
  double worst = 0;
  for (std::size_t i = 0; i < N; ++i)
    worst = std::max(worst, std::abs(r.at(r.rows() - 1, i + 1) - x[off + i]));
  return worst;
}

template <int N, bool TwoStep>
void add_pair(const std::string& type, const std::string& label) {
  const std::string name = "paper/" + label + " n=" + std::to_string(N);
  register_benchmark(name, [type](benchmark::State& state) {
    auto d = build(paper_graph(type, N));
    run_loop(state, *d);
    state.counters["max_diff_vs_fused"] = disagreement<N, TwoStep>(type);
  })->Unit(benchmark::kMillisecond);
  register_benchmark((name + " fused"), [](benchmark::State& state) {
    FusedPaper<N, TwoStep> f(fused_setup());
    for (auto _ : state) {
      auto x = f.run();
      benchmark::DoNotOptimize(x);
    }
    state.SetItemsProcessed(state.iterations() * fused_setup().steps);
  })->Unit(benchmark::kMillisecond);
  const bool main = TwoStep && N == 4;
  const double work = static_cast<double>(steps());
  add_row({.name = name,
           .baseline = name + " fused",
           .work = work,
           .unit = "ns/step",
           .target = main ? "ratio <= 1.25" : "",
           .met = main ? std::function<bool(double, double)>(
                             [](double, double ratio) { return ratio <= 1.25; })
                       : nullptr});
  add_row({.name = name + " fused", .work = work, .unit = "ns/step"});
}

// ---- odeint's runge_kutta4 against a hand-written RK4, over the same blocks ----------------

/// The paper diagram's blocks (taken from a built Diagram, so configured exactly as the runtime
/// configures them) evaluated as one OdeSystem, the way the runtime evaluates them: at each stage
/// the delay's and the differentiator's outputs and the differentiator's derivatives; at each
/// major step the outputs of all and the delay's new input sample.
class PaperSystem final : public OdeSystem {
 public:
  explicit PaperSystem(Diagram& d)
      : src_(d.block("source")), delay_(d.block("delay")), diff_(d.block("diff")) {
    const std::size_t ports = diff_.output_ports().size();
    const std::size_t w = d.num_states();  // every port of the differentiators: order wide
    y_diff_.assign(ports * w, 0.0);
    for (std::size_t p = 0; p < ports; ++p)
      diff_out_.emplace_back(y_diff_.data() + p * w, w);
  }
  void operator()(const State& x, State& dx, double t) override {
    stage(t, x);
    diff_.derivatives(t, x, Inputs(&diff_in_, 1), dx);
  }
  void initialize(double t0, State& x) {
    std::fill(x.begin(), x.end(), 0.0);
    src_.initialize(t0, {});
    delay_.initialize(t0, {});
    delay_.recorded_inputs()[0].history->clear();
    diff_.initialize(t0, x);
  }
  void major(double t, const State& x) {
    src_.outputs(t, {}, {}, Outputs(&src_out_, 1));
    stage(t, x);
    delay_.recorded_inputs()[0].history->push(src_in_);  // as the runtime records the input
  }

 private:
  void stage(double t, const State& x) {
    delay_.outputs(t, {}, {}, Outputs(&delay_out_, 1));
    diff_.outputs(t, x, Inputs(&diff_in_, 1), Outputs(diff_out_.data(), diff_out_.size()));
  }
  Block &src_, &delay_, &diff_;
  double y_src_ = 0, y_delay_ = 0;
  std::vector<double> y_diff_;
  Vec src_out_{&y_src_, 1}, delay_out_{&y_delay_, 1};
  ConstVec src_in_{&y_src_, 1}, diff_in_{&y_delay_, 1};
  std::vector<Vec> diff_out_;
};

/// odeint's generic runge_kutta4 (the Butcher-tableau stepper, which also sums the tableau's
/// zeros) behind the Solver seam, as solver.cpp had it before runge_kutta4_classic.
class OdeintRk4 final : public Solver {
 public:
  void step(OdeSystem& f, State& x, double t, double dt) override {
    stepper_.do_step([&f](const State& xs, State& dxdt, double ts) { f(xs, dxdt, ts); }, x, t, dt);
  }
  int order() const override { return 4; }
  int stages() const override { return 4; }

 private:
  boost::numeric::odeint::runge_kutta4<State> stepper_;
};

/// A hand-written RK4 with runge_kutta4_classic's coefficients and summation order (bit-identical
/// results with the runtime's rk4).
class HandRk4 final : public Solver {
 public:
  void step(OdeSystem& f, State& x, double t, double dt) override {
    const std::size_t n = x.size();
    k1_.resize(n), k2_.resize(n), k3_.resize(n), k4_.resize(n), xt_.resize(n);
    const double h2 = dt / 2, c1 = dt / 6, c2 = dt / 3;
    f(x, k1_, t);
    for (std::size_t i = 0; i < n; ++i)
      xt_[i] = x[i] + h2 * k1_[i];
    f(xt_, k2_, t + h2);
    for (std::size_t i = 0; i < n; ++i)
      xt_[i] = x[i] + h2 * k2_[i];
    f(xt_, k3_, t + h2);
    for (std::size_t i = 0; i < n; ++i)
      xt_[i] = x[i] + dt * k3_[i];
    f(xt_, k4_, t + dt);
    for (std::size_t i = 0; i < n; ++i)
      x[i] = x[i] + c1 * k1_[i] + c2 * k2_[i] + c2 * k3_[i] + c1 * k4_[i];
  }
  int order() const override { return 4; }
  int stages() const override { return 4; }

 private:
  State k1_, k2_, k3_, k4_, xt_;
};

void add_stepper(const std::string& label, std::function<std::unique_ptr<Solver>()> make) {
  const std::string name = "solver/paper two_step n=4, " + label;
  register_benchmark(name, [make](benchmark::State& state) {
    auto d = build(paper_graph("two_step_differentiator", 4));
    PaperSystem sys(*d);
    auto solver = make();
    State x(d->num_states());
    const double dt = d->info().dt;
    const std::int64_t n = d->info().steps;
    for (auto _ : state) {
      sys.initialize(0, x);
      sys.major(0, x);
      for (std::int64_t k = 0; k < n; ++k) {
        solver->step(sys, x, static_cast<double>(k) * dt, dt);
        sys.major(static_cast<double>(k + 1) * dt, x);
      }
      benchmark::DoNotOptimize(x.data());
    }
    state.SetItemsProcessed(state.iterations() * n);
  })->Unit(benchmark::kMillisecond);
  add_row(
      {.name = name,
       .baseline = label == "hand-written rk4" ? "" : "solver/paper two_step n=4, hand-written rk4",
       .work = static_cast<double>(steps()),
       .unit = "ns/step"});
}

}  // namespace

void register_paper_benchmarks() {
  if (!registry().find("two_step_differentiator") || !registry().find("high_gain_differentiator"))
    throw Error("the differentiator plugins are not loaded");
  add_pair<4, true>("two_step_differentiator", "two_step");
  add_pair<2, true>("two_step_differentiator", "two_step");
  add_pair<8, true>("two_step_differentiator", "two_step");
  add_pair<4, false>("high_gain_differentiator", "high_gain");
  add_pair<2, false>("high_gain_differentiator", "high_gain");
  add_pair<8, false>("high_gain_differentiator", "high_gain");
  add_stepper("hand-written rk4", [] { return std::make_unique<HandRk4>(); });
  add_stepper("odeint runge_kutta4", [] { return std::make_unique<OdeintRk4>(); });
  add_stepper("runtime's make_solver(rk4)", [] { return make_solver("rk4"); });
}

}  // namespace blockflow::bench
