// What the stepping loop evaluates, and that what it skips is never read stale. A "probe" block
// (y = 2 u, or with a state x' = u, y = x) counts its output evaluations; the diagrams around it
// have closed-form solutions, so an output left stale at a stage moving in t or x would show as an
// O(dt) error in an RK4 result that is otherwise accurate to O(dt^4). After a discrete update,
// a noise block whose draw changes at every major step shows a stale first stage by value.
#include <array>
#include <cmath>
#include <span>
#include <string>
#include <tuple>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

/// What the batch-hook test watches: the runtime's `current` as each probe or relay call sees it.
struct Witness {
  static inline const std::size_t* current = nullptr;
  static inline std::vector<std::size_t> seen;
  static void note() {
    if (current) seen.push_back(*current);
  }
};

class Probe final : public Block {
 public:
  explicit Probe(const Params& p) : stateful_(p.boolean("stateful")), extra_(p.boolean("extra")) {
    set_feedthrough("u", !stateful_);
    if (!extra_) set_output_width("z", kNoPort);
    if (stateful_) declare_states(1);
    if (const auto first = p.integer("output_state", -1, 8); first >= 0)
      declare_output_states("y", static_cast<std::size_t>(first));
    calls = 0;
  }
  static inline std::int64_t calls = 0;  // output evaluations of the last probe built

 protected:
  void do_outputs(double, ConstVec x, Inputs u, Outputs y) override {
    ++calls;
    Witness::note();
    y[0][0] = stateful_ ? x[0] : 2 * u[0][0];
    if (extra_) y[1][0] = 3 * y[0][0];
  }
  void do_derivatives(double, ConstVec, Inputs u, Vec dx) override {
    Witness::note();
    dx[0] = u[0][0];
  }

 private:
  bool stateful_, extra_;
};

/// y = u (or with a state x' = u, y = x), batched; throws from outputs() at t >= `fail_at` and
/// from its discrete update at t >= `update_fails_at` (never by default; no update without it).
class Relay : public Block {
 public:
  explicit Relay(const Params& p)
      : fail_at_(p.number("fail_at")),
        update_fails_at_(p.number("update_fails_at")),
        stateful_(p.boolean("stateful")) {
    set_feedthrough("u", !stateful_);
    if (stateful_) declare_states(1);
    if (update_fails_at_ < 1e300) declare_update();
  }

 protected:
  void do_outputs(double t, ConstVec x, Inputs u, Outputs y) override {
    if (t >= fail_at_) throw Error("relay failed on purpose");
    Witness::note();
    y[0][0] = stateful_ ? x[0] : u[0][0];
  }
  void do_derivatives(double, ConstVec, Inputs u, Vec dx) override {
    Witness::note();
    dx[0] = u[0][0];
  }
  void do_update(double t, ConstVec, Inputs) override {
    if (t >= update_fails_at_) throw Error("relay's update failed on purpose");
  }

 private:
  double fail_at_, update_fails_at_;
  bool stateful_;
};

/// y = factor u, a block as plain as the docs show one: each call of a batch must read its own
/// block's factor.
class Scale : public Block {
 public:
  explicit Scale(const Params& p) : factor_(p.number("factor")) {}

 protected:
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override { y[0][0] = factor_ * u[0][0]; }

 private:
  double factor_;
};

const Registry& probe_registry() {
  static const Registry r = [] {
    Registry reg = builtins_and(
        {.name = "probe",
         .doc = "test probe",
         .params = {{"stateful", false, "x' = u, y = x instead of y = 2 u"},
                    {"output_state", -1, "declare y as the states from this one on (-1: do not)"},
                    {"extra", false, "a second output z = 3 y, not a state"}},
         .inputs = {{"u", "1", ""}},
         .outputs = {{"y", "1", ""}, {"z", "1", "with extra: 3 y"}},
         .factory = [](const Params& p) { return BlockPtr(new Probe(p)); }});  // virtual calls
    reg.add({.name = "relay",
             .doc = "test relay, batched",
             .params = {{"fail_at", 1e300, "throw from outputs() from this time on"},
                        {"update_fails_at", 1e300, "throw from update() from this time on"},
                        {"stateful", false, "x' = u, y = x instead of y = u"}},
             .inputs = {{"u", "1", ""}},
             .outputs = {{"y", "1", ""}},
             .factory = [](const Params& p) { return make_block<Relay>(p); }});
    reg.add({.name = "scale",
             .doc = "test gain, a plain block",
             .params = {{"factor", 1, "y = factor u"}},
             .inputs = {{"u", "1", ""}},
             .outputs = {{"y", "1", ""}},
             .factory = [](const Params& p) { return make_block<Scale>(p); }});
    return reg;
  }();
  return r;
}

