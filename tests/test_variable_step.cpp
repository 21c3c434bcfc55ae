// The variable-step solvers (rk45, bdf) against closed forms, the runtime's sample clock, and the
// accuracy each run reports, fixed-step runs' included.
#include <cmath>
#include <complex>
#include <numbers>
#include <string>
#include <vector>

#include "support.hpp"

#include "blockflow/solver.hpp"

namespace blockflow::test {
namespace {

/// The forced oscillator x'' = -w^2 x + F sin(W t), x(0) = 1, x'(0) = 0 (test_solver.cpp's),
/// recorded at every `period` s (a variable-step run), or every step (a fixed one).
struct Oscillator {
  double w = 2, W = 1, F = 1, t_end = 4;

  json doc(json simulation, double period) const {
    json rec = {{"type", "memory_sink"}, {"params", {{"inputs", {"x", "v"}}}}};
    if (period > 0) rec["params"]["period"] = period;
    simulation["t_end"] = t_end;
    return graph(simulation,
                 {{"ix", {{"type", "integrator"}, {"params", {{"x0", {1}}}}}},
                  {"iv", {{"type", "integrator"}, {"params", {{"x0", {0}}}}}},
                  {"g", {{"type", "gain"}, {"params", {{"k", -w * w}}}}},
                  {"f", {{"type", "sine"}, {"params", {{"amplitude", F}, {"omega", W}}}}},
                  {"s", {{"type", "sum"}}},
                  {"rec", rec}},
                 {{{"from", "ix.y"}, {"to", "g.u"}},
                  {{"from", "g.y"}, {"to", "s.u0"}},
                  {{"from", "f.y"}, {"to", "s.u1"}},
                  {{"from", "s.y"}, {"to", "iv.u"}},
                  {{"from", "iv.y"}, {"to", "ix.u"}},
                  {{"from", "ix.y"}, {"to", "rec.x"}},
                  {{"from", "iv.y"}, {"to", "rec.v"}}});
  }
  double C() const { return F / (w * w - W * W); }
  double B() const { return -C() * W / w; }
  double x(double t) const {
    return std::cos(w * t) + B() * std::sin(w * t) + C() * std::sin(W * t);
  }
  double v(double t) const {
    return -w * std::sin(w * t) + B() * w * std::cos(w * t) + C() * W * std::cos(W * t);
  }
  /// The largest error over the recorded rows, in the energy norm.
  static double worst(const Oscillator& o, const Recording& r) {
    double e = 0;
    for (std::size_t i = 0; i < r.rows(); ++i) {
      const double t = r.at(i, 0);
      e = std::max(e, std::hypot(r.at(i, r.column("ix.y")) - o.x(t),
                                 (r.at(i, r.column("iv.y")) - o.v(t)) / o.w));
    }
    return e;
  }
};

json variable(const char* solver, double rtol, double atol) {
  return {{"solver", solver}, {"rtol", rtol}, {"atol", atol}};
}

TEST(VariableStep, Rk45ErrorFollowsItsTolerance) {
  const Oscillator o;
  double previous = 0;
  for (const double rtol : {1e-5, 1e-8, 1e-11}) {
    auto d = build(o.doc(variable("rk45", rtol, rtol), 0.05));
    const RunSummary s = d->run();
    const double e = Oscillator::worst(o, d->recording("rec"));
    // Local error per unit step at the tolerance; over the run's few periods, within 100x.
    EXPECT_LT(e, 100 * rtol) << "rtol " << rtol;
    if (previous > 0) {
      EXPECT_LT(e, previous / 30) << "rtol " << rtol;  // 3 decades: >= 30x
    }
    previous = e;
    EXPECT_TRUE(s.accuracy.variable_step);
    EXPECT_LE(s.accuracy.error_estimate, 1.0);  // every accepted step within its tolerance
    EXPECT_GT(s.accuracy.evaluations, 6 * s.accuracy.steps);
    EXPECT_LE(s.accuracy.evaluations, 7 * (s.accuracy.steps + s.accuracy.rejected) + 2);
    EXPECT_EQ(s.steps, s.accuracy.steps);
  }
}

TEST(VariableStep, SamplesBetweenStepsComeFromTheDenseOutputAtTheirExactTimes) {
  // Rows every 0.01 s, far more often than rk45 steps at this tolerance: each row is the dense
  // output at t_start + j period exactly, fourth-order accurate.
  const Oscillator o;
  auto d = build(o.doc(variable("rk45", 1e-10, 1e-10), 0.01));
  const RunSummary s = d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.rows(), 401u);
  for (std::size_t i = 0; i < r.rows(); ++i)
    EXPECT_EQ(r.at(i, 0), static_cast<double>(i) * 0.01) << i;
  EXPECT_LT(s.steps, 200);  // the rows did not end steps
  EXPECT_LT(Oscillator::worst(o, r), 1e-7);
}

TEST(VariableStep, BdfSolvesAStiffChainWithFewEvaluations) {
  // Three lowpass stages of tau = 1e-4 on sin(t): y = Im(H e^{jt}), H = 1/(1 + j tau)^3 once
  // the transient (a few tau) is gone. rk45 is held to |lambda h| < 3.3 by stability; bdf is not.
  const double tau = 1e-4;
  const auto doc = [&](json simulation) {
    simulation["t_end"] = 2.0;
    return graph(
        simulation,
        {{"src", {{"type", "sine"}, {"params", {{"omega", 1.0}}}}},
         {"lp", {{"type", "lowpass"}, {"params", {{"tau", tau}, {"order", 3}}}}},
         {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y"}}, {"period", 0.1}}}}}},
        {{{"from", "src.y"}, {"to", "lp.u"}}, {{"from", "lp.y"}, {"to", "rec.y"}}});
  };
  const std::complex<double> H = 1.0 / std::pow(std::complex<double>(1, tau), 3);
  auto check = [&](Diagram& d) {
    const Recording& r = d.recording("rec");
    double e = 0;
    for (std::size_t i = 1; i < r.rows(); ++i) {
      const double t = r.at(i, 0);
      e = std::max(e, std::abs(r.at(i, 1) - std::imag(H * std::polar(1.0, t))));
    }
    return e;
  };
  auto bdf = build(doc(variable("bdf", 1e-8, 1e-10)));
  const RunSummary sb = bdf->run();
  auto rk45 = build(doc(variable("rk45", 1e-8, 1e-10)));
  const RunSummary sr = rk45->run();
  EXPECT_LT(check(*bdf), 1e-6);
  EXPECT_LT(check(*rk45), 1e-6);
  EXPECT_GT(sb.accuracy.jacobians, 0);
  EXPECT_LT(sb.accuracy.evaluations * 10, sr.accuracy.evaluations)
      << "bdf " << sb.accuracy.evaluations << ", rk45 " << sr.accuracy.evaluations;
}

TEST(VariableStep, NoiseHitsEndStepsAndMatchAFineFixedStep) {
  // Noise held for 0.01 s into a lowpass: the input jumps at every hit, so a variable-step run
  // must end a step at each; then it agrees with rk4 at a fine step to the tolerance.
  const auto doc = [](json simulation) {
    simulation["t_end"] = 1.0;
    return graph(
        simulation,
        {{"src", {{"type", "constant"}, {"params", {{"value", 0.0}}}}},
         {"n", {{"type", "gaussian_noise"}, {"params", {{"sigma", 1.0}, {"period", 0.01}}}}},
         {"lp", {{"type", "lowpass"}, {"params", {{"tau", 0.02}}}}},
         {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y"}}, {"period", 0.01}}}}}},
        {{{"from", "src.y"}, {"to", "n.u"}},
         {{"from", "n.y"}, {"to", "lp.u"}},
         {{"from", "lp.y"}, {"to", "rec.y"}}});
  };
  auto fine = build(doc({{"dt", 1e-4}, {"solver", "rk4"}}));
  fine->run();
  auto adaptive = build(doc(variable("rk45", 1e-9, 1e-12)));
  const RunSummary s = adaptive->run();
  const Recording &a = fine->recording("rec"), &b = adaptive->recording("rec");
  ASSERT_EQ(a.rows(), b.rows());
  double e = 0, size = 0;
  for (std::size_t i = 0; i < a.rows(); ++i) {
    EXPECT_EQ(b.at(i, 0), static_cast<double>(i) * 0.01);
    e = std::max(e, std::abs(a.at(i, 1) - b.at(i, 1)));
    size = std::max(size, std::abs(a.at(i, 1)));
  }
  EXPECT_GT(size, 0.1);
  EXPECT_LT(e, 1e-6 * size);
  EXPECT_GE(s.steps, 100);  // a step ends at every hit
}

TEST(VariableStep, DelayedSineIsReadByTime) {
  // sin(t) through a transport delay of 0.5 under rk45: the history is sampled every dt from
  // the solver's dense output, whatever steps it takes (long ones before the input arrives).
  json blocks = {
      {"src", {{"type", "sine"}, {"params", {{"omega", 1.0}}}}},
      {"del", {{"type", "transport_delay"}, {"params", {{"delay", 0.5}}}}},
      {"lp", {{"type", "lowpass"}, {"params", {{"tau", 0.5}}}}},
      {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y", "f"}}, {"period", 0.25}}}}}};
  auto d =
      build(graph({{"t_end", 10.0}, {"solver", "rk45"}, {"rtol", 1e-9}, {"atol", 1e-12}}, blocks,
                  {{{"from", "src.y"}, {"to", "del.u"}},
                   {{"from", "del.y"}, {"to", "lp.u"}},
                   {{"from", "del.y"}, {"to", "rec.y"}},
                   {{"from", "lp.y"}, {"to", "rec.f"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  for (std::size_t i = 0; i < r.rows(); ++i) {
    const double t = r.at(i, 0);
    EXPECT_NEAR(r.at(i, 1), t < 0.5 ? 0.0 : std::sin(t - 0.5), 1e-6) << t;
  }
}

TEST(VariableStep, AMillionSamplesBetweenStepsStayOnTheirTimes) {
  // 10^6 samples of a delay's input between the steps of bdf, to t = 1000: the clock counts
  // hits (t_start + j period), so the last ones are as exact as the first, and the delayed sine
  // through a lowpass still matches its closed form, y = Im(H e^{j(t - 0.5)}), H = 1/(1 + j tau).
  const double tau = 0.5;
  json blocks = {
      {"src", {{"type", "sine"}, {"params", {{"omega", 1.0}}}}},
      {"del", {{"type", "transport_delay"}, {"params", {{"delay", 0.5}}}}},
      {"lp", {{"type", "lowpass"}, {"params", {{"tau", tau}}}}},
      {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y"}}, {"period", 10.0}}}}}};
  auto d = build(
      graph({{"t_end", 1000.0}, {"dt", 1e-3}, {"solver", "bdf"}, {"rtol", 1e-10}, {"atol", 1e-12}},
            blocks,
            {{{"from", "src.y"}, {"to", "del.u"}},
             {{"from", "del.y"}, {"to", "lp.u"}},
             {{"from", "lp.y"}, {"to", "rec.y"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.rows(), 101u);
  const std::complex<double> H = 1.0 / std::complex<double>(1, tau);
  for (std::size_t i = 5; i < r.rows(); ++i) {  // after the transient, e^(-t/tau)
    const double t = r.at(i, 0);
    EXPECT_EQ(t, 10.0 * static_cast<double>(i));
    EXPECT_NEAR(r.at(i, 1), std::imag(H * std::polar(1.0, t - 0.5)), 1e-7) << t;
  }
}

TEST(VariableStep, ASecondRunOfADiagramRepeatsTheFirst) {
  // What a study does: the same built diagram run again, through the blocks that sample or
  // hold between steps (the delays' histories, held noise), from a coarse dt.
  for (const char* solver : {"bdf", "rk45"}) {
    json blocks = {
        {"src", {{"type", "sine"}, {"params", {{"omega", 1.0}}}}},
        {"del", {{"type", "transport_delay"}, {"params", {{"delay", 0.5}}}}},
        {"half", {{"type", "constant"}, {"params", {{"value", 0.25}}}}},
        {"vd", {{"type", "variable_delay"}, {"params", {{"max_delay", 0.5}}}}},
        {"n", {{"type", "gaussian_noise"}, {"params", {{"sigma", 0.1}, {"period", 0.05}}}}},
        {"s", {{"type", "sum"}}},
        {"lp", {{"type", "lowpass"}, {"params", {{"tau", 1e-3}, {"order", 2}}}}},
        {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y"}}, {"period", 1.0}}}}}};
    auto d = build(
        graph({{"t_end", 4.0}, {"dt", 1e-3}, {"solver", solver}, {"rtol", 1e-10}, {"atol", 1e-10}},
              blocks,
              {{{"from", "src.y"}, {"to", "del.u"}},
               {{"from", "src.y"}, {"to", "vd.u"}},
               {{"from", "half.y"}, {"to", "vd.delay"}},
               {{"from", "del.y"}, {"to", "n.u"}},
               {{"from", "n.y"}, {"to", "s.u0"}},
               {{"from", "vd.y"}, {"to", "s.u1"}},
               {{"from", "s.y"}, {"to", "lp.u"}},
               {{"from", "lp.y"}, {"to", "rec.y"}}}));
    const RunSummary first = d->run();
    const std::vector<double> rows(d->recording("rec").data.begin(),
                                   d->recording("rec").data.end());
    const RunSummary second = d->run();
    EXPECT_EQ(first.accuracy.steps, second.accuracy.steps) << solver;
    EXPECT_EQ(first.accuracy.evaluations, second.accuracy.evaluations) << solver;
    EXPECT_EQ(rows,
              std::vector<double>(d->recording("rec").data.begin(), d->recording("rec").data.end()))
        << solver;
  }
}

TEST(SampleTimes, FixedStepRefusesAPeriodOffTheGrid) {
  const json doc = graph(sim(1.0, 0.01),
                         {{"src", {{"type", "constant"}, {"params", {{"value", 0.0}}}}},
                          {"n", {{"type", "gaussian_noise"}, {"params", {{"period", 0.015}}}}},
                          {"rec", memory_sink({"y"})}},
                         {{{"from", "src.y"}, {"to", "n.u"}}, {{"from", "n.y"}, {"to", "rec.y"}}});
  expect_error(error_of(doc), "/blocks/n/params/period", "not a whole number of steps of dt");
}

TEST(SampleTimes, VariableStepRefusesWhatCountsSteps) {
  const json blocks = {
      {"src", {{"type", "sine"}}},
      {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y"}}, {"every", 10}}}}}};
  const json conns = {{{"from", "src.y"}, {"to", "rec.y"}}};
  const json rk45 = {{"t_end", 1.0}, {"dt", 0.001}, {"solver", "rk45"}};
  expect_error(error_of(graph(rk45, blocks, conns)), "/blocks/rec", "(every x dt = 0.01 here)");
  json noisy = {
      {"src", {{"type", "sine"}}},
      {"n", {{"type", "gaussian_noise"}}},
      {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y"}}, {"period", 0.1}}}}}};
  expect_error(
      error_of(graph(rk45, noisy,
                     {{{"from", "src.y"}, {"to", "n.u"}}, {{"from", "n.y"}, {"to", "rec.y"}}})),
      "/blocks/n", "give `period`");
  json metric = {{"src", {{"type", "sine"}}}, {"m", {{"type", "metrics"}}}};
  expect_error(error_of(graph(rk45, metric,
                              {{{"from", "src.y"}, {"to", "m.estimate"}},
                               {{"from", "src.y"}, {"to", "m.reference"}}})),
               "/blocks/m", "give `period`");
}

TEST(SampleTimes, SolverKeysAreChecked) {
  const json blocks = {
      {"src", {{"type", "sine"}}},
      {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"y"}}, {"period", 0.1}}}}}};
  const json conns = {{{"from", "src.y"}, {"to", "rec.y"}}};
  auto with = [&](json extra) {
    json s = {{"t_end", 1.0}, {"dt", 0.01}};
    s.update(extra);
    return error_of(graph(s, blocks, conns));
  };
  expect_error(with({{"solver", "rk54"}}), "/simulation/solver", "(known: bdf, euler, rk4, rk45)");
  expect_error(with({{"solver", "rk45"}, {"rtol", 0}}), "/simulation/rtol", "must be > 0");
  expect_error(with({{"solver", "rk45"}, {"rtol", -1e-6}}), "/simulation/rtol", "must be > 0");
  expect_error(with({{"solver", "rk45"}, {"rtol", 1e-20}}), "/simulation/rtol", ">= 1e-14");
  expect_error(with({{"solver", "bdf"}, {"atol", 0}}), "/simulation/atol", "must be > 0");
  expect_error(with({{"solver", "bdf"}, {"max_step", 0}}), "/simulation/max_step", "must be > 0");
  expect_error(with({{"solver", "rk45"}, {"rtol", "tight"}}), "/simulation/rtol",
               "must be a number");
  expect_error(with({{"rtol", 1e-6}}), "/simulation/rtol", "rk4 takes fixed steps");
}

TEST(SampleTimes, KalmanMeasuresOncePerSample) {
  // The runtime calls the update at each sample, before the outputs there: one measurement a
  // sample, where the filter used to measure in both its outputs and its update.
  json blocks = {{"src", {{"type", "sine"}}},
                 {"kf",
                  {{"type", "kalman_differentiator"},
                   {"params", {{"order", 3}, {"period", 0.01}, {"steady_state", true}}}}},
                 {"rec", memory_sink({"x"})}};
  auto d = build(graph(sim(1.0, 0.001), blocks,
                       {{{"from", "src.y"}, {"to", "kf.u"}}, {{"from", "kf.x"}, {"to", "rec.x"}}}),
                 {}, with_plugins());
  const RunSummary s = d->run();
  ASSERT_EQ(s.reports.size(), 1u);
  EXPECT_EQ(s.reports[0].second["measurements"], 101);
}

TEST(Accuracy, FixedStepEstimateBoundsTheOscillatorsError) {
  // The oscillator's errors are never forgotten (no decaying mode): the estimate sums the local
  // errors over the run, which for this linear system is the true error within a small factor.
  const Oscillator o;
  for (const double dt : {0.04, 0.01}) {
    auto d = build(o.doc({{"dt", dt}, {"solver", "rk4"}}, 0));
    const RunSummary s = d->run();
    const double e = Oscillator::worst(o, d->recording("rec"));
    const double estimate = s.accuracy.error_estimate;  // relative to scales of about 1
    EXPECT_GT(estimate, e / 3) << dt;
    EXPECT_LT(estimate, 3 * e) << dt;
    EXPECT_EQ(s.accuracy.steps, s.steps);
    EXPECT_GT(s.accuracy.evaluations, 4 * s.steps);
  }
}

}  // namespace
}  // namespace blockflow::test
