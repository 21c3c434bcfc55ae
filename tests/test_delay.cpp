// transport_delay: y(t) = u(t - delay) against the closed form sin(t - delay), with the error of
// each interpolation bounded by the Lagrange remainder, and its convergence order.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

struct DelayRun {
  double delay = 0.3141, dt = 0.01, t_start = 0, t_end = 3;
  std::string interpolation = "cubic";
  json initial = 0.0;
  json amplitude = 1.0, phase = 0.0;

  std::unique_ptr<Diagram> run() const {
    auto d = build(graph(
        {{"t_start", t_start}, {"t_end", t_end}, {"dt", dt}},
        {{"src", {{"type", "sine"}, {"params", {{"amplitude", amplitude}, {"phase", phase}}}}},
         {"del",
          {{"type", "transport_delay"},
           {"params", {{"delay", delay}, {"interpolation", interpolation}, {"initial", initial}}}}},
         {"rec", {{"type", "memory_sink"}}}},
        {{{"from", "src.y"}, {"to", "del.u"}}, {{"from", "del.y"}, {"to", "rec.u"}}}));
    d->run();
    return d;
  }
};

/// Position of y(t)'s source time in samples since t_start, and its fraction in [0, 1).
double samples(const DelayRun& c, double t) {
  return (t - c.delay - c.t_start) / c.dt;
}

/// |x (x-1) (x-2) (x-3)|: the 4-point Lagrange remainder factor at x on the stencil 0..3.
double omega4(double x) {
  return std::abs(x * (x - 1) * (x - 2) * (x - 3));
}

struct Errors {
  double max = 0;    // max |y - sin(t - delay)| over t >= t_start + delay
  double bound = 0;  // max of the Lagrange remainder bound over the same t
};

/// Compares a scalar run of sin(t) with sin(t - delay). The remainder bound, with
/// max|sin^(n)| = 1: linear |f (1 - f)| dt^2 / 2; cubic on samples i-1..i+2 (x = 1 + f)
/// omega4(x) dt^4 / 24.
Errors errors(const DelayRun& c) {
  auto d = c.run();
  const Recording& r = d->recording("rec");
  EXPECT_EQ(r.rows(), static_cast<std::size_t>(std::lround((c.t_end - c.t_start) / c.dt)) + 1);
  Errors e;
  for (std::size_t k = 0; k < r.rows(); ++k) {
    const double t = r.at(k, 0), y = r.at(k, 1);
    const double s = samples(c, t);
    if (s < 1) continue;  // the first sample interval uses the stencil 0..3; checked elsewhere
    const double f = s - std::floor(s);
    e.max = std::max(e.max, std::abs(y - std::sin(t - c.delay)));
    e.bound =
        std::max(e.bound, c.interpolation == "linear" ? f * (1 - f) * c.dt * c.dt / 2
                                                      : omega4(1 + f) * std::pow(c.dt, 4) / 24);
  }
  return e;
}

TEST(Delay, NonIntegerDelayFollowsTheClosedForm) {
  // delay / dt = 31.41: every output is interpolated between samples.
  DelayRun c;
  for (const char* interp : {"cubic", "linear"}) {
    SCOPED_TRACE(interp);
    c.interpolation = interp;
    const Errors e = errors(c);
    EXPECT_GT(e.bound, 0.0);
    // The error is the interpolant's: within its remainder bound (plus round-off), and close to
    // it somewhere (|sin| reaches 1 on the range).
    EXPECT_LE(e.max, e.bound * (1 + 1e-6) + 1e-14);
    EXPECT_GE(e.max, 0.5 * e.bound);
  }
}

TEST(Delay, CubicIsFarMoreAccurateThanLinear) {
  DelayRun c;
  const Errors cubic = errors(c);
  c.interpolation = "linear";
  const Errors linear = errors(c);
  EXPECT_LT(cubic.max, 1e-9);
  EXPECT_GT(linear.max, 1e-6);
  EXPECT_LT(cubic.max * 1000, linear.max);
}

TEST(Delay, WholeRunIncludingTheFirstIntervalIsWithinTheUniformBound) {
  // Over any stencil position x in [0, 3], omega4(x) <= 1: every cubic output after
  // t_start + delay is within dt^4 / 24 of the truth.
  DelayRun c;
  auto d = c.run();
  const Recording& r = d->recording("rec");
  for (std::size_t k = 0; k < r.rows(); ++k) {
    const double t = r.at(k, 0);
    if (samples(c, t) < 0) continue;
    EXPECT_LE(std::abs(r.at(k, 1) - std::sin(t - c.delay)), std::pow(c.dt, 4) / 24 + 1e-15)
        << "t=" << t;
  }
}

/// Max errors for dt, dt/2, dt/4.
std::vector<Errors> refine(DelayRun c) {
  std::vector<Errors> out;
  for (int i = 0; i < 3; ++i, c.dt /= 2)
    out.push_back(errors(c));
  return out;
}