constexpr double kDt = 0.01;
constexpr std::int64_t kSteps = 200;  // t in [0, 2]

json connect(std::initializer_list<std::pair<const char*, const char*>> edges) {
  json c = json::array();
  for (const auto& [from, to] : edges)
    c.push_back({{"from", from}, {"to", to}});
  return c;
}

/// Runs the graph and returns the last recorded value of sink column 1.
double run_last(const json& blocks, const json& connections) {
  json b = blocks;
  b["sink"] = {{"type", "memory_sink"}};
  auto d =
      build(graph({{"t_end", kDt * kSteps}, {"dt", kDt}}, b, connections), {}, probe_registry());
  d->run({.estimate_error = false});
  const Recording& r = d->recording("sink");
  return r.at(r.rows() - 1, 1);
}

TEST(Evaluation, FeedthroughOfASourceIsEvaluatedAtTheStagesThatChangeItsTime) {
  // sine -> probe -> integrator: x(t) = 2 (1 - cos t). The probe depends on t only: RK4 needs it
  // at t + dt/2 and t + dt, the major step reuses the value at t + dt, stage 1 the major step's.
  const double x = run_last(
      {{"src", {{"type", "sine"}}}, {"p", {{"type", "probe"}}}, {"int", {{"type", "integrator"}}}},
      connect({{"src.y", "p.u"}, {"p.y", "int.u"}, {"int.y", "sink.u"}}));
  EXPECT_NEAR(x, 2 * (1 - std::cos(kDt * kSteps)), 1e-9);
  EXPECT_EQ(Probe::calls, 1 + 2 * kSteps);
}

TEST(Evaluation, AfterANewSampleTheFirstStageReEvaluatesOnlyTheReadsThatReachedIt) {
  // sine -> transport_delay(d) -> probe -> integrator: x(t) = 2 (1 - cos(t - d)) for t >= d, 0
  // before (the delay's initial output). The runtime records the delay's input. A delay of
  // 1.5 dt interpolates up to the sample the major step adds, so stage 1 evaluates the delay
  // and the probe again; one of 50 dt never reads it (InputHistory::take_read_newest), and
  // stage 1 keeps the major step's values. Before the first samples all reads are of the
  // delay's initial output, which a sample does not change: at 1.5 dt the first stages of steps
  // 0 and 1 follow reads at t - d < t_start only, and keep the values too.
  // (A delay this short interpolates off-centre near the newest sample, and linearly over the
  // first samples: 1e-5 is its interpolation error, the same whether or not stage 1 evaluates.)
  struct Case {
    double d;
    int calls_per_step, kept_early;
    double tol;
  };
  for (const auto& [d, calls_per_step, kept_early, tol] :
       {Case{1.5 * kDt, 3, 2, 1e-5}, Case{50 * kDt, 2, 0, 1e-7}}) {
    SCOPED_TRACE("delay " + std::to_string(d));
    const double x = run_last(
        {{"src", {{"type", "sine"}}},
         {"delay", {{"type", "transport_delay"}, {"params", {{"delay", d}}}}},
         {"p", {{"type", "probe"}}},
         {"int", {{"type", "integrator"}}}},
        connect({{"src.y", "delay.u"}, {"delay.y", "p.u"}, {"p.y", "int.u"}, {"int.y", "sink.u"}}));
    const double t = kDt * kSteps;
    EXPECT_NEAR(x, 2 * (1 - std::cos(t - d)), tol);
    EXPECT_EQ(Probe::calls, 1 + calls_per_step * kSteps - kept_early);
  }
}

TEST(Evaluation, AfterADiscreteUpdateTheFirstStageSeesTheNewValue) {
  // constant 0 -> gaussian_noise (period dt) -> probe -> integrator. Each major step's update
  // draws the value held over the coming step, so at the same t the noise's output changes: draw
  // k holds on (t_k, t_k+1] (draw 0 also at t_0), and RK4 integrates the constant 2 w_k over that
  // step exactly. A first stage that kept the output from before the update would use w_k-1 for
  // a sixth of each step. The sink records at t_j the output there: w_j-1 (w_0 at t_0).
  json blocks = {{"zero", {{"type", "constant"}, {"params", {{"value", 0}}}}},
                 {"noise", {{"type", "gaussian_noise"}, {"params", {{"seed", 11}}}}},
                 {"p", {{"type", "probe"}}},
                 {"int", {{"type", "integrator"}}},
                 {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"w", "x"}}}}}}};
  auto d = build(graph({{"t_end", kDt * kSteps}, {"dt", kDt}}, blocks,
                       connect({{"zero.y", "noise.u"},
                                {"noise.y", "p.u"},
                                {"p.y", "int.u"},
                                {"noise.y", "sink.w"},
                                {"int.y", "sink.x"}})),
                 {}, probe_registry());
  d->run({.estimate_error = false});
  const Recording& r = d->recording("sink");
  ASSERT_EQ(r.rows(), static_cast<std::size_t>(kSteps + 1));
  double x = 0, change = 0;
  for (std::size_t j = 1; j < r.rows(); ++j) {
    x += 2 * kDt * r.at(j, 1);  // step j-1 integrates w_j-1
    EXPECT_NEAR(r.at(j, 2), x, 1e-12) << "t = " << r.at(j, 0);
    change += std::abs(r.at(j, 1) - r.at(j - 1, 1));
  }
  EXPECT_GT(change / kSteps, 0.5);  // the draws do change from step to step
}

TEST(Evaluation, OutputsThatDependOnTheStateAreEvaluatedAtEveryStageThatMovesIt) {
  // A loop: y' = 1 - y through sum(u0 - u1) -> integrator, with the probe (y -> 2y, then gain 0.5)
  // on the feedback path: y(t) = 1 - e^-t. The probe depends on x: the major step, stages 2, 3
  // and 4; stage 1 repeats the major step's (t, x) and there is no update.
  const double y = run_last({{"one", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                             {"sum", {{"type", "sum"}, {"params", {{"signs", "+-"}}}}},
                             {"int", {{"type", "integrator"}}},
                             {"p", {{"type", "probe"}}},
                             {"half", {{"type", "gain"}, {"params", {{"k", 0.5}}}}}},
                            connect({{"one.y", "sum.u0"},
                                     {"half.y", "sum.u1"},
                                     {"sum.y", "int.u"},
                                     {"int.y", "p.u"},
                                     {"p.y", "half.u"},
                                     {"int.y", "sink.u"}}));
  EXPECT_NEAR(y, 1 - std::exp(-kDt * kSteps), 1e-9);
  EXPECT_EQ(Probe::calls, 1 + 4 * kSteps);
}

TEST(Evaluation, AStatefulBlockThatNoDerivativeReadsIsEvaluatedAtMajorStepsOnly) {
  // sine -> probe(x' = u, y = x) -> sink: x(t) = 1 - cos t; nothing reads y at a stage.
  const double x = run_last(
      {{"src", {{"type", "sine"}}}, {"p", {{"type", "probe"}, {"params", {{"stateful", true}}}}}},
      connect({{"src.y", "p.u"}, {"p.y", "sink.u"}}));
  EXPECT_NEAR(x, 1 - std::cos(kDt * kSteps), 1e-9);
  EXPECT_EQ(Probe::calls, 1 + kSteps);
}

// ---- outputs that are states (Block::output_states) -----------------------------------------

/// The graph's sink rows and the probe's output evaluations, with the probe's output declared as
/// its state or not.
std::pair<std::vector<double>, std::int64_t> rows_and_calls(json blocks, const json& connections,
                                                            bool declared,
                                                            const std::string& solver = "rk4",
                                                            bool extra = false) {
  blocks["p"] = {
      {"type", "probe"},
      {"params", {{"stateful", true}, {"output_state", declared ? 0 : -1}, {"extra", extra}}}};
  blocks["sink"] = {{"type", "memory_sink"}};
  auto d =
      build(graph({{"t_end", kDt * kSteps}, {"dt", kDt}, {"solver", solver}}, blocks, connections),
            {}, probe_registry());
  d->run({.estimate_error = false});
  return {d->recording("sink").data, Probe::calls};
}

TEST(OutputStates, WhereNoStageReadsThemTheirReadersReadTheStatesAndTheBlockIsNotCalled) {
  // sine -> probe(x' = u, y = x) -> gain(3) -> sink: 3 (1 - cos t). Nothing reads y at a stage,
  // so the gain and the sink read the probe's state at the major steps, bit for bit what the
  // probe's outputs() would have written there, and outputs() is never called.
  const json blocks = {{"src", {{"type", "sine"}}},
                       {"g", {{"type", "gain"}, {"params", {{"k", 3}}}}}};
  const json conns = connect({{"src.y", "p.u"}, {"p.y", "g.u"}, {"g.y", "sink.u"}});
  const auto [called, n_called] = rows_and_calls(blocks, conns, false);
  const auto [read, n_read] = rows_and_calls(blocks, conns, true);
  EXPECT_EQ(n_called, 1 + kSteps);
  EXPECT_EQ(n_read, 0);
  EXPECT_EQ(read, called);
  EXPECT_NEAR(read.back(), 3 * (1 - std::cos(kDt * kSteps)), 1e-9);
}

TEST(OutputStates, WhereAStageReadsThemTheStageReadsItsOwnStates) {
  // sine -> probe(x' = u, y = x) -> integrator -> sink: t - sin t. The integrator's derivative
  // reads y at every stage, at the stage's x: read in the stage's state vector, it is bit for
  // bit what outputs() would have written there, and outputs() is never called. A stage that
  // read the major step's x instead would be an O(dt) error. (Euler's one stage is at the major
  // step's x, so only RK4 tells the stage vector from x_; Euler checks the major step's reads.)
  const json blocks = {{"src", {{"type", "sine"}}}, {"int", {{"type", "integrator"}}}};
  const json conns = connect({{"src.y", "p.u"}, {"p.y", "int.u"}, {"int.y", "sink.u"}});
  for (const std::string solver : {"rk4", "euler"}) {
    SCOPED_TRACE(solver);
    const auto [called, n_called] = rows_and_calls(blocks, conns, false, solver);
    const auto [read, n_read] = rows_and_calls(blocks, conns, true, solver);
    EXPECT_GE(n_called, 1 + kSteps);
    EXPECT_EQ(n_read, 0);
    EXPECT_EQ(read, called);
    const double t = kDt * kSteps;
    // Euler's global error is O(dt): t dt / 2 bounds it here (|y''| <= 1, twice integrated).
    EXPECT_NEAR(read.back(), t - std::sin(t), solver == "rk4" ? 1e-9 : t * kDt);
  }
}

TEST(OutputStates, AFeedbackLoopThroughAStateReadInPlaceIsExact) {
  // one - probe.y -> probe(x' = u, y = x): y' = 1 - y, y = 1 - e^-t, with y read in place by the
  // sum (feedthrough) at every stage and by the sink.
  const json blocks = {{"one", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                       {"sum", {{"type", "sum"}, {"params", {{"signs", "+-"}}}}}};
  const json conns =
      connect({{"one.y", "sum.u0"}, {"p.y", "sum.u1"}, {"sum.y", "p.u"}, {"p.y", "sink.u"}});
  const auto [called, n_called] = rows_and_calls(blocks, conns, false);
  const auto [read, n_read] = rows_and_calls(blocks, conns, true);
  EXPECT_EQ(n_read, 0);
  EXPECT_EQ(read, called);
  EXPECT_NEAR(read.back(), 1 - std::exp(-kDt * kSteps), 1e-9);  // RK4: O(dt^4)
}

TEST(OutputStates, ARerunReadsTheStatesWhereTheFirstRunLeftTheStageViews) {
  // The loop above, one diagram run twice: the second run starts with the stage views already
  // on the solver's stage vector, and must record what the first did.
  json blocks = {{"one", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                 {"sum", {{"type", "sum"}, {"params", {{"signs", "+-"}}}}},
                 {"p", {{"type", "probe"}, {"params", {{"stateful", true}, {"output_state", 0}}}}},
                 {"sink", {{"type", "memory_sink"}}}};
  auto d = build(
      graph({{"t_end", kDt * kSteps}, {"dt", kDt}}, blocks,
            connect({{"one.y", "sum.u0"}, {"p.y", "sum.u1"}, {"sum.y", "p.u"}, {"p.y", "sink.u"}})),
      {}, probe_registry());
  d->run({.estimate_error = false});
  const std::vector<double> first = d->recording("sink").data;
  d->run({.estimate_error = false});
  EXPECT_EQ(d->recording("sink").data, first);
  EXPECT_NEAR(first.back(), 1 - std::exp(-kDt * kSteps), 1e-9);
}

TEST(OutputStates, ABlockWithAnotherOutputIsCalledForItAndItsStatesAreReadInPlace) {
  // sine -> probe(x' = u, y = x, z = 3 y) -> y into one integrator, z into another: t - sin t
  // and 3 (t - sin t). Both are read at every stage; the probe is called for z, y is read in
  // place, and the results are bit for bit those without the declaration.
  const json blocks = {{"src", {{"type", "sine"}}},
                       {"iy", {{"type", "integrator"}}},
                       {"iz", {{"type", "integrator"}}},
                       {"mux", {{"type", "mux"}}}};
  const json conns = connect({{"src.y", "p.u"},
                              {"p.y", "iy.u"},
                              {"p.z", "iz.u"},
                              {"iy.y", "mux.u0"},
                              {"iz.y", "mux.u1"},
                              {"mux.y", "sink.u"}});
  const auto [called, n_called] = rows_and_calls(blocks, conns, false, "rk4", true);
  const auto [read, n_read] = rows_and_calls(blocks, conns, true, "rk4", true);
  EXPECT_EQ(n_read, n_called);
  EXPECT_GT(n_read, 1 + kSteps);
  EXPECT_EQ(read, called);
  const double t = kDt * kSteps, y = t - std::sin(t);
  ASSERT_GE(read.size(), 3u);
  EXPECT_NEAR(read[read.size() - 2], y, 1e-9);
  EXPECT_NEAR(read.back(), 3 * y, 1e-9);
}

TEST(OutputStates, AChainOfLowpassesMatchesItsClosedForm) {
  // step 1 at t = 0 -> lowpass -> lowpass (tau 0.5, first order each, outputs that are states):
  // the second reads the first's state at every stage. y2(t) = 1 - (1 + t/tau) e^-t/tau.
  json blocks = {{"u", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                 {"l1", {{"type", "lowpass"}, {"params", {{"tau", 0.5}}}}},
                 {"l2", {{"type", "lowpass"}, {"params", {{"tau", 0.5}}}}},
                 {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", 2}, {"dt", 1e-3}}, blocks,
                       connect({{"u.y", "l1.u"}, {"l1.y", "l2.u"}, {"l2.y", "sink.u"}})));
  d->run({.estimate_error = false});
  const Recording& r = d->recording("sink");
  ASSERT_EQ(r.rows(), 2001u);
  for (std::size_t j = 0; j < r.rows(); j += 100) {
    const double t = r.at(j, 0);
    EXPECT_NEAR(r.at(j, 1), 1 - (1 + t / 0.5) * std::exp(-t / 0.5), 1e-11) << "t = " << t;
  }
}

TEST(OutputStates, ADivergingStateReadInPlaceIsReportedBeforeASinkRecordsIt) {
  // constant 1e308 -> probe(x' = u, y = x) -> sink: x passes the largest double near t = 1.8.
  json blocks = {{"c", {{"type", "constant"}, {"params", {{"value", 1e308}}}}},
                 {"p", {{"type", "probe"}, {"params", {{"stateful", true}, {"output_state", 0}}}}},
                 {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", kDt * kSteps}, {"dt", kDt}}, blocks,
                       connect({{"c.y", "p.u"}, {"p.y", "sink.u"}})),
                 {}, probe_registry());
  std::string error;
  try {
    d->run({.estimate_error = false});
  } catch (const RunError& e) {
    error = e.what();
  }
  EXPECT_THAT(error, testing::ContainsRegex("diverged at t = 1\\.[78][0-9]*: block 'p' \\(probe\\) "
                                            "state 0 is Inf"));
  const Recording& r = d->recording("sink");
  ASSERT_GT(r.rows(), 0u);
  for (double v : r.data)
    EXPECT_TRUE(std::isfinite(v));
}

TEST(OutputStates, ADivergingSignalBesideAStateReadInPlaceIsReported) {
  // constant 1 -> integrator i (y = x, read in place, also by a second integrator at every
  // stage) -> gain(1e308) -> sink: x = t, and the gain's output, a signal that is not a state,
  // passes the largest double near t = 1.8. The check skips the integrator's signal, which only
  // repeats its state, and must still read the gain's.
  json blocks = {{"one", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                 {"i", {{"type", "integrator"}}},
                 {"i2", {{"type", "integrator"}}},
                 {"big", {{"type", "gain"}, {"params", {{"k", 1e308}}}}},
                 {"sink", {{"type", "memory_sink"}}}};
  auto d = build(
      graph({{"t_end", 2}, {"dt", 0.01}}, blocks,
            connect({{"one.y", "i.u"}, {"i.y", "i2.u"}, {"i.y", "big.u"}, {"big.y", "sink.u"}})));
  std::string error;
  try {
    d->run({.estimate_error = false});
  } catch (const RunError& e) {
    error = e.what();
  }
  EXPECT_THAT(error,
              testing::ContainsRegex("diverged at t = 1\\.[78][0-9]*: block 'big' \\(gain\\) "
                                     "output 'y'\\[0\\] is Inf"));
  const Recording& r = d->recording("sink");
  ASSERT_GT(r.rows(), 0u);
  for (double v : r.data)
    EXPECT_TRUE(std::isfinite(v));
}

TEST(OutputStates, AnOutputDeclaredBeyondTheBlocksStatesIsRefused) {
  json blocks = {{"src", {{"type", "sine"}}},
                 {"p", {{"type", "probe"}, {"params", {{"stateful", true}, {"output_state", 1}}}}},
                 {"sink", {{"type", "memory_sink"}}}};
  try {
    build(
        graph({{"t_end", 1}, {"dt", 0.5}}, blocks, connect({{"src.y", "p.u"}, {"p.y", "sink.u"}})),
        {}, probe_registry());
    ADD_FAILURE() << "expected an Error";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(),
                 "block type 'probe' (block 'p') declares its output 'y' as states 1..1 but has 1 "
                 "states");
  }
}

TEST(Evaluation, EulerEvaluatesAtEveryMajorStep) {
  // One stage per step, at the major step's (t, x) with no update: only the major step evaluates.
  json b = {{"src", {{"type", "sine"}}},
            {"p", {{"type", "probe"}}},
            {"int", {{"type", "integrator"}}},
            {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", kDt * kSteps}, {"dt", kDt}, {"solver", "euler"}}, b,
                       connect({{"src.y", "p.u"}, {"p.y", "int.u"}, {"int.y", "sink.u"}})),
                 {}, probe_registry());
  d->run({.estimate_error = false});
  // Euler: x_{k+1} = x_k + dt 2 sin(t_k), summed exactly.
  double x = 0;
  for (std::int64_t k = 0; k < kSteps; ++k)
    x += kDt * 2 * std::sin(static_cast<double>(k) * kDt);
  const Recording& r = d->recording("sink");
  EXPECT_NEAR(r.at(r.rows() - 1, 1), x, 1e-12);
  EXPECT_EQ(Probe::calls, 1 + kSteps);
}

// ---- batches: runs of blocks of one type are evaluated in one call ------------------

TEST(Batches, AChainOfFirstOrderLowpassesIsTheHigherOrderLowpassBitForBit) {
  // Three first-order lowpass blocks in series (one batch of outputs, one of derivatives) solve
  // the same ODE, with the same arithmetic, as one lowpass of order 3.
  json blocks = {{"src", {{"type", "sine"}, {"params", {{"omega", 3}}}}},
                 {"f3", {{"type", "lowpass"}, {"params", {{"tau", 0.2}, {"order", 3}}}}},
                 {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"chain", "one"}}}}}}};
  for (const char* id : {"a", "b", "c"})
    blocks[id] = {{"type", "lowpass"}, {"params", {{"tau", 0.2}}}};
  auto d = build(graph({{"t_end", 2}, {"dt", 0.01}}, blocks,
                       connect({{"src.y", "a.u"},
                                {"a.y", "b.u"},
                                {"b.y", "c.u"},
                                {"src.y", "f3.u"},
                                {"c.y", "sink.chain"},
                                {"f3.y", "sink.one"}})),
                 {}, probe_registry());
  d->run({.estimate_error = false});
  // The chain's derivatives in each of the three stage programs (its outputs are states, read
  // in place, so never called).
  EXPECT_GE(d->num_batches(), 3u);
  const Recording& r = d->recording("sink");
  ASSERT_EQ(r.rows(), 201u);
  for (std::size_t i = 0; i < r.rows(); ++i)
    ASSERT_EQ(r.at(i, 1), r.at(i, 2)) << "t = " << r.at(i, 0);
  EXPECT_GT(std::abs(r.at(r.rows() - 1, 1)), 0.05);  // the signal got through
}