TEST(Delay, CubicIsFourthOrderLinearSecondOrder) {
  // delay / dt = 31 + 1/3, 62 + 2/3, 125 + 1/3: the sample fraction alternates between 2/3 and 1/3,
  // where both remainder factors are equal (they are symmetric about the middle of the
  // interval), so the error constant is the same at every dt and the ratios are the orders'.
  DelayRun c;
  c.delay = 0.31 + 1.0 / 300;
  for (const auto& [interp, lo, hi] :
       {std::tuple{"cubic", 12.0, 20.0}, std::tuple{"linear", 3.5, 4.5}}) {
    SCOPED_TRACE(interp);
    c.interpolation = interp;
    const auto e = refine(c);
    for (std::size_t i = 1; i < e.size(); ++i) {
      EXPECT_GE(e[i - 1].max / e[i].max, lo) << e[i - 1].max << " -> " << e[i].max;
      EXPECT_LE(e[i - 1].max / e[i].max, hi) << e[i - 1].max << " -> " << e[i].max;
    }
  }
}

TEST(Delay, NormalisedErrorConvergesAtTheOrderForAnyDelay) {
  // With delay = 0.3141 the sample fraction differs at each dt (0.59, 0.18, 0.36), so the raw
  // ratios are off 16 and 4 by the remainder factor; divided by it, they are the orders'.
  DelayRun c;
  for (const auto& [interp, lo, hi] :
       {std::tuple{"cubic", 12.0, 20.0}, std::tuple{"linear", 3.5, 4.5}}) {
    SCOPED_TRACE(interp);
    c.interpolation = interp;
    const auto e = refine(c);
    const int order = std::string(interp) == "cubic" ? 4 : 2;
    for (std::size_t i = 1; i < e.size(); ++i) {
      // bound = factor * dt^order / n!, so error / bound * dt^order isolates dt^order.
      const double before = e[i - 1].max / e[i - 1].bound;
      const double after = e[i].max / e[i].bound;
      const double ratio = std::pow(2.0, order) * before / after;
      EXPECT_GE(ratio, lo);
      EXPECT_LE(ratio, hi);
    }
  }
}

TEST(Delay, OutputIsInitialBeforeStartPlusDelay) {
  DelayRun c;
  c.t_start = 1;
  c.t_end = 2;
  c.initial = 0.7;
  auto d = c.run();
  const Recording& r = d->recording("rec");
  std::size_t held = 0;
  for (std::size_t k = 0; k < r.rows(); ++k) {
    const double t = r.at(k, 0);
    if (t < c.t_start + c.delay) {
      EXPECT_EQ(r.at(k, 1), 0.7) << "t=" << t;
      ++held;
    } else {
      EXPECT_NEAR(r.at(k, 1), std::sin(t - c.delay), 1e-9) << "t=" << t;
    }
  }
  // t = 1.00, 1.01, ..., 1.31 are before 1.3141.
  EXPECT_EQ(held, 32u);
}

TEST(Delay, DelayEqualToDtRepeatsThePreviousSample) {
  DelayRun c;
  c.delay = c.dt;
  c.initial = -4;
  auto d = c.run();
  const Recording& r = d->recording("rec");
  EXPECT_EQ(r.at(0, 1), -4.0);
  for (std::size_t k = 1; k < r.rows(); ++k)
    EXPECT_NEAR(r.at(k, 1), std::sin(r.at(k - 1, 0)), 1e-12) << "t=" << r.at(k, 0);
}