TEST(Batches, EachCallOfABatchReadsItsOwnBlocksParameters) {
  // Runs of lowpasses, gains and test scales, each block with its own parameter. Step into
  // lowpasses with distinct tau_i in series:
  // y(t) = 1 - sum_i tau_i^(n-1) / prod_(j != i) (tau_i - tau_j) e^(-t/tau_i); the gains and the
  // scales multiply.
  const std::vector<double> taus = {0.1, 0.25, 0.4}, ks = {2, -3, 0.5}, factors = {1.5, 4, -2};
  json blocks = {
      {"u", {{"type", "constant"}, {"params", {{"value", 1}}}}},
      {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"l", "g1", "g3", "s3"}}}}}}};
  json conns = json::array({{{"from", "u.y"}, {"to", "l0.u"}},
                            {{"from", "l2.y"}, {"to", "sink.l"}},
                            {{"from", "u.y"}, {"to", "g1.u"}},
                            {{"from", "g1.y"}, {"to", "sink.g1"}},
                            {{"from", "g3.y"}, {"to", "sink.g3"}},
                            {{"from", "u.y"}, {"to", "s1.u"}},
                            {{"from", "s3.y"}, {"to", "sink.s3"}}});
  for (std::size_t i = 0; i < 3; ++i) {
    const std::string n = std::to_string(i + 1), before = std::to_string(i);
    const std::string l = "l" + before;
    blocks[l] = {{"type", "lowpass"}, {"params", {{"tau", taus[i]}}}};
    blocks["g" + n] = {{"type", "gain"}, {"params", {{"k", ks[i]}}}};
    blocks["s" + n] = {{"type", "scale"}, {"params", {{"factor", factors[i]}}}};
    if (i > 0) {
      conns.push_back({{"from", "l" + std::to_string(i - 1) + ".y"}, {"to", l + ".u"}});
      conns.push_back({{"from", "g" + before + ".y"}, {"to", "g" + n + ".u"}});
      conns.push_back({{"from", "s" + before + ".y"}, {"to", "s" + n + ".u"}});
    }
  }
  auto d = build(graph({{"t_end", 2}, {"dt", 1e-3}}, blocks, conns), {}, probe_registry());
  d->run({.estimate_error = false});
  // The gains and the scales at the major step and at a major step after a stage at its t, the
  // lowpasses' derivatives in the three stage programs.
  EXPECT_EQ(d->num_batches(), 7u);
  const Recording& r = d->recording("sink");
  ASSERT_EQ(r.rows(), 2001u);
  for (std::size_t j = 0; j < r.rows(); j += 50) {
    const double t = r.at(j, 0);
    double y = 1;
    for (std::size_t i = 0; i < 3; ++i) {
      double den = 1;
      for (std::size_t m = 0; m < 3; ++m)
        if (m != i) den *= taus[i] - taus[m];
      y -= taus[i] * taus[i] / den * std::exp(-t / taus[i]);
    }
    ASSERT_NEAR(r.at(j, 1), y, 1e-9) << "t = " << t;
    ASSERT_EQ(r.at(j, 2), 2.0);
    ASSERT_EQ(r.at(j, 3), -3.0);   // 2 * -3 * 0.5
    ASSERT_EQ(r.at(j, 4), -12.0);  // 1.5 * 4 * -2
  }
}

TEST(Batches, AFailingBlockInsideABatchIsNamed) {
  // sine -> r1 -> r2 -> r3 -> integrator: the relays are needed at every stage and form one
  // batch; r2 fails from t = 0.5 on, and the error names r2, not the batch's first block.
  json blocks = {{"src", {{"type", "sine"}}},
                 {"r1", {{"type", "relay"}}},
                 {"r2", {{"type", "relay"}, {"params", {{"fail_at", 0.5}}}}},
                 {"r3", {{"type", "relay"}}},
                 {"int", {{"type", "integrator"}}},
                 {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", 1}, {"dt", 0.01}}, blocks,
                       connect({{"src.y", "r1.u"},
                                {"r1.y", "r2.u"},
                                {"r2.y", "r3.u"},
                                {"r3.y", "int.u"},
                                {"int.y", "sink.u"}})),
                 {}, probe_registry());
  const std::string error = run_error_of(*d);
  EXPECT_GE(d->num_batches(), 1u);
  EXPECT_THAT(error, testing::HasSubstr("block 'r2' (relay"));
  EXPECT_THAT(error, testing::HasSubstr("relay failed on purpose"));
}

TEST(Batches, AFailingCallOutsideABatchOrAFailingUpdateIsNamed) {
  // sine -> r -> integrator, with blocks called before and after r at every stage and major
  // step: r alone is no batch, so the loop that called it names it. And a block whose discrete
  // update fails, between two others that have updates.
  const json blocks = {{"src", {{"type", "sine"}}},
                       {"r", {{"type", "relay"}}},
                       {"int", {{"type", "integrator"}}},
                       {"after", {{"type", "relay"}, {"params", {{"update_fails_at", 1e299}}}}},
                       {"sink", {{"type", "memory_sink"}}}};
  const json conns =
      connect({{"src.y", "r.u"}, {"r.y", "int.u"}, {"int.y", "after.u"}, {"after.y", "sink.u"}});
  for (const char* failing : {"fail_at", "update_fails_at"}) {
    SCOPED_TRACE(failing);
    json b = blocks;
    b["r"]["params"] = {{failing, 0.505}};
    auto d = build(graph({{"t_end", 1}, {"dt", 0.01}}, b, conns), {}, probe_registry());
    const std::string error = run_error_of(*d);
    EXPECT_THAT(error, testing::HasSubstr("block 'r' (relay"));
    EXPECT_THAT(error, testing::HasSubstr("failed on purpose"));
    EXPECT_THAT(error, testing::HasSubstr(std::string(failing) == "fail_at" ? "at t = 0.5"
                                                                            : "at t = 0.51"));
  }
}