TEST(Delay, ANewSampleChangesTheOutputsExactlyWhenTheHistoryNotesIt) {
  // The runtime records the delay's input (Block::record_input) and keeps the outputs at t_k
  // after it adds sample k unless a read since the last sample noted that it depended on the
  // newest one (InputHistory::take_read_newest). So where the note is not set, the outputs at
  // t_k after the push must be the ones before it, bit for bit. Checked at every major step from
  // the start (the initial output, the clamped stencils near sample 0) on, on and off the grid
  // of dt, for a scalar (the inline common path) and a width-2 signal (the general one); and the
  // note must be set where the push does change them.
  for (const char* interp : {"cubic", "linear"})
    for (const double t_start : {0.0, 0.3713})
      for (const std::size_t w : {1, 2})
        for (const double ratio : {1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 4.5, 5.0, 5.3, 8.0, 40.5}) {
          SCOPED_TRACE(std::string(interp) + ", t_start " + std::to_string(t_start) + ", width " +
                       std::to_string(w) + ", delay/dt " + std::to_string(ratio));
          DelayRun c;
          c.interpolation = interp;
          c.t_start = t_start;
          c.t_end = t_start + 1;
          c.delay = ratio * c.dt;
          if (w == 2) c.amplitude = {1, 2};
          auto d = c.run();
          Block& del = d->block("del");
          EXPECT_FALSE(del.has_update());
          ASSERT_EQ(del.recorded_inputs().size(), 1u);
          InputHistory& history = *del.recorded_inputs()[0].history;
          std::vector<double> u(w), y(w), before(w);
          const ConstVec in[] = {ConstVec(u)};
          const Vec out[] = {Vec(y)};
          del.initialize(t_start, {});
          history.clear();
          std::int64_t noted = 0, changed = 0;
          for (std::int64_t k = 0; k < 200; ++k) {
            const double t = t_start + static_cast<double>(k) * c.dt;
            del.outputs(t, {}, Inputs(in, 1), Outputs(out, 1));
            before = y;
            for (std::size_t e = 0; e < w; ++e)
              u[e] = std::sin(3 * t + static_cast<double>(e)) + 2;  // never 0: a new sample shows
            const bool note = history.take_read_newest();
            history.push(u);
            del.outputs(t, {}, Inputs(in, 1), Outputs(out, 1));
            history.take_read_newest();  // this read is not the runtime's
            noted += note;
            changed += y != before;
            if (!note) {
              EXPECT_EQ(y, before) << "t = " << t;
            }
          }
          // Past the first samples, a stencil that ends before sample k (i + 2 < k, i = floor(k
          // - ratio)) is not noted: from delay/dt > 2 for the cubic, > 1 for the linear (which
          // reads i and i + 1); at the bound itself rounding in t decides. Below it every step
          // is noted, and the note is no false alarm: at delay/dt = 1.5 the cubic stencil
          // reaches the sample the push adds, which moves the output at most steps.
          const double reach = std::string(interp) == "cubic" ? 2 : 1;
          if (ratio > reach) {
            EXPECT_LT(noted, 5);
          } else if (ratio < reach) {
            EXPECT_GT(noted, 190);
          }
          if (ratio == 1.5 && std::string(interp) == "cubic") {
            EXPECT_GT(changed, 150);
          }
        }
}

TEST(Delay, DelayEqualToDtAtSolverStages) {
  // The delay feeds an integrator, so rk4 asks for y at t + dt/2 and t + dt, where the delay
  // needs input up to the newest sample. x(t) = int_0^t y = 1 - cos(t - dt) for t >= dt.
  const double dt = 0.01;
  auto d = build(graph({{"t_end", 3}, {"dt", dt}},
                       {{"src", {{"type", "sine"}}},
                        {"del", {{"type", "transport_delay"}, {"params", {{"delay", dt}}}}},
                        {"int", {{"type", "integrator"}}},
                        {"rec", {{"type", "memory_sink"}}}},
                       {{{"from", "src.y"}, {"to", "del.u"}},
                        {{"from", "del.y"}, {"to", "int.u"}},
                        {{"from", "int.y"}, {"to", "rec.u"}}}));
  d->run();
  const Recording& r = d->recording("rec");
  for (std::size_t k = 1; k < r.rows(); ++k) {
    const double t = r.at(k, 0);
    EXPECT_NEAR(r.at(k, 1), 1 - std::cos(t - dt), 1e-8) << "t=" << t;
  }
}

TEST(Delay, WidthTwoInput) {
  // y_i(t) = a_i sin(t - delay + phase_i) after the delay, initial_i before.
  for (const char* interp : {"cubic", "linear"}) {
    SCOPED_TRACE(interp);
    DelayRun c;
    c.interpolation = interp;
    c.amplitude = {1, 2};
    c.phase = {0, 1};
    c.initial = {0.7, -0.2};
    auto d = c.run();
    const Recording& r = d->recording("rec");
    ASSERT_EQ(r.columns, (std::vector<std::string>{"t", "del.y[0]", "del.y[1]"}));
    const double a[2] = {1, 2}, ph[2] = {0, 1}, init[2] = {0.7, -0.2};
    const double tol =
        std::string(interp) == "cubic" ? 2 * std::pow(c.dt, 4) / 24 : 2 * c.dt * c.dt / 8;
    for (std::size_t k = 0; k < r.rows(); ++k) {
      const double t = r.at(k, 0);
      for (std::size_t e = 0; e < 2; ++e) {
        if (t < c.delay)
          EXPECT_EQ(r.at(k, 1 + e), init[e]);
        else
          EXPECT_NEAR(r.at(k, 1 + e), a[e] * std::sin(t - c.delay + ph[e]), tol) << "t=" << t;
      }
    }
  }
}

TEST(Delay, LongDelayWrapsTheHistoryManyTimes) {
  // 2.5 s of delay at dt = 0.001 over 10 s: the ring buffer is reused four times over.
  DelayRun c;
  c.delay = 2.5;
  c.dt = 0.001;
  c.t_end = 10;
  auto d = c.run();
  const Recording& r = d->recording("rec");
  double worst = 0;
  for (std::size_t k = 0; k < r.rows(); ++k) {
    const double t = r.at(k, 0);
    if (t >= c.delay) worst = std::max(worst, std::abs(r.at(k, 1) - std::sin(t - c.delay)));
  }
  EXPECT_LT(worst, 1e-12);
}

}  // namespace
}  // namespace blockflow::test