TEST(Batches, TheCallFunctionsOfAnyBlockMakeEachCallInOrder) {
  // Block::call_function on two calls built by hand, for a block not made by make_block (probe:
  // one call at a time, through the virtual hooks) and one that is (relay: make_block's direct
  // calls, and its loop over a run). The calls are in series, u -> first -> a -> second -> b, so a
  // call made out of order reads a stale a, and a call skipped leaves its output or derivative slot
  // at 0. Each block notes the `current` it sees: one call at a time, its own call's node, which
  // the loop sets before the call; in a batch, which stores nothing per call (it names only a
  // call that throws), what `current` was before the batch.
  json blocks = {{"src", {{"type", "sine"}}}};
  json conns = json::array();
  for (const char* type : {"probe", "relay"})
    for (const char* kind : {"", "_stateful"})
      for (const char* n : {"1", "2"}) {
        const std::string id = std::string(type) + kind + n;
        blocks[id] = {{"type", type}, {"params", {{"stateful", *kind != 0}}}};
        conns.push_back({{"from", "src.y"}, {"to", id + ".u"}});
      }
  auto d = build(graph({{"t_end", 1}, {"dt", 0.5}}, blocks, conns), {}, probe_registry());
  double u = 1.25, a = 0, b = 0, x[2] = {0, 0}, dx[2] = {0, 0};
  const ConstVec in[2] = {{&u, 1}, {&a, 1}};
  const Vec out[2] = {{&a, 1}, {&b, 1}};
  auto calls = [&](const std::string& first, const std::string& second) {
    return std::array<BlockCall, 2>{BlockCall{.block = &d->block(first),
                                              .in = &in[0],
                                              .out = &out[0],
                                              .n_in = 1,
                                              .n_out = 1,
                                              .x_offset = 0,
                                              .nx = 1,
                                              .node = 10},
                                    BlockCall{.block = &d->block(second),
                                              .in = &in[1],
                                              .out = &out[1],
                                              .n_in = 1,
                                              .n_out = 1,
                                              .x_offset = 1,
                                              .nx = 1,
                                              .node = 11}};
  };
  std::size_t current = 0;
  Witness::current = &current;
  struct Unwatch {  // also when an assertion ends the test early
    ~Unwatch() { Witness::current = nullptr; }
  } unwatch;
  // Both calls of a pair: as one batch where the type batches, else one at a time as the
  // runtime's loop makes them (setting `current` first).
  auto make = [&](std::array<BlockCall, 2>& pair, bool derivatives) {
    double* slots = derivatives ? dx : nullptr;
    if (const CallFunction batch = pair[0].block->call_function(derivatives, true)) {
      pair[0].run = 2;
      batch(pair.data(), 0, x, slots, current);
      return;
    }
    for (const BlockCall& c : pair) {
      current = c.node;
      c.block->call_function(derivatives, false)(&c, 0, x, slots, current);
    }
  };
  for (const auto& [type, factor, batched] :
       {std::tuple{"probe", 2.0, false}, std::tuple{"relay", 1.0, true}}) {
    SCOPED_TRACE(type);
    const std::string t = type;
    auto outputs = calls(t + "1", t + "2");
    for (const bool derivatives : {false, true})
      ASSERT_EQ(outputs[0].block->call_function(derivatives, true) != nullptr, batched);
    a = b = 0;
    current = 0;
    Witness::seen.clear();
    make(outputs, false);
    EXPECT_EQ(a, factor * u);
    EXPECT_EQ(b, factor * factor * u);  // 0 if the second call came first
    const std::vector<std::size_t> seen =
        batched ? std::vector<std::size_t>{0, 0} : std::vector<std::size_t>{10, 11};
    EXPECT_EQ(Witness::seen, seen);

    auto derivatives = calls(t + "_stateful1", t + "_stateful2");
    a = 0.75;
    dx[0] = dx[1] = 0;
    current = 0;
    Witness::seen.clear();
    make(derivatives, true);
    EXPECT_EQ(dx[0], u);  // x' = u of each call, into its own slot
    EXPECT_EQ(dx[1], a);
    EXPECT_EQ(Witness::seen, seen);
  }
}

TEST(Batches, RelaysInABatchPassTheValueThrough) {
  // The same chain without the failure: x(t) = 1 - cos t to RK4 accuracy.
  json blocks = {{"src", {{"type", "sine"}}},
                 {"r1", {{"type", "relay"}}},
                 {"r2", {{"type", "relay"}}},
                 {"r3", {{"type", "relay"}}},
                 {"int", {{"type", "integrator"}}}};
  const double x = run_last(blocks, connect({{"src.y", "r1.u"},
                                             {"r1.y", "r2.u"},
                                             {"r2.y", "r3.u"},
                                             {"r3.y", "int.u"},
                                             {"int.y", "sink.u"}}));
  EXPECT_NEAR(x, 1 - std::cos(kDt * kSteps), 1e-9);
}

}  // namespace
}  // namespace blockflow::test
